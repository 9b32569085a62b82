"""The raw CDR fast path of the 1 kHz topics: same bytes as rclpy's serializer,
same parsed values as the object path, other layouts fall back."""
from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from intarder_ros.nodes import bremsomatic_controller, retarder_plant, vehicle_dynamics
from intarder_ros.runtime.cdr import JointStateLayout, JointStateView, layout
from intarder_ros.runtime.messages import InputError, stamp_ns

LOOP = {  # topic -> a parser of each subscriber, and the fields its publisher fills
    "/vehicle/joint_states": [retarder_plant.parse_driveshaft, bremsomatic_controller.parse_vehicle],
    "/retarder/joint_states": [vehicle_dynamics.parse_retarder],
    "/retarder/command": [retarder_plant.parse_command],
}
VALUES = {"position": [12.5, 0.0, 0.0], "velocity": [16.0, 86.0, 140.0], "effort": [0.5, 1.0, 300.0]}


def as_message(lay: JointStateLayout, t_ns: int, values) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    m.name = list(lay.names)
    for f in lay.fields:
        setattr(m, f, [float(v) for v in values[f]])
    return m


@pytest.mark.parametrize("topic", list(LOOP))
def test_encode_is_rclpys_serialization(topic):
    lay = layout(topic)
    values = {f: VALUES[f][: len(lay.names)] for f in lay.fields}
    t_ns = 123 * 1_000_000_000 + 456_789
    raw = lay.encode(t_ns, **values)
    assert deserialize_message(raw, JointState) == as_message(lay, t_ns, values)
    # exactly the content, as rclpy's publish(msg) sends it: rosbags (strict on size) reads it
    from intarder_ros.bags.writer import jazzy_typestore

    decoded = jazzy_typestore().deserialize_cdr(raw, "sensor_msgs/msg/JointState")
    assert list(decoded.name) == list(lay.names) and decoded.header.stamp.nanosec == 456_789
    for f in lay.fields:
        assert list(getattr(decoded, f)) == values[f]
    assert raw == lay.encode(t_ns, **values)  # padding zeroed: same values, same bytes (bags compare)
    back = deserialize_message(raw, JointState)
    assert stamp_ns(back) == t_ns and list(back.name) == list(lay.names)
    for f in ("position", "velocity", "effort"):
        assert list(getattr(back, f)) == (values[f] if f in lay.fields else [])


@pytest.mark.parametrize("topic", list(LOOP))
def test_fast_decode_parses_like_the_object(topic):
    lay = layout(topic)
    values = {f: VALUES[f][: len(lay.names)] for f in lay.fields}
    msg = as_message(lay, 7_000_000, values)
    raw = bytes(serialize_message(msg))  # what another publisher of our layout sends
    view = lay.decode(raw)
    assert isinstance(view, JointStateView) and stamp_ns(view) == 7_000_000
    for parse in LOOP[topic]:
        assert parse(view) == parse(msg)


@pytest.mark.parametrize("topic", list(LOOP))
def test_every_byte_padding_ignored_content_checked(topic):
    """Change one byte at a time: where the message's content stays the same (padding, which
    the serializer leaves uninitialised) the fast path still takes it; where names, frame_id
    or array lengths change, it must not."""
    lay = layout(topic)
    values = {f: VALUES[f][: len(lay.names)] for f in lay.fields}
    raw = bytearray(serialize_message(as_message(lay, 5_000_000, values)))
    ref = deserialize_message(bytes(raw), JointState)
    fast = slow = 0
    for i in range(len(raw)):
        mutated = bytearray(raw)
        mutated[i] ^= 0x5A
        try:
            got = deserialize_message(bytes(mutated), JointState)
            same_layout = (list(got.name) == list(ref.name) and got.header.frame_id == ""
                           and all(len(getattr(got, f)) == len(getattr(ref, f)) for f in ("position", "velocity", "effort")))
        except Exception:
            same_layout = False
        assert lay.matches(bytes(mutated)) == same_layout, i
        if same_layout:
            view = lay.decode(bytes(mutated))
            fast += 1
            assert stamp_ns(view) == stamp_ns(got)
            for f in lay.fields:
                assert list(getattr(view, f)) == list(getattr(got, f)), (i, f)
        else:
            slow += 1
    assert fast > 0 and slow > 0


def test_other_layouts_fall_back_to_deserialization():
    lay = layout("/vehicle/joint_states")
    reordered = JointState(name=["engine", "driveshaft", "vehicle"], position=[0.0] * 3,
                           velocity=[140.0, 86.0, 16.0], effort=[0.0] * 3)
    framed = as_message(lay, 0, VALUES)
    framed.header.frame_id = "base_link"
    extra = JointState(name=[*lay.names, "trailer"], position=[0.0] * 4, velocity=[16.0, 86.0, 140.0, 1.0],
                       effort=[0.0] * 4)
    for msg in (reordered, framed, extra):
        got = lay.decode(bytes(serialize_message(msg)))
        assert isinstance(got, JointState)
        assert retarder_plant.parse_driveshaft(got) == 86.0
        assert bremsomatic_controller.parse_vehicle(got) == (16.0, 86.0)


def test_bad_values_on_the_fast_path_are_rejected():
    lay = layout("/retarder/command")
    for ip, ib in ((math.nan, 0.0), (math.inf, 0.0), (9.0, 0.0), (0.5, 0.5)):
        view = lay.decode(lay.encode(0, effort=(ip, ib)))
        assert isinstance(view, JointStateView)
        with pytest.raises((InputError, ValueError)):
            retarder_plant.parse_command(view)


def test_garbage_is_a_value_error_not_a_crash():
    lay = layout("/retarder/command")
    with pytest.raises(ValueError, match="JointState"):
        lay.decode(b"\x00\x01\x00\x00\xff\xff\xff\xff")


def test_encode_keeps_earlier_bytes():
    lay = layout("/retarder/command")
    a = lay.encode(1, effort=(0.1, 0.0))
    b = lay.encode(2, effort=(0.2, 1.0))
    assert list(deserialize_message(a, JointState).effort) == [0.1, 0.0]
    assert np.array_equal(lay.decode(b).effort, [0.2, 1.0])


def test_unknown_field_is_named():
    with pytest.raises(ValueError, match="torque"):
        JointStateLayout(("a",), ("torque",))
