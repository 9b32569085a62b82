"""Both roles on one virtual channel: data path, address claim, TX allow-list and rates, TP."""
import math
import statistics

import pytest
from conftest import start, wait_for

from intarder_ros.can import j1939
from intarder_ros.can.config import ConfigError, load_config_file, load_role_config
from intarder_ros.can.dbc import load as load_codec
from intarder_ros.can.roles import EcuSide, PlantSide
from intarder_ros.can.status import Level

pytestmark = pytest.mark.wallclock  # cycle times


def test_both_roles_talk(buses, roles):
    plant = start(roles, PlantSide(buses()))
    ecu = start(roles, EcuSide(buses()))
    plant.update(speed_mps=22.5, driveshaft_rad_s=104.7, engine_rad_s=157.0, gear=12, coolant_degC=88.0,
                 brake_pedal=0.3, engine_torque_pct=-5.0, ntc_ohm=1870.0)
    ecu.update(ip_A=0.8124, ib=1, actual_braking_pct=55, intended_braking_pct=60, max_available_pct=98,
               driver_demand_pct=66, torque_mode=1)
    assert wait_for(lambda: plant.command().valid and plant.command().ip_A > 0.8)
    assert wait_for(lambda: ecu.inputs().coolant_degC is not None, timeout=3.0)  # ET1 comes at 1 s

    cmd = plant.command()
    assert cmd.ip_A == pytest.approx(0.8124, abs=0.0005)  # 0.001 A/bit
    assert cmd.ib == 1
    assert (cmd.actual_braking_pct, cmd.intended_braking_pct, cmd.max_available_pct,
            cmd.driver_demand_pct, cmd.torque_mode) == (55, 60, 98, 66, 1)
    assert cmd.ecu_age_s < 0.3 and cmd.io_age_s < 0.3

    v = ecu.inputs()
    assert v.speed_mps == pytest.approx(22.5, abs=1 / 256 / 3.6)  # 1/256 km/h per bit
    assert v.driveshaft_rad_s == pytest.approx(104.7, abs=0.125 * 2 * math.pi / 60)  # 0.125 rpm per bit
    assert v.engine_rad_s == pytest.approx(157.0, abs=0.125 * 2 * math.pi / 60)
    assert v.gear == 12
    assert v.coolant_degC == 88.0
    assert v.brake_pedal == pytest.approx(0.3, abs=0.002)  # 0.4 %/bit
    assert v.brake_switch is True
    assert v.engine_torque_pct == -5.0
    assert v.ntc_ohm == pytest.approx(1870.0, abs=0.05)
    assert v.retarder_limit_pct is None
    assert v.all_fresh and v.stale == ()
    # the box reports back the NTC resistance the host asked for
    assert wait_for(lambda: ecu.stats["rx_frames"] > 0)
    assert plant.status().level == Level.OK, plant.status().message
    assert ecu.status().level == Level.OK, ecu.status().message


def test_address_claim_first_and_name(buses, roles, sniffer):
    ecu = start(roles, EcuSide(buses()))
    wait_for(lambda: sniffer.of(0x18F00010), timeout=1.0)
    cfg = load_role_config("ecu")
    for node in cfg.nodes.values():
        claim_id = 0x18EEFF00 | node.address
        claims = sniffer.of(claim_id)
        assert len(claims) == 1
        assert j1939.Name.from_bytes(claims[0].data) == node.j1939_name
        # nothing from that address before its claim
        first = next(m for m in sniffer.frames if m.arbitration_id & 0xFF == node.address)
        assert first.arbitration_id == claim_id
    # a request for address claim (global) is answered by every node
    sniffer.clear()
    sniffer.send(*j1939.request_frame(j1939.PGN_ADDRESS_CLAIM, 0xF9))
    assert wait_for(lambda: sniffer.of(0x18EEFF10) and sniffer.of(0x18EEFFE0))
    assert ecu.addresses == {"Retarder": 0x10, "HIL_IO": 0xE0}


def test_address_contest_lost_stops_that_node(buses, roles, sniffer):
    ecu = start(roles, EcuSide(buses()))
    assert wait_for(lambda: sniffer.of(0x18F00010))
    # a contender with a lower NAME (wins) claims 0x10
    contender = j1939.Name(identity_number=1, function=13)
    sniffer.send(*j1939.address_claim_frame(contender, 0x10))
    assert wait_for(lambda: ecu.stats["address_lost"] == 1)
    assert wait_for(lambda: sniffer.of(0x18EEFFFE))  # cannot claim, with our NAME
    assert j1939.Name.from_bytes(sniffer.of(0x18EEFFFE)[0].data) == load_role_config("ecu").nodes["Retarder"].j1939_name
    sniffer.clear()
    wait_for(lambda: False, timeout=0.35)
    assert 0x18F00010 not in sniffer.ids()  # ERC1 from 0x10 stopped
    assert sniffer.of(0x18FF10E0)  # the I/O box (0xE0) kept its address and goes on
    st = ecu.status()
    assert st.level == Level.ERROR and "0x10" in st.message


def test_address_contest_won_keeps_address(buses, roles, sniffer):
    ecu = start(roles, EcuSide(buses()))
    loser = j1939.Name(identity_number=0x1FFFFF, manufacturer_code=0x7FF, function=200)  # higher NAME
    sniffer.clear()
    sniffer.send(*j1939.address_claim_frame(loser, 0x10))
    assert wait_for(lambda: sniffer.of(0x18EEFF10))  # we repeat our claim
    assert ecu.stats["address_lost"] == 0 and ecu.stats["address_contests"] == 1
    assert wait_for(lambda: sniffer.of(0x18F00010))


def _periods(frames):
    t = [m.timestamp for m in frames]
    return [b - a for a, b in zip(t, t[1:])]


def test_tx_allow_list_and_rates(buses, roles, sniffer):
    plant = start(roles, PlantSide(buses()))
    ecu = start(roles, EcuSide(buses()))
    plant.update(speed_mps=10.0, ntc_ohm=2000.0)
    ecu.update(ip_A=0.5, ib=0)
    wait_for(lambda: False, timeout=3.2)
    for role in (plant, ecu):
        plan = role.tx_plan()
        own = set(role.addresses.values())
        claims = {0x18EEFF00 | a for a in own}
        seen = {i for i in sniffer.ids() if i & 0xFF in own}
        # only planned periodic frames and the claims; every planned frame seen
        assert seen - claims == set(plan), role.ROLE
        for can_id, period in plan.items():
            p = _periods(sniffer.of(can_id))
            assert len(p) >= 2, hex(can_id)
            # behaviour, not a benchmark: median within 20 %; python-can's send
            # thread catches up after a late wake-up (machine under load), so a
            # few short intervals are allowed, not many
            assert statistics.median(p) == pytest.approx(period, rel=0.2), hex(can_id)
            assert sum(x < period / 2 for x in p) <= max(1, 0.05 * len(p)), hex(can_id)
            assert sum(p) / len(p) == pytest.approx(period, rel=0.1), hex(can_id)
    # configured rates, from can_gateway.yaml / the DBC
    assert plant.tx_plan()[0x0CF00203] == 0.010  # ETC1
    assert plant.tx_plan()[0x18FF10E1] == 0.100  # HILIO from the host, slowed down
    assert ecu.tx_plan()[0x18F00010] == 0.100  # ERC1
    # nobody sent anything from an address no role claims
    assert {i & 0xFF for i in sniffer.ids()} <= set(plant.addresses.values()) | set(ecu.addresses.values())


def _cfg_with(role, mutate):
    data = load_config_file()
    mutate(data["roles"][role])
    return data


@pytest.mark.parametrize("role,mutate,match", [
    ("ecu", lambda r: r["tx"].append({"message": "NOPE", "sender": "Retarder"}), "NOPE"),
    ("plant", lambda r: r["tx"].append({"message": "ERC1", "sender": "Engine"}), "does not let Engine"),
    ("ecu", lambda r: r["tx"].append({"message": "TSC1", "sender": "Brakes"}), "not a node of this role"),
    ("plant", lambda r: r["tx"].__setitem__(3, {"message": "ETC1", "sender": "Transmission", "period_ms": 5}),
     "faster"),
    ("ecu", lambda r: r.update(tx=r["tx"][:1], on_request=[{"message": "RF", "sender": "Retarder"}]), "cyclic"),
    ("ecu", lambda r: r["tx"].append({"message": "RC", "sender": "Retarder"}), "on_request"),
    ("ecu", lambda r: r["nodes"]["HIL_IO"].__setitem__("address", 0x10), "share an address"),
])
def test_config_rejected_at_construction(buses, sniffer, role, mutate, match):
    cls = PlantSide if role == "plant" else EcuSide
    with pytest.raises(ConfigError, match=match):
        cls(buses(), _cfg_with(role, mutate))
    wait_for(lambda: False, timeout=0.1)
    assert sniffer.frames == []


def test_raw_passthrough_off_by_default(buses, roles, sniffer):
    ecu = start(roles, EcuSide(buses()))
    assert ecu.send_raw(0x123, b"\x01") is False
    assert ecu.stats["tx_refused"] == 1
    opened = start(roles, EcuSide(buses(), load_config_file() | {"raw_passthrough": True}))
    assert opened.send_raw(0x1FFFFF01, b"\x02\x03") is True
    assert wait_for(lambda: sniffer.of(0x1FFFFF01))
    assert not sniffer.of(0x123)


def test_tsc1_limit_counter_and_checksum(buses, roles, sniffer):
    plant = start(roles, PlantSide(buses()))
    ecu = start(roles, EcuSide(buses()))
    assert plant.set_retarder_limit(0.0)  # 0 % disables the retarder
    assert wait_for(lambda: ecu.inputs().retarder_limit_pct == 0.0)
    plant.set_retarder_limit(40.0)
    assert wait_for(lambda: ecu.inputs().retarder_limit_pct == 40.0)
    n = len(sniffer.of(0x0C00100B))
    assert wait_for(lambda: len(sniffer.of(0x0C00100B)) >= n + 16, timeout=2.0)  # 50 ms each
    frames = sniffer.of(0x0C00100B)[-16:]
    assert len(frames) == 16
    counters = [m.data[7] & 0x0F for m in frames]
    assert all((b - a) % 8 == 1 for a, b in zip(counters, counters[1:]))  # 0..7 wrapping
    assert all(j1939.tsc1_check(bytes(m.data), m.arbitration_id)[0] for m in frames)
    assert frames[-1].data[3] == 125 - 40  # torque limit -40 % (J1939 sign)
    plant.set_retarder_limit(None)
    assert wait_for(lambda: ecu.inputs().retarder_limit_pct is None)
    assert plant.set_retarder_limit(math.nan) is False and plant.stats["tx_rejected_nan"] == 1


def test_rc_request_answered_with_transport_protocol(buses, roles, sniffer):
    pytest.importorskip("j1939")  # can-j1939 does the transport protocol
    plant = start(roles, PlantSide(buses()))
    ecu = start(roles, EcuSide(buses()))
    assert plant.retarder_config() is None
    assert plant.request_retarder_config()
    assert wait_for(lambda: plant.retarder_config() is not None, timeout=2.0)
    rc = plant.retarder_config()
    assert rc["ReferenceRetarderTorque"] == 4000.0
    assert rc["RetarderLocation"] == 4 and rc["PercentTorqueAtPeakTorquePoint5"] == -100.0
    assert wait_for(lambda: plant.command().reference_torque_Nm == 4000.0)
    assert ecu.stats["requests_answered"] == 1 and plant.stats["tp_received"] == 1
    # the wire, reassembled here by hand: request, BAM announce, 3 data packets
    assert sniffer.of(0x18EA10E1)[0].data == bytes([0xE1, 0xFE, 0x00])
    bam = sniffer.of(0x18ECFF10)
    assert len(bam) == 1 and bam[0].data[0] == 32  # TP.CM_BAM
    size, packets = bam[0].data[1] | bam[0].data[2] << 8, bam[0].data[3]
    assert (size, packets, j1939.requested_pgn(bam[0].data[5:8])) == (19, 3, 65249)
    dts = sniffer.of(0x1CEBFF10)
    assert [m.data[0] for m in dts] == [1, 2, 3]
    payload = b"".join(bytes(m.data[1:]) for m in dts)[:size]
    codec = load_codec()
    assert payload == codec.encode("RC", load_role_config("ecu").rc)


def test_unsupported_request_is_nacked(buses, roles, sniffer):
    start(roles, EcuSide(buses()))
    sniffer.send(*j1939.request_frame(0xFEEE, 0xF9, 0x10))  # ET1 is not ours to send
    assert wait_for(lambda: sniffer.of(0x18E8FF10))
    nack = sniffer.of(0x18E8FF10)[0].data
    assert nack[0] == 1 and nack[4] == 0xF9 and j1939.requested_pgn(nack[5:8]) == 0xFEEE


def test_rc_answer_with_rts_cts_is_reassembled(buses, roles, sniffer):
    """A real ECU may answer our destination-specific request with RTS/CTS: play that ECU by hand."""
    pytest.importorskip("j1939")
    plant = start(roles, PlantSide(buses()))
    codec = load_codec()
    rc = dict(load_role_config("ecu").rc, ReferenceRetarderTorque=3200.0)
    payload = codec.encode("RC", rc) + b"\xff\xff"  # 21 bytes = 3 packets of 7
    sniffer.clear()
    # TP.CM_RTS from 0x10 to 0xE1 (priority 7): size 19, 3 packets, max 255 per CTS, PGN 65249
    sniffer.send(0x1CECE110, bytes([16, 19, 0, 3, 0xFF, 0xE1, 0xFE, 0x00]))
    sent = set()
    for _ in range(3):
        assert wait_for(lambda: len(sniffer.of(0x1CEC10E1)) > len(sent))  # CTS from the plant's HIL host
        cts = sniffer.of(0x1CEC10E1)[len(sent)].data
        assert cts[0] == 17 and j1939.requested_pgn(cts[5:8]) == 65249
        for seq in range(cts[2], cts[2] + cts[1]):
            sniffer.send(0x1CEBE110, bytes([seq]) + payload[(seq - 1) * 7:seq * 7])
            sent.add(seq)
        if len(sent) == 3:
            break
    assert wait_for(lambda: plant.retarder_config() is not None)
    assert plant.retarder_config()["ReferenceRetarderTorque"] == 3200.0
    eom = sniffer.of(0x1CEC10E1)[-1].data  # end of message acknowledgement
    assert eom[0] == 19 and eom[1] == 19


def test_ecu_torques_in_newton_metres(buses, roles):
    plant = start(roles, PlantSide(buses()))
    ecu = start(roles, EcuSide(buses()))
    assert ecu.reference_torque_Nm == 4000.0
    ecu.update(ip_A=0.3, ib=0, intended_torque_Nm=2000.0, actual_torque_Nm=1800.0, max_available_Nm=4000.0)
    assert wait_for(lambda: plant.command().intended_braking_pct == 50.0)
    cmd = plant.command()
    assert (cmd.actual_braking_pct, cmd.max_available_pct) == (45.0, 100.0)
    assert ecu.update(actual_torque_Nm=6000.0) == 0  # 150 %: out of SPN 520's range
    assert ecu.stats["tx_rejected_range"] == 1


def test_without_can_j1939_rc_request_is_nacked(buses, roles, sniffer, monkeypatch):
    from intarder_ros.can import tp

    monkeypatch.setattr(tp, "AVAILABLE", False)
    ecu = start(roles, EcuSide(buses()))
    sniffer.send(*j1939.request_frame(65249, 0xE1, 0x10))
    assert wait_for(lambda: sniffer.of(0x18E8FF10))
    assert j1939.requested_pgn(sniffer.of(0x18E8FF10)[0].data[5:8]) == 65249
    assert not sniffer.of(0x18ECFF10)
    st = ecu.status()
    assert st.level == Level.WARN and "can-j1939" in st.message and ecu.stats["tp_unavailable"] == 1


def _tsc1_frames(codec, sa, limit_pct, counters, da=0x10):
    """TSC1 frames from source address `sa` to `da` with the given message counters (valid checksums)."""
    data = codec.encode("TSC1", {"OverrideControlMode": 3, "OverrideControlModePriority": 3,
                                 "RequestedTorqueLimit": -float(limit_pct)} if limit_pct is not None
                        else {"OverrideControlMode": 0, "OverrideControlModePriority": 3})
    can_id = codec.frame_id("TSC1", sa=sa, da=da)
    return can_id, [j1939.tsc1_with_counter(data, c, can_id) for c in counters]


def test_two_tsc1_senders_keep_their_own_counters(buses, roles, sniffer):
    """Two valid senders interleaved (A0 B0 A1 B1 ...): none of the 48 frames is a repeated counter."""
    ecu = start(roles, EcuSide(buses()))
    codec = load_codec()
    id_a, frames_a = _tsc1_frames(codec, 0x0B, 40.0, [k % 8 for k in range(24)])  # brakes
    id_b, frames_b = _tsc1_frames(codec, 0x03, 20.0, [k % 8 for k in range(24)])  # transmission
    for fa, fb in zip(frames_a, frames_b):
        sniffer.send(id_a, fa)
        sniffer.send(id_b, fb)
    assert wait_for(lambda: ecu.stats["rx_frames"] + ecu.stats["rx_counter"] + ecu.stats["rx_checksum"] >= 48)
    assert (ecu.stats["rx_counter"], ecu.stats["rx_checksum"], ecu.stats["rx_frames"]) == (0, 0, 48)
    assert ecu.inputs().retarder_limit_pct == 20.0  # both limits fresh: the lower one holds
    # a repeat from one sender is still a repeat, whatever the other sends in between
    sniffer.send(id_a, frames_a[-1])
    sniffer.send(id_b, _tsc1_frames(codec, 0x03, 20.0, [0])[1][0])
    sniffer.send(id_a, frames_a[-1])
    assert wait_for(lambda: ecu.stats["rx_counter"] >= 2)
    assert ecu.stats["rx_counter"] == 2 and ecu.stats["rx_frames"] == 49


def test_tsc1_release_by_one_sender_keeps_the_others_limit(buses, roles, sniffer):
    ecu = start(roles, EcuSide(buses()))
    codec = load_codec()
    id_a, frames_a = _tsc1_frames(codec, 0x0B, 40.0, [0, 1, 2])
    id_b, frames_b = _tsc1_frames(codec, 0x03, None, [0, 1, 2])  # the transmission sends "no override"
    for fa, fb in zip(frames_a, frames_b):
        sniffer.send(id_a, fa)
        sniffer.send(id_b, fb)
    assert wait_for(lambda: ecu.stats["rx_frames"] >= 6)
    assert ecu.stats["rx_counter"] == 0
    assert ecu.inputs().retarder_limit_pct == 40.0  # not flipping with whichever frame came last


def test_tsc1_counter_per_destination_of_one_sender(buses, roles, sniffer):
    """One sender's TSC1 to us and its global TSC1 are two streams with their own counters."""
    ecu = start(roles, EcuSide(buses()))
    codec = load_codec()
    id_us, to_us = _tsc1_frames(codec, 0x0B, 40.0, [k % 8 for k in range(8)])
    id_all, to_all = _tsc1_frames(codec, 0x0B, 40.0, [k % 8 for k in range(8)], da=j1939.ADDRESS_GLOBAL)
    for a, b in zip(to_us, to_all):
        sniffer.send(id_us, a)
        sniffer.send(id_all, b)
    assert wait_for(lambda: ecu.stats["rx_frames"] + ecu.stats["rx_counter"] >= 16)
    assert (ecu.stats["rx_counter"], ecu.stats["rx_frames"]) == (0, 16)
