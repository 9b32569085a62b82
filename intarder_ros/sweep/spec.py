"""Sweep files (config/sweeps/*.yaml): loading and validation.

A sweep names a base scenario, axes over dotted scenario keys (as they read
in a scenario file: `vehicle.mass_kg`, `commands[0].bremsomatic_kmh`) or
over model parameters (`params.<name>` as `intarder params` lists them, or
`params.<model>.<name>` where two models share a name), a design and the
outputs. Every key is checked before anything runs; an error names the key
and the valid values or range (SweepError, one line).
"""
from __future__ import annotations

import copy
import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..paths import config_file
from ..sim.scenario import RENAMED_KEYS
from ..sim.scenario import TOP_KEYS as SCENARIO_KEYS
from ..yamlfile import locate, read
from .cases import build_cases, resolve_param
from .errors import SweepError

DESIGNS = ("grid", "zip", "lhs", "sobol", "morris")
SAMPLED = ("lhs", "sobol", "morris")

# summary.json keys a sweep can ask for (numeric and deterministic: no wall time)
SUMMARY_OUTPUTS = (
    "sim_time_s", "max_speed_kmh", "mean_speed_kmh", "min_speed_kmh", "final_speed_kmh",
    "max_retarder_outlet_temp_degC", "max_torque_ds_Nm", "cutback_first_s", "braking_count",
    "full_torque_first_s", "full_torque_second_s", "energy_retarder_driveshaft_J", "energy_into_coolant_J",
    "energy_stored_hx_J", "energy_balance_rel_error", "speed_oscillation_pp_kmh",
    "speed_oscillation_period_s", "nan_detected", "max_engine_speed_rpm", "overspeed_detected",
    "energy_retarder_wheel_J", "energy_engine_brake_crank_J", "energy_engine_brake_wheel_J",
    "energy_engine_drag_crank_J", "energy_engine_drag_wheel_J", "energy_service_brake_wheel_J",
    "energy_engine_brake_balance_rel_error", "road_energy_balance_rel_error",
)
# derived metrics: name -> the spec section that configures them
DERIVED_OUTPUTS = {"steepest_grade_held_pct": "steepest_grade"}
OUTPUTS = SUMMARY_OUTPUTS + tuple(DERIVED_OUTPUTS)

TOP_KEYS = {"name", "description", "base", "design", "samples", "seed", "levels", "second_order",
            "axes", "overrides", "outputs", "steepest_grade", "fill_missing"}
STEEPEST_KEYS = {"tolerance_kmh", "hold_s", "settle_s", "max_pct", "iterations"}
AXIS_RANGE_KEYS = {"min", "max", "n"}


@dataclass(frozen=True)
class Axis:
    key: str  # as written: vehicle.mass_kg, params.fan_on_degC, commands[0].lever_pct
    values: tuple = ()  # grid / zip
    lo: float | None = None  # sampled designs
    hi: float | None = None

    @property
    def is_param(self) -> bool:
        return self.key.startswith("params.")


@dataclass(frozen=True)
class SteepestGrade:
    """Bisection for the steepest constant descent the Bremsomatic holds."""
    tolerance_kmh: float = 5.0
    hold_s: float = 1800.0
    settle_s: float = 60.0  # the start (retarder filling, controller settling) is not judged
    max_pct: float = 12.0
    iterations: int = 6


@dataclass(frozen=True)
class Spec:
    name: str
    description: str
    base: str  # scenario name or path (resolved)
    base_doc: dict  # the base scenario mapping
    design: str
    samples: int
    seed: int
    levels: int
    second_order: bool
    axes: tuple  # of Axis
    overrides: dict
    outputs: tuple
    steepest_grade: SteepestGrade | None
    fill_missing: dict
    source: str = ""
    raw: dict = field(default_factory=dict, compare=False, repr=False)


def _num(value, key: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SweepError(f"{key}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < lo or v > hi:
        raise SweepError(f"{key} = {value!r} is out of range: valid {lo} .. {hi}")
    return v


def _int(value, key: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise SweepError(f"{key} = {value!r}: expected an integer in {lo} .. {hi}")
    return value


def _base_doc(base, source_dir: Path | None) -> tuple[str, dict]:
    """The base scenario's path and mapping, validated as `intarder sim` would (errors name its file and line)."""
    from ..paths import scenario_path
    from ..sim import scenario as scenario_mod

    if not isinstance(base, str) or not base:
        raise SweepError(f"base: expected a scenario name or path, got {base!r}")
    cand = Path(base)
    if source_dir is not None and cand.suffix in (".yaml", ".yml") and not cand.is_absolute():
        if (source_dir / cand).exists():
            cand = source_dir / cand
    try:
        path = scenario_path(cand if cand.suffix in (".yaml", ".yml") else base)
        sc = scenario_mod.load(path)
    except FileNotFoundError as exc:
        raise SweepError(f"base: {exc}") from None
    except (OSError, ValueError) as exc:  # ScenarioError, a name the file system refuses
        raise SweepError(f"base: {exc}") from None
    return str(path), copy.deepcopy(sc.raw)


def check_key(key: str, where: str) -> None:
    """The first part of a dotted key must be a scenario key or params/road.grade_scale."""
    if not isinstance(key, str) or not key:
        raise SweepError(f"{where}: expected a dotted key, got {key!r}")
    if key.startswith("params."):
        resolve_param(key, where)
        return
    head = key.split(".")[0].split("[")[0]
    if head not in SCENARIO_KEYS - {"name", "description", "expect"}:
        valid = sorted(SCENARIO_KEYS - {"name", "description", "expect"})
        raise SweepError(f"{where}: unknown key {head!r}; valid: a dotted scenario key under {valid}, "
                         "road.grade_scale, or params.<name from intarder params>")


def _axis(key: str, value, design: str) -> Axis:
    where = f"axes.{key}"
    check_key(key, where)
    if design in SAMPLED:
        if not isinstance(value, dict) or set(value) != {"min", "max"}:
            raise SweepError(f"{where}: design {design} needs a range {{min: ..., max: ...}}, got {value!r}")
        lo, hi = _num(value["min"], f"{where}.min"), _num(value["max"], f"{where}.max")
        if not lo < hi:
            raise SweepError(f"{where}: min ({lo}) must be below max ({hi})")
        return Axis(key, lo=lo, hi=hi)
    if isinstance(value, dict):
        unknown = sorted(set(value) - AXIS_RANGE_KEYS)
        if unknown or set(value) != AXIS_RANGE_KEYS:
            raise SweepError(f"{where}: expected a list of values or {{min, max, n}}, got keys {sorted(value)}")
        lo, hi = _num(value["min"], f"{where}.min"), _num(value["max"], f"{where}.max")
        n = _int(value["n"], f"{where}.n", 1, 100000)
        if n > 1 and not lo < hi:
            raise SweepError(f"{where}: min ({lo}) must be below max ({hi})")
        vals = tuple(lo + (hi - lo) * i / (n - 1) for i in range(n)) if n > 1 else (lo,)
        return Axis(key, values=tuple(round(v, 12) for v in vals))
    if not isinstance(value, list) or not value:
        raise SweepError(f"{where}: expected a non-empty list of values or {{min, max, n}}, got {value!r}")
    for i, v in enumerate(value):
        if isinstance(v, float) and not math.isfinite(v):
            raise SweepError(f"{where}[{i}] = {v!r}: not a finite number")
        if not (v is None or isinstance(v, (bool, int, float, str))):
            raise SweepError(f"{where}[{i}]: expected a number, string, bool or null, got {v!r}")
    if design == "grid" and len(set(map(repr, value))) != len(value):  # zip: a point is a row, a column may repeat
        raise SweepError(f"{where}: repeated values {value!r} (a grid would run each case twice)")
    return Axis(key, values=tuple(value))


# keys that only some designs read: given to another design, they are refused (a silent no-op misleads)
DESIGN_KEYS = {"samples": SAMPLED, "seed": SAMPLED, "levels": ("morris",), "second_order": ("sobol",),
               "fill_missing": ("sobol", "morris")}


def _top(doc: Any) -> str:
    """Check the top-level keys; returns the design."""
    if not isinstance(doc, dict):
        raise SweepError(f"sweep: expected a mapping with keys {sorted(TOP_KEYS)}, got {type(doc).__name__}")
    unknown = sorted(set(doc) - TOP_KEYS, key=str)
    if unknown:
        close = {k: difflib.get_close_matches(str(k), TOP_KEYS, 1) for k in unknown}
        hint = "".join(f" ({k}: did you mean {c[0]!r}?)" for k, c in close.items() if c)
        raise SweepError(f"sweep: unknown key(s) {unknown}{hint}; valid keys: {sorted(TOP_KEYS)}")
    for k in ("base", "axes", "outputs"):
        if k not in doc:
            raise SweepError(f"sweep: missing key {k!r}")
    design = doc.get("design", "grid")
    if design not in DESIGNS:
        raise SweepError(f"design = {design!r}: valid: {', '.join(DESIGNS)}")
    for k, designs in DESIGN_KEYS.items():
        if k in doc and design not in designs:
            raise SweepError(f"{k}: only for design{'s' if len(designs) > 1 else ''} {', '.join(designs)}, "
                             f"not {design} (remove it, or change the design)")
    return design


def _design_settings(doc: dict, design: str) -> tuple[int, int, int, bool]:
    """samples, seed, levels, second_order."""
    samples = 0
    if design in SAMPLED:
        if doc.get("samples") is None:
            raise SweepError(f"samples: design {design} needs samples (an integer >= 2)")
        samples = _int(doc["samples"], "samples", 2, 1_000_000)
        if design == "sobol" and samples & (samples - 1):
            raise SweepError(f"samples = {samples}: design sobol needs a power of 2 (e.g. 64, 128, 256)")
    seed = _int(doc.get("seed", 1), "seed", 0, 2**32 - 1)
    levels = _int(doc.get("levels", 4), "levels", 2, 100)
    second_order = doc.get("second_order", False)
    if not isinstance(second_order, bool):
        raise SweepError(f"second_order = {second_order!r}: valid: true, false")
    return samples, seed, levels, second_order


def _axes(doc: dict, design: str) -> tuple:
    axes_doc = doc["axes"]
    if not isinstance(axes_doc, dict) or not axes_doc:
        raise SweepError("axes: expected a mapping of dotted key -> values")
    axes = tuple(_axis(k, v, design) for k, v in axes_doc.items())
    if design == "zip":
        lens = {a.key: len(a.values) for a in axes}
        if len(set(lens.values())) != 1:
            raise SweepError(f"axes: design zip needs axes of equal length, got {lens}")
    if design in ("sobol", "morris") and len(axes) < 2:
        raise SweepError(f"axes: design {design} needs at least 2 axes")
    overrides = doc.get("overrides") or {}
    if not isinstance(overrides, dict):
        raise SweepError("overrides: expected a mapping of dotted key -> value")
    for k in overrides:
        check_key(k, f"overrides.{k}")
    dup = sorted(set(overrides) & set(axes_doc))
    if dup:
        raise SweepError(f"overrides: {dup} are also axes; give each key once")
    return axes, dict(overrides)


def _outputs(doc: dict) -> tuple:
    outputs = doc["outputs"]
    if not isinstance(outputs, list) or not outputs:
        raise SweepError(f"outputs: expected a non-empty list of {list(OUTPUTS)}")
    for i, o in enumerate(outputs):
        if not isinstance(o, str) or o not in OUTPUTS:
            close = [RENAMED_KEYS[o]] if o in RENAMED_KEYS else difflib.get_close_matches(str(o), OUTPUTS, 1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise SweepError(f"outputs[{i}] = {o!r}: unknown output{hint}; valid: {list(OUTPUTS)}")
    if len(set(outputs)) != len(outputs):
        raise SweepError(f"outputs: repeated names {outputs}")
    return tuple(outputs)


def _steepest(doc: dict, outputs: tuple) -> SteepestGrade | None:
    if "steepest_grade_held_pct" not in outputs and "steepest_grade" not in doc:
        return None
    sg = doc.get("steepest_grade") or {}
    if not isinstance(sg, dict):
        raise SweepError(f"steepest_grade: expected a mapping with keys {sorted(STEEPEST_KEYS)}")
    unknown = sorted(set(sg) - STEEPEST_KEYS, key=str)
    if unknown:
        raise SweepError(f"steepest_grade: unknown key(s) {unknown}; valid keys: {sorted(STEEPEST_KEYS)}")
    d = SteepestGrade()
    steep = SteepestGrade(
        tolerance_kmh=_num(sg.get("tolerance_kmh", d.tolerance_kmh), "steepest_grade.tolerance_kmh", 0.1, 50.0),
        hold_s=_num(sg.get("hold_s", d.hold_s), "steepest_grade.hold_s", 1.0, 1e5),
        settle_s=_num(sg.get("settle_s", d.settle_s), "steepest_grade.settle_s", 0.0, 1e5),
        max_pct=_num(sg.get("max_pct", d.max_pct), "steepest_grade.max_pct", 0.1, 30.0),
        iterations=_int(sg.get("iterations", d.iterations), "steepest_grade.iterations", 1, 20),
    )
    if steep.settle_s >= steep.hold_s:
        raise SweepError(f"steepest_grade.settle_s = {steep.settle_s}: must be below hold_s ({steep.hold_s})")
    if "steepest_grade_held_pct" not in outputs:
        raise SweepError("steepest_grade: configured but steepest_grade_held_pct is not in outputs")
    return steep


def _fill_missing(doc: dict, outputs: tuple) -> dict:
    fill = doc.get("fill_missing") or {}
    if not isinstance(fill, dict):
        raise SweepError("fill_missing: expected a mapping of output -> number")
    for k, v in fill.items():
        if k not in outputs:
            raise SweepError(f"fill_missing.{k}: not one of the outputs {list(outputs)}")
        _num(v, f"fill_missing.{k}")
    return {k: float(v) for k, v in fill.items()}


def parse(doc: Any, source: str = "<sweep>", source_dir: Path | None = None) -> Spec:
    """Validate a sweep mapping (as loaded from YAML) and resolve every case once."""
    design = _top(doc)
    base, base_doc = _base_doc(doc["base"], source_dir)
    samples, seed, levels, second_order = _design_settings(doc, design)
    axes, overrides = _axes(doc, design)
    outputs = _outputs(doc)
    steep = _steepest(doc, outputs)
    fill = _fill_missing(doc, outputs)
    name = doc.get("name", Path(source).stem if source != "<sweep>" else "sweep")
    if not isinstance(name, str) or not name:
        raise SweepError(f"name: expected a non-empty string, got {name!r}")
    desc = doc.get("description", "")
    if not isinstance(desc, str):
        raise SweepError("description: expected a string")
    spec = Spec(name=name, description=desc, base=base, base_doc=base_doc, design=design,
                samples=samples, seed=seed, levels=levels, second_order=second_order, axes=axes,
                overrides=overrides, outputs=outputs, steepest_grade=steep,
                fill_missing=fill, source=source, raw=copy.deepcopy(doc))
    build_cases(spec)  # every case resolves (and every value is in range) before anything runs
    return spec


def sweep_path(name_or_path: str | Path) -> Path:
    """A sweep file by path or by name (config/sweeps/NAME.yaml)."""
    try:
        return config_file(name_or_path, "sweeps", "sweep")
    except (OSError, ValueError) as exc:  # not found; a name the file system refuses
        raise SweepError(str(exc)) from None


def load(name_or_path: str | Path) -> Spec:
    """A sweep file, validated; every error is one SweepError line naming the file (and the line of the key)."""
    path = sweep_path(name_or_path)
    doc, text = read(path, SweepError, "sweep")
    if doc is None:
        raise SweepError(f"{path}: the file is empty (or only comments): a sweep is a mapping of {sorted(TOP_KEYS)}")
    try:
        return parse(doc, str(path), path.parent)
    except SweepError as exc:
        raise SweepError(locate(path, text, str(exc), prefixes=("", "axes.", "overrides."))) from None
