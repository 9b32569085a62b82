"""Faults a bench meets (issue: a stopped harness is not a pass, floods never stall the lockstep,
hung nodes and stale inputs are caught, a second publisher is noticed, absurd values are refused).

Each test drives the fault the way a hostile tester did and checks what the run says about it.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from helpers.rosutil import MOUNTAIN_S, domain, early_braking, physics, summary

from intarder_ros import topics
from intarder_ros.graph import processes
from intarder_ros.graph.plan import GraphOptions
from intarder_ros.graph.processes import node_command, ros_env
from intarder_ros.graph.supervisor import run_graph

STEP = "retarder_step_500rpm_20pct"  # 12 s, the fastest scenario with a retarder torque to compare
STEP_S = 9.0  # the clean, garbage-peer and absurd-energy runs: the step's braking (1-8 s) and its end








def _in_thread(scenario_name, out_dir, **options):
    """run_graph in a thread (options: GraphOptions's fields); returns (thread, result dict, procs dict)."""
    result, procs = {}, {}

    def go():
        result["code"] = run_graph(scenario_name, out_dir, GraphOptions(plots=False,
            on_started=lambda g: procs.update({p.name: p for p in g.procs}), **options))

    th = threading.Thread(target=go)
    th.start()
    t0 = time.monotonic()
    while "test_harness" not in procs and time.monotonic() - t0 < 30:
        time.sleep(0.1)
    return th, result, procs


def _cont(proc) -> None:
    try:
        os.kill(proc.popen.pid, signal.SIGCONT)  # the supervisor may have killed it already
    except ProcessLookupError:
        pass


def _wait_for_progress(folder: Path, word: str = "progress:", timeout: float = 60.0) -> None:
    log = folder / "logs" / "test_harness.log"
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if log.exists() and word in log.read_text(errors="replace"):
            return
        time.sleep(0.2)
    raise AssertionError(f"no '{word}' in {log}")


LONG_S = MOUNTAIN_S  # a sim-time run long enough (5-10 s wall) for an intruder to be matched and heard


@pytest.fixture(scope="module")
def clean_long(mountain_runs):
    code, out = mountain_runs.get("composed_1")  # shared with test_compose
    assert code == 0  # the checks a 25 s cut covers pass; braking_count (the second descent) is not judged
    return summary(out)


@pytest.fixture(scope="module")
def clean_step(run_once):
    out, code = run_once("clean_step", lambda out: run_graph(STEP, out, GraphOptions(
        plots=False, sim_time=True, quiet=True, duration_s=STEP_S, domain_id=domain(), compose=True)))
    assert code == 0
    return summary(out)


# --- 1. a stopped harness is not a pass ------------------------------------------------------
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_a_stopped_harness_is_never_a_pass(tmp_path, sig, capsys):
    th, result, procs = _in_thread(scenario_name="mountain_sine", out_dir=tmp_path, sim_time=True, duration_s=200.0,
                                   domain_id=domain(), compose=True)
    _wait_for_progress(tmp_path)
    os.kill(procs["test_harness"].popen.pid, sig)
    th.join(timeout=60)
    assert result["code"] == 3, result
    err = capsys.readouterr().err
    assert f"test_harness stopped by {signal.Signals(sig).name}" in err
    if sig != signal.SIGKILL:  # a killed harness writes nothing; a signalled one its partial summary
        s = summary(tmp_path)
        assert s["complete"] is False
        assert s["incomplete"]["reason"] == f"interrupted by {signal.Signals(sig).name}"
        assert 0 < s["incomplete"]["reached_s"] < 200.0


# --- 2. a flood never stalls the lockstep -------------------------------------------------------
@pytest.mark.parametrize("mode", ["composed", "separate"])
def test_a_garbage_flood_leaves_a_sim_time_run_bit_identical_under_load(mountain_runs, clean_long, mode):
    """A flooded run with a core busy (flood.py) equals the clean run to the last digit (no sim-time
    decision about a value reads the wall clock: doc/faults.md). One process per node: the flood reaches
    the retarder's checks, and what it fills must not depend on when messages came. Composed: a composed
    node refuses the flood unparsed (a second writer on a topic written inside the process:
    intra.outside_gate), and what is judged is that 10 kHz of it changes nothing. The flooded runs are
    shared (conftest.MountainRuns): test_graph and test_compose read them as the second run of their
    reproducibility checks, so a flood that changed a run "differently each time" fails those too."""
    code, out, sent = mountain_runs.flooded(mode)
    log = "container.log" if mode == "composed" else "retarder_plant.log"
    assert code in (0, 1)
    assert sent > 5_000  # a flood of thousands of messages reached the graph during the run
    s = summary(out)
    assert physics(s) == physics(clean_long)
    assert s["extra_publishers"].get("/retarder/command")  # and the second publisher was noticed
    assert "rejected input on /retarder/command" in (out / "logs" / log).read_text()


# an outside controller (the package's own, as an outside ECU emulator would be) whose command is
# NaN for the steps given: a peer that really sends garbage for some stamps
GARBAGE_CONTROLLER = textwrap.dedent('''
    import math, sys
    from intarder_ros.nodes.bremsomatic_controller import BremsomaticController
    from intarder_ros.runtime.runner import run
    BAD = {int(k) for k in sys.argv[1].split(",")}

    class GarbageController(BremsomaticController):
        def publish(self, k, t_ns):
            if k in BAD:
                self.pub_cmd.publish(self.cmd.encode(t_ns, effort=(math.nan, 0.0)))
                return
            super().publish(k, t_ns)

    sys.exit(run(GarbageController))
''')
GARBAGE_STEPS = (2_501, 4_003, 6_007, 7_501)  # while braking (1-8 s), none at a 10 Hz slot


def _garbage_peer_run(folder: Path) -> tuple[int, list[str]]:
    sc = STEP
    cmd = [sys.executable, "-c", GARBAGE_CONTROLLER, ",".join(map(str, GARBAGE_STEPS)), "--ros-args",
           *processes.ros_args("bremsomatic_controller", {"use_sim_time": True, "scenario": sc})]
    code = run_graph(sc, folder, GraphOptions(plots=False, sim_time=True, quiet=True, domain_id=domain(), compose=True,
        duration_s=STEP_S, without=("bremsomatic_controller",), extra_nodes=[("garbage_controller", cmd)]))
    held = [ln.split("stamp ")[1].split(" s")[0] for ln in (folder / "logs" / "container.log").read_text().splitlines()
            if "was rejected and its writer has moved on" in ln]
    return code, held


def test_a_peer_that_sends_garbage_for_some_stamps_does_not_stall_the_run(tmp_path, clean_step):
    """The retarder holds the command of the step before each garbage stamp, on the evidence that the
    controller has moved on; the same stamps, the same values, every time."""
    runs = [_garbage_peer_run(tmp_path / f"run{i}") for i in range(2)]
    for code, held in runs:
        assert code == 0
        assert held == [f"{k * 1e-3:.3f}" for k in GARBAGE_STEPS]  # each garbage stamp held once, logged
    a, b = (physics(summary(tmp_path / f"run{i}")) for i in range(2))
    assert a == b
    assert a["max_torque_ds_Nm"] == pytest.approx(clean_step["max_torque_ds_Nm"], rel=0.02)


# --- 3 and 4. a stall is 4 and names the node; real time notices a hung node -------------------
def test_sim_time_stall_exits_4_naming_the_node(tmp_path, capsys):
    # 40 s: the first progress line (every duration / 20) at 2 s of model time, not 10 s
    th, result, procs = _in_thread(scenario_name="mountain_sine", out_dir=tmp_path, sim_time=True, duration_s=40.0,
                                   domain_id=domain(), compose=False,
                                   node_params={"test_harness": {"stall_timeout_s": 6.0}})
    _wait_for_progress(tmp_path)
    os.kill(procs["cooling_system"].popen.pid, signal.SIGSTOP)
    try:
        th.join(timeout=90)
    finally:
        _cont(procs["cooling_system"])
    assert result["code"] == 4
    s = summary(tmp_path)
    reason = s["incomplete"]["reason"]
    assert s["complete"] is False and "cooling_system" in reason, reason
    assert not all(n in reason for n in ("vehicle_dynamics", "retarder_plant")), reason  # not every state topic


@pytest.mark.wallclock
def test_real_time_hung_node_is_named_and_ends_the_run(tmp_path):
    th, result, procs = _in_thread(scenario_name="bench_descent_60s", out_dir=tmp_path, sim_time=False,
                                   duration_s=40.0, domain_id=domain(), compose=False,
                                   node_params={"test_harness": {"hung_timeout_s": 3.0}})
    _wait_for_progress(tmp_path)
    os.kill(procs["retarder_plant"].popen.pid, signal.SIGSTOP)
    try:
        th.join(timeout=90)
    finally:
        _cont(procs["retarder_plant"])
    assert result["code"] == 4
    s = summary(tmp_path)
    assert s["complete"] is False and s["hung_nodes"] == ["retarder_plant"]
    assert s["sim_time_s"] < 30.0  # ended within seconds of the hang, not at the end of the 40 s
    vd = s["real_time"]["vehicle_dynamics"]
    print("vehicle_dynamics", vd)
    assert vd["stale_input_s"] > 0.5, vd  # its torque input went stale


@pytest.mark.wallclock
def test_real_time_hung_gateway_zeroes_the_command_and_is_named(tmp_path):
    th, result, procs = _in_thread(scenario_name=str(early_braking(tmp_path)), out_dir=tmp_path / "run",
                                   sim_time=False, domain_id=domain(), compose=False, can="virtual",
                                   node_params={"test_harness": {"hung_timeout_s": 4.0}})
    tmp_path = tmp_path / "run"
    _wait_for_progress(tmp_path, "t = 6.")  # the lever at 1 s: braking at full torque from about 2 s
    os.kill(procs["can_gateway"].popen.pid, signal.SIGSTOP)
    try:
        th.join(timeout=90)
    finally:
        _cont(procs["can_gateway"])
    assert result["code"] == 4
    s = summary(tmp_path)
    assert "can_gateway" in s["hung_nodes"]
    assert s["real_time"]["retarder_plant"]["stale_input_s"] > 1.0  # its command went stale ...
    from intarder_ros.sim.output import read_signals_csv

    sig, _ = read_signals_csv(tmp_path / "signals.csv")
    t, torque = sig["t"], sig["torque_ds"]
    assert np.nanmax(torque[(t > 4.0) & (t < 6.0)]) > 2000.0  # braking before the hang
    assert np.nanmax(torque[t > t[-1] - 1.0]) < 200.0  # ... and the safe state emptied the retarder


# --- 5. a second publisher, an ahead-stamped publisher ------------------------------------------
AHEAD = textwrap.dedent('''
    import signal, sys, time
    import rclpy
    signal.signal(signal.SIGINT, lambda *a: sys.exit(0))  # the graph's stop (a process of the run): a quiet end
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from intarder_ros.runtime.qos import LOOP_QOS
    from intarder_ros.bags.writer import header_stamp_ns
    ahead_ns = int(float(sys.argv[1]) * 1e9)
    rclpy.init()
    node = rclpy.create_node("ahead_vehicle")
    pub = node.create_publisher(JointState, "/vehicle/joint_states", LOOP_QOS)
    now = [None]
    # the graph's time: the real vehicle's newest 10 Hz state (not /vehicle/joint_states: that has our own too)
    node.create_subscription(JointState, "/vehicle/state", lambda m: now.__setitem__(0, header_stamp_ns(m)),
                             10, raw=True)
    m = JointState()
    m.name = ["vehicle", "driveshaft", "engine"]
    m.position, m.velocity, m.effort = [0.0, 0.0, 0.0], [30.0, 300.0, 250.0], [0.0, 0.0, 0.0]
    sent = 0
    end = time.monotonic() + float(sys.argv[2])
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.002)
        if now[0] is not None:
            for d in range(0, 100_000_000, 5_000_000):  # stamps over 0.1 s, ahead by ahead_ns
                t = now[0] + ahead_ns + d
                m.header.stamp.sec, m.header.stamp.nanosec = t // 10**9, t % 10**9
                pub.publish(m)
                sent += 1
            if sent == 20:
                print("publishing ahead", flush=True)
            now[0] = None
    print(f"sent {sent}", flush=True)
''')


@pytest.mark.wallclock  # the intruder stamps ahead of the graph's time as it hears it: a starved one lags
def test_ahead_stamped_publisher_changes_nothing_and_is_noticed(tmp_path, clean_long):
    dom = domain()
    # stamps from the newest vehicle state it heard to 0.1 s beyond: the composed nodes run at most
    # about 0.1 s ahead of that state, so many fall inside their 20 ms window, valid, racing the graph's
    # own vehicle for a stamp. A composed node refuses them all: on a topic written inside the process,
    # what comes on DDS is a second writer's (intra.outside_gate). Before, they were refused only when
    # stamped beyond the window, and a run that stepped faster than the intruder heard it changed (CI)
    # started by the graph, first, as a process of the run (extra_nodes): matched during the graph's start,
    # as its own nodes are. Started a second before the graph by the test, it was sometimes matched and heard
    # only after a short run (2-3 s wall on a quiet host) had ended: it then printed nothing
    ahead = ("ahead_vehicle", [sys.executable, "-c", AHEAD, "0.0", "60"])
    code = run_graph("mountain_sine", tmp_path, GraphOptions(plots=False, sim_time=True, duration_s=LONG_S, quiet=True,
        domain_id=dom, compose=True, extra_nodes=[ahead]))
    out = (tmp_path / "logs" / "ahead_vehicle.log").read_text()
    assert code in (0, 1)
    assert "Traceback" not in out
    assert "publishing ahead" in out  # it heard the graph's vehicle and published during the run
    s = summary(tmp_path)
    assert physics(s) == physics(clean_long)
    assert s["extra_publishers"]["/vehicle/joint_states"] == ["/ahead_vehicle", "/vehicle_dynamics"]
    log = (tmp_path / "logs" / "container.log").read_text()
    assert "published outside the process on a topic a composed node writes" in log


@pytest.mark.wallclock
def test_a_second_vehicle_dynamics_is_in_the_summary(tmp_path):
    cmd = node_command("vehicle_dynamics", {"use_sim_time": False, "scenario": "bench_descent_60s"}) \
        + ["-r", "__node:=vehicle_dynamics_2"]
    # 5 s of real time: the second vehicle is started first, and the harness looks for second publishers
    # once a second and once more at the end
    code = run_graph("bench_descent_60s", tmp_path, GraphOptions(plots=False, sim_time=False, duration_s=5.0, quiet=True,
        domain_id=domain(), compose=True, extra_nodes=[("second_vehicle", cmd)]))
    assert code in (0, 1)
    s = summary(tmp_path)
    assert s["extra_publishers"]["/vehicle/joint_states"] == ["/vehicle_dynamics", "/vehicle_dynamics_2"]
    assert "more than one publisher on /vehicle/joint_states" in (tmp_path / "logs" / "test_harness.log").read_text()


def test_a_node_stopped_by_sigstop_ends_on_the_first_signal_not_the_last(tmp_path):
    """stop_all continues a stopped process after its SIGINT: it ends by that SIGINT (before, it sat
    through the grace times and died by SIGKILL)."""
    g = processes.GraphRun(out_dir=tmp_path, env=dict(os.environ))
    p = g.start("sleeper", [sys.executable, "-c", "import time; print('up', flush=True); time.sleep(60)"])
    end = time.monotonic() + 30
    while "up" not in p.log.read_text() and time.monotonic() < end:
        time.sleep(0.05)
    os.kill(p.popen.pid, signal.SIGSTOP)
    end = time.monotonic() + 10
    while not processes.stopped(p.popen.pid) and time.monotonic() < end:
        time.sleep(0.02)
    assert processes.stopped(p.popen.pid)
    g.stop_all(grace_s=30.0)
    assert p.popen.returncode == -signal.SIGINT, p.popen.returncode  # not -SIGKILL
    assert not processes.stopped(p.popen.pid)


def test_the_supervisor_picks_a_domain_nobody_uses(monkeypatch):
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    monkeypatch.setattr(processes, "domains_in_use", lambda: set(range(10, 99)))
    assert processes.ros_env()["ROS_DOMAIN_ID"] == "99"
    monkeypatch.setattr(processes, "domains_in_use", lambda: set(range(0, 100)))
    with pytest.raises(ValueError, match="every ROS_DOMAIN_ID in 10..99 is in use"):
        processes.ros_env()
    # the real scan sees this test process's own environment when it has one
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(10)"], env={**os.environ})
    try:
        time.sleep(0.2)
        monkeypatch.undo()
        assert 42 in processes.domains_in_use()
    finally:
        child.kill()


# --- 6. absurd values inside the old accepted range -----------------------------------------------
ENERGY = textwrap.dedent('''
    import sys, time
    import rclpy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from intarder_ros import topics
    from intarder_ros.runtime.qos import LOOP_QOS
    first, then = (float(v) for v in sys.argv[1].split(","))  # the first value until 6 s, then the other
    rclpy.init()
    node = rclpy.create_node("energy_injector")
    pub = node.create_publisher(JointState, "/retarder/state", LOOP_QOS)
    now = [None]
    node.create_subscription(Clock, "/clock", lambda c: now.__setitem__(0, c.clock.sec * 10**9 + c.clock.nanosec), 10)
    m = JointState()
    m.name = list(topics.RETARDER_STATE)
    m.position = [0.0] * len(m.name)
    sent = 0
    end = time.monotonic() + float(sys.argv[2])
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
        if now[0] is not None and now[0] >= 2 * 10**9 and pub.get_subscription_count() > 0:
            t = now[0] + 100_000_000  # the next slot: before the retarder's own message, in a race
            m.position[topics.RETARDER_STATE.index("energy_J")] = first if now[0] < 6 * 10**9 else then
            m.header.stamp.sec, m.header.stamp.nanosec = t // 10**9, t % 10**9
            pub.publish(m)
            sent += 1
            now[0] = None
    print(f"sent {sent}", flush=True)
''')


def test_an_absurd_energy_is_refused(tmp_path, clean_step):
    """1e12 J is outside energy's physical range; 5e9 J inside it but more than a retarder delivers
    in the elapsed seconds: both refused, the coolant stays as in the clean run. One process per node:
    a composed graph refuses them unparsed, as a second writer's (test_ahead_stamped_...), and these
    must reach the cooling system's checks."""
    dom = domain()
    inj = subprocess.Popen([sys.executable, "-c", ENERGY, "1e12,5e9", "90"], env=ros_env(dom),
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        time.sleep(1.0)
        code = run_graph(STEP, tmp_path, GraphOptions(plots=False, sim_time=True, quiet=True, domain_id=dom,
                                                      duration_s=STEP_S, compose=False))
    finally:
        inj.kill()
        out = inj.communicate()[0]
    assert code in (0, 1), out
    s = summary(tmp_path)
    assert s["max_retarder_outlet_temp_degC"] == clean_step["max_retarder_outlet_temp_degC"]
    assert s["energy_into_coolant_J"] == clean_step["energy_into_coolant_J"]
    assert s["out_of_range"] == {}
    log = (tmp_path / "logs" / "cooling_system.log").read_text()
    assert "energy_J" in log and "outside its physical range" in log, log[-3000:]  # 1e12 J
    assert "more than a retarder can deliver" in log, log[-3000:]  # 5e9 J


def test_energy_check_and_physical_bounds_unit():
    from sensor_msgs.msg import JointState

    from intarder_ros.nodes.cooling_system import EnergyCheck
    from intarder_ros.runtime.messages import InputError, named_vector

    def msg(e, t_s):
        m = JointState()
        m.name = list(topics.RETARDER_STATE)
        m.position = [0.0] * len(m.name)
        m.position[topics.RETARDER_STATE.index("energy_J")] = e
        m.header.stamp.sec, m.header.stamp.nanosec = int(t_s), int(round((t_s % 1) * 1e9))
        return m

    chk = EnergyCheck(sim_time=True)
    assert chk(msg(0.0, 0.0)) == 0.0
    assert chk(msg(5e4, 0.1)) == 5e4  # 500 kW for 0.1 s
    with pytest.raises(ValueError, match="more than a retarder can deliver"):
        chk(msg(5e9, 0.2))
    assert chk(msg(1.0, 0.3)) == 1.0  # a restarted retarder counts from zero again
    with pytest.raises(InputError, match="outside its physical range"):
        named_vector(msg(1e12, 0.4), topics.RETARDER_STATE)
    m = msg(0.0, 0.5)
    m.position[topics.RETARDER_STATE.index("steering_pressure_bar")] = 1e6
    with pytest.raises(InputError, match="steering_pressure_bar"):
        named_vector(m, topics.RETARDER_STATE)


# --- 8. node parameters at start -----------------------------------------------------------------
def test_bad_node_parameter_is_one_line_exit_2(tmp_path):
    env = ros_env(domain())
    cmd = node_command("retarder_plant", {"model.prop_valve_tau_s": "fast"}, params_file=False)
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)
    out = (r.stdout + r.stderr).strip()
    assert r.returncode == 2, out
    assert "Traceback" not in out and len([ln for ln in out.splitlines() if "error" in ln]) == 1, out
    cmd = node_command("retarder_plant", {"rate_hz": 1e9}, params_file=False)
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "rate_hz" in r.stdout and "valid 1 .. 2000" in r.stdout, r.stdout + r.stderr


def test_integer_for_a_double_parameter_is_accepted(tmp_path):
    """-p model.mass_kg:=30000 (an integer) for a double: the node takes 30000.0."""
    code = run_graph(STEP, tmp_path, GraphOptions(plots=False, sim_time=True, quiet=True, domain_id=domain(), compose=True,
        node_params={"vehicle_dynamics": {"model.mass_kg": 30000}, "retarder_plant": {"rate_hz": 1000}}))
    assert code == 0, (tmp_path / "logs" / "container.log").read_text()[-2000:]


# --- 10. a rerun into an existing --out -----------------------------------------------------------
def test_graph_rerun_moves_the_previous_run_aside(tmp_path):
    (tmp_path / "summary.json").write_text('{"scenario": "an earlier run"}')
    (tmp_path / "overview.png").write_bytes(b"old")
    with pytest.raises(ValueError, match="--duration"):
        run_graph(STEP, tmp_path, GraphOptions(plots=False, duration_s=float("nan")))  # refused before anything moves
    assert (tmp_path / "summary.json").exists()
    code = run_graph(STEP, tmp_path, GraphOptions(plots=False, sim_time=True, quiet=True, domain_id=domain(), compose=True))
    assert code == 0, "".join(f"--- {f.name}\n{f.read_text(errors='replace')[-1500:]}"
                              for f in sorted((tmp_path / "logs").glob("*.log")))
    assert json.loads((tmp_path / "previous_run" / "summary.json").read_text()) == {"scenario": "an earlier run"}
    assert summary(tmp_path)["scenario"] == STEP and summary(tmp_path)["complete"] is True
    assert not (tmp_path / "overview.png").exists()  # moved aside, and this run (no plots) wrote none
