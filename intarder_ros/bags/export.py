"""Flatten a bag's messages into numeric tables, and `intarder bag export --csv`.

One table per topic: column `time` is the bag time stamp in s since the bag's
first message (the same origin for every topic of a bag), then the message's
numeric fields. JointState gives one column per joint and field
(`driveshaft.velocity`), the 10 Hz `*/state` named vectors one column per
entry (`retarder_outlet_degC`), the harness Joy one column per named axis
(`grade_rad`), DiagnosticArray one column per status name and numeric key
(`intarder_ros: retarder_plant.level`), other types their field paths (`header.stamp`, `status[0].level`).
Strings are left out. Units come from `units.unit_for`. The CAN topics (can_msgs/msg/Frame: /can/tx,
/can/rx) are written as frames: time, stamp, ID and data in hex, DLC, flags (can_frames.csv_rows).
"""
from __future__ import annotations

import csv
import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from intarder_ros.bags import can_frames
from intarder_ros.bags.errors import BagError
from intarder_ros.bags.reader import Bag, open_bag
from intarder_ros.bags.units import AXIS_NAMES, header_label, is_named_vector, unit_for
from intarder_ros.bags.writer import jazzy_typestore

TIME_TYPES = frozenset({"builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration"})
MAX_ARRAY = 64  # longer numeric arrays (images, point clouds) are not exported
NAN = float("nan")


@dataclass
class Table:
    topic: str
    msgtype: str
    columns: list[str]  # column names without unit; columns[0] == "time"
    units: list[str]
    data: np.ndarray  # shape (messages, columns), NaN where a message lacks a field

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]

    @property
    def labels(self) -> list[str]:
        return [header_label(c, u) for c, u in zip(self.columns, self.units)]


def flatten_message(topic: str, msgtype: str, msg, out: dict[str, float], fielddefs=None) -> None:
    """Add the numeric fields of a decoded (rosbags) message to `out`.

    fielddefs: the typestore's field definitions (default: ROS 2 Jazzy), which
    tell fields from constants (rosbags keeps both as dataclass fields).
    """
    if is_named_vector(topic, msgtype):
        out["header.stamp"] = _seconds(msg.header.stamp)
        for name, value in zip(msg.name, msg.position.tolist()):
            out[name] = float(value)
    elif msgtype == "sensor_msgs/msg/JointState":
        out["header.stamp"] = _seconds(msg.header.stamp)
        for i, name in enumerate(msg.name):
            for fieldname in ("position", "velocity", "effort"):
                values = getattr(msg, fieldname)
                if i < len(values):
                    out[f"{name}.{fieldname}"] = float(values[i])
    elif msgtype == "sensor_msgs/msg/Joy" and topic in AXIS_NAMES:
        names = AXIS_NAMES[topic]
        out["header.stamp"] = _seconds(msg.header.stamp)
        for i, value in enumerate(_tolist(msg.axes)):
            out[names[i] if i < len(names) else f"axes[{i}]"] = value
        for i, value in enumerate(msg.buttons):
            out[f"buttons[{i}]"] = float(value)
    elif msgtype == "diagnostic_msgs/msg/DiagnosticArray":
        # by status name (each node publishes its own array); numeric key values only
        out["header.stamp"] = _seconds(msg.header.stamp)
        for status in msg.status:
            out[f"{status.name}.level"] = float(status.level)
            for kv in status.values:
                try:
                    out[f"{status.name}.{kv.key}"] = float(kv.value)
                except ValueError:
                    pass
    else:
        _flatten(msg, "", out, fielddefs if fielddefs is not None else jazzy_typestore().fielddefs)


def _tolist(values: np.ndarray) -> list[float]:
    """Array values as floats; float32 rounded to its 7 digits (0.05, not 0.05000000074505806)."""
    if values.dtype == np.float32:
        return [float(f"{v:.7g}") for v in values.tolist()]
    return [float(v) for v in values.tolist()]


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _flatten(value, prefix: str, out: dict[str, float], fielddefs) -> None:
    if hasattr(value, "__msgtype__"):
        if value.__msgtype__ in TIME_TYPES:
            out[prefix] = _seconds(value)
            return
        for name, _ in fielddefs[value.__msgtype__][1]:
            _flatten(getattr(value, name), f"{prefix}.{name}" if prefix else name, out, fielddefs)
    elif isinstance(value, np.ndarray):
        if value.dtype.kind in "biuf" and value.size <= MAX_ARRAY:
            for i, item in enumerate(_tolist(value.ravel())):
                out[f"{prefix}[{i}]"] = item
    elif isinstance(value, (list, tuple)):  # sequences of messages (or strings, skipped)
        for i, item in enumerate(value[:MAX_ARRAY]):
            _flatten(item, f"{prefix}[{i}]", out, fielddefs)
    elif isinstance(value, (bool, int, float, np.number)):
        out[prefix] = float(value)


class _Columns:
    """Growing columns; a column that appears late is padded with NaN."""

    def __init__(self) -> None:
        self.cols: dict[str, array] = {}
        self.rows = 0

    def add(self, row: dict[str, float]) -> None:
        cols = self.cols
        for key, value in row.items():
            col = cols.get(key)
            if col is None:
                col = cols[key] = array("d", [NAN]) * self.rows
            col.append(value)
        self.rows += 1
        if len(row) != len(cols):
            for col in cols.values():
                if len(col) < self.rows:
                    col.append(NAN)


def read_tables(bag: Bag, topics: Sequence[str] | None = None) -> dict[str, Table]:
    """One table per topic, in one pass over the bag; raises BagError on unknown types."""
    types = {name: typ for name, (typ, _) in bag.topics().items()}
    selected = list(topics) if topics else sorted(types)
    if missing := [t for t in selected if t not in types]:
        raise BagError(f"topic(s) {', '.join(missing)} not in bag {bag.file}")
    unknown = [f"{t} ({types[t]})" for t in selected if types[t] not in bag.typestore.fielddefs]
    if unknown:
        raise BagError(
            f"unknown message type in {bag.file}: {', '.join(unknown)}: not a ROS 2 Jazzy type and "
            f"no usable definition in the bag; leave the topic out with --topics"
        )
    t0 = bag.start_ns
    collectors = {t: _Columns() for t in selected}
    for msg in bag.messages(selected):
        row = {"time": (msg.timestamp_ns - t0) * 1e-9}
        flatten_message(msg.topic, msg.msgtype, bag.decode(msg), row, bag.typestore.fielddefs)
        collectors[msg.topic].add(row)
    tables = {}
    for topic, col in collectors.items():
        names = list(col.cols) or ["time"]
        data = (
            np.column_stack([np.frombuffer(col.cols[n], dtype=np.float64) for n in names])
            if col.rows else np.empty((0, len(names)))
        )
        units = [unit_for(topic, types[topic], n) for n in names]
        tables[topic] = Table(topic, types[topic], names, units, data)
    return tables


def topic_filename(topic: str, suffix: str) -> str:
    """`/vehicle/joint_states` -> `vehicle_joint_states.csv`."""
    return topic.strip("/").replace("/", "_") + suffix


def write_csv(table: Table, path: Path) -> None:
    def cell(x: float) -> str:
        return "" if math.isnan(x) else repr(x)

    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(table.labels)
        for start in range(0, table.data.shape[0], 10_000):  # a block at a time: bounded memory
            for row in table.data[start:start + 10_000].tolist():
                out.writerow([cell(x) for x in row])


def write_per_topic(bag_path: str | Path, out_dir: str | Path, topics: Sequence[str] | None, write, what: str
                    ) -> list[Path]:
    """Read the bag's tables, then write(table, out_dir) -> [files] for each topic; returns the files.

    BagError (one line, naming out_dir) when out_dir cannot be made or written to."""
    out_dir = Path(out_dir)
    with open_bag(bag_path) as bag:
        tables = read_tables(bag, topics)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        return [path for table in tables.values() for path in write(table, out_dir)]
    except OSError as err:
        raise BagError(f"cannot write {what} to {out_dir}: {err.strerror or err}") from None


def write_frames_csv(table: Table, path: Path) -> None:
    """A can_msgs/msg/Frame table as one row a frame: `time [s]`, `header.stamp [s]`, `id` (hex), `dlc`,
    `data` (hex, DLC bytes), `flags` (extended, rtr, error)."""
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(can_frames.csv_header())
        out.writerows(can_frames.csv_rows(table.columns, table.data))


def _csv_file(table: Table, out_dir: Path) -> list[Path]:
    path = out_dir / topic_filename(table.topic, ".csv")
    (write_frames_csv if table.msgtype == can_frames.CAN_FRAME_TYPE else write_csv)(table, path)
    return [path]


def export_csv(bag_path: str | Path, out_dir: str | Path, topics: Sequence[str] | None = None) -> list[Path]:
    """Write one CSV per topic into out_dir; returns the files written."""
    return write_per_topic(bag_path, out_dir, topics, _csv_file, "CSV files")
