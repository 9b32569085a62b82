"""One test per fault: silence, wrong DLC, unknown ID, out of range, error frame,
NaN input, send error. Each checks the counter, the status and that the role goes on."""
import math

import can
import pytest
from can.interfaces.virtual import VirtualBus
from conftest import start, wait_for

from intarder_ros.can.dbc import load as load_codec
from intarder_ros.can.roles import EcuSide, PlantSide
from intarder_ros.can.status import Level

pytestmark = pytest.mark.wallclock  # silence and bus-off timing


@pytest.fixture
def pair(buses, roles):
    plant = start(roles, PlantSide(buses()))
    ecu = start(roles, EcuSide(buses()))
    ecu.update(ip_A=0.6, ib=1, actual_braking_pct=40)
    plant.update(speed_mps=15.0)
    assert wait_for(lambda: plant.command().valid and plant.command().actual_braking_pct == 40)
    return plant, ecu


def test_ecu_silence_zeroes_command_then_recovers(pair):
    plant, ecu = pair
    assert plant.command().ip_A == pytest.approx(0.6) and plant.command().ib == 1
    ecu.stop()
    # default timeout 0.3 s (ERC1 at 100 ms: 3 cycles)
    assert wait_for(lambda: not plant.command().valid, timeout=1.0)
    cmd = plant.command()
    assert (cmd.ip_A, cmd.ib, cmd.valid) == (0.0, 0, False)
    assert cmd.ecu_age_s > 0.3
    st = plant.status()
    assert st.level == Level.ERROR
    assert "ERC1 silent" in st.message and "forced to zero" in st.message
    assert wait_for(lambda: plant.stats["rx_timeouts"] >= 2)  # ERC1 and HILIO
    ecu.start()  # frames return
    assert wait_for(lambda: plant.command().valid, timeout=2.0)
    assert plant.command().ip_A == pytest.approx(0.6)
    assert plant.status().level == Level.OK, plant.status().message


def test_wrong_dlc_counted_and_ignored(pair, sniffer):
    plant, _ = pair
    sniffer.send(0x18F00010, bytes([0xFF, 0x00, 0xFF, 0xFF, 0xFF]))  # ERC1 with 5 bytes, 'actual -125 %'
    assert wait_for(lambda: plant.stats["rx_dlc"] == 1)
    assert plant.command().actual_braking_pct == 40  # the bad frame changed nothing
    st = plant.status()
    assert st.level == Level.WARN and "rx_dlc=1" in st.message
    assert plant.command().valid  # still running


def test_unknown_id_counted(pair, sniffer):
    plant, _ = pair
    sniffer.send(0x18FFAA55, bytes(8))
    sniffer.bus.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01"))
    assert wait_for(lambda: plant.stats["rx_unknown_id"] == 2)
    assert plant.status().level == Level.WARN


def test_unknown_id_not_a_warning_when_switched_off(buses, roles, sniffer):
    from intarder_ros.can.config import load_config_file

    ecu = start(roles, EcuSide(buses(), load_config_file() | {"warn_on_unknown_id": False}))
    sniffer.send(0x18FFAA55, bytes(8))
    assert wait_for(lambda: ecu.stats["rx_unknown_id"] == 1)
    assert "rx_unknown_id" not in ecu.status().message


def test_out_of_range_counted_and_ignored(pair, sniffer):
    plant, _ = pair
    codec = load_codec()
    # 6.0 A from the I/O box: above the DBC's 5 A maximum (raw 6000 is valid J1939 data)
    bad = bytearray(codec.encode("HILIO", {"ProportionalValveCurrent": 1.0, "BoosterValve": 1}))
    bad[0:2] = (6000).to_bytes(2, "little")
    sniffer.send(0x18FF10E0, bytes(bad))
    # reserved raw value 0xFB in ERC1 actual torque
    sniffer.send(0x18F00010, bytes([0xFF, 0xFB] + [0xFF] * 6))
    assert wait_for(lambda: plant.stats["rx_range"] == 1 and plant.stats["rx_reserved"] == 1)
    wait_for(lambda: False, timeout=0.05)
    assert plant.command().ip_A == pytest.approx(0.6)
    assert plant.status().level == Level.WARN


def test_error_frame_and_bus_off(pair, sniffer):
    plant, _ = pair
    sniffer.bus.send(can.Message(is_error_frame=True, arbitration_id=0x040, dlc=8))  # CAN_ERR_BUSOFF
    assert wait_for(lambda: plant.stats["rx_error_frames"] == 1 and plant.stats["bus_off"] == 1)
    st = plant.status()
    assert st.level == Level.ERROR and "bus-off" in st.message
    # frames arriving again clear bus-off; the ERROR is held for 1 s to be seen
    assert wait_for(lambda: "bus-off" not in plant.status().message, timeout=2.0)
    assert plant.command().valid
    assert plant.status().level == Level.WARN  # the error frame is still recent


def test_nan_input_rejected_and_counted(pair, sniffer):
    plant, ecu = pair
    assert wait_for(lambda: ecu.inputs().speed_mps == pytest.approx(15.0, abs=0.01))
    assert plant.update(speed_mps=math.nan) == 0
    assert plant.update(speed_mps=math.inf, gear=3) == 1  # gear accepted, speed not
    assert plant.update(speed_mps=100.0) == 0  # 360 km/h: above SPN 84's range
    assert plant.stats["tx_rejected_nan"] == 2 and plant.stats["tx_rejected_range"] == 1
    assert ecu.update(ip_A=math.nan, ib=0) == 1
    assert ecu.stats["tx_rejected_nan"] == 1
    sniffer.clear()
    assert wait_for(lambda: len(sniffer.of(0x18FEF100)) >= 3)  # CCVS1 goes on with the last good value
    speed = load_codec().decode(0x18FEF100, sniffer.of(0x18FEF100)[-1].data).values["WheelBasedVehicleSpeed"]
    assert speed == pytest.approx(15.0 * 3.6, abs=0.01)
    assert ecu.inputs().gear == 3 or wait_for(lambda: ecu.inputs().gear == 3)
    assert wait_for(lambda: plant.command().ib == 0)
    assert plant.command().ip_A == pytest.approx(0.6)  # the NaN current was not sent
    st = plant.status()
    assert st.level == Level.WARN and "tx_rejected_nan=2" in st.message
    with pytest.raises(TypeError):
        plant.update(speed_mps="fast")  # not a number: a programming error
    with pytest.raises(TypeError):
        plant.update(velocity=3.0)


class FlakyBus(VirtualBus):
    """A virtual bus whose send raises while `failing` is set."""

    failing = False

    def send(self, msg, timeout=None):
        if self.failing:
            raise can.CanOperationError("simulated: no ACK / transmit buffer full")
        super().send(msg, timeout)


def test_send_error_counted_no_crash(buses, roles, sniffer):
    bus = buses(FlakyBus)
    ecu = start(roles, EcuSide(bus))
    assert wait_for(lambda: sniffer.of(0x18F00010))
    bus.failing = True
    assert wait_for(lambda: ecu.stats["tx_errors"] >= 10)
    st = ecu.status()
    assert st.level == Level.ERROR and "send errors" in st.message
    ecu.request("RC", 0x10)  # a one-off send while failing: counted too, no exception
    assert ecu.running
    bus.failing = False
    sniffer.clear()
    assert wait_for(lambda: len(sniffer.of(0x18F00010)) >= 2)  # periodic sending went on
    assert wait_for(lambda: ecu.status().level != Level.ERROR, timeout=2.0)
