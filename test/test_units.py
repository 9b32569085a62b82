"""Units and physical constants have one home, intarder_ros/units.py (issue 14).

Outside units.py no package module may write km/h <-> m/s (3.6), gravity
(9.81, 9.80665), 0 degC in kelvin (273.15) or the rpm <-> rad/s factor
(60 / (2 pi), 30 / pi) as a bare number, nor define its own copy of a
constant units.py holds.
"""
import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

from intarder_ros import units

PKG = Path(__file__).resolve().parents[1] / "intarder_ros"

# files not yet converted, each owned by another branch (the lead: nodes/; sweep/):
# they empty this list. A file listed here without a finding fails the test: take it off.
ALLOW: set[str] = set()

BARE = {3.6, 9.81, 9.80665, 273.15}
RPM_FACTOR = re.compile(r"60(\.0*)?/\(2(\.0*)?\*(math\.|np\.|numpy\.)?pi\)|30(\.0*)?/(math\.|np\.|numpy\.)?pi\b"
                        r"|\bpi/30\b|\bpi/30\.0*")
CONSTANT_NAMES = {name for name in vars(units) if name.isupper()} | {"G", "RPM", "KMH", "G_MPS2"}


def findings(src: str) -> list[str]:
    out = []
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.NUMBER:
            try:
                value = float(tok.string)
            except ValueError:
                continue
            if value in BARE:
                out.append(f"{tok.start[0]}: bare {tok.string}")
    code = "".join(t.string for t in tokenize.generate_tokens(io.StringIO(src).readline)
                   if t.type not in (tokenize.COMMENT, tokenize.STRING, tokenize.NL, tokenize.NEWLINE))
    out += [f"rpm factor {m.group(0)}" for m in RPM_FACTOR.finditer(code)]
    for node in ast.parse(src).body:
        if isinstance(node, ast.Assign) and any(isinstance(c, ast.Constant) for c in ast.walk(node.value)):
            out += [f"{node.lineno}: own copy of {t.id}" for t in node.targets
                    if isinstance(t, ast.Name) and t.id in CONSTANT_NAMES]
    return out


def package_findings() -> dict[str, list[str]]:
    found = {}
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG).as_posix()
        if rel != "units.py":
            f = findings(path.read_text())
            if f:
                found[rel] = f
    return found


def test_no_bare_unit_factors_outside_units_py():
    found = {k: v for k, v in package_findings().items() if k not in ALLOW}
    assert not found, f"use intarder_ros.units instead: {found}"


def test_allow_list_only_holds_files_still_to_convert():
    found = package_findings()
    assert all(name.startswith(("nodes/", "sweep/")) for name in ALLOW)
    done = sorted(name for name in ALLOW if name not in found)
    assert not done, f"no bare unit factors left in {done}: take them off ALLOW"


def test_the_check_sees_each_kind_of_offence():
    assert findings("v = x / 3.6\n")
    assert findings("f = m * 9.81\n")
    assert findings("RPM = 60.0 / (2.0 * math.pi)\n")
    assert findings("w = n * math.pi / 30\n")
    assert findings("PA_PER_BAR = 1.0e5\n")
    assert findings("t_K = t + 273.15\n")
    assert not findings("from intarder_ros.units import KMH_PER_MPS\nv = x / KMH_PER_MPS  # not 3.6\n")
    assert not findings('s = "Fig. 3.6"\nRPM = RPM_PER_RAD_S\n')


def test_factors_have_their_values():
    import math

    assert units.KMH_PER_MPS == 3.6
    assert units.RPM_PER_RAD_S == 60.0 / (2.0 * math.pi)
    assert units.rpm_to_rad_s(units.rad_s_to_rpm(12.5)) == pytest.approx(12.5, rel=1e-15)
    assert units.G_MPS2 == 9.80665
    assert units.PA_PER_BAR == 1.0e5
