"""The node graph: fidelity with the in-process engine, reproducibility, supervision, restart."""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from helpers.rosutil import MOUNTAIN_S, domain, mountain_early, node_pids, progress_s, spawn, stop

from intarder_ros.graph.plan import MODEL_NODES, GraphOptions
from intarder_ros.graph.supervisor import run_graph
from intarder_ros.sim import engine, scenario
from intarder_ros.sim.output import read_signals_csv

SHORT_S = MOUNTAIN_S  # mountain_sine's first cutback comes at about 19 s
# the restart test, on mountain_sine with the lever at 1 s (rosutil.mountain_early): cooling_system killed
# at KILL_AT_S of model time, while braking, so it resumes a hot state (before, the kill came before the
# braking, when the state was nearly the start's); the run goes past the first cutback (about 10.5 s),
# whose cap makes max_retarder_outlet_temp comparable (a run that ends before it has its maximum in its
# last row, where the graph's outlet temperature is a slot off the engine's). 25 s with the lever at 10 s before.
RESTART_RUN_S = 14.0
KILL_AT_S = 5.0


def _summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


@pytest.fixture(scope="module")
def graph_runs(mountain_runs):
    """Two sim-time runs of the shortened mountain_sine on the node graph, one process per node (shared):
    a clean one, and one under a garbage flood with a core busy (conftest.MountainRuns.flooded)."""
    code, out, _ = mountain_runs.flooded("separate")
    return [mountain_runs.get("separate_1"), (code, out)]


def test_graph_agrees_with_engine(graph_runs):
    code, out = graph_runs[0]
    assert code in (0, 1), code  # 1: the full scenario's expects do not hold for a 30 s cut
    g = _summary(out)
    sc = dataclasses.replace(scenario.load("mountain_sine"), duration_s=SHORT_S)
    e = engine.run(sc, progress=False).summary
    assert g["sim_time_s"] == pytest.approx(SHORT_S)
    assert "real_time" not in g  # lockstep never skips model time; only real-time runs report it
    assert abs(g["max_retarder_outlet_temp_degC"] - e["max_retarder_outlet_temp_degC"]) < 0.5
    assert abs(g["mean_speed_kmh"] - e["mean_speed_kmh"]) < 0.2
    assert g["cutback_first_s"] is not None and abs(g["cutback_first_s"] - e["cutback_first_s"]) < 1.0
    # same model code, same Jacobi order: the energies agree to the float32 rounding of
    # the harness's Joy axes (grade, set speeds), far inside the tolerances
    assert g["energy_retarder_driveshaft_J"] == pytest.approx(e["energy_retarder_driveshaft_J"], rel=1e-5)
    sig, units = read_signals_csv(out / "signals.csv")
    assert units["torque_ds"] == "Nm" and sig["torque_ds"].max() > 3500.0
    assert (out / "overview.png").stat().st_size > 10_000


def test_sim_time_runs_are_reproducible(graph_runs):
    """The second run is the flooded one (test_faults): reproducible to the last digit though 10 kHz of
    garbage and a busy core changed every arrival time."""
    (c1, a), (c2, b) = graph_runs
    s1, s2 = _summary(a), _summary(b)
    for k in ("max_speed_kmh", "mean_speed_kmh", "max_retarder_outlet_temp_degC", "cutback_first_s",
              "energy_retarder_driveshaft_J", "energy_into_coolant_J", "max_torque_ds_Nm"):
        assert s1[k] == pytest.approx(s2[k], rel=1e-9, abs=0.0), k
    # the second run had no plots (plots=False, `intarder graph --no-plots`): its summary and signals only
    assert not any(b.glob("*.png")) and (b / "signals.csv").is_file()


@pytest.mark.wallclock
def test_killed_node_is_named_and_graph_stops(tmp_path, capsys):
    procs = {}
    result = {}

    def go():
        # 40 s: the harness's first progress line (every duration / 20) at 2 s of model time, not 10 s
        result["code"] = run_graph("mountain_sine", tmp_path, GraphOptions(plots=False, sim_time=True, duration_s=40.0,
            domain_id=domain(), on_started=lambda g: procs.update({p.name: p for p in g.procs})))

    th = threading.Thread(target=go)
    t0 = time.monotonic()
    th.start()
    while progress_s(tmp_path / "logs" / "test_harness.log") < 2.0 and time.monotonic() - t0 < 60:
        time.sleep(0.1)  # the run under way (its first progress line; 6 s of sleep before)
    os.killpg(procs["cooling_system"].popen.pid, signal.SIGKILL)
    th.join(timeout=60)
    assert not th.is_alive(), "intarder graph hung after a node died"
    assert result["code"] == 3
    err = capsys.readouterr().err
    assert "node cooling_system died" in err
    assert all(p.popen.poll() is not None for p in procs.values())  # nothing left running


def test_restarted_cooling_rejoins_and_changes_nothing(tmp_path):
    """Kill cooling_system mid-run in sim time, start a new one: it resumes from its checkpoint."""
    dom = domain()
    sc_file = str(mountain_early(tmp_path, RESTART_RUN_S))
    ckpt = tmp_path / "cooling.ckpt"
    common = {"use_sim_time": True, "scenario": sc_file}
    logs = tmp_path / "logs"
    logs.mkdir()
    procs = {n: spawn(n, {**common, **({"checkpoint_file": str(ckpt)} if n == "cooling_system" else {})},
                      logs / f"{n}.log", dom) for n in MODEL_NODES}
    harness = spawn("test_harness", {**common, "output_dir": str(tmp_path / "out"), "duration_s": RESTART_RUN_S},
                    logs / "harness.log", dom)
    try:
        t0 = time.monotonic()  # killed while braking (lever at 1 s): a hot state to resume, unlike the start's
        while progress_s(logs / "harness.log") < KILL_AT_S and time.monotonic() - t0 < 90 and harness.poll() is None:
            time.sleep(0.05)
        assert ckpt.exists() and harness.poll() is None, (logs / "harness.log").read_text()[-2000:]
        os.killpg(procs["cooling_system"].pid, signal.SIGKILL)
        procs["cooling_system"].wait(timeout=5)
        time.sleep(1.0)
        procs["cooling_system"] = spawn("cooling_system", {**common, "checkpoint_file": str(ckpt)},
                                        logs / "cooling_system_2.log", dom)
        code = harness.wait(timeout=120)
    finally:
        stop(harness, *procs.values())
    assert code in (0, 1), "".join(f"--- {n}\n" + (logs / n).read_text()[-1500:]
                                   for n in ("harness.log", "cooling_system.log", "cooling_system_2.log"))
    assert "restarted from checkpoint" in (logs / "cooling_system_2.log").read_text()
    s = _summary(tmp_path / "out")
    e = engine.run(scenario.load(sc_file), progress=False).summary
    assert s["cutback_first_s"] is not None and e["cutback_first_s"] is not None  # past the first cutback
    assert s["max_retarder_outlet_temp_degC"] == pytest.approx(e["max_retarder_outlet_temp_degC"], rel=1e-5)
    assert s["energy_into_coolant_J"] == pytest.approx(e["energy_into_coolant_J"], rel=1e-5)
    sig, _ = read_signals_csv(tmp_path / "out" / "signals.csv")
    assert np.all(np.isfinite(sig["retarder_outlet_temp"]))


def test_without_unknown_node_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="unknown node"):
        run_graph("mountain_sine", tmp_path, GraphOptions(plots=False, without=("no_such_node",)))


def test_graph_bag_has_every_message(graph_bags):
    """`intarder graph --bag`: the recorder starts first, the run waits for it, nothing is lost (the
    composed 10 s bench step recorded for the suite, test/conftest.graph_bags)."""
    from intarder_ros.bags.reader import open_bag

    counts = {}
    b = open_bag(graph_bags["step"])
    for m in b.messages(None):
        counts[m.topic] = counts.get(m.topic, 0) + 1
    steps = 10_000  # 10 s at 1 kHz, plus the step-0 outputs
    assert counts["/vehicle/joint_states"] == steps + 1
    assert counts["/retarder/command"] == steps + 1
    assert counts["/retarder/joint_states"] >= steps + 1
    assert counts["/harness/inputs"] == 100 and counts["/clock"] == 100
    for t in ("/vehicle/state", "/retarder/state", "/cooling/state", "/controller/state", "/engine_brake/state"):
        assert counts[t] == 101, t


def test_the_recorder_composed_writes_the_bag_a_recorder_process_writes(graph_bags):
    """Issue 31: the recorder in the container (the default of a composed --bag) records what the nodes hand
    over in the process; its bag holds every message of every topic, with the same stamps and bytes, as the
    bag of a recorder in a process of its own (the same sim-time run; /diagnostics, a wall-clock topic,
    by count only). Compared decoded: a CDR writer's padding bytes are whatever its memory held."""
    import dataclasses

    from intarder_ros.bags.reader import open_bag

    def plain(v):
        if dataclasses.is_dataclass(v):
            return tuple(plain(getattr(v, f.name)) for f in dataclasses.fields(v))
        if isinstance(v, np.ndarray):
            return tuple(v.tolist())
        return tuple(plain(x) for x in v) if isinstance(v, (list, tuple)) else v

    def read(bag):
        out = {}
        with open_bag(bag) as b:
            for m in b.messages(None):
                out.setdefault(m.topic, []).append((m.timestamp_ns, plain(b.decode(m))))
        return out

    composed, process = read(graph_bags["step"]), read(graph_bags["step_process"])
    assert "bag_recorder" in (graph_bags["step"].parent / "logs" / "container.log").read_text()
    assert (graph_bags["step_process"].parent / "logs" / "bag_recorder.log").is_file()
    assert composed.keys() == process.keys() and len(composed) >= 11
    assert composed.pop("/diagnostics") and process.pop("/diagnostics")
    for topic in composed:
        assert len(composed[topic]) == len(process[topic]), topic
        assert sorted(composed[topic]) == sorted(process[topic]), topic


def test_sim_time_graph_waits_for_a_stopped_bag_recorder(tmp_path):
    """The recorder frozen (SIGSTOP) for 3 s mid-run: in sim time the harness paces the lockstep by
    the recorder's /bag_recorder/recorded_until, so the graph waits instead of running past the
    publishers' 0.2 s of history; every message is in the bag. (Without the pacing the graph ran
    on and the bag missed thousands of 1 kHz messages.)"""
    from intarder_ros.bags.reader import open_bag

    bag, out = tmp_path / "bag", tmp_path / "out"
    paused = {}

    def freeze_recorder(g):
        def run():
            rec = next(p for p in g.procs if p.name == "bag_recorder")
            log = out / "logs" / "test_harness.log"
            end = time.monotonic() + 60.0
            while time.monotonic() < end and not (log.exists() and "progress:" in log.read_text(errors="replace")):
                time.sleep(0.05)
            os.kill(rec.popen.pid, signal.SIGSTOP)
            paused["at"] = log.read_text(errors="replace").count("progress:")
            time.sleep(3.0)
            paused["during"] = log.read_text(errors="replace").count("progress:") - paused["at"]
            os.kill(rec.popen.pid, signal.SIGCONT)
        threading.Thread(target=run, daemon=True).start()

    code = run_graph("retarder_step_500rpm_20pct", out, GraphOptions(plots=False, sim_time=True, bag=str(bag), quiet=True,
        duration_s=6.0, domain_id=domain(), on_started=freeze_recorder, compose=True,  # composed: the faster lockstep
        bag_process=True))  # the recorder in a process of its own (frozen here)
    assert code == 0 and "at" in paused
    assert paused["during"] <= 1, paused  # the lockstep waited (one progress line is 0.3 s of model time)
    counts = {}
    for m in open_bag(bag).messages(None):
        counts[m.topic] = counts.get(m.topic, 0) + 1
    assert counts["/vehicle/joint_states"] == 6_001 and counts["/retarder/command"] == 6_001
    assert counts["/retarder/joint_states"] >= 6_001 and counts["/clock"] == 60


@pytest.mark.wallclock
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL])
def test_a_signal_to_the_supervisor_leaves_no_node_running(tmp_path, sig):
    """`timeout`, a closed terminal or a CI job's kill: the nodes go with the supervisor."""
    import subprocess
    import sys

    dom = domain()
    env = {**os.environ, "ROS_DOMAIN_ID": str(dom)}
    p = subprocess.Popen([sys.executable, "-m", "intarder_ros.cli", "graph", "mountain_sine", "--sim-time",
                          "--out", str(tmp_path), "--separate"], env=env, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while len(node_pids(dom)) < len(MODEL_NODES) + 1 and time.monotonic() - t0 < 60:
            time.sleep(0.2)
        running = node_pids(dom)
        assert len(running) == len(MODEL_NODES) + 1, running  # the model nodes and the harness
        p.send_signal(sig)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    t0 = time.monotonic()
    while node_pids(dom) and time.monotonic() - t0 < 15:
        time.sleep(0.2)
    assert node_pids(dom) == []
    if sig == signal.SIGKILL:
        assert p.returncode == -signal.SIGKILL
    else:
        assert p.returncode == 128 + sig, err
        assert f"{signal.Signals(sig).name}; stopping the graph" in err


def test_graph_engine_brake_follows_the_lever_stage_like_the_engine(tmp_path):
    """DAF stalk at C on the node graph: vehicle_dynamics runs the engine brake and
    bremsomatic_controller maps the stage, as the in-process engine does."""
    import yaml

    from intarder_ros.paths import config_dir

    doc = yaml.safe_load((config_dir() / "scenarios" / "descent_55t_lever_c.yaml").read_text())
    doc.update(duration_s=30.0, expect=[])
    path = tmp_path / "lever_c.yaml"
    path.write_text(yaml.safe_dump(doc))
    # composed, as `intarder graph` runs by default (the same node classes; 3x faster in sim time than one
    # process per node, which the shared mountain runs and the fault tests cover)
    code = run_graph(str(path), tmp_path / "out", GraphOptions(plots=False, sim_time=True, quiet=True, domain_id=domain(),
                                                               compose=True))
    assert code == 0
    g = _summary(tmp_path / "out")
    sc = scenario.load(path)
    e = engine.run(sc, progress=False).summary
    alone = engine.run(dataclasses.replace(sc, lever_mapping="thesis"), progress=False).summary
    # the engine brake makes a difference far larger than graph vs engine
    assert alone["mean_speed_kmh"] - e["mean_speed_kmh"] > 2.0
    assert abs(g["mean_speed_kmh"] - e["mean_speed_kmh"]) < 0.2
    assert abs(g["final_speed_kmh"] - e["final_speed_kmh"]) < 0.5
    assert g["energy_retarder_driveshaft_J"] == pytest.approx(e["energy_retarder_driveshaft_J"], rel=0.02)


def test_graph_warns_when_the_run_leaves_the_envelope(tmp_path):
    """vehicle_dynamics warns once when the vehicle passes the scenario's speed limit."""
    import yaml

    doc = {"name": "over", "duration_s": 8.0, "vehicle": {"mass_kg": 55000.0}, "initial": {"speed_kmh": 90.0},
           "road": {"grade_vs_time": {"type": "constant", "grade_pct": -6.0}}, "limits": {"max_speed_kmh": 95.0},
           "commands": [{"t_s": 0.0, "driver_speed_kmh": 90.0}]}
    path = tmp_path / "over.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert run_graph(str(path), tmp_path / "out", GraphOptions(plots=False, sim_time=True, quiet=True, domain_id=domain(),
                                                               compose=True)) == 0
    e = engine.run(scenario.load(path), progress=False).summary
    first = e["overspeed"]["vehicle"]["first_s"]
    log = (tmp_path / "out" / "logs" / "container.log").read_text()  # composed: vehicle_dynamics is in the container
    assert log.count("left the envelope") == 1
    t = float(log.split("overspeed from t = ")[1].split(" s")[0])
    assert abs(t - first) < 0.2
