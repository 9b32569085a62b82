"""The /harness/inputs message (sensor_msgs/Joy): layout, ranges, parse and build."""
from __future__ import annotations

import math

import numpy as np
from sensor_msgs.msg import Joy

from .. import topics
from .messages import InputError, set_stamp

AX = topics.AX
RANGES = topics.HARNESS_RANGES  # valid range per axis (SI, degC); the FMUs' inputs take them too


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
