"""The /harness/inputs message (sensor_msgs/Joy): layout, ranges, parse and build."""
from __future__ import annotations

import math

import numpy as np
from sensor_msgs.msg import Joy

from .. import topics
from .messages import InputError, set_stamp

AX = topics.AX
# valid range per axis (SI, degC)
RANGES = {
    "grade_rad": (-0.35, 0.35),
    "driver_speed_mps": (0.0, 40.0),
    "lever_pct": (0.0, 100.0),
    "demand_pct": (0.0, 100.0),
    "bremsomatic_set_mps": (0.0, 40.0),
    "controller_linear": (0.0, 1.0),
    "service_brake": (0.0, 1.0),
    "ambient_degC": (-50.0, 60.0),
}


def parse(msg: Joy) -> np.ndarray:
    if len(msg.axes) != len(topics.HARNESS_AXES):
        raise InputError(f"axes has {len(msg.axes)} values, expected {len(topics.HARNESS_AXES)} {topics.HARNESS_AXES}")
    out = np.array([float(a) for a in msg.axes])
    for name, (lo, hi) in RANGES.items():
        v = out[AX[name]]
        if not math.isfinite(v) or v < lo or v > hi:
            raise InputError(f"{name} = {v!r} outside {lo} .. {hi}")
    return out


def build(values: dict, t_ns: int) -> Joy:
    msg = Joy()
    set_stamp(msg, t_ns)
    msg.axes = [float(values[n]) for n in topics.HARNESS_AXES]
    return msg


def default_inputs(ambient_degC: float = 20.0) -> np.ndarray:
    out = np.zeros(len(topics.HARNESS_AXES))
    out[AX["ambient_degC"]] = ambient_degC
    return out
