"""JointState <-> named vectors: how the graph's messages are read (checked) and built."""
from __future__ import annotations

import math

import numpy as np
from sensor_msgs.msg import JointState

from .. import bounds


class InputError(ValueError):
    """An input message was rejected (NaN, out of range, wrong layout)."""


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def set_stamp(msg, t_ns: int) -> None:
    msg.header.stamp.sec = int(t_ns // 1_000_000_000)
    msg.header.stamp.nanosec = int(t_ns % 1_000_000_000)


_INDEX: dict[tuple, tuple] = {}  # (message names, wanted names) -> indices, for the fixed layouts (tuples)


def joint_values(msg: JointState, names: tuple, field: str, lo: float, hi: float) -> list:
    """Values of `field` (velocity/effort/position) for `names`, checked finite and in [lo, hi]."""
    values = getattr(msg, field)
    got = msg.name
    if len(values) != len(got):
        raise InputError(f"{field} has {len(values)} values for {len(got)} names")
    fixed = type(got) is tuple  # a cdr view: the layout's own names, the same object every time
    idx = _INDEX.get((got, names)) if fixed else None
    if idx is None:
        idx = _indices(got, names)
        if fixed:
            _INDEX[(got, names)] = idx
    out = []
    for j, i in enumerate(idx):
        v = float(values[i])
        if not (lo <= v <= hi):  # also false for NaN
            raise InputError(f"{names[j]}.{field} = {v!r} outside {lo} .. {hi}")
        out.append(v)
    return out


def _indices(got, names: tuple) -> tuple:
    if len(got) >= len(names) and all(got[j] == n for j, n in enumerate(names)):
        return tuple(range(len(names)))  # the usual case: our own layout
    index = {n: i for i, n in enumerate(got)}
    missing = [n for n in names if n not in index]
    if missing:
        raise InputError(f"joint(s) {missing} missing (got {list(got)})")
    return tuple(index[n] for n in names)


_BOUNDS_CACHE: dict[tuple, tuple] = {}


def named_vector(msg: JointState, names: tuple) -> np.ndarray:
    """A 10 Hz named-vector message (name[i] -> position[i]) as an array in `names` order, every
    field checked finite and inside its physical range (intarder_ros.bounds)."""
    v = np.array(joint_values(msg, names, "position", -math.inf, math.inf))
    lo, hi = _BOUNDS_CACHE.get(names) or _BOUNDS_CACHE.setdefault(names, tuple(map(np.array, bounds.table(names))))
    bad = ~((v >= lo) & (v <= hi))
    if bad.any():
        j = int(np.argmax(bad))
        raise InputError(f"{names[j]}.position = {v[j]!r} outside its physical range {lo[j]:g} .. {hi[j]:g}")
    return v


def make_named_vector(names: tuple, values, t_ns: int) -> JointState:
    msg = JointState()
    set_stamp(msg, t_ns)
    msg.name = list(names)
    msg.position = [float(v) for v in values]
    return msg
