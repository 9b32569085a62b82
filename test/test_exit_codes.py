"""Exit codes have one home, intarder_ros/exit_codes.py (issue 30): every command and node process
returns its members, no number means two things, and the README's table lists exactly them.

The rule the package is held to (an AST scan of every module but exit_codes.py):
- no module or class binds an int other than 0 to a name of an exit code: one with EXIT in it
  (EXIT_CAN, BUS_EXIT) or an ExitCode member's name (INTERRUPTED = 130; a Level.OK = 0 is no code);
- no code is made from a number: an int literal other than 0 (-9 too), or `128 + ...`, is not
  - returned (directly or as a branch of `a if c else b`),
  - passed to sys.exit, os._exit, exit or SystemExit,
  - assigned to a name or attribute that holds a code (code, rc, exit_code, *_code, *_rc; there
    `code or 5` counts too);
- `128 + ...` appears nowhere: a signal's code comes from for_signal.
0 stays a literal where it means "nothing happened" (`code = 0` before a run), and a function may
return another number by expression (`int(bool(x))`, `width or 1`): only literals are codes.
"""
import ast
import re
import signal
from pathlib import Path

from intarder_ros.exit_codes import ExitCode, for_signal, signal_of

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "intarder_ros"
HOME = PKG / "exit_codes.py"
EXIT_CALLS = {"sys.exit", "os._exit", "exit", "SystemExit"}


def _is_int(node) -> bool:
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        node = node.operand
    return isinstance(node, ast.Constant) and type(node.value) is int


def _signal_sum(node) -> bool:
    """`128 + x` (or `x + 128`): a signal's exit code made by hand."""
    return (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add)
            and any(isinstance(s, ast.Constant) and s.value == 128 for s in (node.left, node.right)))


def _literal_code(node, with_or: bool) -> bool:
    """An exit code made from a number: a literal other than 0, `128 + x`, or a branch of a
    conditional that is one (with_or: also an operand of `or` / `and`)."""
    if isinstance(node, ast.IfExp):
        return _literal_code(node.body, with_or) or _literal_code(node.orelse, with_or)
    if with_or and isinstance(node, ast.BoolOp):
        return any(_literal_code(v, with_or) for v in node.values)
    if _is_int(node):
        return ast.literal_eval(node) != 0
    return _signal_sum(node)


def _holds_code(target) -> bool:
    name = target.id if isinstance(target, ast.Name) else target.attr if isinstance(target, ast.Attribute) else ""
    return name in ("code", "rc") or name.endswith(("_code", "_rc")) or "exit" in name.lower()


def _code_name(name: str) -> bool:
    return "EXIT" in name.upper() or name in ExitCode.__members__


def _bindings(body):
    """(target, value) of the assignments directly in a module or class body."""
    for node in body:
        if isinstance(node, ast.Assign):
            yield from ((t, node.value) for t in node.targets)
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            yield node.target, node.value


def exit_codes_outside_home(source: str) -> list[str]:
    """Where `source` defines an exit code of its own (the rule in the module doc), as "line: text"."""
    tree = ast.parse(source)
    found = []
    scopes = [tree.body] + [n.body for n in ast.walk(tree) if isinstance(n, ast.ClassDef)]
    for body in scopes:
        for target, value in _bindings(body):
            if isinstance(target, ast.Name) and _code_name(target.id) and _literal_code(value, with_or=False):
                found.append(target)
    for node in ast.walk(tree):
        if isinstance(node, ast.Return) and node.value is not None and _literal_code(node.value, with_or=False):
            found.append(node)
        elif isinstance(node, ast.Call) and ast.unparse(node.func) in EXIT_CALLS and node.args \
                and _literal_code(node.args[0], with_or=True):
            found.append(node)
        elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)) and node.value is not None:
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(_holds_code(t) for t in targets) and _literal_code(node.value, with_or=True):
                found.append(node)
        elif _signal_sum(node):
            found.append(node)
    lines = source.splitlines()
    return [f"{n}: {lines[n - 1].strip()}" for n in sorted({node.lineno for node in found})]


def test_no_exit_code_is_defined_outside_its_home():
    hits = {}
    for path in sorted(PKG.rglob("*.py")):
        if path != HOME:
            found = exit_codes_outside_home(path.read_text())
            if found:
                hits[str(path.relative_to(ROOT))] = found
    assert hits == {}


def test_the_scan_finds_a_planted_exit_code():
    planted = """
import os, sys
EXIT_BUS_LOST = 3
INTERRUPTED: int = 130
class Watch:
    STALL_EXIT = 4
def cmd(args):
    if args.bad:
        return 2
    return 1 if args.failed else 0
def node(self, signum):
    self.exit_code = 128 + signum
    code = 0
    code = code or 5
    rc = -9
def main():
    sys.exit(6)
    os._exit(130)
    raise SystemExit(1)
"""
    found = exit_codes_outside_home(planted)
    lines = {int(f.split(":")[0]) for f in found}
    assert lines == {3, 4, 6, 9, 10, 12, 14, 15, 17, 18, 19}, found


def test_the_scan_leaves_codes_from_the_enum_and_numbers_that_are_no_codes():
    clean = """
import sys
from intarder_ros.exit_codes import ExitCode, for_signal
EXIT_HINT = "press Ctrl-C"
class Level:
    OK = 0
    WARN = 1
def cmd(args):
    if args.bad:
        return ExitCode.BAD_INPUT
    return ExitCode.CHECK_FAILED if args.failed else ExitCode.OK
def node(self, signum):
    self.exit_code = for_signal(signum)
    code = 0
    return 0
def flag(x):
    return int(bool(x))
def width(f):
    return f.get("length", 0) or 1
def scaled(x):
    count = 3
    return x * 2
def main():
    sys.exit(main())
"""
    assert exit_codes_outside_home(clean) == []


def test_no_two_codes_share_a_number():
    values = [m.value for m in ExitCode.__members__.values()]  # __members__ holds aliases too
    assert len(values) == len(set(values)), values


def test_the_signal_codes_are_for_signals():
    assert ExitCode.SIGHUP == for_signal(signal.SIGHUP) and ExitCode.INTERRUPTED == for_signal(signal.SIGINT)
    assert ExitCode.SIGTERM == for_signal(signal.SIGTERM) and ExitCode.STDOUT_CLOSED == for_signal(signal.SIGPIPE)
    assert signal_of(ExitCode.SIGTERM) == signal.SIGTERM and signal_of(ExitCode.NODE_DIED) is None
    assert signal_of(for_signal(31)) == 31 and signal_of(160) is None and signal_of(128) is None


def readme_codes() -> list[int]:
    """The numbers in the first column of README.md's exit code table."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index("Exit codes,"):]
    table = re.match(r"[^\n]*\n\n((?:\|[^\n]*\n)+)", section).group(1).splitlines()[2:]
    return [int(n) for row in table for n in row.split("|")[1].split(",")]


def test_the_readme_table_lists_exactly_the_enum():
    codes = readme_codes()
    assert len(codes) == len(set(codes)) and set(codes) == {m.value for m in ExitCode}, codes
