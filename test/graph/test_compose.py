"""The nodes composed in one process (intarder_ros.runtime.container), and the one pacing clock.

- composed and separate sim-time runs give the same summary to the last digit,
  and composed sim time is reproducible;
- an outside process sees one message per model millisecond on the 1 kHz
  topics of a composed real-time run (the pacer publishes catch-up steps too,
  the followers step on each of its messages), and so does the bag of the same run;
- the container builds just the nodes it is asked for; `--without` leaves a
  place for an outside node;
- a killed container is named (with its nodes) and the graph exits 3; SIGINT
  stops everything within 5 s and leaves no process behind.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from helpers.rosutil import MOUNTAIN_S, WALL_KEYS, domain, node_pids, numbers, summary

from intarder_ros.graph.plan import GraphOptions
from intarder_ros.graph.processes import container_command, node_command, ros_env
from intarder_ros.graph.supervisor import run_graph
from intarder_ros.runtime import container

SHORT_S = MOUNTAIN_S  # past mountain_sine's first cutback (about 19 s)
RT_S = 12.0  # the composed real-time run the outside listeners hear (20 s before: 8 s more wall time, no more checked)






@pytest.fixture(scope="module")
def sim_runs(mountain_runs):
    """One separate and two composed sim-time runs of the shortened mountain_sine (shared); the second
    composed run is the one under a garbage flood with a core busy (conftest.MountainRuns.flooded)."""
    code, out, _ = mountain_runs.flooded("composed")
    return {"separate": mountain_runs.get("separate_1"), "composed_1": mountain_runs.get("composed_1"),
            "composed_2": (code, out)}


def test_composed_sim_time_equals_separate_exactly(sim_runs):
    sums = {k: summary(out) for k, (code, out) in sim_runs.items()}
    assert all(code in (0, 1) for code, _ in sim_runs.values())  # 1: the 400 s scenario's checks, cut at 25 s
    sep = {k: v for k, v in numbers(sums["separate"]).items() if k not in WALL_KEYS}
    comp = {k: v for k, v in numbers(sums["composed_1"]).items() if k not in WALL_KEYS}
    assert len(sep) > 20 and sep.keys() == comp.keys()
    assert sums["separate"]["cutback_first_s"] is not None  # the run reached the interesting part
    diff = {k: (sep[k], comp[k]) for k in sep if sep[k] != comp[k]}
    assert diff == {}


PINNED = Path(__file__).parent / "data" / "composed_mountain_25s_pinned.json"


def test_composed_sim_time_is_the_run_before_the_cycle(sim_runs):
    """Issue 31: the cycle thread steps the composed lockstep (and the 10 Hz vectors go as CDR bytes, the
    checkpoint in slots): the same run as before it, recorded from ea5ef65's executor-timer loop: every
    summary figure and signals.csv to the last byte."""
    pinned = json.loads(PINNED.read_text())
    out = sim_runs["composed_1"][1]
    now = {k: v for k, v in numbers(summary(out)).items() if k in pinned["summary"]}
    assert now == pinned["summary"]
    sig = (out / "signals.csv").read_bytes()
    assert (sig.count(b"\n"), hashlib.sha256(sig).hexdigest()) == (pinned["signals_csv_rows"],
                                                                   pinned["signals_csv_sha256"])


def test_composed_sim_time_is_reproducible(sim_runs):
    a = {k: v for k, v in numbers(summary(sim_runs["composed_1"][1])).items() if k not in WALL_KEYS}
    b = {k: v for k, v in numbers(summary(sim_runs["composed_2"][1])).items() if k not in WALL_KEYS}
    assert a == b
    assert (sim_runs["composed_1"][1] / "logs" / "container.log").is_file()


LISTENER = textwrap.dedent('''
    import json, os, sys, time
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from intarder_ros.bags.writer import header_stamp_ns
    out, seconds, stop_file = sys.argv[1], float(sys.argv[2]), sys.argv[3]
    rclpy.init()
    node = rclpy.create_node("outside_listener")
    stamps = {"/vehicle/joint_states": [], "/retarder/joint_states": []}
    for t in stamps:
        # reliable, volatile (the default QoS) with 2 s of history: this judges the publisher, and a
        # listener starved for longer than its history (a loaded CI host: 3.5 % lost with 0.1 s)
        # would lose messages whatever the publisher does
        node.create_subscription(JointState, t, lambda m, t=t: stamps[t].append(header_stamp_ns(m)),
                                 QoSProfile(depth=2000), raw=True)
    from rclpy.experimental import EventsExecutor
    ex = EventsExecutor()
    ex.add_node(node)
    print("listening", flush=True)
    end = time.monotonic() + seconds
    while time.monotonic() < end and rclpy.ok() and not os.path.exists(stop_file):
        ex.spin_once(timeout_sec=0.1)
    json.dump(stamps, open(out, "w"))
    node.destroy_node()
    rclpy.try_shutdown()
''')


PARAM_CLIENT = textwrap.dedent('''
    import json, os, sys, time
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    out, seconds, stop_file = sys.argv[1], float(sys.argv[2]), sys.argv[3]
    rclpy.init()
    node = rclpy.create_node("outside_param_client")
    seen = {}
    result = {}

    def on_diag(m):
        for s in m.status:
            seen.setdefault(s.name, []).append(time.monotonic())
            result.update({"loop": kv.value for kv in s.values if kv.key == "loop"})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    client = AsyncParameterClient(node, "retarder_plant")

    def spin_until(future, timeout):
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        return future.result() if future.done() else None

    end = time.monotonic() + seconds
    ready_at = None
    print("listening", flush=True)
    while time.monotonic() < end and not os.path.exists(stop_file):
        rclpy.spin_once(node, timeout_sec=0.05)
        if ready_at is None and client.services_are_ready():
            ready_at = time.monotonic()
        if "set" not in result and ready_at is not None and time.monotonic() > ready_at + 4.0:
            r = spin_until(client.set_parameters([Parameter("model.prop_valve_tau_s", value=0.041)]), 5.0)
            result["set"] = [x.successful for x in r.results] if r else None
            g = spin_until(client.get_parameters(["model.prop_valve_tau_s", "rate_hz"]), 5.0)
            result["get"] = [v.double_value for v in g.values] if g else None
    result["diagnostics"] = seen
    json.dump(result, open(out, "w"))
    node.destroy_node()
    rclpy.try_shutdown()
''')


def _listen(tmp_path, name: str, dom: int):
    return subprocess.Popen([sys.executable, "-c", LISTENER, str(tmp_path / f"{name}.json"), "90",
                             str(tmp_path / "stop")], env=ros_env(dom), stdout=subprocess.PIPE, text=True)


RECORDER_FROZEN_S = 3.0


def _freeze(proc) -> None:
    """SIGSTOP the process now, SIGCONT it RECORDER_FROZEN_S later (a thread)."""
    os.kill(proc.popen.pid, signal.SIGSTOP)

    def cont():
        time.sleep(RECORDER_FROZEN_S)
        try:
            os.kill(proc.popen.pid, signal.SIGCONT)
        except ProcessLookupError:
            pass
    threading.Thread(target=cont, daemon=True).start()


@pytest.fixture(scope="module")
def composed_real_time(tmp_path_factory):
    """One composed real-time run of bench_descent_60s (RT_S) with a bag of it, one outside listener
    from the start and one that subscribes 5 s after the graph started: (exit code, folder). The bag
    recorder (in a process of its own: --bag-process) is frozen (SIGSTOP) for RECORDER_FROZEN_S as the nodes start, so it matches their
    publishers late: slot 0 must wait for it (test_harness: wait_for_recorder)."""
    tmp_path = tmp_path_factory.mktemp("composed_real_time")
    dom = domain()
    early = _listen(tmp_path, "early", dom)
    # the parameter client from the start too: a Python process starting (rclpy's import, a second of
    # CPU) in the middle of the run starved the recorder process on 2 cores (the bag lost 54 ms once)
    params = subprocess.Popen([sys.executable, "-c", PARAM_CLIENT, str(tmp_path / "params.json"), "90",
                               str(tmp_path / "stop")], env=ros_env(dom), stdout=subprocess.PIPE, text=True)
    procs, result = {}, {}
    late = None
    try:
        assert early.stdout.readline().strip() == "listening"
        assert params.stdout.readline().strip() == "listening"
        th = threading.Thread(target=lambda: result.update(code=run_graph("bench_descent_60s", tmp_path / "run", GraphOptions(plots=False, sim_time=False,
            duration_s=RT_S, bag=str(tmp_path / "bag"), quiet=True, domain_id=dom, compose=True, bag_process=True,
            on_started=lambda g: (procs.update({p.name: p for p in g.procs}), _freeze(procs["bag_recorder"]))))))
        th.start()
        t0 = time.monotonic()
        while "container" not in procs and time.monotonic() - t0 < 30:
            time.sleep(0.1)
        time.sleep(5.0)
        late = _listen(tmp_path, "late", dom)
        th.join(timeout=180)
        (tmp_path / "stop").touch()
        for p in (early, late, params):
            p.wait(timeout=30)
    finally:
        for p in (early, late, params):
            if p is not None and p.poll() is None:
                p.kill()
    return result.get("code"), tmp_path


@pytest.mark.wallclock
def test_outside_subscribers_get_every_model_millisecond_of_a_composed_real_time_run(composed_real_time):
    """Each outside listener gets every model millisecond from the moment it matched (the container
    starts publishing on DDS for it)."""
    code, tmp_path = composed_real_time
    assert code in (0, 1), code  # bench_descent_60s's checks for 60 s: a 12 s run may miss some
    s = summary(tmp_path / "run")
    assert s["sim_time_s"] == pytest.approx(RT_S)
    # model time a node skipped (a stall past its 0.25 s catch-up on a loaded machine) is no model
    # millisecond: nothing could be published for it; the run says how much that was
    skipped = {"/vehicle/joint_states": s["real_time"]["vehicle_dynamics"]["model_time_skipped_s"],
               "/retarder/joint_states": s["real_time"]["retarder_plant"]["model_time_skipped_s"]}
    for name, least_ms in (("early", RT_S * 1000 - 4_000), ("late", RT_S * 1000 - 8_000)):
        stamps = json.loads((tmp_path / f"{name}.json").read_text())
        for topic, ts in stamps.items():
            assert len(ts) > least_ms, (name, topic, len(ts))
            ts = sorted(set(ts))
            # each listener's span: not its first second (its subscription matches each publisher then,
            # and the topics are volatile: what came before the match is not ours to judge) nor the last
            # half second (the supervisor stopping the graph after the run)
            ts = [t for t in ts if ts[0] + 1_000_000_000 <= t <= ts[-1] - 500_000_000]
            first, last = ts[0], ts[-1]
            span_ms = round((last - first) / 1e6) + 1
            model_ms = span_ms - round(skipped[topic] * 1000.0)
            distinct = len({round((t - first) / 1e6) for t in ts})
            assert distinct / model_ms >= 0.999, (name, topic, distinct, span_ms, model_ms)
            assert span_ms >= least_ms, (name, topic, span_ms)


@pytest.mark.wallclock
def test_parameters_and_diagnostics_while_the_cycle_runs(composed_real_time):
    """Issue 31: the executor thread serves the nodes while the cycle thread steps them: an outside client
    sets and reads a composed node's parameter mid-run, and every composed node's /diagnostics keeps
    coming once a second."""
    code, tmp_path = composed_real_time
    r = json.loads((tmp_path / "params.json").read_text())
    assert r["set"] == [True] and r["get"] == [pytest.approx(0.041), pytest.approx(1000.0)]
    log = (tmp_path / "run" / "logs" / "container.log").read_text()
    assert "model parameters changed: ['prop_valve_tau_s']" in log
    assert r["loop"].startswith("cycle thread intarder-cycle: vehicle_dynamics: tick"), r.get("loop")
    for name in ("retarder_plant", "vehicle_dynamics", "bremsomatic_controller", "cooling_system"):
        t = r["diagnostics"].get(f"intarder_ros: {name}", [])
        assert len(t) >= 8, (name, len(t))  # the 12 s run
        gaps = [b - a for a, b in zip(t, t[1:])]
        assert max(gaps) < 2.5 and sum(gaps) / len(gaps) == pytest.approx(1.0, abs=0.25), (name, gaps)


def test_container_builds_only_the_nodes_it_is_asked_for(tmp_path):
    fs = container.factories(["cooling_system", "retarder_plant"], [["retarder_plant", "-p rate_hz:=500.0"]])
    assert [f.node_name for f in fs] == ["cooling_system", "retarder_plant"]
    assert fs[1].keywords == {"cli_args": ["--ros-args", "-p", "rate_hz:=500.0"]}
    assert fs[0].keywords == {}
    with pytest.raises(ValueError, match="unknown node"):
        container.factories(["retarder_plant", "no_such_node"], [])
    with pytest.raises(ValueError, match="not one of --nodes"):
        container.factories(["retarder_plant"], [["cooling_system", "-p x:=1"]])
    # a real container process with two nodes: just those two appear on /diagnostics
    dom = domain()
    env = ros_env(dom)
    cmd = container_command({"retarder_plant": ["-p", "scenario:=mountain_sine"],
                             "cooling_system": ["-p", "scenario:=mountain_sine", "-p", "rate_hz:=500.0"]})
    log = open(tmp_path / "container.log", "w")
    p = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    names = set()
    try:
        names = _diagnostic_names(env, {"retarder_plant", "cooling_system"})
    finally:
        os.killpg(p.pid, signal.SIGINT)
        p.wait(timeout=10)
    assert names == {"retarder_plant", "cooling_system"}, names
    assert p.returncode == 0, (tmp_path / "container.log").read_text()[-2000:]


def test_container_start_error_names_the_node(tmp_path):
    cmd = container_command({"retarder_plant": ["-p", "pacing:=sideways"]})
    r = subprocess.run(cmd, env=ros_env(domain()), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "retarder_plant: error: pacing = 'sideways'" in r.stdout


def _diagnostic_names(env: dict, expect: set, seconds: float = 40.0, after_s: float = 3.0) -> set:
    """The node names on /diagnostics: listened to until all of `expect` have spoken (a loaded CI host took
    over 8 s for the second node of a container), then `after_s` more for any other, `seconds` at most."""
    code = textwrap.dedent(f'''
        import time, rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        rclpy.init()
        n = rclpy.create_node("probe")
        names = set()
        n.create_subscription(DiagnosticArray, "/diagnostics",
                              lambda m: names.update(s.name.split(": ", 1)[-1] for s in m.status), 50)
        end = time.monotonic() + {seconds}
        while time.monotonic() < end:
            rclpy.spin_once(n, timeout_sec=0.1)
            if names >= set({sorted(expect)!r}):
                end = min(end, time.monotonic() + {after_s})
        print(",".join(sorted(names)))
    ''')
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=seconds + 30)
    return set(filter(None, r.stdout.strip().split(",")))


def test_composed_graph_with_an_outside_controller(tmp_path):
    """--compose --without bremsomatic_controller: the controller runs as a process of its own
    (here: the package's own node, as an outside ECU emulator would), the run completes."""
    dom = domain()
    sc = "retarder_step_500rpm_20pct"
    cmd = node_command("bremsomatic_controller", {"use_sim_time": True, "scenario": sc})
    code = run_graph(sc, tmp_path, GraphOptions(plots=False, sim_time=True, quiet=True, domain_id=dom, compose=True,
        without=("bremsomatic_controller",), extra_nodes=[("outside_controller", cmd)]))
    assert code == 0, (tmp_path / "logs" / "test_harness.log").read_text()[-2000:]
    s = summary(tmp_path)
    assert s["max_torque_ds_Nm"] > 500.0  # the outside controller's command reached the composed retarder
    assert "bremsomatic_controller" not in (tmp_path / "logs" / "container.log").read_text()


@pytest.mark.wallclock
def test_killed_container_is_named_and_sigint_leaves_nothing(tmp_path, capsys):
    procs = {}
    result = {}

    def go():
        result["code"] = run_graph("mountain_sine", tmp_path / "kill", GraphOptions(plots=False, sim_time=True, duration_s=200.0,
            domain_id=domain(), compose=True, on_started=lambda g: procs.update({p.name: p for p in g.procs})))

    th = threading.Thread(target=go)
    th.start()
    t0 = time.monotonic()
    while "container" not in procs and time.monotonic() - t0 < 30:
        time.sleep(0.1)
    time.sleep(3.0)
    os.killpg(procs["container"].popen.pid, signal.SIGKILL)
    th.join(timeout=60)
    assert result.get("code") == 3
    err = capsys.readouterr().err
    assert "composed process container (retarder_plant, vehicle_dynamics, bremsomatic_controller, cooling_system) " \
           "died" in err
    assert all(p.popen.poll() is not None for p in procs.values())

    # SIGINT to the supervisor (`intarder graph`, composed by default): all gone within 5 s
    dom = domain()
    p = subprocess.Popen([sys.executable, "-m", "intarder_ros.cli", "graph", "mountain_sine", "--sim-time",
                          "--out", str(tmp_path / "int")], env={**os.environ, "ROS_DOMAIN_ID": str(dom)},
                         stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while len(node_pids(dom)) < 2 and time.monotonic() - t0 < 60:
            time.sleep(0.2)
        assert len(node_pids(dom)) == 2, node_pids(dom)  # the container and the harness
        time.sleep(2.0)
        p.send_signal(signal.SIGINT)
        t_sig = time.monotonic()
        _, err = p.communicate(timeout=30)
        stopped_s = time.monotonic() - t_sig
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert stopped_s < 5.0, stopped_s
    assert node_pids(dom) == []


@pytest.mark.wallclock
def test_real_time_bag_of_a_composed_run_has_every_model_millisecond(composed_real_time):
    """The bag recorder (volatile subscriptions in real time) gets the 1 kHz topics of a composed
    real-time run, catch-up steps included: one message per model millisecond."""
    from intarder_ros.bags.reader import open_bag
    from intarder_ros.bags.writer import header_stamp_ns

    code, tmp_path = composed_real_time  # the run the outside listeners heard
    bag = tmp_path / "bag"
    assert code in (0, 1), code  # a 12 s cut of a 60 s scenario's checks
    skipped = summary(tmp_path / "run")["real_time"]["vehicle_dynamics"]["model_time_skipped_s"]
    stamps = {"/vehicle/joint_states": set(), "/retarder/joint_states": set(), "/retarder/command": set()}
    for m in open_bag(bag).messages(list(stamps)):
        stamps[m.topic].add(header_stamp_ns(m.data))
    # from the run's first slot: the recorder, frozen as the nodes started, matched them before slot 0
    n_state = sum(1 for _ in open_bag(bag).messages(["/vehicle/state"]))
    assert n_state >= RT_S * 10, n_state
    for topic, ts in stamps.items():
        ts = sorted(ts)
        ts = [t for t in ts if ts[0] + 1_000_000_000 <= t <= ts[-1] - 500_000_000]  # as the listener test
        span_ms = round((ts[-1] - ts[0]) / 1e6) + 1
        distinct = len({round((t - ts[0]) / 1e6) for t in ts})
        assert span_ms > RT_S * 1000 - 4_000, (topic, span_ms)
        assert distinct / (span_ms - round(skipped * 1000.0)) >= 0.999, (topic, distinct, span_ms)
