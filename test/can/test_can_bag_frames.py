"""The gateway's frame hooks (nodes/gateway/bag_frames.py) on two real roles on a virtual bus, into a real
bag (bags/can_frames.FrameSink, writer.BackgroundWriter): every frame the roles send is on /can/tx, every
frame they receive on /can/rx, as a sniffer on the bus saw them; and the bus carries the same messages at
the same rates with and without the hooks (recording changes nothing on the bus). No ROS: about 3 s."""
import collections
import time
import uuid

import numpy as np
import pytest
from can.interfaces.virtual import VirtualBus
from conftest import Sniffer

from intarder_ros.bags.can_frames import CAN_FRAME_TYPE, RX_TOPIC, TX_TOPIC, FrameSink
from intarder_ros.bags.reader import open_bag
from intarder_ros.bags.writer import BackgroundWriter, BagWriter
from intarder_ros.can.roles import EcuSide, PlantSide
from intarder_ros.nodes.gateway.bag_frames import BagFrames

RUN_S = 0.8  # after the address claims (0.25 s a role): about 300 frames on the bus


def _run(frames: BagFrames | None):
    """Both roles on a channel of their own for RUN_S, a sniffer beside them from before the first frame to
    after the last; returns the sniffed frames and the roles' own sent-frame counts (tx_frames)."""
    channel = f"intarder-test-{uuid.uuid4().hex[:8]}"
    sniffer = Sniffer(channel)

    def hooks(side):  # what the gateway hands make_role with a composed recorder (can_gateway._role_hooks)
        return {} if frames is None else {"listeners": [frames.listener(side)], "on_sent": frames.on_sent(side)}

    ecu_bus, plant_bus = VirtualBus(channel=channel), VirtualBus(channel=channel)
    ecu, plant = EcuSide(ecu_bus, **hooks("ecu")), PlantSide(plant_bus, **hooks("plant"))
    ecu.start()
    plant.start()
    plant.request_retarder_config()  # a transport-protocol answer from the ECU side: one-off frames too
    ecu.update(ip_A=1.2, ib=1, actual_torque_Nm=900.0)
    plant.update(speed_mps=20.0, engine_rad_s=150.0, gear=10)
    time.sleep(RUN_S)
    plant.stop()
    ecu.stop()
    time.sleep(0.2)  # the sniffer takes what is still queued
    sniffer.close()
    ecu_bus.shutdown()
    plant_bus.shutdown()
    sent = {name: int(r.status().values["tx_frames"]) for name, r in (("ecu", ecu), ("plant", plant))}
    return [m for m in sniffer.frames if not m.is_error_frame], sent


def _by_id(frames) -> collections.Counter:
    return collections.Counter(m.arbitration_id for m in frames)


def test_every_frame_sent_and_received_is_in_the_bag(tmp_path):
    bag_path = tmp_path / "bag"
    writer = BackgroundWriter(BagWriter(bag_path))
    sink = FrameSink(writer, time.time_ns, [TX_TOPIC, RX_TOPIC])
    t0 = time.time_ns()
    on_bus, sent = _run(BagFrames(sink))
    t1 = time.time_ns()
    sink.close()
    writer.close()
    rows = {TX_TOPIC: [], RX_TOPIC: []}
    with open_bag(bag_path) as bag:
        assert bag.topics()[TX_TOPIC][0] == CAN_FRAME_TYPE
        for m in bag.messages([TX_TOPIC, RX_TOPIC]):
            f = bag.decode(m)
            assert f.header.stamp.sec * 1_000_000_000 + f.header.stamp.nanosec == m.timestamp_ns
            rows[m.topic].append((m.timestamp_ns, f.header.frame_id, f.id, f.dlc, bytes(f.data[:f.dlc]),
                                  f.is_extended, f.is_rtr, f.is_error))
    tx, rx = rows[TX_TOPIC], rows[RX_TOPIC]
    assert len(on_bus) > 200, len(on_bus)
    # /can/tx: the frames on the bus, each once, with their bytes; as many a side as it counted itself
    assert collections.Counter((r[2], r[4]) for r in tx) == collections.Counter(
        (m.arbitration_id, bytes(m.data)) for m in on_bus)
    assert {side: sum(r[1] == side for r in tx) for side in sent} == sent
    # /can/rx: each side received what the other sent while it listened (no role hears its own frames)
    assert collections.Counter((r[2], r[4]) for r in rx) <= collections.Counter((r[2], r[4]) for r in tx)
    assert len(rx) >= len(tx) - 30  # at most the frames of the last 0.1 s (a side stopped first)
    assert all(r[5] and not r[6] and not r[7] and 0 < r[3] <= 8 for r in tx + rx)
    assert {r[1] for r in rx} == {"ecu", "plant"}
    # time stamps on the system clock, inside the run, in order per side and ID
    assert all(t0 <= r[0] <= t1 for r in tx + rx)
    for side in ("ecu", "plant"):
        for can_id in {r[2] for r in tx if r[1] == side}:
            times = [r[0] for r in tx if r[1] == side and r[2] == can_id]
            assert np.all(np.diff(times) >= 0), (side, hex(can_id))


def test_the_bus_carries_the_same_messages_with_and_without_recording(tmp_path):
    writer = BackgroundWriter(BagWriter(tmp_path / "bag"))
    sink = FrameSink(writer, time.time_ns, [TX_TOPIC, RX_TOPIC])
    with_bag, sent_with = _run(BagFrames(sink))
    sink.close()
    writer.close()
    without, _ = _run(None)
    a, b = _by_id(with_bag), _by_id(without)
    assert set(a) == set(b), (sorted(map(hex, set(a) ^ set(b))))
    for can_id, n in b.items():  # the same rates: periodic frames within 10 % (or 3 frames), one-offs exactly
        assert a[can_id] == pytest.approx(n, rel=0.1, abs=3), (hex(can_id), a[can_id], n)
    assert writer.writer.counts[TX_TOPIC] == sum(sent_with.values())


def test_a_hook_that_raises_never_stops_the_sender(buses, channel):
    """The role's on_sent must not stop a periodic task: what the hook raises is counted, the frames go on."""
    sniffer = Sniffer(channel)

    def boom(msg):
        raise RuntimeError("hook broken")

    ecu = EcuSide(buses(), on_sent=boom)
    ecu.start()
    time.sleep(0.5)
    ecu.stop()
    sniffer.close()
    values = ecu.status().values
    assert int(values["tx_hook_errors"]) == int(values["tx_frames"]) > 20
    assert len([m for m in sniffer.frames if not m.is_error_frame]) == int(values["tx_frames"])
