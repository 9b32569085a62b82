"""The summary's `can` record and the exit code of a --can run (no ROS): the gateway's /diagnostics values
-> silent and not-available spans, each role's receive counts, and ExitCode.CAN_LINK when the ECU's command
was missing."""
from intarder_ros.can.rx import RX_KINDS
from intarder_ros.nodes.gateway import ecu_silence
from intarder_ros.nodes.harness.report import can_missing, can_record


def test_silence_log_keeps_silent_and_not_available_spans_apart():
    log = ecu_silence.SilenceLog()
    log.update(False, 1.0, "silent")  # before the ECU was heard: nothing
    log.update(True, 2.0, "")
    log.update(False, 3.0, "not available")
    log.update(False, 3.5, "not available")
    log.update(False, 4.0, "silent")  # the frames stop too: the not-available span ends, a silence begins
    log.update(True, 5.0, "")
    log.update(False, 6.0, "not available")
    v = log.values(6.5)
    assert v[ecu_silence.SPANS_KEY] == "4.000-5.000" and v[ecu_silence.SINCE_KEY] == ""
    assert v[ecu_silence.NA_SPANS_KEY] == "3.000-4.000" and v[ecu_silence.NA_SINCE_KEY] == "6.000"
    assert v[ecu_silence.TOTAL_KEY] == "1.000" and v[ecu_silence.NA_TOTAL_KEY] == "1.500"


def _values(**over):
    log = ecu_silence.SilenceLog()
    log.update(True, 10.0, "")
    log.update(False, 12.0, "not available")
    log.update(True, 12.5, "")
    v = {"role": "plant", **log.values(20.0), "plant.rx_frames": "300", "plant.rx_unknown_id": "7",
         "plant.rx ERC1": "valid=100 not_available=3 error=2 wrong_dlc=1 undecodable=0 foreign=4 late=0",
         "plant.rx HILIO": "valid=200 not_available=0 error=0 wrong_dlc=0 undecodable=0 foreign=0 late=1"}
    v.update(over)
    return v


def test_can_record_has_the_spans_and_the_counts_per_message():
    can = can_record(_values(), now_s=20.0, t0_s=10.0)
    assert can["ecu_unavailable_spans"] == [[2.0, 2.5]] and can["ecu_unavailable_s"] == 0.5
    assert can["ecu_silent_spans"] == [] and can["ecu_heard"]
    erc1 = can["rx"]["plant"]["ERC1"]
    assert set(erc1) == set(RX_KINDS) and (erc1["not_available"], erc1["foreign"], erc1["wrong_dlc"]) == (3, 4, 1)
    assert can["other"]["plant"]["rx_unknown_id"] == 7 and can["other"]["plant"]["rx_frames"] == 300
    assert "ecu" not in can["rx"]


def test_not_available_or_silent_voids_the_verdict_of_a_plant_run():
    can = can_record(_values(), now_s=20.0, t0_s=10.0)
    why = can_missing(can)
    assert why and "not available" in why and "silent" not in why
    assert can_missing({**can, "ecu_unavailable_spans": []}) is None
    assert "silent" in can_missing({**can, "ecu_unavailable_spans": [], "ecu_silent_spans": [[1.0, 2.0]]})
    assert can_missing({**can, "role": "both"}) is None  # --can virtual: the expect checks decide
