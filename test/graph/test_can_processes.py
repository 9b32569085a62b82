"""The ECU on its own side of the bus: `intarder ecu` and the plant graph in separate processes on
one bus served by python-can-remote, a listener process beside them (real time, marked slow).

- the two-process run (24 s of mountain_sine with the lever at 1 s, not 10 s): the retarder's torque at
  full demand and the first cutback (about 10.5 s) as the in-process engine has them, 0 frames outside the
  TX plan seen by the listener; then, in the same run, the ECU SIGKILLed (at 13 s): the plant's command
  goes to zero and /diagnostics says why; the ECU restarted (at 14.3 s): the plant follows it again and the
  summary records the silent span (exit 6);
- two plant runs against one ECU program (20 s each): the plant switches the ECU's terminal 15 off and on at
  its start, the ECU program starts it afresh, and the second run has the first's figures (a fresh ECU's:
  the first cutback, the braking count, the torque at full demand), judged from the ECU's power-on;
- the bus server killed: both sides name the lost bus, no traceback, the plant's command is zero,
  the ECU program and the plant run both end with 6 (CAN_LINK), the summary naming the reason;
- `intarder ecu` with a bad spec, a bad scenario or a port where no bus server answers: exit 2, one line.
Timing figures (how fast the command went to zero) are printed, not asserted; the benchmark
(`intarder bench can --processes`) writes them.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from helpers.rosutil import domains, mountain_early, progress_s

from intarder_ros.bags.reader import open_bag
from intarder_ros.can.listener import analyse
from intarder_ros.graph.plan import GraphOptions
from intarder_ros.graph.supervisor import run_graph
from intarder_ros.sim.output import read_signals_csv

pytestmark = pytest.mark.slow  # real-time graph runs across processes (each marked wallclock)
RUN_S = 24.0
FULL = (3.0, 9.0)  # lever at 1 s: full braking before the first cutback (about 10.5 s in the engine)
TOL_FULL_REL = 0.02  # mean driveshaft torque at full demand against the in-process engine
TOL_CUTBACK_S = 1.5  # the target for two processes; compared only when no time was lost
# run time of the ECU's SIGKILL and restart, on the harness's progress lines (every 220 // 20 slots = 1.1 s,
# which the test waits for): after the first cutback, while the ECU still brakes (its derated Ip is
# 0.82 A at 13 s in the engine), with 9.7 s left for the new ECU to start and brake (heard 2.9 s after its
# start in one run here, about 6 s in the runs that set the 27 s this was before; DDS discovery adds 3 s
# to a start in about half the starts, measured: benchmarks/startup_bench.py)
KILL_AT_S, RESTART_AT_S = 13.0, 14.3
SERVER_KILL_AT_S = 3.9  # run time of the bus server's SIGKILL: braking at full demand
# (the lever moved from 10 s to 1 s: the same braking, cutback, kill and restart about 9 s earlier, and
# 36 s of wall time a run before)


def start(cmd: list[str], log: Path) -> subprocess.Popen:
    fh = open(log, "w")
    p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
    fh.close()
    return p


def wait_line(log: Path, text: str, proc: subprocess.Popen | None = None, timeout: float = 90.0) -> str:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = next((ln for ln in log.read_text(errors="replace").splitlines() if text in ln), None)
        if line:
            return line
        assert proc is None or proc.poll() is None, log.read_text()
        time.sleep(0.1)
    raise AssertionError(f"no {text!r} in {log}:\n{log.read_text()[-3000:]}")


def stop(p: subprocess.Popen, sig=signal.SIGINT) -> int:
    if p.poll() is None:
        os.killpg(p.pid, sig)
        try:
            return p.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
    return p.wait()


class Bench:
    """Bus server, listener and ECU program around a plant graph run (in a thread)."""

    def __init__(self, folder: Path, run_s: float = RUN_S):
        self.dir = folder
        self.sc = mountain_early(folder, run_s)
        self.server = start([sys.executable, "-m", "intarder_ros.can.serve", "--port", "0"], folder / "serve.log")
        self.url = wait_line(folder / "serve.log", " at ws://", self.server).split(" at ", 1)[1].split()[0]
        self.spec = f"remote:{self.url}"
        self.listener = start([sys.executable, "-m", "intarder_ros.can.listener", "--can", self.spec,
                               "--log", str(folder / "bus.blf")], folder / "listener.log")
        wait_line(folder / "listener.log", "recording", self.listener)
        self.domain_ecu, self.domain_plant = domains(2)
        self.ecus: list[subprocess.Popen] = []
        self.start_ecu()
        self.out = folder / "plant"
        self.code = None

    def start_ecu(self) -> subprocess.Popen:
        log = self.dir / f"ecu{len(self.ecus)}.log"
        p = start([sys.executable, "-m", "intarder_ros.cli", "ecu", str(self.sc), "--can", self.spec,
                   "--domain-id", str(self.domain_ecu)], log)
        self.ecus.append(p)
        wait_line(log, "role ecu", p)
        return p

    def run_plant(self) -> threading.Thread:

        def go():
            self.code = run_graph(str(self.sc), self.out, GraphOptions(plots=False, sim_time=False,
                without=("bremsomatic_controller",), can=self.spec, bag=str(self.out / "bag"), domain_id=self.domain_plant,
                compose=True, quiet=True, can_log=str(self.out / "frames.log")))
        t = threading.Thread(target=go)
        t.start()
        return t

    def run_time(self) -> float:
        """The plant's run time [s] from the harness's progress lines (0 before the first)."""
        return progress_s(self.out / "logs" / "test_harness.log")

    def wait_run_time(self, plant: threading.Thread, t_s: float) -> None:
        while plant.is_alive() and self.run_time() < t_s:
            time.sleep(0.05)

    def close(self) -> None:
        for p in self.ecus + [self.listener, self.server]:
            stop(p, signal.SIGTERM if p is self.server else signal.SIGINT)

    def summary(self) -> dict:
        return json.loads((self.out / "summary.json").read_text())


def commands(bag_path: Path):
    """(header stamps [s], Ip [A]) of the plant's /retarder/command, and the can_gateway's diagnostics."""
    t, ip, diags = [], [], []
    with open_bag(bag_path) as bag:
        for m in bag.messages(["/retarder/command", "/diagnostics"]):
            msg = bag.decode(m)
            if m.topic == "/retarder/command":
                t.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
                ip.append(float(msg.effort[0]))
            else:
                diags += [(m.timestamp_ns * 1e-9, s) for s in msg.status if s.name.endswith("can_gateway")]
    return np.array(t), np.array(ip), diags


def engine_reference(sc: Path) -> dict:
    from intarder_ros.sim import engine
    from intarder_ros.sim import scenario as scenario_mod

    res = engine.run(scenario_mod.load(str(sc)))
    t, tq = res.signals["t"], res.signals["torque_ds"]
    full = (t >= FULL[0]) & (t <= FULL[1])
    return {"full_torque": float(np.mean(tq[full])), "cutback_s": res.summary["cutback_first_s"]}


@pytest.fixture(scope="module")
def two_processes(tmp_path_factory):
    """One run for the tests below: the ECU program braking through the bus until KILL_AT_S of run
    time, SIGKILLed then, and started again at RESTART_AT_S."""
    b = Bench(tmp_path_factory.mktemp("can_processes"))
    try:
        t = b.run_plant()
        b.wait_run_time(t, KILL_AT_S)
        b.killed_at = time.time()
        os.killpg(b.ecus[0].pid, signal.SIGKILL)
        b.ecus[0].wait(10)
        b.wait_run_time(t, RESTART_AT_S)
        b.start_ecu()
        t.join(RUN_S + 240.0)
    finally:
        b.close()
    return b


@pytest.mark.wallclock
def test_two_processes_brake_as_the_engine_and_keep_the_plan(two_processes):
    b = two_processes
    s = b.summary()
    spans = s["can"]["ecu_silent_spans"]
    assert b.code == 6 and spans, (b.code, s.get("incomplete"))  # 6: the ECU fell silent (its SIGKILL)
    assert s["complete"] and s["can"]["ecu_heard"] and s["can"]["bus_lost"] is None
    ref = engine_reference(b.sc)
    sig, _ = read_signals_csv(b.out / "signals.csv")
    full = (sig["t"] >= FULL[0]) & (sig["t"] <= FULL[1])
    torque = float(np.mean(sig["torque_ds"][full]))
    print(f"full-demand torque {torque:.0f} Nm (engine {ref['full_torque']:.0f}), cutback {s['cutback_first_s']} s "
          f"(engine {ref['cutback_s']}), skipped {s['real_time']}, ECU silent {s['can']['ecu_silent_spans']}")
    assert torque == pytest.approx(ref["full_torque"], rel=TOL_FULL_REL)  # the torque rise through the bus
    assert s["cutback_first_s"] is not None  # the ECU cut back, as in the engine (at ~10.5 s)
    lost = sum(v.get("model_time_skipped_s", 0.0) for v in s["real_time"].values())
    if lost == 0.0 and spans[0][0] > KILL_AT_S - 1.5:  # no time lost, the ECU silent only after its SIGKILL
        assert abs(s["cutback_first_s"] - ref["cutback_s"]) <= TOL_CUTBACK_S
    bus = analyse(b.dir / "bus.blf")  # the listener's log, read back
    assert bus["frames_outside_plan"] == 0, bus["outside_plan_ids"]
    assert all(v["frames"] > 0 for v in bus["per_id"].values()), {k: v["frames"] for k, v in bus["per_id"].items()}
    assert b.ecus[1].returncode == 0  # the restarted ECU, stopped by SIGINT: a clean end
    assert "Traceback" not in (b.dir / "ecu1.log").read_text()


@pytest.mark.wallclock
def test_ecu_killed_plant_zeroes_the_command_and_says_so(two_processes):
    b = two_processes
    t, ip, diags = commands(b.out / "bag")
    before = ip[(t > b.killed_at - 1.0) & (t < b.killed_at)]
    assert before.size and before.min() > 0.5  # braking on the ECU's command when it died
    after = t > b.killed_at
    zero_at = t[after][np.argmax(ip[after] == 0.0)]
    assert ip[after].min() == 0.0
    print(f"command zero {1e3 * (zero_at - b.killed_at):.0f} ms after the SIGKILL (the gateway's timeout: 300 ms "
          "after the last ECU frame)")
    said = [s for w, s in diags if w > b.killed_at and "forced to zero" in s.message]
    assert said and said[0].level in (2, b"\x02")  # ERROR on /diagnostics
    bus = analyse(b.dir / "bus.blf")
    assert bus["frames_outside_plan"] == 0


@pytest.mark.wallclock
def test_ecu_restarted_plant_resumes_and_summary_has_the_silent_span(two_processes):
    b = two_processes
    s = b.summary()
    assert b.code == 6 and s["complete"]  # README: 6 = the ECU on the bus fell silent during the run
    spans = s["can"]["ecu_silent_spans"]
    assert spans and spans[0][0] == pytest.approx(KILL_AT_S, abs=1.5)
    # until the new ECU was heard: after its restart, RESTART_AT_S - KILL_AT_S later (its start-up and first
    # frames take 1-3 s more; a fixed 2 s span assumed the slow end of that and failed on a quick start)
    assert spans[0][1] - spans[0][0] > RESTART_AT_S - KILL_AT_S, s["can"]
    t, ip, _ = commands(b.out / "bag")
    assert ip[t > b.killed_at + (RESTART_AT_S - KILL_AT_S) + 1.0].max() > 0.5  # braking again on its command
    # the silence in the plant's figures of the ECU's ERC1 (100 ms): about a frame missing per 100 ms of it (the
    # span starts 0.3 s after the last frame); a stall the ECU made up for is late, not missing
    erc1, silent = s["can"]["rx"]["plant"]["ERC1"], spans[0][1] - spans[0][0]
    assert erc1["late"] >= 1 and silent / 0.1 - 2 <= erc1["missing"] <= (s["can"]["ecu_silent_s"] + 1.0) / 0.1, (
        erc1, s["can"]["ecu_silent_spans"])
    assert s["can"]["tx"]["plant"]["ETC1"]["count"] > 100 * RUN_S and "can_gateway" in s["real_time"]
    # --can-log on the remote bus: each line names it (it said vcan0)
    lines = (b.out / "frames.log").read_text().splitlines()
    assert len(lines) > 1000 and {ln.split()[1] for ln in lines} == {b.spec}, lines[:2]
    assert "Traceback" not in "".join(p.read_text() for p in (b.out / "logs").glob("*.log"))


# past the first cutback (about 10.5 s in the engine, 11-13 s in these runs, later when a run begins late): the
# ECU ends run 1 braking, derated, as in the 20 s runs
TWO_RUNS_S = 20.0


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """Two plant runs, one after the other, against one ECU program (issue 33, item 2)."""
    b = Bench(tmp_path_factory.mktemp("can_two_runs"), TWO_RUNS_S)
    b.codes, b.summaries = [], []
    try:
        for n in (1, 2):
            b.out = b.dir / f"plant{n}"
            b.run_plant().join(TWO_RUNS_S + 240.0)
            b.codes.append(b.code)
            b.summaries.append(b.summary())
    finally:
        b.close()
    return b


def at_start(out: Path) -> dict:
    sig, _ = read_signals_csv(out / "signals.csv")
    full = (sig["t"] >= FULL[0]) & (sig["t"] <= FULL[1])
    return {"full_torque": float(np.mean(sig["torque_ds"][full])), "speed0": float(sig["speed"][0]),
            # at 0.5 s: the ECU's state from its first steps (a fresh EST42 reports a 0 Nm limit in its very first)
            **{k: float(sig[k][np.argmin(abs(sig["t"] - 0.5))]) for k in ("derate", "torque_limit", "ip")}}


@pytest.mark.wallclock
def test_second_run_against_the_same_ecu_program_starts_it_fresh(two_runs):
    b = two_runs
    first, second = b.summaries
    starts = [at_start(b.dir / f"plant{n}") for n in (1, 2)]
    print(f"exit {b.codes}, cutback {[s['cutback_first_s'] for s in b.summaries]}, braking "
          f"{[s['braking_count'] for s in b.summaries]}, ignition {[s['can']['ignition'] for s in b.summaries]}, "
          f"at the start {starts}, skipped {[s['real_time'] for s in b.summaries]}")
    assert b.codes[0] == b.codes[1] and first["complete"] and second["complete"]
    for s in b.summaries:  # each judged from its ECU's power-on: ignition on before the run's start, no warning
        ig = s["can"]["ignition"]
        assert ig["state"] == "on" and ig["off_s"] == 1.0 and ig["on_s"] < 0.0 and ig["warnings"] == [], ig
        assert ig["ecu_erc1_while_off"] == 0 and s["can"]["ecu_silent_spans"] == [] and s["can"]["ecu_heard"]
    # the ECU program was powered down and started afresh at each run's start (its log says so)
    ecu_log = (b.dir / "ecu0.log").read_text()
    assert ecu_log.count("on: the ECU starts afresh") == 2 and "Traceback" not in ecu_log
    # the second run starts with a fresh ECU, not with run 1's end state (derated 0.88 at 3,520 Nm, braking)
    for st in starts:
        assert st["derate"] == 1.0 and st["torque_limit"] == pytest.approx(4000.0) and st["ip"] == 0.0, st
    assert second["cutback_first_s"] is not None and second["cutback_first_s"] > 5.0
    assert second["braking_count"] == first["braking_count"]
    assert [e["passed"] for e in second["expect"]] == [e["passed"] for e in first["expect"]]
    assert starts[1]["full_torque"] == pytest.approx(starts[0]["full_torque"], rel=TOL_FULL_REL)
    # the cutback within the real-time tolerance, when neither run lost model time or began late: the harness
    # steps the plant from slot 0 while it waits for the ECU (2.5-3.5 s from terminal 15 on here), and a plant
    # graph up before it starts the run slower (58.6 km/h instead of 60 in one run, cutback 1.7 s later; no
    # cutback within 14 s in another): the same figures are then not to be expected, the fresh start still is
    lost = sum(v.get("model_time_skipped_s", 0.0) for s in b.summaries for v in s["real_time"].values())
    if lost <= 0.25 and all(abs(st["speed0"] - starts[0]["speed0"]) < 0.5 for st in starts):
        assert second["cutback_first_s"] == pytest.approx(first["cutback_first_s"], abs=TOL_CUTBACK_S)


@pytest.fixture(scope="module")
def server_killed(tmp_path_factory):
    b = Bench(tmp_path_factory.mktemp("can_server_killed"))
    try:
        t = b.run_plant()
        b.wait_run_time(t, SERVER_KILL_AT_S)
        b.killed_at = time.time()
        os.killpg(b.server.pid, signal.SIGKILL)
        b.ecu_code = b.ecus[0].wait(60)  # the ECU program ends by itself
        t.join(RUN_S + 240.0)
    finally:
        b.close()
    return b


@pytest.mark.wallclock
def test_bus_server_killed_both_sides_name_it(server_killed):
    b = server_killed
    ecu_log = (b.dir / "ecu0.log").read_text()
    assert b.ecu_code == 6 and f"CAN bus remote:{b.url} lost" in ecu_log and "Traceback" not in ecu_log
    assert b.code == 6
    s = b.summary()
    assert s["complete"] is False and s["incomplete"]["reason"].startswith("CAN bus lost: remote:" + b.url)
    assert s["can"]["bus_lost"].startswith("remote:" + b.url)
    logs = "".join(p.read_text() for p in (b.out / "logs").glob("*.log"))
    assert f"CAN bus remote:{b.url} lost" in logs and "Traceback" not in logs
    t, ip, _ = commands(b.out / "bag")
    assert ip[t > b.killed_at + 1.0].size == 0 or ip[t > b.killed_at + 1.0].max() == 0.0  # the safe state


def test_ecu_bad_input_exits_2_with_one_line(tmp_path):
    with socket.socket() as s:  # a port in use by something that is not a bus server: it never answers
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        cases = {"bad spec": ["--can", "remote:nowhere"],
                 "virtual": ["--can", "virtual"],
                 "bad scenario": ["no_such_scenario", "--can", f"remote:ws://127.0.0.1:{port}/"],
                 "port in use": ["mountain_sine", "--can", f"remote:ws://127.0.0.1:{port}/"]}
        for what, args in cases.items():
            r = subprocess.run([sys.executable, "-m", "intarder_ros.cli", "ecu", *args], capture_output=True,
                               text=True, timeout=120)
            assert r.returncode == 2, (what, r.stderr)
            lines = r.stderr.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("intarder ecu: error: "), (what, r.stderr)
            assert not r.stdout.strip(), (what, r.stdout)
