"""Raw CDR for the 1 kHz JointState topics and the 10 Hz named vectors: no Python message objects on
the loop thread.

rclpy turns every message into a Python object and back; at 1 kHz that is
about a third of a node's CPU (measured: publish + take of a JointState
costs about 100 us as objects, about 36 us as bytes). The 1 kHz topics have
a fixed layout (our joint names, the same arrays every tick), so their
serialized form is a fixed template in which only the stamp and the doubles
change:

- `encode` writes stamp and values into the template and returns the bytes
  that `Publisher.publish` sends as they are (rclpy's `publish_raw`);
- `decode` reads a message received with `raw=True`: when its content bytes
  other than stamp and values equal the template's (same names, order, array
  lengths, empty frame_id; padding is not compared, the serializer leaves it
  uninitialised) the values are read straight from the bytes; any other layout (another tool's
  publisher, a reordered joint list) is deserialized the ordinary way, so
  the input checks see the same message either way.

The content spans follow the CDR alignment rules, and are checked against
rclpy's own serializer when a layout is made (the values must sit where the
rules put them), so a changed serializer fails loudly, not silently.
"""
from __future__ import annotations

import functools
import struct
from collections import deque

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

FIELDS = ("position", "velocity", "effort")
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: int32 sec, uint32 nanosec
_STAMP_AT = 4  # after the 4-byte CDR encapsulation header


class _Stamp:
    __slots__ = ("sec", "nanosec")


class _Header:
    __slots__ = ("stamp", "frame_id")


class JointStateView:
    """What `decode` returns for our layout: the attributes the input parsers read, each read from
    the bytes when it is asked for (a parser reads one field of three: the others cost nothing)."""

    __slots__ = ("raw", "layout")

    def __init__(self, raw: bytes, layout: JointStateLayout):
        self.raw, self.layout = raw, layout

    @property
    def name(self) -> tuple:
        return self.layout.names

    @property
    def header(self) -> _Header:
        head, stamp = _Header(), _Stamp()
        stamp.sec, stamp.nanosec = _STAMP.unpack_from(self.raw, _STAMP_AT)
        head.stamp, head.frame_id = stamp, ""
        return head

    @property
    def position(self) -> tuple:
        return self.layout.field(self.raw, "position")

    @property
    def velocity(self) -> tuple:
        return self.layout.field(self.raw, "velocity")

    @property
    def effort(self) -> tuple:
        return self.layout.field(self.raw, "effort")


class JointStateLayout:
    """The fixed CDR form of a JointState with `names` and the given arrays (length len(names))."""

    def __init__(self, names, fields=FIELDS):
        unknown = set(fields) - set(FIELDS)
        if unknown:
            raise ValueError(f"unknown JointState field(s) {sorted(unknown)}: valid {FIELDS}")
        self.names = tuple(names)
        self.fields = tuple(f for f in FIELDS if f in fields)
        n = len(self.names)
        msg = JointState()
        msg.name = list(self.names)
        marks = {}
        for i, f in enumerate(self.fields):  # distinct markers, located in the serialized bytes
            marks[f] = [float.fromhex(f"0x1.{i + 1:x}{j + 1:04x}p-1000") for j in range(n)]
            setattr(msg, f, marks[f])
        msg.header.stamp.sec, msg.header.stamp.nanosec = 0x12345678, 0x0ABCDEF0
        template = bytes(serialize_message(msg))
        if template[:2] != b"\x00\x01" or _STAMP.unpack_from(template, _STAMP_AT) != (0x12345678, 0x0ABCDEF0):
            raise RuntimeError(f"unexpected CDR encapsulation {template[:4].hex()}: little-endian CDR expected")
        # where the content is, by the CDR rules (alignment relative to the body, after the
        # encapsulation header); the padding between is not initialised by the serializer
        static, offsets = self._walk(n)
        for f in self.fields:  # the rules and rclpy's serializer must agree on where the values are
            off = offsets[f]
            if template.find(struct.pack("<d", marks[f][0])) != off or \
                    list(np.frombuffer(template, "<f8", n, off)) != marks[f]:
                raise RuntimeError(f"JointState.{f}: CDR layout not as expected (values not at byte {off})")
        self.offsets = offsets
        # the content's end: what rclpy's publish(msg) sends (serialize_message's buffer is
        # longer, and strict readers such as rosbags reject the extra bytes)
        self.size = max([b for _, b in static] + [off + 8 * n for off in offsets.values()])
        self._static = [(0, 2, template[:2])] + [(a, b, template[a:b]) for a, b in static]  # + encoding
        self._buf = bytearray(self.size)  # zero padding: the same values give the same bytes
        self._buf[:4] = template[:4]  # encapsulation header (its options bytes are not compared)
        for a, b, ref in self._static:
            self._buf[a:b] = ref
        self._pack = {f: (struct.Struct(f"<{n}d"), off) for f, off in self.offsets.items()}
        self._n = n
        # the last messages encoded here: handed over in-process, they are known to be our layout
        self._recent: deque = deque(maxlen=8)

    def _walk(self, n: int):
        """(static byte spans, value offsets per field) of our JointState, by the XCDR1 rules."""
        spans, offsets = [], {}
        o = 8  # body offset after the stamp (int32 sec, uint32 nanosec)

        def put(size, align):
            nonlocal o
            o = (o + align - 1) // align * align
            start = o
            o += size
            return _STAMP_AT + start, _STAMP_AT + o

        spans.append(put(4 + 1, 4))  # frame_id "": length 1, NUL
        spans.append(put(4, 4))  # name count
        for name in self.names:
            spans.append(put(4 + len(name.encode()) + 1, 4))  # length, bytes, NUL
        for f in FIELDS:
            spans.append(put(4, 4))  # sequence length
            if f in self.fields and n:
                offsets[f] = put(8 * n, 8)[0]
        merged = []
        for a, b in spans:
            if merged and merged[-1][1] == a:
                merged[-1] = (merged[-1][0], b)
            else:
                merged.append((a, b))
        return merged, offsets

    # --- publishing ------------------------------------------------------
    def encode(self, t_ns: int, **values) -> bytes:
        """The message's bytes for stamp t_ns and values per field (each len(names) floats)."""
        _STAMP.pack_into(self._buf, _STAMP_AT, int(t_ns // 1_000_000_000), int(t_ns % 1_000_000_000))
        buf = self._buf
        for f, (st, off) in self._pack.items():
            st.pack_into(buf, off, *values[f])
        out = bytes(buf)
        self._recent.append(out)
        return out

    # --- receiving -------------------------------------------------------
    def matches(self, raw: bytes) -> bool:
        """Whether raw is our layout: same names, array lengths, empty frame_id (padding ignored).
        One of the bytes objects encode() just returned (in-process delivery) is, without a look."""
        for r in self._recent:
            if raw is r:
                return True
        return len(raw) >= self.size and all(raw[a:b] == ref for a, b, ref in self._static)

    def stamp(self, raw: bytes) -> int | None:
        """The header stamp [ns] read straight from little-endian CDR bytes (before any decoding), or
        None where the bytes are not little-endian CDR of that length (decode then says what they are)."""
        if len(raw) < _STAMP_AT + 8 or raw[:2] != b"\x00\x01":
            return None
        sec, nsec = _STAMP.unpack_from(raw, _STAMP_AT)
        return sec * 1_000_000_000 + nsec

    def decode(self, raw: bytes):
        """A JointStateView for our layout, else the deserialized JointState (ValueError if it is not one)."""
        if not self.matches(raw):
            try:
                return deserialize_message(raw, JointState)
            except Exception as exc:  # rclpy raises its own error types for bad CDR
                raise ValueError(f"not a sensor_msgs/JointState: {exc}") from None
        return JointStateView(raw, self)

    def field(self, raw: bytes, name: str) -> tuple:
        """One field's values from our layout's bytes, as floats (cheaper to make and to index than
        an array for 2-3 values); () for a field the layout does not carry."""
        p = self._pack.get(name)
        return () if p is None else p[0].unpack_from(raw, p[1])


@functools.cache
def layout(topic: str) -> JointStateLayout:
    """The layout of one of the 1 kHz loop topics, shared by its publisher and its subscribers (one
    instance a process: in a container, a subscriber knows the bytes its publisher just encoded)."""
    from .. import topics

    names, fields = {
        "/vehicle/joint_states": (topics.VEHICLE_JOINTS, FIELDS),
        "/retarder/joint_states": (topics.RETARDER_JOINTS, ("velocity", "effort")),
        "/retarder/command": (topics.COMMAND_JOINTS, ("effort",)),
    }[topic]
    return JointStateLayout(names, fields)


@functools.cache
def named_layout(names: tuple) -> JointStateLayout:
    """The layout of a 10 Hz named vector (messages.make_named_vector's JointState: names, position)."""
    return JointStateLayout(names, ("position",))


def named_vector(names: tuple, values, t_ns: int) -> bytes:
    """A named vector's bytes, as make_named_vector's message would be serialized: published as they are
    (a JointState of 14 names cost rclpy about 80 us a publish as an object, on the loop thread)."""
    return named_layout(names).encode(t_ns, position=values)
