"""Function size across the whole package (issues 14, 20 and 30): no function over 60 lines, none
with more than 8 positional parameters. Each allow-list entry of the length says why it stays; the
parameter count has no allow-list (the numba kernels take grouped inputs, issue 30)."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "intarder_ros"
MAX_LINES = 60
MAX_POSITIONAL = 8
# "area/file.py:function": why it must stay long
LONG_ALLOWED: dict[str, str] = {
    "analysis/cli.py:register": "one argparse sub-command per block: flat declarations, nothing to split out",
    "bags/bench.py:run": "a benchmark script: its steps are the figures it writes, in the order of the JSON",
    "can/bench.py:cycle_run": "a benchmark script: one measured run, set-up, timed loop and figures in sequence",
    "analysis/fit.py:fit_model": "left for a later clean-up (issue 20 named nodes/, sim/ and the CLI): restarts, "
                                 "bounds and the result in one optimiser loop",
    "analysis/frf_signal.py:margins": "left for a later clean-up: the gain and phase margins' search in one pass",
    "bags/player.py:play": "left for a later clean-up: the replay loop with pacing, acks and the live path",
    "bags/validate_io.py:read_bag": "left for a later clean-up: one pass over the bag that fills every series",
}


def _functions(src: str):
    return [n for n in ast.walk(ast.parse(src)) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def long_functions(src: str, name: str, allowed=LONG_ALLOWED) -> list[str]:
    return [f"{name}:{n.name} ({n.end_lineno - n.lineno + 1} lines)" for n in _functions(src)
            if n.end_lineno - n.lineno + 1 > MAX_LINES and f"{name}:{n.name}" not in allowed]


def positional(n) -> int:
    return len([a for a in n.args.posonlyargs + n.args.args if a.arg not in ("self", "cls")])


def many_positional(src: str, name: str) -> list[str]:
    return [f"{name}:{n.name} ({positional(n)} positional)" for n in _functions(src) if positional(n) > MAX_POSITIONAL]


def _package():
    return [(path.read_text(), path.relative_to(PKG).as_posix()) for path in sorted(PKG.rglob("*.py"))]


def test_no_long_functions_in_the_package():
    found = [f for src, name in _package() for f in long_functions(src, name)]
    assert not found, found


def test_no_function_takes_more_than_8_positional_parameters():
    found = [f for src, name in _package() for f in many_positional(src, name)]
    assert not found, found


def test_every_allowed_entry_still_exists_and_still_needs_it():
    """An entry whose function was split, renamed or slimmed must leave the list."""
    funcs = {f"{name}:{n.name}": n for src, name in _package() for n in _functions(src)}
    stale = [k for k in LONG_ALLOWED if k not in funcs or funcs[k].end_lineno - funcs[k].lineno + 1 <= MAX_LINES]
    assert not stale, stale
    assert all(why.strip() for why in LONG_ALLOWED.values())


def test_the_checks_see_a_long_function_and_a_long_parameter_list():
    body = "def f():\n" + "    x = 1\n" * MAX_LINES
    assert long_functions(body, "m.py") == ["m.py:f (61 lines)"]
    assert long_functions("def g():\n    return 1\n", "m.py") == []
    assert many_positional("def h(a, b, c, d, e, f, g, h, i):\n    pass\n", "m.py") == ["m.py:h (9 positional)"]
    assert many_positional("def h(self, a, b, c, d, e, f, g, h, *, i):\n    pass\n", "m.py") == []


def test_no_file_of_the_node_graph_is_over_450_lines():
    """Issues 20 and 30: the 1 kHz machinery in rooms of its own; a newcomer reads one job a file."""
    files = [p for d in ("nodes", "runtime", "graph") for p in sorted((PKG / d).rglob("*.py"))]
    long = {p.relative_to(PKG).as_posix(): n for p in files if (n := len(p.read_text().splitlines())) > 450}
    assert not long, long
