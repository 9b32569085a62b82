"""The package's module-level import arrows (issue 14): no import cycles, nothing outside
nodes/ reaches up into nodes/ at import time, models/ stays free of sim/, nodes/ and ROS
(it may use units and paths, which finds the parameter files).

Imports inside functions (lazy, e.g. the one CLI entry that starts the recorder node)
are not arrows here: they run only when that command runs."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "intarder_ros"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _top_level_imports(tree: ast.Module):
    """Import statements run at import time: module body, also under if/try (not TYPE_CHECKING)."""
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If) and "TYPE_CHECKING" not in ast.unparse(node.test):
            todo += node.body + node.orelse
        elif isinstance(node, ast.Try):
            todo += node.body + node.orelse + node.finalbody + [s for h in node.handlers for s in h.body]


def import_graph(modules: dict[str, str]) -> dict[str, set[str]]:
    """module name -> package modules it imports at import time (modules: name -> source)."""
    graph = {}
    for name, src in modules.items():
        is_pkg = src.startswith("#pkg\n")
        base = name.split(".") if is_pkg else name.split(".")[:-1]
        deps = set()
        for node in _top_level_imports(ast.parse(src)):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                stem = base[:len(base) - node.level + 1] if node.level else []
                mod = ".".join(stem + ([node.module] if node.module else []))
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod for a in node.names]
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    deps.add(t)
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    found, state = [], {}

    def visit(n, stack):
        state[n] = 1
        for d in sorted(graph.get(n, ())):
            if state.get(d) == 1:
                found.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d, stack + [d])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    return found


def package_graph() -> dict[str, set[str]]:
    modules = {}
    for path in PKG.rglob("*.py"):
        src = path.read_text()
        modules[_module_name(path)] = ("#pkg\n" + src) if path.name == "__init__.py" else src
    return import_graph(modules)


def test_no_import_cycles():
    assert cycles(package_graph()) == []


def test_nothing_outside_nodes_imports_nodes_at_import_time():
    up = {m: sorted(d for d in deps if d.startswith("intarder_ros.nodes"))
          for m, deps in package_graph().items() if not m.startswith("intarder_ros.nodes")}
    assert not {m: d for m, d in up.items() if d}


def test_models_depend_only_on_models_units_and_paths():
    graph = package_graph()
    bad = {m: sorted(d for d in deps if not d.startswith(("intarder_ros.models", "intarder_ros.units", "intarder_ros.paths")))
           for m, deps in graph.items() if m.startswith("intarder_ros.models")}
    assert not {m: d for m, d in bad.items() if d}


def test_the_checks_see_a_cycle_and_an_upward_arrow():
    g = import_graph({"p.a": "from . import b\n", "p.b": "from .a import x\n", "p.c": "def f():\n    from . import a\n"})
    assert cycles(g) == [["p.a", "p.b", "p.a"]]
    assert g["p.c"] == set()  # lazy: not an arrow
    g = import_graph({"intarder_ros.bags.cli": "from intarder_ros.nodes.bag_recorder import run\n",
                      "intarder_ros.nodes.bag_recorder": ""})
    assert g["intarder_ros.bags.cli"] == {"intarder_ros.nodes.bag_recorder"}


def test_models_never_import_ros():
    hits = [p.name for p in (PKG / "models").rglob("*.py") if any(
        (isinstance(n, ast.Import) and any(a.name.split(".")[0] == "rclpy" for a in n.names))
        or (isinstance(n, ast.ImportFrom) and (n.module or "").split(".")[0] == "rclpy")
        for n in ast.walk(ast.parse(p.read_text())))]
    assert hits == []
