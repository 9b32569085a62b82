"""The summary's `can` record and the exit code of a --can run (no ROS): the gateway's /diagnostics values
-> silent and not-available spans, each role's receive counts, and ExitCode.CAN_LINK when the ECU's command
was missing."""
import json

import pytest

from intarder_ros.analysis import report
from intarder_ros.can.cycles import FIELDS, CycleStats, figures_text
from intarder_ros.can.rx import RX_KINDS
from intarder_ros.nodes.gateway import ecu_silence
from intarder_ros.nodes.harness.report import GatewayRate, can_missing, can_record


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


def _cycles(cycle_s, intervals):
    cs = CycleStats(cycle_s)
    t = 100.0
    cs.add(t)
    for d in intervals:
        t += d
        cs.add(t)
    return cs.figures(t)


def _values(**over):
    log = ecu_silence.SilenceLog()
    log.update(True, 10.0, "")
    log.update(False, 12.0, "not available")
    log.update(True, 12.5, "")
    v = {"role": "plant", **log.values(20.0), "plant.rx_frames": "300", "plant.rx_unknown_id": "7",
         "plant.rx ERC1": "valid=100 not_available=3 error=2 wrong_dlc=1 undecodable=0 foreign=4 late=0",
         "plant.rx HILIO": "valid=200 not_available=0 error=0 wrong_dlc=0 undecodable=0 foreign=0 late=1",
         "plant.tx_frames": "9000", "plant.cycle rx ERC1": figures_text(_cycles(0.1, [0.1] * 99 + [0.3])),
         "plant.cycle tx ETC1": figures_text(_cycles(0.01, [0.01] * 50 + [0.02]))}
    v.update(over)
    return v


def test_can_record_has_the_spans_and_the_counts_per_message():
    can = can_record(_values(), now_s=20.0, t0_s=10.0)
    assert can["ecu_unavailable_spans"] == [[2.0, 2.5]] and can["ecu_unavailable_s"] == 0.5
    assert can["ecu_silent_spans"] == [] and can["ecu_heard"]
    erc1 = can["rx"]["plant"]["ERC1"]
    assert set(erc1) == set(RX_KINDS) | set(FIELDS) and (erc1["not_available"], erc1["foreign"], erc1["wrong_dlc"]) == (3, 4, 1)
    # beside the refused counts: the cycle figures of the accepted frames (a 300 ms gap: late, 2 missing)
    assert (erc1["count"], erc1["cycle_ms"], erc1["late"], erc1["missing"], erc1["max_ms"]) == (101, 100.0, 1, 2, 300.0)
    assert erc1["p50_ms"] == pytest.approx(100.0)
    etc1 = can["tx"]["plant"]["ETC1"]
    assert (etc1["count"], etc1["late"], etc1["missing"], etc1["max_ms"]) == (52, 1, 1, 20.0)
    assert can["frames"]["plant"] == {"tx_frames": 9000, "rx_frames": 300}
    assert set(can["rx"]["plant"]["HILIO"]) == set(RX_KINDS)  # no cycle figures reported: the counts alone
    assert can["other"]["plant"]["rx_unknown_id"] == 7 and can["other"]["plant"]["rx_frames"] == 300
    assert "ecu" not in can["rx"]


def test_not_available_or_silent_voids_the_verdict_of_a_plant_run():
    can = can_record(_values(), now_s=20.0, t0_s=10.0)
    why = can_missing(can)
    assert why and "not available" in why and "silent" not in why
    assert can_missing({**can, "ecu_unavailable_spans": []}) is None
    assert "silent" in can_missing({**can, "ecu_unavailable_spans": [], "ecu_silent_spans": [[1.0, 2.0]]})
    assert can_missing({**can, "role": "both"}) is None  # --can virtual: the expect checks decide


def test_gateway_rate_over_the_run():
    """The issue's gateway: 348-864 Hz a second (median 641) against 1,000, its level OK, and the summary's
    real_time left it out: now its achieved rate over the run and the per-second spread."""
    g = GatewayRate()
    assert g.figures() is None
    steps = 0
    for i, rate in enumerate([900.0, 348.0, 641.0, 864.0, 600.0]):
        steps += int(rate)
        g.add({"steps": str(steps), "achieved rate [Hz]": f"{rate:.1f}", "target rate [Hz]": "1000"}, 10.0 + i)
    g.add({"steps": "x"}, 20.0)  # not a gateway status: left out
    f = g.figures()
    assert f["achieved_rate_hz"] == pytest.approx((348 + 641 + 864 + 600) / 4.0, abs=0.1)
    assert f["target_rate_hz"] == 1000.0 and f["window_s"] == 4.0 and f["steps"] == 348 + 641 + 864 + 600
    assert f["per_second_hz"] == {"min": 348.0, "p50": 620.5, "max": 864.0}


def test_report_has_the_can_and_real_time_sections(tmp_path):
    summary = {"scenario": "mountain_sine", "sim_time_s": 17.0, "expect": [],
               "real_time": {"retarder_plant": {"model_time_skipped_s": 0.012, "catchup_ticks": 3},
                             "can_gateway": {"achieved_rate_hz": 641.0, "target_rate_hz": 1000.0,
                                             "per_second_hz": {"min": 348.0, "p50": 641.0, "max": 864.0}}},
               "can": can_record(_values(), now_s=20.0, t0_s=10.0)}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    text = report.build(tmp_path)
    assert "## Real time" in text and "## CAN" in text
    assert "| retarder_plant | 0.012 | 3 | - | - | - | - |" in text
    assert "| can_gateway | - | - | - | 641 | 1000 | 348 / 641 / 864 |" in text
    assert "| plant | received | ERC1 | 101 | 100 | 100 | " in text and "| 1 | 2 | 5 |" in text  # refused 1 + 0 + 4
    assert "| plant | sent | ETC1 | 52 | 10 |" in text and "- plant: 9000 frames sent, 300 accepted" in text
