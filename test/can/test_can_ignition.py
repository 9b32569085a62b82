"""Terminal 15 (can/ignition.py): the plant switches it off, then on; the ECU program's power supply stops the
ECU while it is off (nothing on the bus from it) and starts it afresh when it goes on; an old host that never
switches it leaves the ECU powered; the warnings on an ECU that does not power down or starts in an old state."""
import threading
import time

import pytest
from can.interfaces.virtual import VirtualBus
from conftest import start, wait_for

from intarder_ros.can import ignition
from intarder_ros.can.config import ConfigError, load_config_file, load_role_config
from intarder_ros.can.dbc import load as load_codec
from intarder_ros.can.roles import EcuSide, PlantSide

pytestmark = pytest.mark.wallclock  # the line's timing on the bus
HOST_HILIO, BOX_HILIO, ERC1 = 0x18FF10E1, 0x18FF10E0, 0x18F00010
ECU_ADDRESSES = (0x10, 0xE0)


def plant_config(off_s):
    data = load_config_file()
    if off_s is None:  # a config written before the line existed
        data["roles"]["plant"].pop("ignition_off_s", None)
    else:
        data["roles"]["plant"]["ignition_off_s"] = off_s
    return data


def line_values(sniffer):
    codec = load_codec()
    return [(m.timestamp, codec.decode_marked("HILIO", m.data)[ignition.SIGNAL]) for m in sniffer.of(HOST_HILIO)]


def test_plant_switches_the_line_off_then_on(buses, roles, sniffer):
    plant = start(roles, PlantSide(buses(), plant_config(0.6)))
    t0 = time.monotonic()
    assert plant.ignition_record()["state"] == "off" and not plant.ignition_record()["ready"]
    assert wait_for(lambda: plant.ignition_record()["state"] == "on", timeout=2.0)
    on_after = time.monotonic() - t0
    assert wait_for(lambda: line_values(sniffer) and line_values(sniffer)[-1][1] == ignition.ON, timeout=1.0)
    values = line_values(sniffer)
    assert values[0][1] == ignition.OFF  # off from the first frame
    off = [t for t, v in values if v == ignition.OFF]
    assert off[-1] - off[0] >= 0.6 - 0.15  # off for ignition_off_s (frames every 100 ms)
    assert 0.55 <= on_after <= 1.2
    rec = plant.ignition_record()
    assert rec["ready"] and rec["off_s"] == 0.6 and rec["on_age_s"] >= 0.0 and rec["warnings"] == []


def test_old_config_never_switches_and_the_line_is_not_available(buses, roles, sniffer):
    plant = start(roles, PlantSide(buses(), plant_config(None)))
    assert wait_for(lambda: len(line_values(sniffer)) >= 3, timeout=1.5)
    assert {type(v).__name__ for _, v in line_values(sniffer)} == {"Mark"}  # 3: not available
    rec = plant.ignition_record()
    assert rec["state"] == "not switched" and rec["ready"] and rec["warnings"] == []


@pytest.mark.parametrize("role,off_s", [("plant", 0.2), ("plant", 61.0), ("plant", -1.0), ("ecu", 1.0)])
def test_ignition_off_s_outside_its_range_is_a_config_error(role, off_s):
    data = load_config_file()
    data["roles"][role]["ignition_off_s"] = off_s
    with pytest.raises(ConfigError, match="ignition_off_s") as exc:
        load_role_config(role, data).validate(load_codec())
    assert role == "ecu" or "0.5..60 s" in str(exc.value)


class InProcessEcu:
    """An ECU started by the power supply: a fresh EcuSide on a bus of its own (what a new process is)."""

    started: list = []

    def __init__(self, channel, ip_A=0.0):
        self.bus = VirtualBus(channel=channel)
        self.role = EcuSide(self.bus).start()
        self.role.update(ip_A=ip_A, intended_braking_pct=0.0, actual_braking_pct=0.0)
        self.alive = True

    def poll(self):
        return None if self.alive else 0

    def kill(self):
        self.alive = False
        self.role.stop()
        self.bus.shutdown()


def run_power(power, stop):
    while not stop.is_set():
        power.step(0.02)


def power_supply(channel, factory):
    codec = load_codec()
    bus = VirtualBus(channel=channel)
    power = ignition.EcuPower(bus, codec, host_sa=0xE1, start_ecu=factory)
    power.switch()  # powered before any host is heard (as before the line existed)
    stop = threading.Event()
    t = threading.Thread(target=run_power, args=(power, stop), daemon=True)
    t.start()
    return power, bus, stop, t


def stop_power(stop, t, ecus, bus):
    """End power_supply's thread, the ECUs it started and its bus."""
    stop.set()
    t.join(2.0)
    for e in ecus:
        if e.alive:
            e.kill()
    bus.shutdown()


def test_ecu_sends_nothing_while_off_and_starts_afresh_on(channel, buses, roles, sniffer):
    ecus = []

    def factory():
        ecus.append(InProcessEcu(channel, ip_A=0.832 if not ecus else 0.0))  # the first one "brakes"
        return ecus[-1]

    power, bus, stop, t = power_supply(channel, factory)
    try:
        assert wait_for(lambda: sniffer.of(BOX_HILIO), timeout=1.0)  # the ECU runs before any plant
        plant = start(roles, PlantSide(buses(), plant_config(1.5)))
        off_from = time.monotonic()
        assert wait_for(lambda: power.power_offs == 1, timeout=1.0)
        assert wait_for(lambda: plant.ignition_record()["state"] == "on", timeout=3.0)
        on_at = time.monotonic()
        quiet = [m for m in sniffer.frames if m.arbitration_id & 0xFF in ECU_ADDRESSES
                 and off_from + ignition.POWER_DOWN_GRACE_S < m.timestamp < on_at - 0.05]
        assert quiet == []  # a powered-down ECU sends nothing, its I/O box neither
        assert wait_for(lambda: power.boots == 2 and plant.command().valid, timeout=2.0)
        claims = sniffer.of(0x18EEFF10)
        assert len(claims) == 2  # the new ECU claims its address again: a cold start
        assert len(ecus) == 2 and not ecus[0].alive and ecus[1].alive  # the old one stopped, a new one runs
        assert plant.command().ip_A == 0.0  # not the 0.832 A of the ECU before
        assert plant.ignition_record()["warnings"] == []
    finally:
        stop_power(stop, t, ecus, bus)


def test_an_old_host_that_never_switches_leaves_the_ecu_powered(channel, buses, roles):
    ecus = []
    power, bus, stop, t = power_supply(channel, lambda: ecus.append(InProcessEcu(channel)) or ecus[-1])
    try:
        plant = start(roles, PlantSide(buses(), plant_config(None)))
        assert wait_for(lambda: power.line is None and plant.command().valid, timeout=2.0)
        time.sleep(0.5)
        assert power.boots == 1 and power.power_offs == 0 and power.powered
    finally:
        stop_power(stop, t, ecus, bus)


def test_an_ecu_that_ignores_the_line_is_warned_about(buses, roles):
    ecu = start(roles, EcuSide(buses()))  # no power supply: it keeps sending while the line is off
    ecu.update(ip_A=0.832, intended_braking_pct=60.0, actual_braking_pct=58.0)
    plant = start(roles, PlantSide(buses(), plant_config(0.6)))
    assert wait_for(lambda: len(plant.ignition_record()["warnings"]) >= 3, timeout=3.0)
    text = " | ".join(plant.ignition_record()["warnings"])
    assert "did not power down" in text and "0.832 A" in text and "IntendedRetarderPercentTorque 60 %" in text


def test_power_on_warnings_from_frames():
    assert ignition.power_on_warnings(None, None) == []
    fresh_erc1 = {"IntendedRetarderPercentTorque": None, "ActualRetarderPercentTorque": -0.0}
    fresh_box = {"ProportionalValveCurrent": None, "BoosterValve": 0}
    assert ignition.power_on_warnings(fresh_erc1, fresh_box) == []
    assert ignition.power_on_warnings(fresh_erc1, {"ProportionalValveCurrent": 0.0, "BoosterValve": None}) == []
    old = ignition.power_on_warnings({"IntendedRetarderPercentTorque": -62.0, "ActualRetarderPercentTorque": -60.0},
                                     {"ProportionalValveCurrent": 0.832, "BoosterValve": 1})
    assert len(old) == 4 and "0.832 A" in old[0] and "booster" in old[1] and "62 %" in old[2]


def test_the_summary_has_when_the_line_went_on_and_the_warnings():
    from intarder_ros.nodes.gateway import ecu_silence
    from intarder_ros.nodes.harness.report import can_record

    log = ecu_silence.SilenceLog()
    log.update(True, 12.0, "")
    rec = {"state": "on", "off_s": 1.0, "ready": True, "on_age_s": 9.0, "frames_while_off": 7,
           "warnings": ["the ECU sent 7 ERC1 frames while its ignition (terminal 15) was off", "valve current 0.832 A"]}
    values = {"role": "plant", **log.values(20.0), **ecu_silence.ignition_values(rec, now_s=20.0)}
    ig = can_record(values, now_s=20.0, t0_s=12.5)["ignition"]
    assert ig == {"state": "on", "off_s": 1.0, "on_s": -1.5, "ecu_erc1_while_off": 7, "warnings": rec["warnings"]}
    old = {"role": "plant", **log.values(20.0)}  # a gateway from before the line: no record, no error
    assert can_record(old, now_s=20.0, t0_s=12.5)["ignition"] is None


class FakeBus:
    def __init__(self, frames):
        self.frames = list(frames)

    def recv(self, timeout=None):
        return self.frames.pop(0) if self.frames else None


class FakeEcu:
    def __init__(self):
        self.killed = False

    def poll(self):
        return None

    def kill(self):
        self.killed = True


def host_line(value):
    import can

    data = load_codec().encode("HILIO", {"CoolantSensorResistance": 1000.0, "LeverPosition": 0.0,
                                         ignition.SIGNAL: value})
    return can.Message(arbitration_id=HOST_HILIO, is_extended_id=True, data=data)


@pytest.mark.parametrize("value,powered_after", [(ignition.ON, False), (3, True)])
def test_a_host_that_drove_the_line_and_fell_silent_leaves_it_off(value, powered_after):
    """The box's watchdog: after its run ended, a host that switched the line leaves the ECU off (it does not
    go on braking between runs); an old host that never switched it (3, not available) leaves it powered."""
    now = [0.0]
    ecus = []
    power = ignition.EcuPower(FakeBus([host_line(value)]), load_codec(), 0xE1,
                              lambda: ecus.append(FakeEcu()) or ecus[-1], clock=lambda: now[0])
    power.step(0.0)
    assert power.powered and len(ecus) == 1
    now[0] = ignition.HOST_SILENT_OFF_S - 0.1
    power.step(0.0)
    assert power.powered  # a stall shorter than the watchdog changes nothing
    now[0] = ignition.HOST_SILENT_OFF_S + 0.1
    power.step(0.0)
    assert power.powered is powered_after and ecus[0].killed is not powered_after
    assert power.host_silent is not powered_after


def test_the_plant_judges_the_ecus_cycles_from_ignition_on(buses, roles):
    """The ECU's RX cycle figures start again when terminal 15 goes on: the ECU's silence while it was off
    (and its boot) is not counted as missing frames of a run that begins at its power-on."""
    from intarder_ros.can.roles import PlantSide

    plant = PlantSide(buses(), plant_config(0.6))
    roles.append(plant)
    slot = next(iter(plant._rx.values()))
    slot.cycles.add(0.0)
    slot.cycles.add(5.0)  # a 5 s gap before power-on
    plant.start()
    end = time.monotonic() + 3.0
    while plant.ignition.state != "on" and time.monotonic() < end:
        time.sleep(0.02)
    assert plant.ignition.state == "on"
    assert slot.cycles.count == 0 and slot.cycles.max_s is None
