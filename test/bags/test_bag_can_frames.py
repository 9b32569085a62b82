"""CAN frames in a bag without a bus (bags/can_frames.py): the frame sink's time stamps, the writer thread's
CDR read back by the project's reader and by mcap's ROS 2 decoder (mcap-ros2-support, a test extra),
`bag info` per message ID, `bag export` as frame rows, `bag plot` per ID. The bus and the graph:
test/can/test_can_bag_frames.py, test/graph/test_can_gateway_graph.py."""
import csv
import json

import pytest

from intarder_ros.bags.can_frames import CAN_FRAME_MSG, CAN_FRAME_TYPE, MAX_AGE_NS, RX_TOPIC, TX_TOPIC, FrameSink
from intarder_ros.bags.reader import open_bag
from intarder_ros.bags.writer import BackgroundWriter, BagWriter
from intarder_ros.cli import main

T0 = 1_800_000_000_000_000_000  # [ns] a wall-clock time
ERC1, HILIO = 0x18F00010, 0x18FF10E0


class Clocks:
    """The recorder's clock and the frames' own (wall) clock, set by hand."""

    def __init__(self):
        self.bag_ns = T0 + 5_000  # the recorder's receive clock runs 5 us ahead of the wall clock
        self.wall_ns = T0

    def advance(self, ns):
        self.bag_ns += ns
        self.wall_ns += ns


def frames_bag(path, clocks: Clocks):
    """A bag with 20 ERC1 (100 ms, sent, no stamp of their own) and 200 HILIO (10 ms, received, stamped
    2 ms before they were handed over) and one received frame with a stamp from another clock."""
    writer = BackgroundWriter(BagWriter(path))
    sink = FrameSink(writer, lambda: clocks.bag_ns, [TX_TOPIC, RX_TOPIC, "/vehicle/state"], lambda: clocks.wall_ns)
    for k in range(200):
        if k % 10 == 0:
            sink.put(TX_TOPIC, None, ("ecu", ERC1, False, True, False, 8, bytes([k // 10] * 8)))
        sink.put(RX_TOPIC, clocks.wall_ns - 2_000_000, ("plant", HILIO, False, True, False, 8, bytes(range(8))))
        clocks.advance(10_000_000)
    sink.put(RX_TOPIC, 12345, ("plant", 0x123, True, False, False, 2, b"\x01\x02"))  # a hardware clock's stamp
    sink.close()
    sink.put(TX_TOPIC, None, ("ecu", ERC1, False, True, False, 8, bytes(8)))  # after the close: not in the bag
    writer.close()
    assert sink.late == 1
    return clocks.bag_ns


def test_frames_are_stamped_on_the_recorder_clock_and_read_back(tmp_path):
    clocks = Clocks()
    end_ns = frames_bag(tmp_path / "bag", clocks)
    with open_bag(tmp_path / "bag") as bag:
        assert bag.topics() == {TX_TOPIC: (CAN_FRAME_TYPE, 20), RX_TOPIC: (CAN_FRAME_TYPE, 201)}
        msgs = [(m, bag.decode(m)) for m in bag.messages()]
    tx = [(m, f) for m, f in msgs if m.topic == TX_TOPIC]
    rx = [(m, f) for m, f in msgs if m.topic == RX_TOPIC]
    # sent: the recorder's clock when handed over; received: its own stamp, 2 ms before, on the recorder clock
    assert [m.timestamp_ns for m, _ in tx] == [T0 + 5_000 + k * 100_000_000 for k in range(20)]
    assert [m.timestamp_ns for m, _ in rx[:200]] == [T0 + 5_000 - 2_000_000 + k * 10_000_000 for k in range(200)]
    assert rx[-1][0].timestamp_ns == end_ns  # a stamp more than MAX_AGE_NS off: the time it was handed over
    assert end_ns - 12345 > MAX_AGE_NS
    for m, f in msgs:
        assert f.header.stamp.sec * 1_000_000_000 + f.header.stamp.nanosec == m.timestamp_ns
    assert (tx[3][1].id, tx[3][1].header.frame_id, bytes(tx[3][1].data), tx[3][1].is_extended) == (ERC1, "ecu", bytes([3] * 8), True)
    odd = rx[-1][1]
    assert (odd.id, odd.dlc, bytes(odd.data), odd.is_rtr, odd.is_extended) == (0x123, 2, b"\x01\x02" + bytes(6), True, False)


def test_mcap_ros2_decoder_reads_the_frames(tmp_path):
    """The schema is in the MCAP: a reader that knows no can_msgs (mcap's ROS 2 decoder, as Foxglove) decodes them."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    frames_bag(tmp_path / "bag", Clocks())
    seen = {}
    with open(tmp_path / "bag" / "bag.mcap", "rb") as f:
        for schema, channel, message, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            assert (schema.name, schema.encoding, channel.message_encoding) == (CAN_FRAME_TYPE, "ros2msg", "cdr")
            assert schema.data.decode().startswith(CAN_FRAME_MSG)
            assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == message.log_time
            seen.setdefault(channel.topic, []).append((msg.id, msg.dlc, bytes(msg.data)))
    assert len(seen[TX_TOPIC]) == 20 and len(seen[RX_TOPIC]) == 201
    assert seen[TX_TOPIC][5] == (ERC1, 8, bytes([5] * 8)) and seen[RX_TOPIC][0] == (HILIO, 8, bytes(range(8)))


def test_info_export_and_plot_handle_the_can_topics(tmp_path, capsys):
    frames_bag(tmp_path / "bag", Clocks())
    assert main(["bag", "info", str(tmp_path / "bag"), "--json"]) == 0
    topics = {t["name"]: t for t in json.loads(capsys.readouterr().out)["topics"]}
    assert topics[TX_TOPIC]["ids"] == {"0x18F00010": {"count": 20, "rate_hz": pytest.approx(10.0)}}
    assert topics[RX_TOPIC]["ids"]["0x18FF10E0"] == {"count": 200, "rate_hz": pytest.approx(100.0)}
    assert topics[RX_TOPIC]["ids"]["0x123"]["count"] == 1
    assert main(["bag", "info", str(tmp_path / "bag")]) == 0
    assert "id 0x18FF10E0" in capsys.readouterr().out
    assert main(["bag", "export", str(tmp_path / "bag"), "--csv", str(tmp_path / "csv")]) == 0
    with open(tmp_path / "csv" / "can_rx.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time [s]", "header.stamp [s]", "id", "dlc", "data", "flags"]
    assert rows[1][2:] == ["0x18FF10E0", "8", "0001020304050607", "extended"]
    assert rows[-1][2:] == ["0x123", "2", "0102", "rtr"]
    assert float(rows[2][0]) - float(rows[1][0]) == pytest.approx(0.01)
    assert main(["bag", "plot", str(tmp_path / "bag"), "--out", str(tmp_path / "png")]) == 0
    assert sorted(p.name for p in (tmp_path / "png").iterdir()) == ["can_rx.png", "can_tx.png"]


def test_bag_play_leaves_the_frames_out_where_can_msgs_is_missing(tmp_path):
    """A `--can` run's bag plays as it is: rclpy has no can_msgs/msg/Frame here, so /can/tx and /can/rx are left
    out with a line; asked for by name they are an error, as any type that is not installed."""
    import subprocess
    import sys

    from intarder_ros.bags.writer import joint_state, to_cdr

    clocks = Clocks()
    writer = BackgroundWriter(BagWriter(tmp_path / "bag"))
    sink = FrameSink(writer, lambda: clocks.bag_ns, [TX_TOPIC, RX_TOPIC])
    for k in range(20):
        sink.put(TX_TOPIC, None, ("ecu", ERC1, False, True, False, 8, bytes(8)))
        writer.put("/vehicle/state", "sensor_msgs/msg/JointState", clocks.bag_ns,
                   to_cdr(joint_state(clocks.bag_ns, ["speed_mps"], position=[k]), "sensor_msgs/msg/JointState"))
        clocks.advance(10_000_000)
    writer.close()
    cli = [sys.executable, "-m", "intarder_ros.cli", "bag", "play", str(tmp_path / "bag"), "--rate", "10", "--delay", "0"]
    r = subprocess.run(cli, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "not playing /can/tx (can_msgs/msg/Frame" in r.stderr and "published 20 messages on 1 topics" in r.stderr
    r = subprocess.run(cli + ["--topics", TX_TOPIC], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "unknown message type can_msgs/msg/Frame" in r.stderr, r.stderr
