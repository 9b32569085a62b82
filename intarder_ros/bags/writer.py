"""Write rosbag2 bags (MCAP storage, metadata version 9) from raw CDR messages.

`BagWriter` is a thin layer on `rosbags.rosbag2.Writer`: a topic's
connection (type, message definition from the ROS 2 Jazzy type store,
offered QoS profiles) is added on its first message, and every failure is a
`BagError` that names the bag. `BackgroundWriter` moves the writing off the
ROS callbacks onto a thread. `record_messages` writes a whole iterable, for
the in-process simulator. No rclpy here (rclpy messages are serialized with
rclpy only if you pass some).
"""
from __future__ import annotations

import collections
import struct
import threading
from collections.abc import Iterable, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from intarder_ros.bags import can_frames
from intarder_ros.bags.errors import BagError

BAG_VERSION = 9  # rosbag2 metadata version written by Jazzy
HEADER_TYPE = "std_msgs/msg/Header"

# rmw's "infinite" duration (2**63 - 1 ns) as rosbag2 on Jazzy writes it
INFINITE = QosTime(9223372036, 854775807)


def make_qos(*, reliable: bool = True, depth: int = 10, transient_local: bool = False) -> Qos:
    """A QoS profile for a bag's `offered_qos_profiles` (what `ros2 bag play` offers)."""
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
        deadline=INFINITE,
        lifespan=INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=INFINITE,
        avoid_ros_namespace_conventions=False,
    )


# Offered QoS written for topics whose publisher QoS is not known (record_messages):
# the ROS 2 default profile, reliable, volatile, keep last 10.
DEFAULT_OFFERED_QOS: tuple[Qos, ...] = (make_qos(),)


@lru_cache(maxsize=1)
def jazzy_typestore() -> Typestore:
    """The ROS 2 Jazzy message types known to rosbags (common_interfaces and more), and can_msgs/msg/Frame
    (the /can/tx and /can/rx topics: can_frames.py)."""
    return can_frames.register(get_typestore(Stores.ROS2_JAZZY))


def has_header(msgtype: str, typestore: Typestore | None = None) -> bool:
    """True if the message type's first field is a std_msgs/Header."""
    fields = (typestore or jazzy_typestore()).fielddefs.get(msgtype, ([], []))[1]
    return bool(fields) and fields[0][1][1] == HEADER_TYPE


def header_stamp_ns(data: bytes | memoryview) -> int:
    """The header stamp [ns] of a CDR message whose first field is a Header.

    CDR starts with a 4-byte encapsulation header (byte 1: 0 big, 1 little
    endian), then Header.stamp as int32 sec, uint32 nanosec.
    """
    sec, nsec = struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec


class BagWriter:
    """A rosbag2 bag being written; use as a context manager or call close().

    MCAP chunks are zstd-compressed unless compress=False (measured: 6x
    smaller for JointState, and no slower); ros2 bag, Foxglove and
    PlotJuggler read compressed chunks. Not thread-safe: one thread writes
    (see BackgroundWriter).
    """

    def __init__(self, path: str | Path, *, typestore: Typestore | None = None, compress: bool = True):
        self.path = Path(path)
        self.typestore = typestore or jazzy_typestore()
        self.offered_qos: dict[str, Sequence[Qos]] = {}  # topic -> profiles, read on its first message
        self.counts: dict[str, int] = {}  # topic -> messages written
        self._connections: dict[str, Any] = {}
        self._closed = False
        if self.path.exists():
            raise BagError(f"{self.path} exists already: a bag is never overwritten, choose a new folder")
        try:
            self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
            if compress:
                self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self._writer.open()
        except WriterError as err:
            raise BagError(f"cannot create bag {self.path}: {err}") from None
        except OSError as err:
            raise BagError(f"cannot create bag {self.path}: {err.strerror or err}") from None
        self.storage_file = self.path / f"{self.path.name}.mcap"

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] | None = None) -> None:
        """Declare a topic (optional: write() declares a topic on its first message)."""
        if topic in self._connections:
            return
        if msgtype not in self.typestore.fielddefs:
            raise BagError(
                f"unknown message type {msgtype!r} on topic {topic}: not a ROS 2 Jazzy type, "
                f"so its definition cannot be written to {self.path}"
            )
        qos = offered_qos if offered_qos is not None else self.offered_qos.get(topic, DEFAULT_OFFERED_QOS)
        try:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=self.typestore, offered_qos_profiles=list(qos)
            )
        except OSError as err:
            self._fail(err)
        self.counts[topic] = 0

    def write(self, topic: str, msgtype: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message with its bag time stamp [ns]."""
        conn = self._connections.get(topic)
        if conn is None:
            self.add_topic(topic, msgtype)
            conn = self._connections[topic]
        elif conn.msgtype != msgtype:
            raise BagError(f"topic {topic} is {conn.msgtype} in {self.path}, got a {msgtype}")
        try:
            self._writer.write(conn, timestamp_ns, data)
        except OSError as err:
            self._fail(err)
        self.counts[topic] += 1

    def close(self) -> None:
        """Write the MCAP summary and metadata.yaml; the bag is complete after this."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.close()
        except OSError as err:
            self._fail(err)

    def _fail(self, err: OSError) -> None:
        self._closed = True
        try:
            self._writer.abort()
        except Exception:  # the file system failed already; report the first error
            pass
        raise BagError(
            f"cannot write bag {self.path}: {err.strerror or err} (errno {err.errno}); the bag is "
            f"incomplete: {self.storage_file.name} holds the messages up to the last chunk that "
            f"reached the disk, and metadata.yaml was not written"
        ) from None

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


class BackgroundWriter:
    """Takes messages from ROS callbacks and writes them on a thread of its own.

    put() only appends to a deque; the thread writes what has accumulated
    every `period_s`. After a write error the thread keeps emptying the queue
    (counting `dropped`) and `error` holds the BagError: the owner checks it.
    """

    def __init__(self, writer: BagWriter, period_s: float = 0.02):
        self.writer = writer
        self.period_s = period_s
        self.error: BagError | None = None
        self.dropped = 0
        self.max_backlog = 0  # the largest number of messages waiting at once
        self._queue: collections.deque = collections.deque()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()

    def put(self, topic: str, msgtype: str, timestamp_ns: int, data: bytes, clean: bool = False) -> None:
        """Queue one message; clean: it came from rclpy's serialize_message (clean_cdr, on the writer thread)."""
        self._queue.append((topic, msgtype, timestamp_ns, data, clean_cdr if clean else None))

    def put_frame(self, topic: str, timestamp_ns: int, frame: tuple) -> None:
        """Queue one CAN frame as can_frames.FrameSink makes it; its CDR is made on the writer thread."""
        self._queue.append((topic, can_frames.CAN_FRAME_TYPE, timestamp_ns, frame, can_frames.frame_cdr))

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self._drain()
        self._drain()

    def _drain(self) -> None:
        queue = self._queue
        self.max_backlog = max(self.max_backlog, len(queue))
        if self.error is not None:
            while queue:
                queue.popleft()
                self.dropped += 1
            return
        write, ts = self.writer.write, self.writer.typestore
        try:
            while queue:
                topic, msgtype, t_ns, data, make_cdr = queue.popleft()
                write(topic, msgtype, t_ns, make_cdr(data, msgtype, ts) if make_cdr else data)
        except BagError as err:
            self.error = err
        except Exception as err:  # noqa: BLE001 - a message clean_cdr or frame_cdr cannot make: the bag says why
            self.error = BagError(f"{self.writer.path}: a message could not be written ({err})")

    def close(self) -> None:
        """Write what is queued, then close the bag; raises the write error if there was one."""
        self._stop.set()
        self._thread.join()
        if self.error is None:
            try:
                self.writer.close()
            except BagError as err:
                self.error = err
        if self.error is not None:
            raise self.error


def clean_cdr(raw: bytes, msgtype: str, typestore: Typestore | None = None) -> bytes:
    """The CDR of rclpy's serialize_message without what follows the message: rclpy 7.1 (Fast DDS) can
    append stray bytes after it (on the wire it does not), which strict readers (rosbags) refuse.
    Decodes the real length and writes clean CDR."""
    ts = typestore or jazzy_typestore()
    msgdef = ts.get_msgdef(msgtype)
    decode = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
    return ts.serialize_cdr(decode(raw[4:], 0, msgdef.cls, ts)[0], msgtype)


def to_cdr(msg: Any, msgtype: str, typestore: Typestore | None = None) -> bytes | memoryview:
    """Serialize a message: CDR bytes pass through, rosbags and rclpy messages are serialized."""
    if isinstance(msg, (bytes, bytearray, memoryview)):
        return msg
    if hasattr(msg, "__msgtype__"):  # a rosbags message (dataclass)
        return (typestore or jazzy_typestore()).serialize_cdr(msg, msgtype)
    if hasattr(type(msg), "get_fields_and_field_types"):  # an rclpy message
        from rclpy.serialization import serialize_message

        return clean_cdr(serialize_message(msg), msgtype, typestore)
    raise TypeError(f"cannot serialize {type(msg).__name__} as {msgtype}: give CDR bytes, a rosbags or an rclpy message")


def record_messages(
    path: str | Path,
    messages: Iterable[tuple[str, str, int, Any]],
    *,
    offered_qos: dict[str, Sequence[Qos]] | None = None,
) -> dict[str, int]:
    """Write (topic, msgtype, timestamp_ns, message) tuples to a new bag at `path`.

    `message` is CDR bytes, a rosbags message (see joint_state/joy/clock) or
    an rclpy message. Give the messages in time order (players expect it).
    Returns the number of messages written per topic.
    """
    with BagWriter(path) as writer:
        writer.offered_qos.update(offered_qos or {})
        ts = writer.typestore
        for topic, msgtype, t_ns, msg in messages:
            writer.write(topic, msgtype, int(t_ns), to_cdr(msg, msgtype, ts))
    return dict(writer.counts)


# Message builders for record_messages, without rclpy --------------------------

def _stamp(stamp_ns: int, frame_id: str = ""):
    ts = jazzy_typestore()
    time = ts.types["builtin_interfaces/msg/Time"](sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))
    return ts.types[HEADER_TYPE](stamp=time, frame_id=frame_id)


def joint_state(stamp_ns: int, names: Sequence[str], position=(), velocity=(), effort=(), frame_id: str = ""):
    """A sensor_msgs/msg/JointState (rosbags message) for record_messages."""
    return jazzy_typestore().types["sensor_msgs/msg/JointState"](
        header=_stamp(stamp_ns, frame_id),
        name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64),
    )


def joy(stamp_ns: int, axes: Sequence[float], buttons: Sequence[int] = (), frame_id: str = ""):
    """A sensor_msgs/msg/Joy (rosbags message) for record_messages."""
    return jazzy_typestore().types["sensor_msgs/msg/Joy"](
        header=_stamp(stamp_ns, frame_id),
        axes=np.asarray(axes, dtype=np.float32),
        buttons=np.asarray(buttons, dtype=np.int32),
    )


def clock(t_ns: int):
    """A rosgraph_msgs/msg/Clock (rosbags message) for record_messages."""
    return jazzy_typestore().types["rosgraph_msgs/msg/Clock"](clock=_stamp(t_ns).stamp)
