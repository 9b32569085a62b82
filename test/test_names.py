"""No two classes in the package share a name (issue 30): `EcuSide` was both the CAN bus role
(can/roles.py) and the gateway's mixin of its ECU topics, and can_gateway.py used both. A reader who
meets a class name, or greps for it, must land on one definition."""
import ast
from collections import defaultdict
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "intarder_ros"


def shared_class_names(modules: dict[str, str]) -> dict[str, list[str]]:
    """class name -> the modules (module name -> source) that define it, for each name defined in more than
    one; nested classes count (ast.walk)."""
    where = defaultdict(set)
    for module, src in modules.items():
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, ast.ClassDef):
                where[node.name].add(module)
    return {name: sorted(mods) for name, mods in where.items() if len(mods) > 1}


def package_sources() -> dict[str, str]:
    return {str(p.relative_to(PKG.parent)): p.read_text() for p in sorted(PKG.rglob("*.py"))}


def test_no_two_classes_in_the_package_share_a_name():
    assert shared_class_names(package_sources()) == {}


def test_the_check_sees_a_class_name_defined_in_two_modules():
    fake = {"p/roles.py": "class EcuSide:\n    pass\n",
            "p/ecu_topics.py": "class EcuTopics:\n    pass\n\n\nclass EcuSide(EcuTopics):\n    pass\n",
            "p/nested.py": "def f():\n    class Status:\n        pass\n",
            "p/status.py": "class Level:\n    class Status:\n        pass\n"}
    assert shared_class_names(fake) == {"EcuSide": ["p/ecu_topics.py", "p/roles.py"],
                                        "Status": ["p/nested.py", "p/status.py"]}
    assert shared_class_names({"p/a.py": "class A:\n    pass\n", "p/b.py": "A = 1\n"}) == {}
