"""Scenario files (config/scenarios/*.yaml): loading and validation.

Every key is checked; an unknown key or a value out of range is an error
that names the key and the valid range. Grades are in percent (rise/run x
100, positive uphill); speeds in km/h at this user-facing edge, converted to
SI once here.

Commands are a time line; each entry changes only what it names. Commands
and the road grade take effect on the 0.1 s grid of the thermal/harness
rate (the node graph's harness publishes at 10 Hz, and the in-process engine
follows the same rule so both run the same experiment).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..paths import scenario_path
from ..units import KMH_PER_MPS
from ..yamlfile import locate, read
from ..yamlfile import short as _short

SLOW_DT_S = 0.1  # command/grade/thermal grid [s]


class ScenarioError(ValueError):
    """A scenario file is wrong; the message names the key and valid range."""


@dataclass(frozen=True)
class Road:
    kind: str  # constant | sine | table_time | table_distance
    amplitude_pct: float = 0.0
    period_s: float = 1.0
    offset_pct: float = 0.0
    phase_deg: float = 0.0
    x: tuple = ()
    grade_pct: tuple = ()

    def grade_pct_at(self, t_s: float, distance_m: float) -> float:
        import numpy as np

        if self.kind == "constant":
            return self.offset_pct
        if self.kind == "sine":
            return self.offset_pct + self.amplitude_pct * math.sin(
                2.0 * math.pi * t_s / self.period_s + math.radians(self.phase_deg))
        xq = t_s if self.kind == "table_time" else distance_m
        return float(np.interp(xq, self.x, self.grade_pct))


@dataclass(frozen=True)
class Command:
    t_s: float
    changes: dict  # key -> value (SI inside: *_mps), only what the entry names


@dataclass(frozen=True)
class Expect:
    key: str
    min: float | None = None
    max: float | None = None
    equals: Any = None


DEFAULT_MAX_SPEED_KMH = 100.0
LEVER_MAPPINGS = ("daf", "thesis")


@dataclass(frozen=True)
class R13Test:
    """UN ECE R13 Type II-A judgement (doc/r13.md): speed held by the endurance brakes."""
    target_speed_kmh: float = 30.0
    tolerance_kmh: float = 5.0
    distance_m: float = 6000.0
    start_distance_m: float = 0.0


@dataclass(frozen=True)
class Reference:
    """`reference:` (doc/compare.md): a run folder or bag to compare the run with at its end, and the
    tolerances file (None: config/compare/default.yaml); allow_different: a run of another scenario
    or length is compared over the common span, with a warning, instead of being an error."""
    run: str  # resolved path of the reference (a run folder, reference folder or bag)
    tolerances: str | None = None  # resolved path
    allow_different: bool = False


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    description: str
    mass_kg: float | None
    ambient_degC: float
    initial_speed_mps: float
    initial_coolant_degC: float
    road: Road
    dyno_rpm: float | None
    commands: tuple
    expect: tuple
    source: str = ""
    raw: dict = field(default_factory=dict, compare=False, repr=False)
    lever_mapping: str = "daf"  # daf | thesis (models/blending.py)
    bremsomatic_engine_brake: bool = False
    max_speed_kmh: float = DEFAULT_MAX_SPEED_KMH  # vehicle speed envelope for `overspeed`
    r13: R13Test | None = None
    reference: Reference | None = None  # judge the run by its signals against a reference (compare/)
    scenario_duration_s: float | None = None  # [s] its own duration when a run is cut (shortened); None: duration_s


# user key -> (internal key, kind, lo, hi, unit)
COMMAND_KEYS = {
    "driver_speed_kmh": ("driver_speed_mps", "kmh", 0.0, 130.0, "km/h"),
    "lever_pct": ("lever_pct", "lever", 0.0, 100.0, "% (0, 33, 66 or 100)"),
    "demand_pct": ("demand_pct", "float", 0.0, 100.0, "%"),
    "bremsomatic_kmh": ("bremsomatic_set_mps", "kmh_or_off", 0.0, 130.0, "km/h (0 or null: off)"),
    "controller": ("controller_linear", "controller", None, None, "nonlinear | linear"),
    "service_brake": ("service_brake", "bool", None, None, "true | false"),
    "engine_brake_pct": ("engine_brake_pct", "float", 0.0, 100.0, "% (a direct engine-brake request)"),
}
LEVER_STAGES = (0.0, 33.0, 66.0, 100.0)
DEFAULT_COMMAND_STATE = {
    "driver_speed_mps": 0.0,
    "lever_pct": 0.0,
    "demand_pct": 0.0,
    "bremsomatic_set_mps": 0.0,
    "controller_linear": 0.0,
    "service_brake": 0.0,
    "engine_brake_pct": 0.0,
}
EXPECT_KEYS = {
    "scenario", "sim_time_s", "max_speed_kmh", "mean_speed_kmh", "min_speed_kmh",
    "max_retarder_outlet_temp_degC", "cutback_first_s", "energy_retarder_driveshaft_J",
    "energy_into_coolant_J", "energy_balance_rel_error", "speed_oscillation_pp_kmh",
    "speed_oscillation_period_s", "nan_detected", "max_torque_ds_Nm", "final_speed_kmh",
    "braking_count", "full_torque_first_s", "full_torque_second_s",
    "max_engine_speed_rpm", "overspeed_detected", "energy_retarder_wheel_J", "energy_engine_brake_crank_J",
    "energy_engine_brake_wheel_J", "energy_engine_drag_crank_J", "energy_engine_drag_wheel_J",
    "energy_service_brake_wheel_J", "energy_engine_brake_balance_rel_error", "road_energy_balance_rel_error",
    "r13_passed",
}
# summary keys renamed when every energy got the place it is measured in its name (issue 22)
RENAMED_KEYS = {"energy_retarder_J": "energy_retarder_driveshaft_J",
                "energy_engine_brake_J": "energy_engine_brake_crank_J"}


def _num(value, key: str, lo: float, hi: float, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{key}: expected a number [{unit}], got {_short(value)}{_text_hint(value)}")
    try:
        v = float(value)
    except OverflowError:  # an integer beyond float range
        v = math.inf
    if not math.isfinite(v) or v < lo or v > hi:
        raise ScenarioError(f"{key} = {value!r} is out of range: valid {lo} .. {hi} [{unit}]")
    return v


def _mapping(value, key: str, allowed: set[str], required: set[str] = frozenset()) -> dict:
    if not isinstance(value, dict):
        raise ScenarioError(f"{key}: expected a mapping with keys {sorted(allowed)}, got {_short(value)}")
    unknown = sorted(set(value) - allowed, key=str)  # YAML keys may be numbers, null, ...
    if unknown:
        raise ScenarioError(f"{key}: unknown key(s) {unknown}; valid keys: {sorted(allowed)}")
    missing = sorted(required - set(value))
    if missing:
        raise ScenarioError(f"{key}: missing key(s) {missing}")
    return value


def _table(spec: dict, key: str, xkey: str, xunit: str) -> tuple[tuple, tuple]:
    xs, gs = spec[xkey], spec["grade_pct"]
    if not isinstance(xs, list) or not isinstance(gs, list) or len(xs) != len(gs) or len(xs) < 2:
        raise ScenarioError(f"{key}: {xkey} and grade_pct must be lists of equal length >= 2")
    x = tuple(_num(v, f"{key}.{xkey}[{i}]", 0.0, 1e9, xunit) for i, v in enumerate(xs))
    g = tuple(_num(v, f"{key}.grade_pct[{i}]", -30.0, 30.0, "%") for i, v in enumerate(gs))
    if any(b <= a for a, b in zip(x, x[1:])):
        raise ScenarioError(f"{key}.{xkey}: must be strictly increasing, got {list(x)}")
    return x, g


def _road(value) -> Road:
    road = _mapping(value, "road", {"grade_vs_time", "grade_vs_distance"})
    if len(road) != 1:
        raise ScenarioError("road: give exactly one of grade_vs_time, grade_vs_distance")
    (kind, spec), = road.items()
    key = f"road.{kind}"
    if kind == "grade_vs_distance":
        spec = _mapping(spec, key, {"type", "distance_m", "grade_pct"}, {"type", "distance_m", "grade_pct"})
        if spec["type"] != "table":
            raise ScenarioError(f"{key}.type = {spec['type']!r}: valid: table")
        x, g = _table(spec, key, "distance_m", "m")
        return Road("table_distance", x=x, grade_pct=g)
    if not isinstance(spec, dict) or "type" not in spec:
        raise ScenarioError(f"{key}: needs a type (constant | sine | table)")
    t = spec["type"]
    if t == "constant":
        spec = _mapping(spec, key, {"type", "grade_pct"}, {"type", "grade_pct"})
        return Road("constant", offset_pct=_num(spec["grade_pct"], f"{key}.grade_pct", -30.0, 30.0, "%"))
    if t == "sine":
        spec = _mapping(spec, key, {"type", "amplitude_pct", "period_s", "offset_pct", "phase_deg"},
                        {"type", "amplitude_pct", "period_s"})
        return Road(
            "sine",
            amplitude_pct=_num(spec["amplitude_pct"], f"{key}.amplitude_pct", 0.0, 30.0, "%"),
            period_s=_num(spec["period_s"], f"{key}.period_s", 1.0, 1e6, "s"),
            offset_pct=_num(spec.get("offset_pct", 0.0), f"{key}.offset_pct", -30.0, 30.0, "%"),
            phase_deg=_num(spec.get("phase_deg", 0.0), f"{key}.phase_deg", -360.0, 360.0, "deg"),
        )
    if t == "table":
        spec = _mapping(spec, key, {"type", "time_s", "grade_pct"}, {"type", "time_s", "grade_pct"})
        x, g = _table(spec, key, "time_s", "s")
        return Road("table_time", x=x, grade_pct=g)
    raise ScenarioError(f"{key}.type = {t!r}: valid: constant, sine, table")


def _command(entry, i: int, duration_s: float) -> Command:
    key = f"commands[{i}]"
    entry = _mapping(entry, key, {"t_s", *COMMAND_KEYS}, {"t_s"})
    t = _num(entry["t_s"], f"{key}.t_s", 0.0, duration_s, "s")
    changes = {}
    for user_key, value in entry.items():
        if user_key == "t_s":
            continue
        internal, kind, lo, hi, unit = COMMAND_KEYS[user_key]
        k = f"{key}.{user_key}"
        if kind == "kmh":
            changes[internal] = _num(value, k, lo, hi, unit) / KMH_PER_MPS
        elif kind == "kmh_or_off":
            changes[internal] = 0.0 if value is None else _num(value, k, lo, hi, unit) / KMH_PER_MPS
        elif kind == "lever":
            v = _num(value, k, lo, hi, unit)
            if v not in LEVER_STAGES:
                raise ScenarioError(f"{k} = {value!r}: valid lever stages are 0, 33, 66, 100 [%]")
            changes[internal] = v
        elif kind == "float":
            changes[internal] = _num(value, k, lo, hi, unit)
        elif kind == "controller":
            if value not in ("nonlinear", "linear"):
                raise ScenarioError(f"{k} = {value!r}: valid: nonlinear, linear")
            changes[internal] = 1.0 if value == "linear" else 0.0
        elif kind == "bool":
            if not isinstance(value, bool):
                raise ScenarioError(f"{k} = {value!r}: valid: true, false")
            changes[internal] = 1.0 if value else 0.0
    return Command(t, changes)


def _expect(entry, i: int) -> Expect:
    key = f"expect[{i}]"
    entry = _mapping(entry, key, {"key", "min", "max", "equals"}, {"key"})
    if isinstance(entry["key"], str) and entry["key"] in RENAMED_KEYS:
        raise ScenarioError(f"{key}.key = {entry['key']!r} was renamed {RENAMED_KEYS[entry['key']]!r}")
    if not isinstance(entry["key"], str) or entry["key"] not in EXPECT_KEYS:  # a list or mapping is no key
        raise ScenarioError(f"{key}.key = {_short(entry['key'])}: valid keys: {sorted(EXPECT_KEYS)}")
    lo = entry.get("min")
    hi = entry.get("max")
    for name, v in (("min", lo), ("max", hi)):
        if v is not None:
            _finite(v, f"{key}.{name}")
    if lo is not None and hi is not None and lo > hi:
        raise ScenarioError(f"{key}: min = {lo!r} is above max = {hi!r}")
    eq = entry.get("equals")
    if "equals" in entry:
        if isinstance(eq, (int, float)) and not isinstance(eq, bool):
            _finite(eq, f"{key}.equals")
        elif not isinstance(eq, (bool, str)):
            raise ScenarioError(f"{key}.equals: expected a number, true/false or a string, got {_short(eq)}")
    if lo is None and hi is None and "equals" not in entry:
        raise ScenarioError(f"{key}: give min, max or equals")
    return Expect(entry["key"], lo, hi, eq)


def _finite(value, key: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{key}: expected a number, got {_short(value)}")
    try:
        ok = math.isfinite(float(value))
    except OverflowError:
        ok = False
    if not ok:
        raise ScenarioError(f"{key} = {_short(value)}: expected a finite number (not nan or inf)")


def _sections(doc: dict) -> None:
    """Optional sections: absent or null means the defaults; any other non-mapping is an error."""
    for key, kind in (("vehicle", dict), ("ambient", dict), ("initial", dict), ("expect", list)):
        value = doc.get(key)
        if value is not None and not isinstance(value, kind):
            what = "a mapping" if kind is dict else "a list of {key, min/max/equals}"
            raise ScenarioError(f"{key}: expected {what}, got {_short(value)}")


def _text_hint(value) -> str:
    """Why YAML read a number-looking value as text (PyYAML: an exponent needs a dot and a sign)."""
    if not isinstance(value, str):
        return ""
    try:
        float(value)
    except ValueError:
        return ""
    return " (YAML reads it as text: write an exponent as 1.0e+5)" if "e" in value.lower() else " (quoted: text)"


TOP_KEYS = {"name", "description", "duration_s", "vehicle", "ambient", "initial", "road", "dyno",
            "commands", "expect", "brakes", "limits", "r13", "reference"}


def _brakes(value) -> tuple[str, bool]:
    brakes = _mapping(value or {}, "brakes", {"lever_mapping", "bremsomatic_engine_brake"})
    mapping = brakes.get("lever_mapping", "daf")
    if mapping not in LEVER_MAPPINGS:
        raise ScenarioError(f"brakes.lever_mapping = {mapping!r}: valid: daf, thesis")
    eb = brakes.get("bremsomatic_engine_brake", False)
    if not isinstance(eb, bool):
        raise ScenarioError(f"brakes.bremsomatic_engine_brake = {eb!r}: valid: true, false")
    return mapping, eb


def _limits(value) -> float:
    limits = _mapping(value or {}, "limits", {"max_speed_kmh"})
    return _num(limits.get("max_speed_kmh", DEFAULT_MAX_SPEED_KMH), "limits.max_speed_kmh", 5.0, 200.0, "km/h")


def _r13(value) -> R13Test | None:
    if value is None:
        return None
    r = _mapping(value, "r13", {"test", "target_speed_kmh", "tolerance_kmh", "distance_m", "start_distance_m"},
                 {"test"})
    if r["test"] != "type_II_A":
        raise ScenarioError(f"r13.test = {r['test']!r}: valid: type_II_A")
    d = R13Test()
    return R13Test(
        target_speed_kmh=_num(r.get("target_speed_kmh", d.target_speed_kmh), "r13.target_speed_kmh", 5.0, 130.0, "km/h"),
        tolerance_kmh=_num(r.get("tolerance_kmh", d.tolerance_kmh), "r13.tolerance_kmh", 0.0, 50.0, "km/h"),
        distance_m=_num(r.get("distance_m", d.distance_m), "r13.distance_m", 1.0, 1e6, "m"),
        start_distance_m=_num(r.get("start_distance_m", d.start_distance_m), "r13.start_distance_m", 0.0, 1e6, "m"),
    )


def _found(value, key: str, base: Path, folder: str, is_ok) -> str:
    """A path relative to the scenario's folder (or absolute), else a name in config/<folder>/."""
    from ..paths import config_dir

    if not isinstance(value, str) or not value:
        raise ScenarioError(f"{key}: expected a path or a name in config/{folder}, got {_short(value)}")
    for cand in (base / value, config_dir() / folder / value, config_dir() / folder / f"{value}.yaml"):
        if is_ok(cand):
            return str(cand.resolve())
    known = sorted(p.stem for p in (config_dir() / folder).glob("*")) if (config_dir() / folder).is_dir() else []
    raise ScenarioError(f"{key} = {value!r}: not found (relative to {base}, or one of config/{folder}: {known})")


def _reference(value, source: str) -> Reference | None:
    """`reference: NAME_OR_PATH` or `{run: ..., tolerances: ..., allow_different: false}`; compare/ reads them."""
    if value is None:
        return None
    spec = _mapping({"run": value} if isinstance(value, str) else value, "reference",
                    {"run", "tolerances", "allow_different"}, {"run"})
    base = Path(source).parent if source and not source.startswith("<") else Path.cwd()
    run = _found(spec["run"], "reference.run", base, "references",
                 lambda p: p.is_dir() and ((p / "signals.csv").is_file() or (p / "metadata.yaml").is_file())
                 or p.suffix in (".mcap", ".db3") and p.is_file())
    tol = spec.get("tolerances")
    tol = None if tol is None else _found(tol, "reference.tolerances", base, "compare",
                                          lambda p: p.is_file() and p.suffix in (".yaml", ".yml"))
    allow = spec.get("allow_different", False)
    if not isinstance(allow, bool):
        raise ScenarioError(f"reference.allow_different = {allow!r}: valid: true, false")
    return Reference(run, tol, allow)


def parse(doc: Any, source: str = "<scenario>") -> Scenario:
    """Validate a scenario mapping (as loaded from YAML)."""
    doc = _mapping(doc, "scenario", TOP_KEYS, {"name", "duration_s", "road", "commands"})
    _sections(doc)
    name = doc["name"]
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"name: expected a non-empty string, got {name!r}")
    duration = _num(doc["duration_s"], "duration_s", SLOW_DT_S, 1e6, "s")
    duration = math.ceil(round(duration / SLOW_DT_S, 6)) * SLOW_DT_S
    vehicle = _mapping(doc.get("vehicle") or {}, "vehicle", {"mass_kg"})
    mass = _num(vehicle["mass_kg"], "vehicle.mass_kg", 1000.0, 80000.0, "kg") if "mass_kg" in vehicle else None
    ambient = _mapping(doc.get("ambient") or {}, "ambient", {"temperature_degC"})
    t_amb = _num(ambient.get("temperature_degC", 20.0), "ambient.temperature_degC", -40.0, 55.0, "degC")
    initial = _mapping(doc.get("initial") or {}, "initial", {"speed_kmh", "coolant_temperature_degC"})
    v0 = _num(initial.get("speed_kmh", 0.0), "initial.speed_kmh", 0.0, 130.0, "km/h") / KMH_PER_MPS
    t0 = _num(initial.get("coolant_temperature_degC", 85.0), "initial.coolant_temperature_degC",
              -40.0, 125.0, "degC")
    dyno = doc.get("dyno")
    dyno_rpm = None
    if dyno is not None:
        dyno = _mapping(dyno, "dyno", {"driveshaft_speed_rpm"}, {"driveshaft_speed_rpm"})
        dyno_rpm = _num(dyno["driveshaft_speed_rpm"], "dyno.driveshaft_speed_rpm", 1.0, 4000.0, "rpm")
    cmds = doc["commands"]
    if not isinstance(cmds, list) or not cmds:
        raise ScenarioError("commands: expected a non-empty list of {t_s: ..., ...} entries")
    commands = tuple(sorted((_command(c, i, duration) for i, c in enumerate(cmds)), key=lambda c: c.t_s))
    exp = doc.get("expect") or []
    if not isinstance(exp, list):
        raise ScenarioError("expect: expected a list of {key, min/max/equals}")
    expect = tuple(_expect(e, i) for i, e in enumerate(exp))
    mapping, bremso_eb = _brakes(doc.get("brakes"))
    desc = doc.get("description", "")
    if not isinstance(desc, str):
        raise ScenarioError("description: expected a string")
    return Scenario(name=name, duration_s=duration, description=desc, mass_kg=mass, ambient_degC=t_amb,
                    initial_speed_mps=v0, initial_coolant_degC=t0, road=_road(doc["road"]),
                    dyno_rpm=dyno_rpm, commands=commands, expect=expect, source=source, raw=doc,
                    lever_mapping=mapping, bremsomatic_engine_brake=bremso_eb,
                    max_speed_kmh=_limits(doc.get("limits")), r13=_r13(doc.get("r13")),
                    reference=_reference(doc.get("reference"), source))


def shortened(sc: Scenario, duration_s: float) -> Scenario:
    """The scenario run for `duration_s` [s] of sim time (--duration; on the 0.1 s grid, as duration_s):
    the same time line, cut there (or held past its end); its own duration is kept for the checks
    (checks.py: a check whose window the run did not cover is not judged)."""
    d = math.ceil(round(duration_s / SLOW_DT_S, 6)) * SLOW_DT_S
    return dataclasses.replace(sc, duration_s=round(d, 6), scenario_duration_s=sc.scenario_duration_s or sc.duration_s)


def load(name_or_path: str | Path) -> Scenario:
    """Load a scenario by name (config/scenarios/NAME.yaml) or path.

    Every problem with the file is a one-line ScenarioError naming the file (and
    the line and key for YAML errors); FileNotFoundError when there is no such scenario.
    """
    try:
        path = scenario_path(name_or_path)
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as exc:  # a name too long for the file system, ...
        raise ScenarioError(f"scenario {_short(str(name_or_path))}: cannot open: "
                            f"{getattr(exc, 'strerror', None) or exc}") from None
    doc, text = read(path, ScenarioError, "scenario")
    if doc is None:
        raise ScenarioError(f"{path}: the file is empty (or only comments): a scenario is a mapping of "
                            f"{sorted(TOP_KEYS)}")
    try:
        return parse(doc, str(path))
    except ScenarioError as exc:
        raise ScenarioError(locate(path, text, str(exc))) from None


def command_state_at(scenario: Scenario, t_s: float) -> dict:
    """The accumulated command state in effect at time t_s."""
    state = dict(DEFAULT_COMMAND_STATE)
    for c in scenario.commands:
        if c.t_s <= t_s + 1e-9:
            state.update(c.changes)
    return state


def slow_index(t_s: float) -> int:
    """Index of the 0.1 s grid slot at or after t_s (when a command takes effect)."""
    return int(math.ceil(round(t_s / SLOW_DT_S, 6)))
