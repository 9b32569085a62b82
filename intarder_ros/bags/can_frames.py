"""CAN frames in a bag (doc/bags.md, "CAN frames"): the can_msgs/msg/Frame type, the /can/tx and /can/rx
topics, the sink a recorder offers the CAN gateway composed into its process, and a bag's frames as
CSV rows (`bag export`) and as counts per message ID (`bag info`, `bag plot`).

The type is ROS 2's can_msgs/msg/Frame, field for field as ros-industrial's ros_canopen defines it
(can_msgs/msg/Frame.msg) and ros2_socketcan publishes it. It cannot be installed from PyPI, so there is
no rclpy class and no DDS topic for it: its definition is registered in the bags' typestore (`register`,
called by writer.jazzy_typestore and the reader), so the MCAP carries the schema (Foxglove, PlotJuggler
and mcap's ROS 2 decoder read it) and the CDR is rosbags' own serialization.

No rclpy and no python-can here: the gateway hands a frame over as a tuple (`FrameSink.put`).
"""
from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np
from rosbags.typesys import get_types_from_msg
from rosbags.typesys.store import Typestore

CAN_FRAME_TYPE = "can_msgs/msg/Frame"
# can_msgs/msg/Frame.msg of ros-industrial/ros_canopen (its ROS 2 branches), as ros2_socketcan uses it
CAN_FRAME_MSG = """std_msgs/Header header
uint32 id
bool is_rtr
bool is_extended
bool is_error
uint8 dlc
uint8[8] data
"""
TX_TOPIC = "/can/tx"  # every frame the gateway sent
RX_TOPIC = "/can/rx"  # every frame the gateway received
CAN_TOPICS = (TX_TOPIC, RX_TOPIC)
DATA_BYTES = 8  # classic CAN: can_msgs/msg/Frame holds 8 data bytes (a longer CAN FD frame is not recorded)
# a received frame's own time stamp (python-can: the system clock on virtual, SocketCAN, remote) is used
# when it is at most this old; one older, or ahead of the clock (a hardware clock of its own), is not
# trusted: the frame gets the time it was handed over
MAX_AGE_NS = 1_000_000_000
FLAG_NAMES = ("extended", "rtr", "error")  # the `flags` column of `bag export`


def register(typestore: Typestore) -> Typestore:
    """Add can_msgs/msg/Frame to `typestore` (once); returns it."""
    if CAN_FRAME_TYPE not in typestore.fielddefs:
        typestore.register(get_types_from_msg(CAN_FRAME_MSG, CAN_FRAME_TYPE))
    return typestore


def frame_cdr(frame: tuple, msgtype: str, typestore: Typestore) -> bytes:
    """The CDR of one can_msgs/msg/Frame from FrameSink's tuple (t_ns, side, id, is_rtr, is_extended,
    is_error, dlc, data): header.stamp t_ns, header.frame_id the gateway's side. On the writer thread."""
    t_ns, side, can_id, rtr, extended, error, dlc, data = frame
    types = typestore.types
    stamp = types["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
    payload = np.zeros(DATA_BYTES, dtype=np.uint8)
    raw = np.frombuffer(bytes(data[:DATA_BYTES]), dtype=np.uint8)
    payload[:raw.size] = raw
    msg = types[CAN_FRAME_TYPE](header=types["std_msgs/msg/Header"](stamp=stamp, frame_id=side), id=can_id,
                                is_rtr=bool(rtr), is_extended=bool(extended), is_error=bool(error),
                                dlc=min(int(dlc), DATA_BYTES), data=payload)
    return typestore.serialize_cdr(msg, CAN_FRAME_TYPE)


class FrameSink:
    """Takes the CAN gateway's frames into a recorder's bag, for a gateway composed into the recorder's
    process (runtime/process.NodeProcess.bag); writer: its writer.BackgroundWriter (not imported here:
    writer.py imports this module). put() is called from whatever thread saw the frame
    (python-can's receive and send threads): it reads two clocks and appends to the writer's queue, never
    blocks and never raises; the writer thread makes the CDR (frame_cdr).

    clock_ns: the recorder's receive clock [ns] (the system clock in real time, /clock in sim time);
    topics: the recorder's topics (only CAN_TOPICS among them are taken); wall_ns: the clock of a
    received frame's own stamp (python-can's msg.timestamp: time.time())."""

    def __init__(self, writer: Any, clock_ns: Callable[[], int], topics: Iterable[str],
                 wall_ns: Callable[[], int] = time.time_ns):
        self.path = writer.writer.path
        self.topics = frozenset(t for t in topics if t in CAN_TOPICS)
        self._put = writer.put_frame
        self._clock_ns, self._wall_ns = clock_ns, wall_ns
        self.closed = False
        self.late = 0  # frames handed over after the bag was closed: not in it

    def bag_time_ns(self, wall_ns: int | None) -> int:
        """The bag time [ns] of a frame seen at wall_ns [ns, the system clock] (None: now)."""
        now = self._clock_ns()
        if wall_ns is None:
            return now
        age = self._wall_ns() - wall_ns
        return now - age if 0 <= age <= MAX_AGE_NS else now

    def put(self, topic: str, wall_ns: int | None, frame: tuple) -> None:
        """One frame on `topic`: frame = (side, id, is_rtr, is_extended, is_error, dlc, data bytes)."""
        if self.closed:
            self.late += 1
            return
        if topic in self.topics:
            t_ns = self.bag_time_ns(wall_ns)
            self._put(topic, t_ns, (t_ns, *frame))

    def close(self) -> None:
        """The bag is about to close: later frames are counted in `late`, not queued."""
        self.closed = True


# --- a bag's frames (the tables of export.read_tables) ------------------------------------------------
def csv_header() -> list[str]:
    return ["time [s]", "header.stamp [s]", "id", "dlc", "data", "flags"]


def csv_rows(columns: list[str], data: np.ndarray) -> Iterator[list[str]]:
    """One row a frame of a can_msgs/msg/Frame table (export.Table's columns and data): time and stamp [s],
    the ID in hex, the DLC, the data bytes in hex (DLC of them), the flags (FLAG_NAMES) set."""
    col = {name: i for i, name in enumerate(columns)}
    data_cols = [col[f"data[{i}]"] for i in range(DATA_BYTES) if f"data[{i}]" in col]
    flag_cols = [(name, col.get(f"is_{name}")) for name in FLAG_NAMES]
    stamp = col.get("header.stamp")
    for row in data.tolist():
        dlc = int(row[col["dlc"]])
        flags = " ".join(name for name, i in flag_cols if i is not None and row[i])
        yield [repr(row[0]), "" if stamp is None else repr(row[stamp]), f"0x{int(row[col['id']]):X}", str(dlc),
               bytes(int(row[i]) for i in data_cols[:dlc]).hex().upper(), flags]


def per_id(ids: Iterable[int], times_ns: Iterable[int]) -> dict[int, tuple[int, float]]:
    """ID -> (frames, mean rate [Hz]: (frames - 1) / (last - first)), in ID order."""
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    count: dict[int, int] = {}
    for can_id, t in zip(ids, times_ns):
        first.setdefault(can_id, t)
        last[can_id] = t
        count[can_id] = count.get(can_id, 0) + 1
    out = {}
    for can_id in sorted(count):
        span = (last[can_id] - first[can_id]) * 1e-9
        out[can_id] = (count[can_id], (count[can_id] - 1) / span if count[can_id] > 1 and span > 0 else 0.0)
    return out
