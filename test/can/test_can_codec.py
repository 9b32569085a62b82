"""The DBC against the J1939 facts, and encode/decode round trips for every message."""
import math

import pytest

from intarder_ros.can import j1939
from intarder_ros.can.dbc import Codec, CodecError


@pytest.fixture(scope="module")
def codec():
    return Codec()


# (message, signal, SPN, start bit, length, resolution, offset) from J1939_NOTES.md
FACTS = [
    ("ERC1", "RetarderTorqueMode", 900, 0, 4, 1, 0),
    ("ERC1", "RetarderEnableBrakeAssistSwitch", 571, 4, 2, 1, 0),
    ("ERC1", "RetarderEnableShiftAssistSwitch", 572, 6, 2, 1, 0),
    ("ERC1", "ActualRetarderPercentTorque", 520, 8, 8, 1, -125),
    ("ERC1", "IntendedRetarderPercentTorque", 1085, 16, 8, 1, -125),
    ("ERC1", "EngineCoolantLoadIncrease", 1082, 24, 2, 1, 0),
    ("ERC1", "RetarderRequestingBrakeLight", 1667, 26, 2, 1, 0),
    ("ERC1", "SourceAddressOfControllingDevice", 1480, 32, 8, 1, 0),
    ("ERC1", "DriversDemandRetarderPercentTorque", 1715, 40, 8, 1, -125),
    ("ERC1", "RetarderSelectionNonEngine", 1716, 48, 8, 0.4, 0),
    ("ERC1", "ActualMaxAvailableRetarderPercentTorque", 1717, 56, 8, 1, -125),
    ("TSC1", "OverrideControlMode", 695, 0, 2, 1, 0),
    ("TSC1", "RequestedSpeedControlConditions", 696, 2, 2, 1, 0),
    ("TSC1", "OverrideControlModePriority", 897, 4, 2, 1, 0),
    ("TSC1", "RequestedSpeedLimit", 898, 8, 16, 0.125, 0),
    ("TSC1", "RequestedTorqueLimit", 518, 24, 8, 1, -125),
    ("TSC1", "OverrideControlModeRate", 3349, 32, 3, 1, 0),
    ("TSC1", "ControlPurpose", 3350, 35, 5, 1, 0),
    ("TSC1", "RequestedTorqueHighResolution", 4191, 40, 4, 0.125, 0),
    ("TSC1", "MessageCounter", 4206, 56, 4, 1, 0),
    ("TSC1", "MessageChecksum", 4207, 60, 4, 1, 0),
    ("CCVS1", "WheelBasedVehicleSpeed", 84, 8, 16, 1 / 256, 0),
    ("CCVS1", "BrakeSwitch", 597, 28, 2, 1, 0),
    ("CCVS1", "CruiseControlSetSpeed", 86, 40, 8, 1, 0),
    ("EEC1", "ActualEnginePercentTorque", 513, 16, 8, 1, -125),
    ("EEC1", "EngineSpeed", 190, 24, 16, 0.125, 0),
    ("ET1", "EngineCoolantTemperature", 110, 0, 8, 1, -40),
    ("ET1", "EngineOilTemperature", 175, 16, 16, 0.03125, -273),
    ("ETC1", "OutputShaftSpeed", 191, 8, 16, 0.125, 0),
    ("ETC1", "InputShaftSpeed", 161, 40, 16, 0.125, 0),
    ("ETC2", "SelectedGear", 524, 0, 8, 1, -125),
    ("ETC2", "ActualGearRatio", 526, 8, 16, 0.001, 0),
    ("ETC2", "CurrentGear", 523, 24, 8, 1, -125),
    ("EBC1", "BrakePedalPosition", 521, 8, 8, 0.4, 0),
    ("EBC1", "EngineRetarderSelection", 973, 32, 8, 0.4, 0),
    ("RF", "HydraulicRetarderPressure", 119, 0, 8, 16, 0),
    ("RF", "HydraulicRetarderOilTemperature", 120, 8, 8, 1, -40),
    ("RF", "RetarderOverheatIndicator", 5346, 16, 2, 1, 0),
    ("RC", "RetarderType", 901, 0, 4, 1, 0),
    ("RC", "RetarderLocation", 902, 4, 4, 1, 0),
    ("RC", "RetarderControlMethod", 557, 8, 8, 1, 0),
    ("RC", "ReferenceRetarderTorque", 556, 128, 16, 1, 0),
]

# message -> (CAN ID, cycle time ms or None, senders)
MESSAGES = {
    "ERC1": (0x18F00010, 100, ["Retarder", "EngineRetarder"]),
    "TSC1": (0x0C00100B, 50, ["Brakes"]),
    "CCVS1": (0x18FEF100, 100, ["Engine"]),
    "EEC1": (0x0CF00400, 20, ["Engine"]),
    "ET1": (0x18FEEE00, 1000, ["Engine"]),
    "ETC1": (0x0CF00203, 10, ["Transmission"]),
    "ETC2": (0x18F00503, 100, ["Transmission"]),
    "EBC1": (0x18F0010B, 100, ["Brakes"]),
    "RF": (0x18FEFB10, 1000, ["Retarder"]),
    "RC": (0x18FEE110, None, ["Retarder", "EngineRetarder"]),
    "HILIO": (0x18FF10E0, 10, ["HIL_IO", "HIL_Host"]),
}


@pytest.mark.parametrize("message,signal,spn,start,length,scale,offset", FACTS)
def test_dbc_matches_j1939_facts(codec, message, signal, spn, start, length, scale, offset):
    s = codec.message(message).get_signal_by_name(signal)
    assert (s.spn, s.start, s.length, s.byte_order, s.is_signed) == (spn, start, length, "little_endian", False)
    assert s.scale == pytest.approx(scale)
    assert s.offset == pytest.approx(offset)


def test_dbc_messages_ids_cycle_times_senders(codec):
    assert sorted(codec.names) == sorted(MESSAGES)
    for name, (can_id, cycle, senders) in MESSAGES.items():
        m = codec.message(name)
        assert (m.frame_id, m.cycle_time, m.senders, m.is_extended_frame, m.protocol) == (
            can_id, cycle, senders, True, "j1939"), name
    assert codec.message("RC").length == 19
    assert codec.message("RC").send_type == "OnRequest"
    # the proprietary PGN is in the Proprietary B range 0xFF00..0xFFFF
    assert 0xFF00 <= codec.pgn("HILIO") <= 0xFFFF


def _sample(sig, k):
    """A value on the signal's resolution grid, inside its range, different per k."""
    lo, hi = sig.minimum, sig.maximum
    steps = round((hi - lo) / sig.scale)
    return lo + ((steps * (k + 1) * 37 // 101) % (steps + 1)) * sig.scale


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_round_trip_every_signal(codec, name):
    msg = codec.message(name)
    values = {s.name: _sample(s, k) for k, s in enumerate(msg.signals)}
    data = codec.encode(name, values)
    assert len(data) == msg.length
    got = codec.decode(codec.frame_id(name), data).values
    for s in msg.signals:
        assert got[s.name] == pytest.approx(values[s.name], abs=s.scale / 2), s.name


def test_scale_and_offset_on_the_wire(codec):
    # ERC1 actual torque -60 % -> raw (-60 + 125) / 1 = 65 = 0x41 in byte 2
    assert codec.encode("ERC1", {"ActualRetarderPercentTorque": -60})[1] == 0x41
    # CCVS1 80 km/h -> raw 80 * 256 = 20480 = 0x5000, little-endian in bytes 2-3
    assert codec.encode("CCVS1", {"WheelBasedVehicleSpeed": 80.0})[1:3] == bytes([0x00, 0x50])
    # EEC1 1500 rpm -> raw 1500 / 0.125 = 12000 = 0x2EE0 in bytes 4-5
    assert codec.encode("EEC1", {"EngineSpeed": 1500.0})[3:5] == bytes([0xE0, 0x2E])
    # ET1 85 degC -> raw 85 + 40 = 125
    assert codec.encode("ET1", {"EngineCoolantTemperature": 85})[0] == 125
    # ET1 oil 90 degC -> raw (90 + 273) / 0.03125 = 11616 = 0x2D60
    assert codec.encode("ET1", {"EngineOilTemperature": 90.0})[2:4] == bytes([0x60, 0x2D])
    # HILIO 0.75 A -> 750 = 0x02EE; 2345.6 Ohm -> 23456 = 0x005BA0 (24 bits)
    d = codec.encode("HILIO", {"ProportionalValveCurrent": 0.75, "BoosterValve": 1,
                               "CoolantSensorResistance": 2345.6})
    assert d[0:2] == bytes([0xEE, 0x02]) and d[2] & 0x03 == 1 and d[3:6] == bytes([0xA0, 0x5B, 0x00])
    # RC reference torque 4000 Nm -> 0x0FA0 in bytes 17-18
    assert codec.encode("RC", {"ReferenceRetarderTorque": 4000})[16:18] == bytes([0xA0, 0x0F])


def test_not_available_and_padding(codec):
    data = codec.encode("ERC1", {"ActualRetarderPercentTorque": -10})
    # unset signals are all ones: J1939 "not available"; unused bits too
    assert data == bytes([0xFF, 0x73, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF])
    v = codec.decode(0x18F00010, data).values
    assert v["ActualRetarderPercentTorque"] == -10
    assert v["IntendedRetarderPercentTorque"] is None  # 0xFF
    assert v["RetarderTorqueMode"] == 15  # status field: raw value
    # error indicator 0xFE decodes to None as well
    assert codec.decode(0x18F00010, bytes([0xFF, 0xFE] + [0xFF] * 6)).values["ActualRetarderPercentTorque"] is None


def test_lookup_masks_source_and_destination(codec):
    data = codec.encode("ERC1", {"ActualRetarderPercentTorque": -50})
    d = codec.decode(0x18F0000F, data)  # ERC1 from the engine retarder, SA 0x0F
    assert (d.name, d.sa, d.da, d.values["ActualRetarderPercentTorque"]) == ("ERC1", 0x0F, 0xFF, -50)
    tsc1 = codec.encode("TSC1", {"OverrideControlMode": 3, "RequestedTorqueLimit": -40})
    d = codec.decode(0x0C001103, tsc1)  # TSC1 from the transmission to DA 0x11
    assert (d.name, d.sa, d.da, d.values["RequestedTorqueLimit"]) == ("TSC1", 0x03, 0x11, -40)
    assert codec.frame_id("TSC1", sa=0x03, da=0x11) == 0x0C001103


@pytest.mark.parametrize("can_id,data,reason", [
    (0x18F00010, bytes(5), "dlc"),  # ERC1 needs 8 bytes
    (0x18F00010, bytes(9), "dlc"),
    (0x18FFAA10, bytes(8), "unknown_id"),  # proprietary PGN we do not define
    (0x18F00010, bytes([0xFF, 0xFB] + [0xFF] * 6), "reserved"),  # 0xFB..0xFD are reserved
    (0x18FF10E0, bytes([0x70, 0x17] + [0xFF] * 6), "range"),  # 6.0 A > 5 A maximum
])
def test_decode_rejections(codec, can_id, data, reason):
    with pytest.raises(CodecError) as exc:
        codec.decode(can_id, data)
    assert exc.value.reason == reason


@pytest.mark.parametrize("value,reason", [(math.nan, "nan"), (math.inf, "nan"), (126, "range"), (-126, "range")])
def test_encode_rejections(codec, value, reason):
    with pytest.raises(CodecError) as exc:
        codec.encode("ERC1", {"ActualRetarderPercentTorque": value})
    assert exc.value.reason == reason


def test_encode_unknown_signal_is_a_programming_error(codec):
    with pytest.raises(KeyError):
        codec.encode("ERC1", {"NoSuchSignal": 1})


def test_pgn_lookup_for_every_message(codec):
    for name in codec.names:
        assert codec.by_pgn(j1939.pgn_of(codec.message(name).frame_id)).name == name
