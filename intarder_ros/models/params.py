"""Parameter sets: frozen dataclasses whose fields carry unit, range and source.

The values live in exactly one place, the `model:` section of the node's
`config/<node>.param.yaml` (ROS 2 parameter file). `intarder sim` reads the
same files, so the fast engine and the node graph cannot drift apart.

Each field is declared with :func:`param`, which records
- `unit`: the physical unit (also in the name as a suffix),
- `lo`, `hi`: the valid range (checked on load; the nodes use it for the
  ROS parameter descriptor's FloatingPointRange),
- `source`: where the value comes from (thesis section/figure, a section of
  doc/parameters.md, physics, or "assumed, because ...").

Models are compiled with numba and take their parameters as one float64
vector; :func:`vector` packs a dataclass in field order and :func:`index`
gives the position of each field, so model code reads `p[P_TAU_PR]`.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np


class ParameterError(ValueError):
    """A parameter file or value is wrong; the message names key and range."""


ORDERS = ("increasing", "decreasing")


def param(unit: str, lo: float, hi: float, source: str, length: int = 0, order: str | None = None) -> Any:
    """Declare a model parameter (no default: the value comes from YAML).

    `length` > 0 declares a table (a list of that many numbers, each in range).
    `order` ("increasing" or "decreasing", strictly) for a table whose order the model
    relies on: the x points of a table it interpolates, gear ratios that fall with the gear.
    """
    if order not in (None, *ORDERS) or (order and not length):
        raise ValueError(f"order must be one of {ORDERS} and only for a table, got {order!r}")
    return dataclasses.field(
        metadata={"unit": unit, "lo": lo, "hi": hi, "source": source, "length": length, "order": order}
    )


def _width(f) -> int:
    return f.metadata.get("length", 0) or 1


def index(cls) -> dict[str, int]:
    """Offset of each field of a parameter dataclass in its vector (tables take `length` slots)."""
    out, i = {}, 0
    for f in dataclasses.fields(cls):
        out[f.name] = i
        i += _width(f)
    return out


def vector(obj) -> np.ndarray:
    """Pack a parameter dataclass into a float64 vector in field order."""
    vals: list[float] = []
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if f.metadata.get("length", 0):
            vals.extend(float(x) for x in v)
        else:
            vals.append(float(v))
    return np.array(vals, dtype=np.float64)


def describe(cls) -> list[dict]:
    """Field metadata as dicts (name, unit, lo, hi, source), for docs and ROS descriptors."""
    return [dict(name=f.name, **f.metadata) for f in dataclasses.fields(cls)]


def from_mapping(cls, values: Mapping[str, Any], where: str):
    """Build a parameter dataclass from a mapping, checking names and ranges."""
    if not isinstance(values, Mapping):
        raise ParameterError(f"{where}: expected a mapping of parameters, got {type(values).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ParameterError(f"{where}: unknown parameter(s) {unknown}; valid names: {sorted(fields)}")
    missing = sorted(set(fields) - set(values))
    if missing:
        raise ParameterError(f"{where}: missing parameter(s) {missing}")
    out = {}
    for name, f in fields.items():
        n = f.metadata.get("length", 0)
        raw = values[name]
        if n:
            if isinstance(raw, (str, bytes)) or not hasattr(raw, "__len__") or len(raw) != n:  # list, tuple, array
                raise ParameterError(f"{where}.{name}: expected a list of {n} numbers [{f.metadata['unit']}], got {raw!r}")
            out[name] = tuple(_number(f, x, f"{where}.{name}[{i}]") for i, x in enumerate(raw))
            _check_order(f, out[name], f"{where}.{name}")
        else:
            out[name] = _number(f, raw, f"{where}.{name}")
    return cls(**out)


def _check_order(f, values: tuple, where: str) -> None:
    order = f.metadata.get("order")
    if order is None:
        return
    for i, (a, b) in enumerate(zip(values, values[1:])):
        if (b <= a) if order == "increasing" else (b >= a):
            raise ParameterError(
                f"{where}: must be strictly {order} [{f.metadata['unit']}], but [{i}] = {a:g} and [{i + 1}] = {b:g}: "
                f"{', '.join(f'{v:g}' for v in values)}")


def _number(f, raw, where: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise ParameterError(f"{where}: expected a number [{f.metadata['unit']}], got {raw!r}")
    try:
        v = float(raw)
    except OverflowError:  # an integer beyond float range
        v = math.inf
    lo, hi = f.metadata["lo"], f.metadata["hi"]
    if not math.isfinite(v) or v < lo or v > hi:
        raise ParameterError(f"{where} = {raw!r} is out of range: valid {lo} .. {hi} [{f.metadata['unit']}]")
    return v


def as_double(value):
    """An integer (not a bool) as float, a list of numbers as a list of floats; anything else unchanged.

    rclpy types `-p model.mass_kg:=30000` (and `30000` in a parameter file) as INTEGER and
    refuses it for a parameter declared DOUBLE; this is the conversion a node applies first.
    """
    if isinstance(value, int) and not isinstance(value, bool):
        try:
            return float(value)
        except OverflowError:
            return math.inf
    if isinstance(value, (list, tuple)) and value and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        return [as_double(v) if isinstance(v, int) else float(v) for v in value]
    return value


def node_value(cls, name: str, value, where: str):
    """Check one model parameter a node is given at start (override or parameter file).

    `value` is what rclpy holds (an int for `:=30000`, a list, a string ...). Returns what
    the node declares, a float or a list of floats (integers accepted for doubles), or raises
    ParameterError with one line naming `where.name`, the valid range and unit (or the list
    length and order for a table).
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if name not in fields:
        raise ParameterError(f"{where}: unknown parameter {name!r}; valid names: {sorted(fields)}")
    f = fields[name]
    n = f.metadata.get("length", 0)
    key = f"{where}.{name}"
    value = as_double(value)
    if n:
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != n:
            raise ParameterError(f"{key}: expected a list of {n} numbers [{f.metadata['unit']}], "
                                 f"each {f.metadata['lo']:g} .. {f.metadata['hi']:g}, got {value!r}")
        out = tuple(_number(f, x, f"{key}[{i}]") for i, x in enumerate(value))
        _check_order(f, out, key)
        return list(out)
    return _number(f, value, key)


def double_value(name: str, value, lo: float, hi: float, unit: str) -> float:
    """A node's own double parameter (`rate_hz`, ...): the float to declare, or a one-line ParameterError."""
    value = as_double(value)
    if isinstance(value, bool) or not isinstance(value, float):
        raise ParameterError(f"{name}: expected a number [{unit}], got {value!r}")
    if not math.isfinite(value) or not lo <= value <= hi:
        raise ParameterError(f"{name} = {value!r} is out of range: valid {lo:g} .. {hi:g} [{unit}]")
    return value


def replace(obj, where: str = "override", **changes):
    """Copy of a parameter set with some values changed (range-checked)."""
    merged = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    merged.update(changes)
    return from_mapping(type(obj), merged, where)


def read_param_file(path: Path) -> dict:
    """Read a ROS 2 parameter file `{node: {ros__parameters: {...}}}`.

    Returns the `ros__parameters` mapping of its single node.
    """
    import yaml  # here, not at the top: the models' kernels need no YAML (an FMU bundles them without it)

    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except yaml.MarkedYAMLError as exc:  # one line: file, line, problem (PyYAML's own text has four)
        mark = exc.problem_mark or exc.context_mark
        where = "" if mark is None else f" line {mark.line + 1}, column {mark.column + 1}:"
        what = " ".join(", ".join(x for x in (exc.context, exc.problem) if x).split())
        raise ParameterError(f"{path}:{where} not valid YAML: {what}") from None
    except yaml.YAMLError as exc:
        raise ParameterError(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{path}: not UTF-8 text (byte {exc.start} cannot be decoded)") from None
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read: {exc}") from exc
    if not isinstance(doc, dict) or len(doc) != 1:
        raise ParameterError(f"{path}: expected one node name at top level")
    (node, body), = doc.items()
    if not isinstance(body, dict) or "ros__parameters" not in body:
        raise ParameterError(f"{path}: node {node!r} has no ros__parameters")
    params = body["ros__parameters"]
    if not isinstance(params, dict):
        raise ParameterError(f"{path}: ros__parameters must be a mapping")
    return params
