"""A bad frame is not silence (issue 32): malformed, "not available", "error" and foreign frames on every
ID either side reads are counted and change nothing; a signal not available for too long goes to its
safe value with the reason said; transfers and requests that are not ours put nothing on the bus.

The runs here are exact: the role's receive path is fed frame by frame from the test's thread on a clock
of the test's own (no wall clock, no bus timing), and the outputs are compared at every step.
"""
import math
import tracemalloc

import can
import pytest
from can.interfaces.virtual import VirtualBus
from conftest import start, wait_for

from intarder_ros.can import j1939
from intarder_ros.can.config import load_config_file
from intarder_ros.can.dbc import load as load_codec
from intarder_ros.can.roles import EcuSide, PlantSide
from intarder_ros.can.status import Level
from intarder_ros.can.tp import T1_S, T2_S

STEP_S = 0.01
STEPS = 150  # 1.5 s of bus time
FOREIGN_SA = 0xF9  # an off-board diagnostic tool left on the bus
PLANT_READS = ("ERC1", "HILIO", "RF")  # from the ECU side (0x10, the I/O box 0xE0)
ECU_READS = ("CCVS1", "ETC1", "EEC1", "ET1", "ETC2", "EBC1", "HILIO", "TSC1")
KINDS = ("short", "not_available", "error", "foreign", "reserved")
COUNTED_AS = {"short": "wrong_dlc", "not_available": "not_available", "error": "error", "foreign": "foreign",
              "reserved": "undecodable"}
# TSC1 is read from any sender; all-0xFF is a valid TSC1 (mode 3, every limit not available: no limit), and
# all-0xFE carries a reserved message counter (14)
TSC1_COUNTED_AS = {"not_available": "valid", "error": "undecodable"}


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


@pytest.fixture
def bus(channel):
    b = VirtualBus(channel=channel)
    yield b
    b.shutdown()


def frame(can_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=can_id, is_extended_id=True, data=data)


def ecu_values(sender: EcuSide, t: float) -> None:
    sender.update(ip_A=0.5 + 0.3 * math.sin(3.0 * t), ib=1 if t > 0.4 else 0, intended_braking_pct=40 + 20 * t,
                  max_available_pct=100 - 10 * t, driver_demand_pct=60, torque_mode=1, oil_temp_degC=80 + t,
                  oil_pressure_Pa=3e5, overheat=t > 1.0)


def plant_values(sender: PlantSide, t: float) -> None:
    sender.update(speed_mps=15 + t, driveshaft_rad_s=80 + 3 * t, engine_rad_s=150 + 5 * t, engine_torque_pct=-10,
                  gear=8, gear_ratio=1.3, coolant_degC=85 + t, brake_pedal=0.2 if t > 0.7 else 0.0,
                  ntc_ohm=2500 - 100 * t, lever_pct=100 if t > 0.2 else 0, set_speed_mps=20.0)


SIDES = {  # the role under test, the role that sends what it reads, how that sender's values move
    "plant": (PlantSide, EcuSide, ecu_values),
    "ecu": (EcuSide, PlantSide, plant_values),
}


def bad_frame(kind: str, can_id: int, good: bytes, message: str) -> tuple[int, bytes]:
    if kind == "short":
        return can_id, good[:3]
    if kind == "not_available":
        return can_id, b"\xff" * 8
    if kind == "error":
        return can_id, b"\xfe" * 8
    if kind == "foreign":
        return (can_id & ~0xFF) | FOREIGN_SA, good
    codec = load_codec()  # reserved: 0xFB in the first byte-aligned J1939 parameter
    sig = next(s for s in codec.message(message).signals
               if s.length == 8 and s.start % 8 == 0 and s.choices and 255 in s.choices)
    data = bytearray(good)
    data[sig.start // 8] = 0xFB
    return can_id, bytes(data)


def run(side: str, bus, bad: tuple[str, str] | None = None, every: int = 1):
    """STEPS of bus time: the sender's frames at their periods, each fed to the role under test; with
    `bad` = (message, kind), a bad frame of that kind right after every `every`-th good frame of that
    message. The outputs (command() without ages, or inputs()) after each step and the role."""
    role_cls, sender_cls, values = SIDES[side]
    clock = Clock()
    role = role_cls(bus, clock=clock)
    sender = sender_cls(bus)
    out, seen = [], {}
    for k in range(STEPS):
        clock.t = k * STEP_S
        values(sender, clock.t)
        for slot in sender._tx.values():
            if k % round(slot.period_s / STEP_S):
                continue
            frames = sender._frames(slot)
            data = bytes(frames[k % len(frames)].data)
            role.on_message_received(frame(slot.frame_id, data))
            n = seen[slot.message] = seen.get(slot.message, 0) + 1
            if bad and bad[0] == slot.message and slot.frame_id & 0xFF != 0x0F and n % every == 0:
                clock.t = k * STEP_S + 0.0005
                role.on_message_received(frame(*bad_frame(bad[1], slot.frame_id, data, slot.message)))
        clock.t = k * STEP_S + 0.001
        if side == "plant":
            c = role.command()
            out.append((c.ip_A, c.ib, c.valid, c.reason, c.intended_braking_pct, c.max_available_pct,
                        c.driver_demand_pct, c.torque_mode, c.oil_temp_degC))
        else:
            out.append(role.inputs())
    return out, role


def test_one_not_available_frame_between_two_good_ones_keeps_the_command(bus):
    """The issue's bug: an all-0xFF HILIO "from the I/O box" between two good ones zeroed the command
    until the next good frame (and the plant called it silence). Now Ip keeps its last valid value."""
    clean, _ = run("plant", bus)
    flooded, role = run("plant", bus, ("HILIO", "not_available"), every=50)
    assert all(c[2] for c in flooded[20:]), "the command went invalid"
    assert flooded == clean
    assert role.rx_counts()["HILIO"]["not_available"] == 3
    assert role.stats["rx_timeouts"] == 0


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("side,message", [("plant", m) for m in PLANT_READS] + [("ecu", m) for m in ECU_READS])
def test_each_bad_frame_alone_is_counted_and_changes_nothing(bus, side, message, kind):
    if message == "TSC1" and kind == "foreign":
        pytest.skip("TSC1 is read from any sender")
    clean, r0 = run(side, bus)
    dirty, r1 = run(side, bus, (message, kind))
    if (side, message, kind) == ("plant", "ERC1", "error"):
        # all 0xFE is a number in a 4-bit field: torque mode 14 ("other"), until the next good ERC1
        assert {c[7] for c in dirty} == {14}  # (sampled right after each bad frame)
        clean, dirty = [c[:7] + c[8:] for c in clean], [c[:7] + c[8:] for c in dirty]
    assert dirty == clean  # every output at every step
    c0, c1 = r0.rx_counts()[message], r1.rx_counts()[message]
    sent = c0["valid"]  # one bad frame after each good one
    expected = (TSC1_COUNTED_AS.get(kind) if message == "TSC1" else None) or COUNTED_AS[kind]
    assert c1[expected] - c0[expected] == sent, (c0, c1)
    assert c1["valid"] == c0["valid"] + (sent if expected == "valid" else 0)
    assert r1.stats["rx_timeouts"] == r0.stats["rx_timeouts"] == 0


def test_counts_on_the_status_values(bus):
    _, role = run("plant", bus, ("ERC1", "error"))
    values = role.status().values
    assert values["rx ERC1"].startswith("valid=15 not_available=0 error=15 wrong_dlc=0")
    assert "rx_error=15" in role.status().message


def _plant_with_ip(bus, ip_not_available_from_s: float, config=None):
    """The plant role fed 1.5 s of good ECU frames, HILIO's Ip "not available" from a time on; the command
    after each step."""
    clock = Clock()
    plant = PlantSide(bus, config, clock=clock)
    ecu = EcuSide(bus)
    cmds = []
    for k in range(STEPS):
        clock.t = k * STEP_S
        ecu_values(ecu, clock.t)
        if clock.t >= ip_not_available_from_s:
            ecu._tx["HILIO"].values["ProportionalValveCurrent"] = None  # the box says: not available
        for slot in ecu._tx.values():
            if k % round(slot.period_s / STEP_S) == 0:
                plant.on_message_received(frame(slot.frame_id, bytes(ecu._frames(slot)[0].data)))
        clock.t += 0.001
        cmds.append((clock.t, plant.command()))
    return cmds, plant


def test_ip_not_available_longer_than_its_timeout_zeroes_the_command_with_that_reason(bus):
    cmds, plant = _plant_with_ip(bus, 0.5)
    held = [c for t, c in cmds if 0.5 <= t < 0.5 + 0.29]
    assert held and all(c.valid and c.ip_A > 0 for c in held)  # the last valid Ip, held
    zero = [c for t, c in cmds if t > 0.5 + 0.31]
    assert zero and all((c.ip_A, c.ib, c.valid, c.reason) == (0.0, 0, False, "not available") for c in zero)
    plant._running, plant._started_at = True, 0.0  # status() judges silences only while running
    st = plant.status()
    assert st.level == Level.ERROR and "not available" in st.message and "silent" not in st.message
    assert plant.rx_counts()["HILIO"]["not_available"] == 100 and plant.stats["rx_timeouts"] == 0


def test_hold_keeps_the_last_valid_ip_as_long_as_frames_come(bus):
    cfg = load_config_file()
    for e in cfg["roles"]["plant"]["rx"]:
        e.pop("not_available", None)  # the default: hold
    cmds, _ = _plant_with_ip(bus, 0.5, cfg)
    last_valid = [c.ip_A for t, c in cmds if t < 0.5][-1]
    assert all(c.valid and c.ip_A == last_valid for t, c in cmds if t >= 0.5)


@pytest.mark.parametrize("entry,match", [
    ({"not_available": "zero"}, "not_available 'zero'"),
    ({"not_available": "safe", "not_available_s": 0.0}, "not_available_s"),
    ({"safe_values": {"ProportionalValveCurrent": 0.0}}, "need not_available: safe"),
    ({"not_available": "safe", "safe_values": {"ProportionalValveCurrent": 9.0}}, "outside"),
    ({"not_available": "safe", "safe_values": {"NoSuchSignal": 0.0}}, "NoSuchSignal"),
])
def test_bad_not_available_config_is_refused(bus, entry, match):
    from intarder_ros.can.config import ConfigError

    cfg = load_config_file()
    rx = next(e for e in cfg["roles"]["plant"]["rx"] if e["message"] == "HILIO")
    rx.pop("not_available")
    rx.update(entry)
    with pytest.raises(ConfigError, match=match):
        PlantSide(bus, cfg)


def test_safe_values_are_used_after_the_timeout(bus):
    cfg = load_config_file()
    rx = next(e for e in cfg["roles"]["plant"]["rx"] if e["message"] == "HILIO")
    rx.update(not_available_s=0.1, safe_values={"ProportionalValveCurrent": 0.2})
    cmds, _ = _plant_with_ip(bus, 0.5, cfg)
    assert all(c.valid and c.ip_A == 0.2 for t, c in cmds if t > 0.61)


# --- transfers and requests that are not ours ------------------------------------------------------
def _cm(ctrl: int, size: int, packets: int, pgn: int) -> bytes:
    return bytes([ctrl, size & 0xFF, size >> 8, packets, 0xFF]) + pgn.to_bytes(3, "little")


def test_a_thousand_incomplete_bam_and_rts_time_out_and_free_their_buffers(buses, roles, sniffer):
    clock = Clock()
    plant = start(roles, PlantSide(buses(), clock=clock))
    rc = 0xFEE1
    sniffer.clear()
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for i in range(1000):  # from the retarder: RC by BAM, never followed by data
        plant.on_message_received(frame(0x1CECFF10, _cm(32, 19, 3, rc)))
        plant.on_message_received(frame(0x1CECFF00 | (0x20 + i % 200), _cm(32, 1785, 255, 0x10000 + i)))
        plant.on_message_received(frame(0x1CECE100 | (0x20 + i % 200), _cm(16, 1785, 255, rc)))  # RTS: not theirs
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    growth = sum(s.size_diff for s in after.compare_to(before, "filename"))
    assert len(plant._tp_rx.sessions) == 1  # one sender, one destination: one buffer
    assert plant.stats["tp_refused"] == 2000 and plant.stats["tp_aborted"] == 999
    assert growth < 200_000, f"{growth} bytes for 3,000 announcements"
    clock.t += T1_S + 0.01
    assert wait_for(lambda: plant.stats["tp_timeouts"] == 1)
    assert not plant._tp_rx.sessions
    # an RTS from the retarder to the HIL host: one CTS, then (no data) an abort after T2, buffer freed
    plant.on_message_received(frame(0x1CECE110, _cm(16, 19, 3, rc)))
    assert wait_for(lambda: sniffer.of(0x1CEC10E1))
    assert sniffer.of(0x1CEC10E1)[0].data[0] == 17  # CTS
    clock.t += T2_S + 0.01
    assert wait_for(lambda: len(sniffer.of(0x1CEC10E1)) == 2)
    abort = sniffer.of(0x1CEC10E1)[1].data
    assert (abort[0], abort[1], j1939.requested_pgn(abort[5:8])) == (255, 3, rc)
    assert plant.stats["tp_timeouts"] == 2 and not plant._tp_rx.sessions
    ours = {m.arbitration_id for m in sniffer.frames if m.arbitration_id & 0xFF in plant._nodes}
    assert ours <= set(plant.tx_plan()) | {0x1CEC10E1}  # nothing but the plan and that session's replies


def test_requests_nack_for_destination_specific_nothing_for_global_within_the_budget(buses, roles, sniffer):
    clock = Clock()
    ecu = start(roles, EcuSide(buses(), clock=clock))
    nack = 0x18E8FF10
    sniffer.clear()
    for i in range(10):
        ecu.on_message_received(frame(*j1939.request_frame(0xFE00 + i, FOREIGN_SA, j1939.ADDRESS_GLOBAL)))
    assert ecu.stats["requests_ignored"] == 10
    ecu.on_message_received(frame(*j1939.request_frame(0xFEEE, FOREIGN_SA, 0x10)))  # ET1: not ours to send
    assert wait_for(lambda: sniffer.of(nack))
    d = sniffer.of(nack)[0].data
    assert (d[0], d[4], j1939.requested_pgn(d[5:8])) == (1, FOREIGN_SA, 0xFEEE)
    for i in range(200):  # a flood at one instant: at most answers_per_s (20) answers
        ecu.on_message_received(frame(*j1939.request_frame(0xFE00 + i % 200, FOREIGN_SA, 0x10)))
    wait_for(lambda: len(sniffer.of(nack)) >= 20, timeout=1.0)
    assert ecu.stats["requests_nacked"] == 20 and ecu.stats["requests_dropped"] == 181
    clock.t += 1.0  # a second later the budget is back
    ecu.on_message_received(frame(*j1939.request_frame(0xFEEE, FOREIGN_SA, 0xE0)))
    assert wait_for(lambda: len(sniffer.of(0x18E8FFE0)) == 1)
    assert len(sniffer.of(nack)) == 20
    ours = {m.arbitration_id for m in sniffer.frames if m.arbitration_id & 0xFF in (0x10, 0xE0)}
    assert ours <= set(ecu.tx_plan()) | {nack, 0x18E8FFE0}


def test_can_info_explains_every_count(capsys):
    import argparse
    import json

    from intarder_ros.can import cli
    from intarder_ros.can.rx import RX_KINDS
    from intarder_ros.can.status import FOREIGN, HELD, MALFORMED, SUMMARY_KEYS

    assert cli.cmd_info(argparse.Namespace(config=None, json=True)) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out["counts"]["per_message"]) == list(RX_KINDS)
    assert set(SUMMARY_KEYS + HELD + FOREIGN + MALFORMED) <= set(out["counts"]["per_role"])
    rx = {e["message"]: e for e in out["plant"]["rx"]}
    assert (rx["HILIO"]["not_available"], rx["HILIO"]["not_available_s"]) == ("safe", 0.3)
    assert cli.cmd_info(argparse.Namespace(config=None, json=False)) == 0
    text = capsys.readouterr().out
    assert all(f"    {k} " in text for k in RX_KINDS) and "not available: safe after 0.3 s" in text
