"""Signals for `intarder fit` from a rosbag2 bag of the node graph.

Reads the bag with :mod:`intarder_ros.bags` (``export.read_tables``) and
returns the same signal names and units as the engine's signals.csv, so the
fit and the open-loop replays see one layout. Each signal is taken from its
topic and held (latest message at or before) onto one time base: the 1 kHz
/retarder/joint_states if the bag has it, else /retarder/command, else the
10 Hz /cooling/state.

Topic fields used (see intarder_ros/topics.py):

=====================  ======================================  ==============
signal [unit]          topic: column                           conversion
=====================  ======================================  ==============
ip [A]                 /retarder/command: proportional_valve.
                       effort
ib [-]                 /retarder/command: booster_valve.effort
driveshaft_speed [rpm] /vehicle/joint_states: driveshaft.      rad/s -> rpm
                       velocity (or /retarder/joint_states)
torque_ds [Nm]         /retarder/joint_states: driveshaft.effort
speed [km/h]           /vehicle/joint_states: vehicle.velocity  m/s -> km/h
engine_speed [rpm]     /vehicle/joint_states: engine.velocity   rad/s -> rpm
retarder_power [kW]    /retarder/state: power_W                W -> kW
retarder_outlet_temp   /cooling/state: retarder_outlet_degC
[degC]
engine_power [kW]      /vehicle/state: engine_power_W          W -> kW
engine_load [-]        /vehicle/state: engine_load
=====================  ======================================  ==============
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..units import KMH_PER_MPS, RPM_PER_RAD_S

# signal -> (unit, [(topic, column, factor), ...] first found wins)
SOURCES = {
    "ip": ("A", [("/retarder/command", "proportional_valve.effort", 1.0)]),
    "ib": ("-", [("/retarder/command", "booster_valve.effort", 1.0)]),
    "driveshaft_speed": ("rpm", [("/vehicle/joint_states", "driveshaft.velocity", RPM_PER_RAD_S),
                                 ("/retarder/joint_states", "driveshaft.velocity", RPM_PER_RAD_S)]),
    "torque_ds": ("Nm", [("/retarder/joint_states", "driveshaft.effort", 1.0)]),
    "speed": ("km/h", [("/vehicle/joint_states", "vehicle.velocity", KMH_PER_MPS)]),
    "engine_speed": ("rpm", [("/vehicle/joint_states", "engine.velocity", RPM_PER_RAD_S)]),
    "retarder_power": ("kW", [("/retarder/state", "power_W", 1e-3)]),
    "retarder_outlet_temp": ("degC", [("/cooling/state", "retarder_outlet_degC", 1.0)]),
    "engine_power": ("kW", [("/vehicle/state", "engine_power_W", 1e-3)]),
    "engine_load": ("-", [("/vehicle/state", "engine_load", 1.0)]),
}
BASE_TOPICS = ("/retarder/joint_states", "/retarder/command", "/cooling/state")


def _hold(t_src: np.ndarray, x: np.ndarray, t: np.ndarray) -> np.ndarray:
    ok = np.isfinite(x)
    t_src, x = t_src[ok], x[ok]
    if x.size == 0:
        return np.full(t.size, np.nan)
    i = np.searchsorted(t_src, t + 1e-9, side="right") - 1
    return x[np.clip(i, 0, x.size - 1)]


def bag_signals(path: Path) -> tuple[dict, dict]:
    """(signals, units) of a node-graph bag, in signals.csv names and units.

    Signals whose topic is missing are left out (the fit then names what it
    lacks). Raises the bag reader's BagError (a ValueError subclass is not
    guaranteed, so callers catch Exception from the bags package) and
    ValueError when the bag has none of the base topics.
    """
    from ..bags.export import read_tables
    from ..bags.reader import open_bag

    with open_bag(path) as bag:
        present = set(bag.topics())
        wanted = {src[0] for _, srcs in SOURCES.values() for src in srcs}
        tables = read_tables(bag, sorted(wanted & present))
    base = next((tp for tp in BASE_TOPICS if tp in tables and tables[tp].data.shape[0] > 1), None)
    if base is None:
        raise ValueError(f"{path}: none of the topics {', '.join(BASE_TOPICS)} in the bag")
    t = tables[base].column("time")
    sig, units = {"t": t - t[0]}, {"t": "s"}
    for name, (unit, srcs) in SOURCES.items():
        for topic, col, factor in srcs:
            tb = tables.get(topic)
            if tb is None or col not in tb.columns or tb.data.shape[0] == 0:
                continue
            sig[name] = _hold(tb.column("time"), tb.column(col) * factor, t)
            units[name] = unit
            break
    return sig, units
