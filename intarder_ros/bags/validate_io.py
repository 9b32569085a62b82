"""Input side of `intarder validate`: the replay's parameters (config, --set, scenario) and the
recorded series read from the bag, with hold-on-stamp helpers."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from .validate_spec import (
    AIR_PRESSURE,
    FAST_NS,
    HI,
    JS,
    MODELS,
    SIM_TIME_MAX_S,
    SPECS,
    ZERO_BEFORE_FIRST,
    ValidationError,
)

# --------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------

def parse_sets(items: Sequence[str] | None) -> dict[str, float]:
    """`NAME=VALUE` strings -> {name: float}; ValidationError on a malformed one."""
    out: dict[str, float] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValidationError(f"--set {item!r}: expected NAME=VALUE, e.g. shape_factor=0.02")
        try:
            out[name] = float(value)
        except ValueError:
            raise ValidationError(f"--set {item!r}: VALUE {value!r} is not a number") from None
        if not math.isfinite(out[name]):
            raise ValidationError(f"--set {item!r}: VALUE must be finite")
    return out


@dataclass
class ReplayParams:
    model: str
    params: object  # the model's parameter dataclass
    air_pressure_bar: float = 8.0
    changed: dict = field(default_factory=dict)  # name -> {"from", "to", "unit"}
    scenario_overrides: dict = field(default_factory=dict)


def load_params(model: str, config: str | Path | None = None, sets: dict | None = None,
                scenario: str | None = None) -> ReplayParams:
    """The model's parameters: the parameter files (package or `config`), the
    scenario's overrides (vehicle mass), then `sets` (range-checked)."""
    from intarder_ros.models import parameter_set
    from intarder_ros.models.params import replace

    check_model(model)
    folder = None
    if config is not None:
        folder = Path(config)
        node_file = parameter_set.SECTIONS[model][0] + ".param.yaml"
        if not (folder / node_file).is_file():
            raise ValidationError(f"--config {folder}: no {node_file} there (the {model} model's parameter file)")
    p = parameter_set.section(model, folder)
    air = 8.0
    if model == "retarder":
        air = parameter_set.node_params("retarder_plant", folder).get(AIR_PRESSURE[0], 8.0)
        if isinstance(air, bool) or not isinstance(air, (int, float)) or not AIR_PRESSURE[1] <= air <= AIR_PRESSURE[2]:
            raise ValidationError(f"retarder_plant.air_pressure_bar = {air!r}: valid 0 .. 20 [bar]")
        air = float(air)
    rp = ReplayParams(model, p, air)
    if scenario:
        from intarder_ros.sim import scenario as scenario_mod

        sc = scenario_mod.load(scenario)
        if model == "vehicle" and sc.mass_kg is not None:
            rp.params = replace(rp.params, f"scenario {sc.name}", mass_kg=sc.mass_kg)
            rp.scenario_overrides["mass_kg"] = sc.mass_kg
    sets = dict(sets or {})
    meta = {f.name: f.metadata for f in fields(type(p))}
    valid = sorted(n for n, m in meta.items() if not m.get("length")) + (
        [AIR_PRESSURE[0]] if model == "retarder" else [])
    for name in sets:
        if name not in valid:
            what = "a table (set it in a --config file)" if name in meta else "not one of them"
            raise ValidationError(f"--set {name}: {what}; the {model} model's scalar parameters are: {', '.join(valid)}")
    if model == "retarder" and AIR_PRESSURE[0] in sets:
        v = sets.pop(AIR_PRESSURE[0])
        if not AIR_PRESSURE[1] <= v <= AIR_PRESSURE[2]:
            raise ValidationError(f"--set air_pressure_bar = {v:g} is out of range: valid 0 .. 20 [bar]")
        rp.changed[AIR_PRESSURE[0]] = {"from": rp.air_pressure_bar, "to": v, "unit": "bar"}
        rp.air_pressure_bar = v
    if sets:
        old = rp.params
        rp.params = replace(old, "--set", **sets)  # ParameterError names the range
        for name, v in sets.items():
            rp.changed[name] = {"from": float(getattr(old, name)), "to": v, "unit": meta[name]["unit"]}
    return rp


def check_model(model: str) -> None:
    if model not in MODELS:
        raise ValidationError(f"model {model!r}: valid {', '.join(MODELS)}")


# --------------------------------------------------------------------------
# the bag
# --------------------------------------------------------------------------

@dataclass
class Series:
    """One topic's columns on its header stamps (ns, relative to the origin, increasing, unique)."""
    topic: str
    msgtype: str
    stamps: np.ndarray  # int64 ns
    columns: dict  # name -> float array

    def col(self, name: str) -> np.ndarray:
        return self.columns[name]


def _needed_topics(model: str) -> tuple[list[str], list[str]]:
    """(required topics: inputs + the primary output, optional: other outputs)."""
    spec = SPECS[model]
    req = list(dict.fromkeys([s.topic for s in spec.inputs.values()] + [spec.outputs[spec.primary].topic]))
    opt = [t for t in dict.fromkeys(s.topic for s in spec.outputs.values()) if t not in req]
    return req, opt


def read_bag(path: str | Path, model: str) -> tuple[dict[str, Series], dict]:
    """The topics the model needs, as Series; raises ValidationError naming what is missing."""
    from intarder_ros.bags.export import read_tables
    from intarder_ros.bags.reader import open_bag

    check_model(model)
    spec = SPECS[model]
    required, optional = _needed_topics(model)
    with open_bag(path) as bag:
        present = bag.topics()
        missing = [t for t in required if t not in present or present[t][1] == 0]
        if missing:
            roles = []
            for t in missing:
                ins = [n for n, s in spec.inputs.items() if s.topic == t]
                outs = [n for n, s in spec.outputs.items() if s.topic == t]
                roles.append(f"{t} (" + "; ".join(
                    ([f"input {', '.join(ins)}"] if ins else []) + ([f"output {', '.join(outs[:3])}"] if outs else [])
                    or ["initial state"]) + ")")
            raise ValidationError(
                f"bag {bag.file} lacks topic(s) needed to validate the {model} model: {'; '.join(roles)}. "
                f"--model {model} needs {', '.join(required)}; the bag has "
                f"{', '.join(sorted(t for t, (_, n) in present.items() if n)) or 'no messages'}")
        use = required + [t for t in optional if t in present and present[t][1] > 0]
        wrong = [f"{t} ({present[t][0]})" for t in use if present[t][0] != JS and t != HI]
        if HI in use and present[HI][0] != "sensor_msgs/msg/Joy":
            wrong.append(f"{HI} ({present[HI][0]})")
        if wrong:
            raise ValidationError(f"bag {bag.file}: unexpected message type on {', '.join(wrong)} "
                                  f"(the graph's layout is in intarder_ros/topics.py)")
        tables = read_tables(bag, use)
    series: dict[str, Series] = {}
    raw_stamps = {}
    for t, tb in tables.items():
        if "header.stamp" not in tb.columns:
            raise ValidationError(f"{t} in {path} has no header stamps")
        # float seconds -> integer ns, snapped to the microsecond: an epoch stamp in a
        # float64 is only good to 0.24 us, and sim-time stamps are whole milliseconds
        st = np.round(tb.column("header.stamp") * 1e6).astype(np.int64) * 1000
        order = np.argsort(st, kind="stable")
        st = st[order]
        keep = np.ones(st.size, bool)
        keep[:-1] = st[1:] != st[:-1]  # a stamp published twice (a restarted node): keep the last
        cols = {c: tb.data[order, i][keep] for i, c in enumerate(tb.columns) if c not in ("time", "header.stamp")}
        if tb.msgtype == "sensor_msgs/msg/Joy":  # float32 axes: exactly the value the nodes used
            cols = {c: v.astype(np.float32).astype(np.float64) for c, v in cols.items()}
        raw_stamps[t] = st[keep]
        series[t] = Series(t, tb.msgtype, st[keep], cols)
    for name, s in list(spec.inputs.items()) + [(spec.primary, spec.outputs[spec.primary])]:
        if s.column not in series[s.topic].columns:
            have = [c for c in series[s.topic].columns]
            raise ValidationError(
                f"{s.topic} in {path} has no {s.column!r} (needed: {name}); it has {', '.join(have[:20])}")
    first = min(int(st[0]) for st in raw_stamps.values() if st.size)
    sim_time = first < SIM_TIME_MAX_S * 1e9
    origin = 0 if sim_time else (first // FAST_NS) * FAST_NS
    for s in series.values():
        s.stamps = s.stamps - origin
    info = {"time_base": "model time (sim-time graph): header stamps from 0" if sim_time
            else "wall clock: header stamps, origin at the first one", "origin_s": origin * 1e-9,
            "topics": {t: {"messages": int(s.stamps.size), "first_s": float(s.stamps[0] * 1e-9),
                           "last_s": float(s.stamps[-1] * 1e-9), "gaps": gaps(s.stamps)}
                       for t, s in series.items()}}
    return series, info


def gaps(stamps: np.ndarray) -> int:
    """Messages missing between the first and the last, on the topic's median period
    (lost by the recorder, or a node that stalled); the replay holds over them."""
    if stamps.size < 3:
        return 0
    d = np.diff(stamps)
    period = float(np.median(d))
    return int(np.sum(np.maximum(np.round(d / period) - 1, 0))) if period > 0 else 0


def hold(s: Series, column: str, t_ns: np.ndarray, fills: dict | None = None, name: str = "") -> np.ndarray:
    """The latest value stamped at or before each t_ns; before the first message: 0 for
    the retarder's and controller's topics (their initial outputs), else the first value."""
    x = s.col(column)
    ok = np.isfinite(x)
    st, x = s.stamps[ok], x[ok]
    if x.size == 0:
        raise ValidationError(f"{s.topic}: column {column!r} has no finite value")
    i = np.searchsorted(st, t_ns, side="right") - 1
    before = i < 0
    out = x[np.clip(i, 0, x.size - 1)].copy()
    if before.any():
        out[before] = 0.0 if s.topic in ZERO_BEFORE_FIRST else x[0]
        if fills is not None:
            fills[name or f"{s.topic}:{column}"] = {
                "steps": int(before.sum()), "until_s": float(st[0] * 1e-9),
                "filled_with": "0 (the node's initial output)" if s.topic in ZERO_BEFORE_FIRST else "the first message"}
    return out


def at_origin(s: Series, column: str) -> float | None:
    if s.stamps.size and s.stamps[0] == 0 and np.isfinite(s.col(column)[0]):
        return float(s.col(column)[0])
    return None


