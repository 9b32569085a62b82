"""`intarder graph --can`: the closed loop through the CAN gateway, and the command line's checks.

The closed-loop tests are real time: two runs of a 17 s copy of mountain_sine
with the lever at 1 s, not 10 s (first cutback at about 11 s), one on direct topics and one
through `--can virtual`, side by side on their own ROS domains (each composed
graph takes about half a core, so two keep real time on the 2-core build
machine: the comparison below fails if either skipped model time), about
25 s of wall time (marked `slow`; they run by default and in CI). What is asserted always: both runs complete,
the full-torque driveshaft torque agrees, the CAN log holds the frames, and
the ECU cuts back at its threshold in every run that got hot enough, and the CAN run's bag (`--bag`,
the recorder composed beside the gateway) holds every frame the gateway sent and received. The
run-to-run comparison of the cutback time and of the mean torque needs both
runs to have kept real time: a node that stalls longer than its catch-up
skips model time (summary.json "real_time"), and a retarder or cooling
system that skipped time put less heat into the coolant, so its cutback
comes later by about the time skipped. With more than MAX_SKIPPED_S skipped
in either run the comparison fails, naming the figures (it used to be skipped:
a skip is for a missing capability, never for a slow machine). Both runs are
composed, as `intarder graph` starts them by default.
"""
from __future__ import annotations

import json
import random
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest
import yaml
from helpers.rosutil import domains, mountain_early

from intarder_ros.can.dbc import load as load_codec
from intarder_ros.graph.plan import CONTROLLER_CAN_REMAP, GraphOptions, can_gateway_plan
from intarder_ros.graph.supervisor import run_graph
from intarder_ros.paths import config_dir
from intarder_ros.sim.output import read_signals_csv

# The lever at 1 s (mountain_sine's is at 10 s; rosutil.mountain_early): the braking, the cutback and every window below 9 s
# earlier than in mountain_sine, and 9 s less of real time a run (the figures below were measured with
# the lever at 10 s, on the windows 9 s later)
SHORT_S = 17.0  # the latest first cutback seen is 20.6 - 9 s; the tests look up to 3 s past it
BRAKE_ON_S = 3.0  # lever at 1 s; the retarder is full about 1 s later (1.4 s in a run at 0.7 of real time)
FULL_END_S = 9.0  # before the first cutback in every run seen (10.2-11.6 s; 10.5 s in the engine)
# Measured on the 2-core build machine, direct vs --can virtual, three pairs with the real-time loop's
# catch-up (doc/can.md, "Closed loop through CAN"): mean driveshaft torque at full demand (12-18 s)
# -0.03 .. -0.04 %, over the braking window (12-40 s) -0.07 .. +0.07 %, first cutback 0.0 .. 0.2 s
# later through CAN. On a host about 3x slower (day 2, `intarder bench sim` 1,013x against 3,250x)
# the bus's lag moves the cutback 0.4-1.0 s later and the braking-window mean +0.44, +0.75, +1.22 %
# (the ECU sees the NTC later, so it derates later). The two runs side by side (26 s each, quiet host):
# -0.03 % at full demand, -0.07 % over 12-26 s, the same cutback; with the lever at 1 s (17 s each, one run):
# -0.02 % at full demand (3-9 s), -0.10 % over 3-17 s, cutback 10.9 / 10.8 s. Limits with margin for a loaded machine:
TOL_FULL_REL = 0.005
TOL_MEAN_REL = 0.02
TOL_CUTBACK_S = 1.0
# Model time a run's retarder_plant or cooling_system may have skipped (stalls longer than the loop's
# catch-up, summary.json "real_time") for the run-to-run comparison: the cutback moves later by about
# the time skipped, so this uses a quarter of TOL_CUTBACK_S and leaves the rest to the bus.
MAX_SKIPPED_S = 0.25
HEAT_NODES = ("retarder_plant", "cooling_system")
HOT_ENOUGH_K = 0.5  # a run whose retarder sensor got this far above the ECU's cutback start must cut back


def _domain() -> int:
    return random.Random(time.monotonic_ns()).randint(10, 99)


@pytest.fixture(scope="module")
def closed_loop(tmp_path_factory):
    """(direct, can) output folders: two real-time runs of the short mountain_sine."""
    base = tmp_path_factory.mktemp("can_graph")
    sc = mountain_early(base, SHORT_S)  # the first descent with its cutback (no second braking to count)
    direct, via_can = base / "direct", base / "can"
    dom_d, dom_c = domains(2)
    # composed, as `intarder graph` runs them by default (the gateway in the container with --can)
    runs = {"direct": (direct, GraphOptions(plots=False, sim_time=False, quiet=True, domain_id=dom_d, compose=True)),
            "can": (via_can, GraphOptions(plots=False, can="virtual", can_log=str(via_can / "frames.blf"), quiet=True,
                                          domain_id=dom_c, compose=True, bag=str(via_can / "bag")))}
    codes, walls = {}, {}

    def go(name):
        t0 = time.monotonic()
        codes[name] = run_graph(str(sc), runs[name][0], runs[name][1])
        walls[name] = time.monotonic() - t0

    threads = [threading.Thread(target=go, args=(name,)) for name in runs]
    for th in threads:
        th.start()
    for th in threads:
        th.join(SHORT_S + 240.0)
    print(f"\nwall time, side by side: direct {walls.get('direct', 0):.0f} s, --can virtual {walls.get('can', 0):.0f} s")
    return {name: (codes.get(name), folder) for name, (folder, _) in runs.items()}


def _run(folder: Path):
    s = json.loads((folder / "summary.json").read_text())
    sig, _ = read_signals_csv(folder / "signals.csv")
    return s, sig


def _mean_torque(sig, a, b):
    t = sig["t"]
    w = (t >= a) & (t <= b)
    return float(np.mean(sig["torque_ds"][w]))


def skipped_s(summary) -> float:
    """Model time the heat path (retarder, cooling) skipped in a real-time run [s]."""
    return max(summary["real_time"][n]["model_time_skipped_s"] for n in HEAT_NODES)


@pytest.mark.slow
@pytest.mark.wallclock  # real-time graph runs
def test_can_virtual_closed_loop_runs_and_torque_matches(closed_loop):
    for name, (code, folder) in closed_loop.items():
        assert code in (0, 1), f"{name} run: exit code {code}; logs in {folder / 'logs'}"
    (s_d, sig_d), (s_c, sig_c) = _run(closed_loop["direct"][1]), _run(closed_loop["can"][1])
    assert s_d["engine"] == s_c["engine"] == "node graph, real time"
    loop_nodes = {"vehicle_dynamics", "retarder_plant", "cooling_system", "bremsomatic_controller"}
    for s in (s_d, s_c):  # every loop node reports what it skipped and caught up during the run
        assert set(s["real_time"]) == loop_nodes | ({"can_gateway"} if s is s_c else set())
        assert all(s["real_time"][n]["model_time_skipped_s"] >= 0.0 and s["real_time"][n]["catchup_ticks"] >= 0
                   for n in loop_nodes)
    assert not s_c["nan_detected"]
    f_d, f_c = _mean_torque(sig_d, BRAKE_ON_S, FULL_END_S), _mean_torque(sig_c, BRAKE_ON_S, FULL_END_S)
    print(f"\nfull-torque {BRAKE_ON_S:.0f}-{FULL_END_S:.0f} s: direct {f_d:.0f} Nm, CAN {f_c:.0f} Nm "
          f"({100 * (f_c / f_d - 1):+.2f} %); model time skipped: direct {skipped_s(s_d):.3f} s, "
          f"CAN {skipped_s(s_c):.3f} s")
    assert f_c > 3900.0
    assert f_c == pytest.approx(f_d, rel=TOL_FULL_REL)


def _ecu_cutback_start_degC() -> float:
    doc = yaml.safe_load((config_dir() / "bremsomatic_controller.param.yaml").read_text())
    return float(doc["bremsomatic_controller"]["ros__parameters"]["model"]["cutback_start_degC"])


@pytest.mark.slow
@pytest.mark.wallclock  # real-time graph runs
def test_cutback_follows_the_ecu_temperature_through_can(closed_loop):
    """Whatever the machine's load: once the retarder sensor is hot, the ECU (behind the bus in the
    CAN run) cuts back, at its threshold. The NTC resistance crosses the bus twice (HILIO host ->
    I/O box -> ecu/cooling/state) and the derated Ip comes back through the box's HILIO."""
    start = _ecu_cutback_start_degC()
    checked = 0
    for name in ("direct", "can"):
        s, sig = _run(closed_loop[name][1])
        if np.nanmax(sig["retarder_sensor_temp"]) < start + HOT_ENOUGH_K:
            continue  # not hot enough in SHORT_S (a run that fell behind real time)
        checked += 1
        cut = s["cutback_first_s"]
        assert cut is not None, f"{name}: sensor at {np.nanmax(sig['retarder_sensor_temp']):.1f} degC, no cutback"
        at = float(sig["retarder_sensor_temp"][np.argmin(np.abs(sig["t"] - cut))])
        assert start - 0.5 <= at <= start + 1.0, f"{name}: cutback at {at:.2f} degC, threshold {start}"
        full = _mean_torque(sig, BRAKE_ON_S, FULL_END_S)
        after = sig["torque_ds"][(sig["t"] >= cut) & (sig["t"] <= cut + 3.0)]
        assert after.min() < full - 50.0, f"{name}: no torque drop after the cutback ({full:.0f} -> {after.min():.0f})"
    assert checked == 2, "a run's sensor never got hot enough for the cutback: it fell behind real time"


@pytest.mark.slow
@pytest.mark.wallclock  # real-time graph runs
def test_cutback_and_torque_match_the_direct_run(closed_loop):
    (s_d, sig_d), (s_c, sig_c) = _run(closed_loop["direct"][1]), _run(closed_loop["can"][1])
    lost = {"direct": skipped_s(s_d), "can": skipped_s(s_c)}
    # no skip for a loaded machine (a skip is for a missing capability): composed, the runs keep real time
    assert max(lost.values()) <= MAX_SKIPPED_S, (
        f"a run did not keep real time: its heat path skipped {lost['direct']:.3f} s (direct) / "
        f"{lost['can']:.3f} s (CAN) of model time, limit {MAX_SKIPPED_S} s")
    start = _ecu_cutback_start_degC()
    hot = {"direct": np.nanmax(sig_d["retarder_sensor_temp"]), "can": np.nanmax(sig_c["retarder_sensor_temp"])}
    assert min(hot.values()) >= start + HOT_ENOUGH_K, (hot, start)
    cut_d, cut_c = s_d["cutback_first_s"], s_c["cutback_first_s"]
    assert cut_d is not None and cut_c is not None, (cut_d, cut_c)
    assert BRAKE_ON_S < cut_c < SHORT_S and abs(cut_c - cut_d) <= TOL_CUTBACK_S, (cut_d, cut_c)
    m_d, m_c = _mean_torque(sig_d, BRAKE_ON_S, SHORT_S), _mean_torque(sig_c, BRAKE_ON_S, SHORT_S)
    print(f"\nmean driveshaft torque {BRAKE_ON_S:.0f}-{SHORT_S:.0f} s: direct {m_d:.0f} Nm, CAN {m_c:.0f} Nm "
          f"({100 * (m_c / m_d - 1):+.2f} %); cutback {cut_d:.1f} / {cut_c:.1f} s")
    assert m_c == pytest.approx(m_d, rel=TOL_MEAN_REL)


@pytest.mark.slow
@pytest.mark.wallclock  # real-time graph runs
def test_can_log_of_the_closed_loop(closed_loop):
    code, folder = closed_loop["can"]
    log = folder / "frames.blf"
    assert log.is_file()
    ids = {}
    for m in can.LogReader(str(log)):
        ids[m.arbitration_id] = ids.get(m.arbitration_id, 0) + 1
    codec = load_codec()
    erc1, hilio_box, etc1 = codec.frame_id("ERC1"), codec.frame_id("HILIO", sa=0xE0), codec.frame_id("ETC1", sa=0x03)
    # the run is SHORT_S plus start-up: ERC1 every 100 ms, the I/O box's HILIO and ETC1 every 10 ms
    assert ids.get(erc1, 0) >= 10 * SHORT_S and ids.get(hilio_box, 0) >= 100 * SHORT_S
    assert ids.get(etc1, 0) >= 100 * SHORT_S
    gw_log = (folder / "logs" / "container.log").read_text()  # composed: the gateway is in the container
    assert "role both" in gw_log


@pytest.mark.slow
@pytest.mark.wallclock  # real-time graph runs
def test_can_verdict_in_the_summary_and_the_report(closed_loop, capsys):
    """summary.json `can`: per message each role sent and received, the count and the cycle figures (beside
    the refused counts); `real_time` the gateway's achieved rate; `intarder report` both as sections; the
    gateway's counts against the frames its log holds, read by `intarder can stats`."""
    from intarder_ros.can.cli import role_plan
    from intarder_ros.can.cycles import FIELDS
    from intarder_ros.cli import main

    code, folder = closed_loop["can"]
    s = json.loads((folder / "summary.json").read_text())
    can_, plan = s["can"], role_plan()
    assert main(["can", "stats", str(folder / "frames.blf"), "--json"]) == 0
    logged = json.loads(capsys.readouterr().out)["messages"]
    for role in ("plant", "ecu"):
        assert set(can_["tx"][role]) == {t["message"] for t in plan[role]["tx"]}, role
        assert set(can_["rx"][role]) == {r["message"] for r in plan[role]["rx"]}, role
        for t in plan[role]["tx"]:
            f = can_["tx"][role][t["message"]]
            assert set(f) == set(FIELDS) and f["cycle_ms"] == t["period_ms"], (role, t, f)
            assert f["count"] >= SHORT_S * 1000.0 / t["period_ms"] and f["late"] >= 0 and f["missing"] >= 0, (role, f)
            assert f["p50_ms"] == pytest.approx(t["period_ms"], rel=0.2), (role, t["message"], f)
            key = next(k for k, v in logged.items() if v["id"] == t["id"])
            assert logged[key]["count"] >= f["count"], (key, logged[key], f)  # the log ran longer than the run
        assert can_["frames"][role]["tx_frames"] >= sum(f["count"] for f in can_["tx"][role].values())
    for name in ("ERC1", "HILIO"):  # what the plant reads from the ECU side, and the ECU from the plant's
        rx = can_["rx"]["plant"][name]
        assert set(rx) >= set(FIELDS) | {"valid", "wrong_dlc", "undecodable", "foreign"} and rx["count"] > 0, rx
    assert all(can_["rx"]["ecu"][m]["count"] > 0 for m in ("CCVS1", "ETC1", "EEC1", "ET1", "ETC2", "EBC1", "HILIO"))
    gw = s["real_time"]["can_gateway"]
    assert gw["target_rate_hz"] == 1000.0 and 0 < gw["achieved_rate_hz"] <= 1100.0, gw
    assert gw["per_second_hz"]["min"] <= gw["per_second_hz"]["p50"] <= gw["per_second_hz"]["max"], gw
    assert main(["report", str(folder)]) == 0
    text = (folder / "report.md").read_text()
    assert "## Real time" in text and "## CAN" in text and "| can_gateway |" in text
    assert "| plant | received | ERC1 |" in text and "| ecu | sent | HILIO |" in text


def _bag_frames(bag_path: Path):
    """{topic: [(bag time [ns], side, id, data)]} of /can/tx and /can/rx, and the (bag time [ns], Ip [A]) of
    /retarder/command, through the project's reader."""
    from intarder_ros.bags.reader import open_bag

    frames, commands = {"/can/tx": [], "/can/rx": []}, []
    with open_bag(bag_path) as bag:
        for m in bag.messages(["/can/tx", "/can/rx", "/retarder/command"]):
            msg = bag.decode(m)
            if m.topic == "/retarder/command":
                commands.append((m.timestamp_ns, float(msg.effort[0])))
                continue
            assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == m.timestamp_ns
            frames[m.topic].append((m.timestamp_ns, msg.header.frame_id, msg.id, bytes(msg.data[:msg.dlc])))
    return frames, commands


@pytest.mark.slow
@pytest.mark.wallclock  # real-time graph runs
def test_can_frames_in_the_bag(closed_loop, capsys, tmp_path):
    """--bag with --can: /can/tx holds every frame the gateway sent (its CAN log's frames, ID for ID and byte
    for byte), /can/rx what its sides received (at least what the roles counted), stamped on the bag's clock
    inside the log's span and after the cause: the plant's first braking /retarder/command follows the first
    braking HILIO it received. mcap's ROS 2 decoder reads the same frames; bag info and export show them."""
    from collections import Counter

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from intarder_ros.cli import main

    code, folder = closed_loop["can"]
    frames, commands = _bag_frames(folder / "bag")
    tx, rx = frames["/can/tx"], frames["/can/rx"]
    logged = list(can.LogReader(str(folder / "frames.blf")))
    assert Counter((r[2], r[3]) for r in tx) == Counter((m.arbitration_id, bytes(m.data)) for m in logged)
    assert Counter((r[2], r[3]) for r in rx) <= Counter((r[2], r[3]) for r in tx)  # a side hears the other's
    counted = json.loads(next(ln for ln in (folder / "logs" / "container.log").read_text().splitlines()
                              if "CAN counts: " in ln).split("CAN counts: ", 1)[1])
    assert len(rx) >= sum(side["other"]["rx_frames"] for side in counted.values()) > 1000
    first, last = logged[0].timestamp * 1e9, logged[-1].timestamp * 1e9
    assert all(first - 5e7 <= r[0] <= last + 5e7 for r in tx + rx)  # the system clock, inside the run
    hilio = load_codec().frame_id("HILIO", sa=0xE0)
    t_rx = next(r[0] for r in rx if r[1] == "plant" and r[2] == hilio
                and (load_codec().decode(r[2], r[3]).values["ProportionalValveCurrent"] or 0.0) > 0.1)
    t_cmd = next(t for t, ip in commands if ip > 0.1)
    print(f"\n{len(tx)} frames sent, {len(rx)} received; the first braking command {1e3 * (t_cmd - t_rx):.1f} ms "
          f"after the first braking HILIO")
    assert 0 <= t_cmd - t_rx <= 0.25e9
    decoded = Counter()
    with open(folder / "bag" / "bag.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(topics=["/can/tx", "/can/rx"]):
            decoded[(channel.topic, msg.id, bytes(msg.data[:msg.dlc]))] += 1
    assert decoded == Counter((t, r[2], r[3]) for t, rows in frames.items() for r in rows)
    capsys.readouterr()
    assert main(["bag", "info", str(folder / "bag"), "--json"]) == 0
    info = {t["name"]: t for t in json.loads(capsys.readouterr().out)["topics"]}
    assert info["/can/tx"]["type"] == "can_msgs/msg/Frame" and info["/can/tx"]["count"] == len(tx)
    assert info["/can/rx"]["ids"][f"0x{hilio:X}"]["rate_hz"] == pytest.approx(100.0, rel=0.1)
    assert main(["bag", "export", str(folder / "bag"), "--csv", str(tmp_path), "--topics", "/can/tx"]) == 0
    rows = (tmp_path / "can_tx.csv").read_text().splitlines()
    assert rows[0] == "time [s],header.stamp [s],id,dlc,data,flags" and len(rows) == len(tx) + 1


def test_a_bag_apart_from_the_gateway_says_it_has_no_frames(tmp_path):
    """--bag-process or --separate: the frames cannot reach the bag, and the console says so at the start."""
    from intarder_ros.graph.plan import plan_run
    from intarder_ros.graph.processes import can_bag_note

    def note(**o):
        return can_bag_note(plan_run("mountain_sine", tmp_path / "o", GraphOptions(bag=str(tmp_path / "b"), **o)))

    assert note(can="virtual", compose=True) is None  # composed: the frames are in the bag
    assert "--bag-process" in note(can="virtual", compose=True, bag_process=True)
    assert "--separate" in note(can="virtual", compose=False) and "/can/tx" in note(can="virtual", compose=False)
    assert note(compose=False) is None  # no CAN, nothing to say


def test_plan_for_virtual_and_for_a_real_ecu(tmp_path):
    both = can_gateway_plan("virtual", str(tmp_path / "f.log"), without=())
    assert both["role"] == "both" and both["expected_extra"] == []
    cmd = both["command"]
    assert "interface:=virtual" in cmd and "role:=both" in cmd and "channel:=intarder" in cmd
    assert f"can_log:={tmp_path / 'f.log'}" in cmd and "use_sim_time:=false" in cmd
    remap = both["remap"]["bremsomatic_controller"]
    assert [remap[i + 1] for i in range(0, len(remap), 2)] == [f"{a}:={b}" for a, b in CONTROLLER_CAN_REMAP.items()]
    bench = can_gateway_plan("socketcan:can0", None, without=("bremsomatic_controller",))
    assert bench["role"] == "plant" and bench["remap"] == {}
    assert "channel:=can0" in bench["command"] and "interface:=socketcan" in bench["command"]
    assert bench["expected_extra"] == ["bremsomatic_controller"]  # /controller/state from the gateway
    assert can_gateway_plan(None, None) is None


def _intarder(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "intarder_ros.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("args, message", [
    (["--can", "virtual", "--without", "bremsomatic_controller"], "needs bremsomatic_controller"),
    (["--can", "udp_multicast"], "udp_multicast"),
    (["--can-log", "x.log"], "--can-log needs --can"),
])
def test_graph_can_errors(tmp_path, args, message):
    r = _intarder("graph", "mountain_sine", "--out", str(tmp_path / "o"), *args)
    assert r.returncode == 2 and message in r.stderr, r.stderr


@pytest.mark.parametrize("spec, message", [
    ("bogus", "--can bogus: interface 'bogus' unknown here; valid: virtual, remote, socketcan"),
    ("remote:ws://127.0.0.1:1/", "cannot open CAN bus 'remote:ws://127.0.0.1:1/'"),  # nothing listens on port 1
    ("silent", "cannot open CAN bus 'remote:ws://127.0.0.1:"),  # a port that accepts and never answers
])
def test_graph_bad_can_is_refused_before_anything_starts(tmp_path, spec, message):
    """issue 33: `graph --can bogus` and an unreachable remote started the graph, then exit 3 (the container
    died); now `intarder ecu`'s check and probe: exit 2, one line, no node process, within seconds."""
    import socket

    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        if spec == "silent":
            spec = f"remote:ws://127.0.0.1:{silent.getsockname()[1]}/"
        t0 = time.monotonic()
        r = _intarder("graph", "mountain_sine", "--out", str(tmp_path / "o"), "--can", spec,
                      "--without", "bremsomatic_controller")
        took = time.monotonic() - t0
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr + r.stdout, r.stderr
    assert lines[0].startswith("intarder: error: ") and message in lines[0], lines[0]
    assert not (tmp_path / "o" / "logs").exists(), "a process was started"
    assert took < 30.0, f"{took:.1f} s: the graph was started"


def test_sim_time_with_can_prints_a_note(tmp_path):
    r = _intarder("graph", str(tmp_path / "missing.yaml"), "--sim-time", "--can", "virtual", "--out", str(tmp_path))
    assert "--can runs in real time" in r.stderr and r.returncode == 2
    r = _intarder("graph", str(tmp_path / "missing.yaml"), "--can", "virtual", "--out", str(tmp_path))
    assert "--can runs in real time" not in r.stderr


def test_can_info_and_bench_registered(tmp_path):
    r = _intarder("can", "info", "--json")
    assert r.returncode == 0, r.stderr
    plan = json.loads(r.stdout)
    assert {t["message"] for t in plan["ecu"]["tx"]} == {"ERC1", "RF", "HILIO"}
    assert plan["plant"]["nodes"]["Brakes"] == "0x0b"
    r = _intarder("bench", "can", "--out", str(tmp_path / "can.json"), "--duration", "0.5", timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "can.json").read_text())["cycle"]["frames_per_s"] > 100


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_gateway_process_stops_cleanly_and_closes_its_log(tmp_path, sig):
    import os
    import signal

    from intarder_ros.graph.processes import node_command, ros_env

    log = tmp_path / "frames.log"
    cmd = node_command("can_gateway", {"interface": "virtual", "role": "both", "can_log": str(log)})
    p = subprocess.Popen(cmd, env=ros_env(_domain()), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True)
    try:
        # behaviour, not timing: signal once the log holds 300 frames (start-up is slow under load)
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and p.poll() is None:
            if log.exists() and log.read_bytes().count(b"\n") >= 300:
                break
            time.sleep(0.2)
        assert p.poll() is None, p.stdout.read()
        os.killpg(p.pid, getattr(signal, sig))
        out, _ = p.communicate(timeout=15)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 0, out
    assert "Exception" not in out and "Traceback" not in out, out
    frames = list(can.LogReader(str(log)))
    assert len(frames) >= 300 and load_codec().frame_id("ERC1") in {m.arbitration_id for m in frames}
