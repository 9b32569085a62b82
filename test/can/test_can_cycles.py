"""Cycle figures (can.cycles): one definition for a role's sent and received messages and for
`intarder can stats LOG`; the roles' tx_frames are the frames they put on the bus."""
import json

import can
import numpy as np
import pytest
from conftest import wait_for

from intarder_ros.can import j1939
from intarder_ros.can.config import load_role_config
from intarder_ros.can.cycles import BINS_PER_CYCLE, CycleStats, parse_figures
from intarder_ros.can.dbc import load as load_codec
from intarder_ros.can.roles import EcuSide, PlantSide
from intarder_ros.can.status import CYCLE_RX_PREFIX, CYCLE_TX_PREFIX
from intarder_ros.cli import main


def expected(times, cycle_s, end_s=None):
    """The figures by their definitions (doc/can.md), from the frame times alone."""
    d = np.diff(np.asarray(times))
    due = int(np.rint((times[-1] - times[0]) / cycle_s)) + 1  # the frames on the grid from the first to the last
    if end_s is not None:  # and those due after the last that are more than 0.5 cycles overdue by the end
        due += max(0, int(np.floor((end_s - times[-1]) / cycle_s - 0.5)))
    return {"count": len(times), "p50": float(np.percentile(d, 50)), "p99": float(np.percentile(d, 99)),
            "max": float(d.max()), "late": int((d > 1.5 * cycle_s).sum()), "missing": max(0, due - len(times))}


def known_times(cycle_s, n, seed):
    """n frames at `cycle_s` with jitter, some late, two gaps (3 and 5 frames lost)."""
    rng = np.random.default_rng(seed)
    t = 1000.0 + np.arange(n) * cycle_s + rng.normal(0.0, 0.03 * cycle_s, n)
    t[40] += 0.7 * cycle_s  # late (1.7 cycles after the one before), the next one early
    keep = np.ones(n, bool)
    keep[100:103] = False  # a gap of 4 cycles: 3 missing
    keep[300:305] = False  # 6 cycles: 5 missing
    return [float(x) for x in np.sort(t[keep])]


def assert_figures(got, want, cycle_s):
    res_ms = 1e3 * cycle_s / BINS_PER_CYCLE / 2 + 2e-3  # the histogram's half bin, the log's microseconds
    assert got["count"] == want["count"]
    assert (got["late"], got["missing"]) == (want["late"], want["missing"])
    assert got["p50_ms"] == pytest.approx(1e3 * want["p50"], abs=res_ms)
    assert got["p99_ms"] == pytest.approx(1e3 * want["p99"], abs=res_ms)
    assert got["max_ms"] == pytest.approx(1e3 * want["max"], abs=2e-3)
    assert got["cycle_ms"] == pytest.approx(1e3 * cycle_s)


@pytest.mark.parametrize("cycle_s", [0.01, 0.1, 1.0])
def test_cycle_figures_of_known_frames(cycle_s):
    times = known_times(cycle_s, 600, seed=int(cycle_s * 1000))
    cs = CycleStats(cycle_s)
    late = [cs.add(t) for t in times]
    end = times[-1] + 3.2 * cycle_s  # the sender stopped: 2 more missing by the end of the record
    want = expected(times, cycle_s, end)
    assert want["late"] >= 3 and want["missing"] == 3 + 5 + 2  # the inputs hold what the test means
    assert_figures(cs.figures(end), want, cycle_s)
    assert sum(late) == want["late"]
    # a stall of 5 cycles that the sender makes up with a burst (python-can's thread tasks): late, not missing
    burst = CycleStats(cycle_s)
    for t in [0.0, 1.0, 2.0, 7.0, 7.0, 7.0, 7.0, 7.0, 8.0, 9.0]:
        burst.add(t * cycle_s)
    f = burst.figures(9.0 * cycle_s)
    assert (f["count"], f["late"], f["missing"], f["max_ms"]) == (10, 1, 0, pytest.approx(5e3 * cycle_s))
    assert burst.figures(10.6 * cycle_s)["missing"] == 1  # the next frame 1.6 cycles overdue
    empty = CycleStats(cycle_s).figures(end)
    assert (empty["count"], empty["p50_ms"], empty["max_ms"], empty["missing"]) == (0, None, None, 0)


def test_tx_frames_are_the_frames_on_the_bus(buses, roles, sniffer):
    """tx_frames used to count the one-off frames only (6 of about 9,000): now every frame a role put on
    the bus, and per message the cycle figures of what it sent and received."""
    cfg = load_role_config("plant")
    cfg.ignition_off_s = 0.0  # not switched: the ECU role here does not follow terminal 15 (test_can_ignition)
    plant, ecu = PlantSide(buses(), cfg), EcuSide(buses())
    roles.extend([plant, ecu])
    ecu.start()
    plant.start()
    plant.request_retarder_config()
    assert wait_for(lambda: len(sniffer.of(load_codec().frame_id("ERC1"))) >= 15, 5.0)
    plant.stop()
    ecu.stop()
    wait_for(lambda: False, timeout=0.2)  # the sniffer's notifier has taken the last frames
    for role in (plant, ecu):
        sas = set(role.addresses.values())
        on_bus = [m for m in sniffer.frames if not m.is_error_frame and m.arbitration_id & 0xFF in sas]
        values = role.status().values
        assert int(values["tx_frames"]) == len(on_bus) > 100
        for can_id in role.tx_plan():
            name = load_codec().by_pgn(j1939.unpack_id(can_id).pgn).name
            fig = parse_figures(values[f"{CYCLE_TX_PREFIX}{name}"])
            assert fig["count"] == len(sniffer.of(can_id)) > 0, name
    erc1 = parse_figures(plant.status().values[f"{CYCLE_RX_PREFIX}ERC1"])
    assert erc1["count"] == plant.rx_counts()["ERC1"]["valid"] >= 15 and erc1["cycle_ms"] == 100.0
    assert erc1["p50_ms"] == pytest.approx(100.0, abs=5.0)


def write_log(path, frames):
    w = can.Logger(str(path))
    for t, can_id in sorted(frames):
        w.on_message_received(can.Message(timestamp=t, arbitration_id=can_id, is_extended_id=True, data=bytes(8)))
    w.stop()


@pytest.mark.parametrize("suffix", [".asc", ".log"])
def test_can_stats_of_a_log_written_by_python_can(tmp_path, capsys, suffix):
    codec = load_codec()
    erc1, etc1, claim = codec.frame_id("ERC1"), codec.frame_id("ETC1", sa=0x03), 0x18EEFF10
    t_erc1, t_etc1 = known_times(0.1, 400, seed=1), known_times(0.01, 1000, seed=2)
    end = max(t_erc1[-1], t_etc1[-1]) + 0.5  # the last frame: an address claim 0.5 s after the others
    write_log(tmp_path / f"bus{suffix}", [(t, erc1) for t in t_erc1] + [(t, etc1) for t in t_etc1] + [(end, claim)])
    assert main(["can", "stats", str(tmp_path / f"bus{suffix}"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["frames"] == len(t_erc1) + len(t_etc1) + 1 and doc["protocol"] == {"AddressClaim": 1}
    assert_figures(doc["messages"]["ERC1@0x10"], expected(t_erc1, 0.1, end), 0.1)
    assert_figures(doc["messages"]["ETC1@0x03"], expected(t_etc1, 0.01, end), 0.01)
    assert doc["messages"]["ETC1@0x03"]["id"] == f"{etc1:#010x}"
    assert main(["can", "stats", str(tmp_path / f"bus{suffix}")]) == 0
    text = capsys.readouterr().out
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("ERC1@0x10"))
    f = doc["messages"]["ERC1@0x10"]
    assert line.split()[2:] == [str(f["count"]), "100", f"{f['p50_ms']:g}", f"{f['p99_ms']:g}", f"{f['max_ms']:g}",
                                str(f["late"]), str(f["missing"])]
    assert "late" in text and "missing" in text


@pytest.mark.parametrize("args, says", [
    (["nope.asc"], "no such log file"),
    (["bus.txt"], "python-can reads .asc, .blf"),
    (["bad.blf"], "not a readable .blf log"),
    (["bus.log", "--tolerance", "0"], "--tolerance 0: valid 0 < tolerance <= 10"),
])
def test_can_stats_bad_input_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch, args, says):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bus.txt").write_text("(1.0) can0 18F00010#00\n")
    (tmp_path / "bad.blf").write_bytes(b"garbage")
    write_log(tmp_path / "bus.log", [(1.0, 0x18F00010)])
    assert main(["can", "stats", *args]) == 2
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
