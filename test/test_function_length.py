"""No function over 60 lines in models/, sim/ and nodes/ (issue 14): long kernels are split
into named sub-steps. EXCEPTIONS lists any that must stay long, with the reason."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "intarder_ros"
MAX_LINES = 60
EXCEPTIONS: dict[str, str] = {}  # "sim/engine.py:run": "why it must stay long"


def long_functions(src: str, name: str) -> list[str]:
    return [f"{name}:{n.name} ({n.end_lineno - n.lineno + 1} lines)" for n in ast.walk(ast.parse(src))
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > MAX_LINES
            and f"{name}:{n.name}" not in EXCEPTIONS]


def test_no_long_functions_in_models_sim_and_nodes():
    found = [f for folder in ("models", "sim", "nodes") for path in sorted((PKG / folder).rglob("*.py"))
             for f in long_functions(path.read_text(), path.relative_to(PKG).as_posix())]
    assert not found, found


def test_the_check_sees_a_long_function():
    body = "def f():\n" + "    x = 1\n" * MAX_LINES
    assert long_functions(body, "m.py") == ["m.py:f (61 lines)"]
    assert long_functions("def g():\n    return 1\n", "m.py") == []
