"""--can-log: every frame on the channel written by python-can's writers, read back with LogReader."""
import can
import pytest
from conftest import wait_for

from intarder_ros.can.bus import open_bus, parse_can_spec
from intarder_ros.can.dbc import load as load_codec
from intarder_ros.can.log import CanLogRecorder, CanLogWriter
from intarder_ros.can.roles import EcuSide, PlantSide

pytestmark = pytest.mark.wallclock  # frames from threads on the virtual bus, stopped with timeouts


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_log_round_trip(tmp_path, channel, buses, roles, sniffer, suffix):
    path = tmp_path / f"bus{suffix}"
    rec = CanLogRecorder(path, interface="virtual", channel=channel)
    plant, ecu = PlantSide(buses()), EcuSide(buses())
    roles.extend([plant, ecu])
    plant.start()
    ecu.start()
    ecu.update(ip_A=0.42, ib=1, actual_braking_pct=30)
    assert wait_for(lambda: plant.command().ip_A == pytest.approx(0.42) and len(sniffer.of(0x18F00010)) >= 3)
    plant.stop()
    ecu.stop()
    wait_for(lambda: False, timeout=0.1)
    rec.stop()
    seen = [m for m in sniffer.frames if not m.is_error_frame]
    logged = [m for m in can.LogReader(str(path)) if not m.is_error_frame]
    assert rec.frames == len(logged) == len(seen)
    assert [(m.arbitration_id, bytes(m.data)) for m in logged] == [(m.arbitration_id, bytes(m.data)) for m in seen]
    assert all(m.is_extended_id for m in logged)
    # timestamps survive to the format's resolution (candump: 1 us)
    assert logged[-1].timestamp - logged[0].timestamp == pytest.approx(seen[-1].timestamp - seen[0].timestamp, abs=1e-3)
    # the ECU's frames are in it and decode
    erc1 = [m for m in logged if m.arbitration_id == 0x18F00010]
    assert load_codec().decode(0x18F00010, erc1[-1].data).values["ActualRetarderPercentTorque"] == -30


def test_log_writer_as_role_listener(tmp_path, buses, roles, sniffer):
    path = tmp_path / "rx.log"
    writer = CanLogWriter(path)
    plant = PlantSide(buses(), listeners=[writer])
    roles.append(plant)
    plant.start()
    sniffer.send(0x18F00010, bytes([0xFF, 0x41] + [0xFF] * 6))
    assert wait_for(lambda: writer.frames >= 1)
    plant.stop()  # the notifier stops its listeners: the file is closed
    got = list(can.LogReader(str(path)))
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(0x18F00010, bytes([0xFF, 0x41] + [0xFF] * 6))]


def test_can_spec():
    assert parse_can_spec("virtual") == ("virtual", "intarder")
    assert parse_can_spec("socketcan:can0") == ("socketcan", "can0")
    assert parse_can_spec("pcan:PCAN_USBBUS1") == ("pcan", "PCAN_USBBUS1")
    with pytest.raises(ValueError):
        parse_can_spec("udp_multicast:239.0.0.1")
    bus = open_bus("virtual:spec-test")
    try:
        assert bus.channel_info.endswith("spec-test")
    finally:
        bus.shutdown()


@pytest.mark.parametrize("channel", ["intarder-test-60f82267", "can0", None, 3])
def test_blf_takes_any_channel_name(tmp_path, channel):
    """BLF numbers channels 1..65535 from the name's trailing digits: a name whose digits overflow that
    (a test channel "intarder-test-60f82267": 82267) is written on the file's own channel, not a crash."""
    path = tmp_path / "bus.blf"
    w = CanLogWriter(path)
    for i in range(3):
        w.on_message_received(can.Message(arbitration_id=0x18F00010 + i, data=[i] * 8, channel=channel))
    w.stop()
    back = list(can.LogReader(str(path)))
    assert w.frames == 3 and [m.arbitration_id for m in back] == [0x18F00010, 0x18F00011, 0x18F00012]
    assert [bytes(m.data) for m in back] == [bytes([i] * 8) for i in range(3)]
