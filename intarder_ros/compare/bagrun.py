"""A node-graph bag as a run: the signals of signals.csv (sim.engine.LOG_COLUMNS names and units),
held onto one uniform time grid, and the summary figures computed from them.

The test harness records its signals.csv rows from the 10 Hz states (nodes/harness); from a bag the
same values come from the same topics, by header stamp (sim time, or model time on the wall clock):
row t holds each state stamped t, and the harness inputs of the slot before (the inputs in effect
during the 0.1 s that ended at t, as the harness's own rows hold them). Where the bag has the 1 kHz
topics, the signals they carry (speeds, distance, torque, valve currents) come from them instead and
the grid is 1 ms; else it is the 0.1 s of the states. Each value is the latest at or before the
grid time (a sampled signal holds). Time 0 is the harness's first input slot (else the earliest stamp).
The grid starts at the first slot, 0.1 s: the states stamped 0 are the models' outputs before their
first step (the harness's row 0), and held they would stand for the whole first slot, where the
engine's log (from its first step, 1 ms or 10 ms) already shows the ECU's first cycle.
The bag holds no per-brake energies and no `retarder_lever`: those signals are left out.

=====================  ====================================================  ==============
signal [unit]          topic: column (first found wins)                      conversion
=====================  ====================================================  ==============
speed [km/h]           /vehicle/joint_states: vehicle.velocity,              m/s -> km/h
                       /vehicle/state: speed_mps
torque_ds [Nm]         /retarder/joint_states: driveshaft.effort,
                       /retarder/state: torque_ds_Nm
ip, ip_cmd [A]         /retarder/command: proportional_valve.effort,
                       /controller/state: ip_A
grade [%]              /harness/inputs: grade_rad                            tan x 100
...                    the rest: SOURCES below
=====================  ====================================================  ==============
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..bags.errors import BagError
from ..bags.export import read_tables
from ..bags.reader import open_bag
from ..sim.engine import LOG_COLUMNS
from ..sim.scenario import SLOW_DT_S
from ..sim.summary import figures
from ..units import KMH_PER_MPS, RPM_PER_RAD_S
from .errors import CompareError

VJ, RJ, RC = "/vehicle/joint_states", "/retarder/joint_states", "/retarder/command"
VS, RS, CS, ES = "/vehicle/state", "/retarder/state", "/cooling/state", "/controller/state"
EB, HI = "/engine_brake/state", "/harness/inputs"
FAST_TOPICS = (VJ, RJ, RC)
KW = 1e-3
# signal -> [(topic, column, factor), ...]: the first whose topic and column the bag has wins
SOURCES = {
    "speed": [(VJ, "vehicle.velocity", KMH_PER_MPS), (VS, "speed_mps", KMH_PER_MPS)],
    "distance": [(VJ, "vehicle.position", 1.0), (VS, "distance_m", 1.0)],
    "gear": [(VS, "gear", 1.0)],
    "engine_speed": [(VJ, "engine.velocity", RPM_PER_RAD_S), (VS, "engine_rad_s", RPM_PER_RAD_S)],
    "accelerator": [(VS, "accelerator", 1.0)],
    "service_brake": [(VS, "service_brake", 1.0)],
    "driveshaft_speed": [(VJ, "driveshaft.velocity", RPM_PER_RAD_S), (VS, "driveshaft_rad_s", RPM_PER_RAD_S)],
    "ip_cmd": [(RC, "proportional_valve.effort", 1.0), (ES, "ip_A", 1.0)],
    "ip": [(RC, "proportional_valve.effort", 1.0), (ES, "ip_A", 1.0)],
    "ib": [(RC, "booster_valve.effort", 1.0), (ES, "ib", 1.0)],
    "torque_ds": [(RJ, "driveshaft.effort", 1.0), (RS, "torque_ds_Nm", 1.0)],
    "torque_cmd": [(ES, "torque_cmd_Nm", 1.0)],
    "torque_limit": [(ES, "torque_limit_Nm", 1.0)],
    "derate": [(ES, "derate", 1.0)],
    "mode": [(ES, "mode", 1.0)],
    "steering_pressure": [(RS, "steering_pressure_bar", 1.0)],
    "outlet_pressure": [(RS, "outlet_pressure_bar", 1.0)],
    "fill": [(RS, "fill", 1.0)],
    "retarder_power": [(RS, "power_W", KW)],
    "retarder_outlet_temp": [(CS, "retarder_outlet_degC", 1.0)],
    "retarder_inlet_temp": [(CS, "retarder_inlet_degC", 1.0)],
    "engine_outlet_temp": [(CS, "engine_outlet_degC", 1.0)],
    "radiator_temp": [(CS, "radiator_degC", 1.0)],
    "retarder_sensor_temp": [(CS, "retarder_sensor_degC", 1.0)],
    "thermostat": [(CS, "thermostat_opening", 1.0)],
    "fan_speed": [(CS, "fan_speed_rad_s", RPM_PER_RAD_S)],
    "heat_to_air": [(CS, "heat_to_air_W", KW)],
    "grade": [(HI, "grade_rad", None)],  # None: tan(x) * 100, a slope in rad to a grade in %
    "lever": [(HI, "lever_pct", 1.0)],
    "set_speed": [(HI, "bremsomatic_set_mps", KMH_PER_MPS)],
    "driver_speed": [(HI, "driver_speed_mps", KMH_PER_MPS)],
    "engine_brake_request": [(EB, "request", 1.0)],
    "engine_brake_level": [(EB, "level", 1.0)],
    "engine_brake_torque": [(EB, "torque_Nm", 1.0)],
    "engine_brake_power": [(EB, "power_W", KW)],
    "engine_brake_active": [(EB, "active", 1.0)],
}
ENERGIES = ((RS, "energy_J"), (CS, "energy_into_coolant_J"), (CS, "hx_stored_J"))  # for the summary figures
INPUT_DELAY_S = {HI: SLOW_DT_S}  # a row holds the inputs of the slot before


def _stamps(table) -> np.ndarray:
    col = "header.stamp" if "header.stamp" in table.columns else "time"
    return table.column(col) + INPUT_DELAY_S.get(table.topic, 0.0)


def _hold(t_src: np.ndarray, x: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The latest finite value at or before each grid time (the first one before it starts)."""
    ok = np.isfinite(x)
    t_src, x = t_src[ok], x[ok]
    if x.size == 0:
        return np.full(grid.size, np.nan)
    i = np.searchsorted(t_src, grid + 1e-9, side="right") - 1
    return x[np.clip(i, 0, x.size - 1)]


def _pick(tables: dict, name: str):
    for topic, col, factor in SOURCES[name]:
        tb = tables.get(topic)
        if tb is not None and col in tb.columns and tb.data.shape[0] > 0:
            return tb, col, factor
    return None


def _grid(tables: dict, chosen: dict) -> tuple[np.ndarray, float]:
    """(grid times relative to time 0, time 0 on the bag's stamps)."""
    used = {tb.topic: tb for tb, _, _ in chosen.values()}
    t0 = float(_stamps(tables[HI])[0] - INPUT_DELAY_S[HI]) if HI in tables and tables[HI].data.shape[0] \
        else min(float(_stamps(tb)[0]) for tb in used.values())
    end = min(float(_stamps(tb)[-1]) for tb in used.values()) - t0
    dt = 1e-3 if any(topic in FAST_TOPICS for topic in used) else SLOW_DT_S
    first = int(round(SLOW_DT_S / dt)) if any(topic not in FAST_TOPICS for topic in used) else 0
    n = int(math.floor(end / dt + 1e-6))
    if n <= first:
        raise CompareError(f"the bag's topics span {end:.3f} s: too short to compare")
    return np.arange(first, n + 1) * dt, t0


def read_bag(path: Path) -> tuple[dict, dict, dict]:
    """(signals, units, summary) of a node-graph bag; CompareError when it has none of the state topics."""
    wanted = sorted({src[0] for srcs in SOURCES.values() for src in srcs} | {t for t, _ in ENERGIES})
    try:
        with open_bag(path) as bag:
            tables = read_tables(bag, [t for t in wanted if t in bag.topics()])
    except BagError as exc:
        raise CompareError(str(exc)) from None
    chosen = {name: pick for name in SOURCES if (pick := _pick(tables, name)) is not None}
    if not any(tb.topic in (VS, RS, CS, ES, *FAST_TOPICS) for tb, _, _ in chosen.values()):
        raise CompareError(f"bag {path}: none of the topics {', '.join((VS, RS, CS, ES))} of a graph run: "
                           f"no signals to compare")
    grid, t0 = _grid(tables, chosen)
    units = dict(LOG_COLUMNS)
    sig, out_units = {"t": grid}, {"t": "s"}
    for name, (tb, col, factor) in chosen.items():
        x = tb.column(col)
        x = np.tan(x) * 100.0 if factor is None else x * factor
        sig[name] = _hold(_stamps(tb) - t0, x, grid)
        out_units[name] = units[name]
    return sig, out_units, _summary(path, tables, sig)


def _summary(path: Path, tables: dict, sig: dict) -> dict:
    """The summary figures of the bag's signals (as the harness computes them from its rows), and the
    scenario's name from the summary.json beside the bag (a graph run's --bag in its --out), if any."""
    last = []
    for topic, col in ENERGIES:
        tb = tables.get(topic)
        x = tb.column(col) if tb is not None and col in tb.columns else np.array([])
        x = x[np.isfinite(x)]
        last.append(float(x[-1]) if x.size else 0.0)
    out = {"scenario": _scenario_beside(Path(path)), "sim_time_s": float(sig["t"][-1])}
    needed = ("speed", "mode", "derate", "retarder_outlet_temp", "torque_ds")
    if all(n in sig for n in needed):
        nan = bool(np.isnan(sig["speed"]).any() or np.isnan(sig["retarder_outlet_temp"]).any())
        out.update(figures(sig, *last, nan))
    return out


def _scenario_beside(path: Path):
    for folder in (path.parent if path.is_file() else path, (path.parent if path.is_file() else path).parent):
        f = folder / "summary.json"
        if f.is_file():
            try:
                return json.loads(f.read_text(encoding="utf-8")).get("scenario")
            except (OSError, ValueError, AttributeError):
                return None
    return None
