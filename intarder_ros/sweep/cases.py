"""A sweep's cases: the design's points, each resolved to a Scenario and a ModelSet.

A case is keyed by a hash of what decides its result: the fully resolved
scenario mapping, every model parameter value, what is evaluated (outputs,
bisection settings) and the package version. `--resume` skips a key that is
already in the table; the same key on any worker gives the same row.
"""
from __future__ import annotations

import copy
import dataclasses
import difflib
import hashlib
import itertools
import json
import re
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .. import __version__
from ..models import parameter_set
from ..models.parameter_set import ModelSet
from ..models.params import ParameterError, replace
from ..sim import scenario as scenario_mod
from ..sim.scenario import Scenario, ScenarioError
from ..units import KMH_PER_MPS
from .errors import SweepError

_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+|\*)\])?$")


@dataclass(frozen=True)
class Case:
    index: int  # position in the design (Sobol / Morris analyses need the order)
    key: str  # hash of the resolved case
    inputs: dict  # axis key -> value
    scenario: Scenario
    params: ModelSet
    outputs: tuple
    steepest_grade: object = None  # spec.SteepestGrade or None


@lru_cache(maxsize=1)
def default_params() -> ModelSet:
    return parameter_set.load()


@lru_cache(maxsize=1)
def param_index() -> dict:
    """Parameter name -> list of (section, field) holding it; only scalar parameters."""
    out: dict = {}
    for section, (_node, _key, cls) in parameter_set.SECTIONS.items():
        for f in dataclasses.fields(cls):
            out.setdefault(f.name, []).append((section, f))
    return out


def _similar(name: str, names: list[str]) -> list[str]:
    """Close names: by spelling, then by shared words (fan_switch_on_temperature_degC -> fan_on_degC)."""
    words = set(name.split("_"))
    by_words = sorted((n for n in names if len(words & set(n.split("_"))) >= 2),
                      key=lambda n: (-len(words & set(n.split("_"))), n))
    out = difflib.get_close_matches(name, names, 3, 0.6)
    return (out + [n for n in by_words if n not in out])[:3]


def resolve_param(key: str, where: str) -> tuple[str, str]:
    """`params.NAME` or `params.MODEL.NAME` -> (model section, parameter name)."""
    parts = key.split(".")[1:]
    index = param_index()
    if len(parts) == 2 and parts[0] in parameter_set.SECTIONS:
        section, name = parts
        hits = [(s, f) for s, f in index.get(name, []) if s == section]
    elif len(parts) == 1:
        section, name = None, parts[0]
        hits = index.get(name, [])
    else:
        raise SweepError(f"{where}: expected params.<name> or params.<model>.<name> "
                         f"(models: {', '.join(parameter_set.SECTIONS)})")
    if not hits:
        close = _similar(name, list(index))
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise SweepError(f"{where}: unknown model parameter {name!r}{hint} (`intarder params` lists them)")
    if len(hits) > 1:
        raise SweepError(f"{where}: {name!r} is a parameter of {', '.join(s for s, _ in hits)}: "
                         f"write params.<model>.{name}")
    section, f = hits[0]
    if f.metadata.get("length", 0):
        raise SweepError(f"{where}: {name!r} is a table of {f.metadata['length']} values; only scalar "
                         "parameters can be swept")
    return section, name


def _scale_grades(doc: dict, scale, where: str) -> None:
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0.0 <= scale <= 10.0:
        raise SweepError(f"{where} = {scale!r} is out of range: valid 0.0 .. 10.0 [-]")
    road = doc.get("road")
    if not isinstance(road, dict) or len(road) != 1:
        raise SweepError(f"{where}: the base scenario has no single road profile to scale")
    (_kind, spec), = road.items()
    if not isinstance(spec, dict):
        raise SweepError(f"{where}: the base scenario's road is not a mapping")
    for k in ("grade_pct", "amplitude_pct", "offset_pct"):
        v = spec.get(k)
        if isinstance(v, list):
            spec[k] = [float(x) * scale for x in v]
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            spec[k] = float(v) * scale


def apply_key(doc: dict, key: str, value, where: str) -> None:
    """Set a dotted scenario key (`vehicle.mass_kg`, `commands[0].lever_pct`, `commands[*].x`)."""
    if key == "road.grade_scale":
        _scale_grades(doc, value, where)
        return
    segs = key.split(".")
    targets = [doc]
    for n, seg in enumerate(segs):
        m = _SEGMENT.match(seg)
        if not m:
            raise SweepError(f"{where}: bad key segment {seg!r} (write name, name[0] or name[*])")
        name, idx = m.group(1), m.group(2)
        last = n == len(segs) - 1
        nxt = []
        for t in targets:
            if not isinstance(t, dict):
                raise SweepError(f"{where}: {'.'.join(segs[:n])} is not a mapping in the base scenario")
            if idx is None:
                if last:
                    t[name] = value
                else:
                    if t.get(name) is None:
                        t[name] = {}
                    nxt.append(t[name])
                continue
            lst = t.get(name)
            if not isinstance(lst, list):
                raise SweepError(f"{where}: {name} is not a list in the base scenario")
            if idx == "*":
                picks = list(range(len(lst)))
                if not last:  # commands[*].lever_pct: only the entries that name it
                    nk = _SEGMENT.match(segs[n + 1])
                    if nk and nk.group(2) is None and n + 1 == len(segs) - 1:
                        picks = [i for i in picks if isinstance(lst[i], dict) and nk.group(1) in lst[i]]
                        if not picks:
                            raise SweepError(f"{where}: no entry of {name} names {nk.group(1)!r}")
            else:
                i = int(idx)
                if i >= len(lst):
                    raise SweepError(f"{where}: {name}[{i}] does not exist: the base scenario has {len(lst)}")
                picks = [i]
            for i in picks:
                if last:
                    lst[i] = value
                else:
                    nxt.append(lst[i])
        targets = nxt


def _apply_params(base: ModelSet, changes: dict, where: str) -> ModelSet:
    """ModelSet with {params.key: value} applied (range-checked, error names the key)."""
    by_section: dict = {}
    for key, value in changes.items():
        section, name = resolve_param(key, f"{where}{key}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SweepError(f"{where}{key}: expected a number, got {value!r}")
        by_section.setdefault(section, {})[name] = value
    parts = {s: getattr(base, s) for s in parameter_set.SECTIONS}
    for section, vals in by_section.items():
        try:
            parts[section] = replace(parts[section], f"{where}params", **vals)
        except ParameterError as exc:
            raise SweepError(str(exc)) from None
    return ModelSet(air_pressure_bar=base.air_pressure_bar, **parts)


def design_points(spec) -> list[dict]:
    """The design's points as {axis key: value}, in design order."""
    keys = [a.key for a in spec.axes]
    if spec.design == "grid":
        return [dict(zip(keys, combo)) for combo in itertools.product(*(a.values for a in spec.axes))]
    if spec.design == "zip":
        return [dict(zip(keys, combo)) for combo in zip(*(a.values for a in spec.axes))]
    problem = salib_problem(spec)
    if spec.design == "lhs":
        from SALib.sample import latin

        x = latin.sample(problem, spec.samples, seed=spec.seed)
    elif spec.design == "sobol":
        from SALib.sample import sobol

        x = sobol.sample(problem, spec.samples, calc_second_order=spec.second_order, seed=spec.seed)
    else:
        from SALib.sample import morris

        x = morris.sample(problem, spec.samples, num_levels=spec.levels, seed=spec.seed)
    x = np.asarray(x, dtype=float)
    return [{k: float(v) for k, v in zip(keys, row)} for row in x]


def salib_problem(spec) -> dict:
    return {"num_vars": len(spec.axes), "names": [a.key for a in spec.axes],
            "bounds": [[a.lo, a.hi] for a in spec.axes]}


def _set_speed_kmh(sc: Scenario) -> float:
    return max((c.changes.get("bremsomatic_set_mps", 0.0) * KMH_PER_MPS for c in sc.commands), default=0.0)


def _cut_commands(doc: dict) -> None:
    """A shortened run keeps only the commands up to its end (a scenario rejects later ones)."""
    d, cmds = doc.get("duration_s"), doc.get("commands")
    if isinstance(d, (int, float)) and isinstance(cmds, list):
        doc["commands"] = [c for c in cmds if not (isinstance(c, dict) and isinstance(c.get("t_s"), (int, float))
                                                   and c["t_s"] > d)] or cmds[:1]


def resolve(spec, inputs: dict, where: str = "") -> tuple[dict, Scenario, ModelSet]:
    """The scenario mapping, Scenario and ModelSet of one point (errors name the key)."""
    doc = copy.deepcopy(spec.base_doc)
    doc.pop("expect", None)  # a sweep reads outputs; the base's expect checks do not apply
    scen_changes = {**{k: v for k, v in spec.overrides.items() if not k.startswith("params.")},
                    **{k: v for k, v in inputs.items() if not k.startswith("params.")}}
    for key, value in scen_changes.items():
        w = f"{'axes' if key in inputs else 'overrides'}.{key}"
        apply_key(doc, key, value, w)
    if "duration_s" in scen_changes:
        _cut_commands(doc)
    sg = spec.steepest_grade
    if sg is not None:
        road_keys = [k for k in scen_changes if k.startswith("road") or k == "duration_s"]
        if road_keys:
            raise SweepError(f"axes/overrides {road_keys}: steepest_grade sets the road and duration itself")
    try:
        sc = scenario_mod.parse(copy.deepcopy(doc), spec.base)
    except ScenarioError as exc:
        if where:  # one axis (or the overrides) alone: the prefix names it
            raise SweepError(f"{where}{exc}") from None
        names = ", ".join(inputs) or "base"
        raise SweepError(f"{exc} (case {names} = {list(inputs.values())})") from None
    if sg is not None:
        v_set = _set_speed_kmh(sc)
        if v_set <= 0.0:
            raise SweepError("steepest_grade: the scenario's commands set no bremsomatic_kmh (the speed to hold)")
        doc["duration_s"] = sg.hold_s
        doc.setdefault("initial", {})
        doc["initial"] = {**(doc["initial"] or {}), "speed_kmh": v_set}
        doc["road"] = {"grade_vs_time": {"type": "constant", "grade_pct": 0.0}}
        _cut_commands(doc)
        try:
            sc = scenario_mod.parse(copy.deepcopy(doc), spec.base)
        except ScenarioError as exc:
            raise SweepError(f"steepest_grade: {exc}") from None
    param_changes = {**{k: v for k, v in spec.overrides.items() if k.startswith("params.")},
                     **{k: v for k, v in inputs.items() if k.startswith("params.")}}
    ps = _apply_params(default_params(), param_changes, where) if param_changes else default_params()
    if sc.mass_kg is not None and any(resolve_param(k, k)[1] == "mass_kg" for k in param_changes):
        raise SweepError(f"{where}params.mass_kg: the scenario sets vehicle.mass_kg, which wins; "
                         "sweep vehicle.mass_kg instead")
    return doc, sc, ps


def case_key(doc: dict, ps: ModelSet, spec) -> str:
    blob = {
        "scenario": doc,
        "params": {s: dataclasses.asdict(getattr(ps, s)) for s in parameter_set.SECTIONS},
        "air_pressure_bar": ps.air_pressure_bar,
        "outputs": list(spec.outputs),
        "steepest_grade": dataclasses.asdict(spec.steepest_grade) if spec.steepest_grade else None,
        "version": __version__,
    }
    text = json.dumps(blob, sort_keys=True, default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


_LAST: dict = {}  # the last spec's cases: parse() validates them, run_sweep and the report reuse them


def build_cases(spec) -> list[Case]:
    """Every case of the sweep, validated; the first bad value raises SweepError."""
    hit = _LAST.get(id(spec))
    if hit is not None and hit[0] is spec:
        return hit[1]
    cases = _build_cases(spec)
    _LAST.clear()
    _LAST[id(spec)] = (spec, cases)
    return cases


def _build_cases(spec) -> list[Case]:
    # the overrides alone, then each axis value alone, so the message names the key
    resolve(spec, {}, where="overrides.")
    for axis in spec.axes:
        probes = axis.values if spec.design in ("grid", "zip") else (axis.lo, axis.hi)
        for v in probes:
            resolve(spec, {axis.key: v}, where="axes.")
    cases = []
    seen = {}
    for i, point in enumerate(design_points(spec)):
        doc, sc, ps = resolve(spec, point, where="")
        key = case_key(doc, ps, spec)
        if key in seen and spec.design in ("grid", "zip"):
            raise SweepError(f"axes: cases {seen[key]} and {i} are the same case ({point})")
        seen.setdefault(key, i)
        cases.append(Case(index=i, key=key, inputs=point, scenario=sc, params=ps,
                          outputs=spec.outputs, steepest_grade=spec.steepest_grade))
    return cases
