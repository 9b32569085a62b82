"""In-process delivery between composed nodes (intarder_ros.runtime.intra_process).

- each local subscription gets every message once, in publish order, as the form it asked for
  (CDR bytes or the object); nothing comes twice through DDS (the participant ignores its own
  endpoints); a QoS DDS would refuse is refused; a late transient-local subscription gets the history;
- a subscriber in another process gets every message published after it matched;
- bad values handed over in-process are rejected and counted exactly as through DDS;
- the spin loop stops within 1 s of SIGINT, SIGTERM and stop_requested, idle or busy.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from helpers.rosutil import domain, domains

from intarder_ros.graph.processes import container_command, node_command, ros_env

UNIT = textwrap.dedent('''
    import json, sys, time
    from intarder_ros.runtime import cdr, intra_process
    from intarder_ros.runtime.process import NodeProcess
    proc = NodeProcess(*intra_process.enable()) if sys.argv[1] == "intra" else NodeProcess()
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from intarder_ros.runtime.graph_node import ModelNode
    from intarder_ros.runtime.qos import LOOP_QOS, loop_qos
    from intarder_ros.runtime.runner import make_executor
    rclpy.init()
    a, b = ModelNode("pub_node", process=proc), ModelNode("sub_node", process=proc)
    lay = cdr.layout("/retarder/command")
    pub = a.create_publisher(JointState, "/retarder/command", loop_qos(False))  # reliable, volatile
    got = {"raw": [], "obj": [], "transient_local": []}
    b.create_subscription(JointState, "/retarder/command", lambda m: got["raw"].append(lay.stamp(m)),
                          loop_qos(False, 10), raw=True)
    b.create_subscription(JointState, "/retarder/command",
                          lambda m: got["obj"].append(m.header.stamp.nanosec // 1000), loop_qos(False, 10))
    tl = QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
    b.create_subscription(JointState, "/retarder/command", lambda m: got["transient_local"].append(1), tl, raw=True)
    hist = a.create_publisher(JointState, "/history", LOOP_QOS)  # transient local, depth 200
    ex = make_executor()
    ex.add_node(a)
    ex.add_node(b)
    mgr = proc.intra
    if mgr is not None:
        mgr.start()
    end = time.monotonic() + 5.0
    while time.monotonic() < end and pub.get_subscription_count() < 2:  # DDS: wait for the local matches
        ex.spin_once(timeout_sec=0.05)
    for i in range(1, 101):
        pub.publish(lay.encode(i * 1000, effort=(0.5, 0.0)))
        hist.publish(lay.encode(i * 1000, effort=(0.5, 0.0)))
        end = time.monotonic() + 1.0  # DDS: let it arrive (a burst would overflow the readers' depth of 10)
        while (len(got["raw"]) < i or len(got["obj"]) < i) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
    late = []
    b.create_subscription(JointState, "/history", lambda m: late.append(lay.stamp(m)), LOOP_QOS, raw=True)
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    got["late_history"] = late
    got["figures"] = mgr.figures() if mgr is not None else {}
    print(json.dumps(got), flush=True)
''')


@pytest.fixture(scope="module")
def unit_runs():
    out = {}
    for mode in ("intra", "dds"):
        r = subprocess.run([sys.executable, "-c", UNIT, mode], env=ros_env(domain()), capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 0, r.stderr[-2000:]
        out[mode] = json.loads(r.stdout.strip().splitlines()[-1])
    return out


def test_each_local_subscription_gets_every_message_once_in_order(unit_runs):
    got = unit_runs["intra"]
    stamps = [i * 1000 for i in range(1, 101)]
    assert got["raw"] == stamps  # once each (no second copy through DDS), in publish order
    assert got["obj"] == [s // 1000 for s in stamps]  # the object form, deserialized from the same bytes
    assert got["transient_local"] == []  # what DDS would not match: a transient-local reader of a volatile writer
    assert "in-process /retarder/command" in got["figures"]  # and the refusal is said on /diagnostics
    assert got["late_history"] == stamps  # a late transient-local subscription gets the kept history


def test_in_process_delivery_gives_what_dds_gives(unit_runs):
    a, b = unit_runs["intra"], unit_runs["dds"]
    for key in ("raw", "obj", "transient_local", "late_history"):
        assert a[key] == b[key], key


OUTSIDE = textwrap.dedent('''
    import json, sys, time
    import rclpy
    from sensor_msgs.msg import JointState
    from rclpy.qos import QoSProfile
    rclpy.init()
    n = rclpy.create_node("outside_listener")
    got = []
    n.create_subscription(JointState, "/retarder/command", lambda m: got.append(m.header.stamp.nanosec), QoSProfile(depth=500))
    print("listening", flush=True)
    end = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < end and len(got) < 300:  # all 300, or the window's end
        rclpy.spin_once(n, timeout_sec=0.05)
    end = time.monotonic() + 1.0  # then a second more: a message that came twice would come now
    while time.monotonic() < end:
        rclpy.spin_once(n, timeout_sec=0.05)
    print(json.dumps(got), flush=True)
''')

PUBLISHER = textwrap.dedent('''
    import sys, time
    from intarder_ros.runtime import cdr, intra_process
    from intarder_ros.runtime.process import NodeProcess
    proc = NodeProcess(*intra_process.enable())
    import rclpy
    from sensor_msgs.msg import JointState
    from intarder_ros.runtime.graph_node import ModelNode
    from intarder_ros.runtime.qos import loop_qos
    from intarder_ros.runtime.runner import make_executor
    rclpy.init()
    a = ModelNode("pub_node", process=proc)
    lay = cdr.layout("/retarder/command")
    pub = a.create_publisher(JointState, "/retarder/command", loop_qos(False))
    ex = make_executor()
    ex.add_node(a)
    proc.intra.start()
    end = time.monotonic() + 20.0
    while time.monotonic() < end and pub.outside == 0:  # counted every 50 ms by the manager's timer
        ex.spin_once(timeout_sec=0.01)
    print("matched", pub.outside, flush=True)
    for i in range(1, 301):
        pub.publish(lay.encode(i, effort=(0.5, 0.0)))
        ex.spin_once(timeout_sec=0.001)
    time.sleep(1.0)
''')


@pytest.mark.wallclock
def test_a_subscriber_outside_the_process_gets_what_is_published_after_it_matched():
    env = ros_env(domain())
    listener = subprocess.Popen([sys.executable, "-c", OUTSIDE, "15"], env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert listener.stdout.readline().strip() == "listening"
        r = subprocess.run([sys.executable, "-c", PUBLISHER], env=env, capture_output=True, text=True, timeout=60)
        assert "matched 1" in r.stdout, r.stdout + r.stderr[-2000:]
        got = json.loads(listener.communicate(timeout=30)[0].strip().splitlines()[-1])
    finally:
        if listener.poll() is None:
            listener.kill()
    assert got == list(range(1, 301))


BAD = textwrap.dedent('''
    import json, math, sys, time
    from intarder_ros.runtime import cdr, intra_process
    from intarder_ros.runtime.process import NodeProcess
    proc = NodeProcess(*intra_process.enable()) if sys.argv[1] == "intra" else NodeProcess()
    import rclpy
    from sensor_msgs.msg import JointState
    from intarder_ros.runtime.graph_node import ModelNode
    from intarder_ros.nodes.retarder_plant import RetarderPlant
    from intarder_ros.runtime.runner import make_executor
    rclpy.init(args=["x", "--ros-args", "-p", "use_sim_time:=true"])
    rp = RetarderPlant(process=proc, cli_args=["--ros-args", "-p", "join_running:=false"])
    inj = ModelNode("injector", process=proc)
    pub = inj.loop_publisher(JointState, "/retarder/command")
    vpub = inj.loop_publisher(JointState, "/vehicle/joint_states")
    ex = make_executor()
    ex.add_node(rp)
    ex.add_node(inj)
    if proc.intra is not None:
        proc.intra.start()
    end = time.monotonic() + 5.0
    while time.monotonic() < end and pub.get_subscription_count() < 1:
        ex.spin_once(timeout_sec=0.05)
    lay = cdr.layout("/retarder/command")
    # step 0 of its inputs: the retarder knows where it starts (k = 0), so the lockstep window applies
    vpub.publish(cdr.layout("/vehicle/joint_states").encode(0, position=(0, 0, 0), velocity=(10.0, 50.0, 100.0),
                                                            effort=(0, 0, 0)))
    pub.publish(lay.encode(0, effort=(0.0, 0.0)))
    wrong = JointState()
    wrong.name, wrong.effort = ["proportional_valve"], [0.5]
    wrong.header.stamp.nanosec = 4_000_000
    msgs = [lay.encode(1_000_000, effort=(0.5, 0.0)),  # good
            lay.encode(2_000_000, effort=(math.nan, 0.0)),  # NaN
            lay.encode(3_000_000, effort=(99.0, 0.0)),  # out of range
            wrong,  # a wrong layout (as an object)
            lay.encode(5_000_000, effort=(0.5, 0.5)),  # booster neither 0 nor 1
            lay.encode(900_000_000, effort=(0.5, 0.0)),  # stamped beyond the lockstep window
            lay.encode(1_000_000, effort=(0.7, 0.0))]  # a second, different message for a held stamp
    for m in msgs:
        pub.publish(m)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.01)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    held = sorted(rp.inputs.by_stamp["/retarder/command"])
    print(json.dumps({"rejected": rp.health.rejected.get("/retarder/command", 0), "held": held, "k": rp.k,
                      "reasons": rp.health.last_reason.get("/retarder/command")}), flush=True)
''')


def test_bad_values_handed_over_in_process_are_rejected_as_through_dds():
    out = {}
    for mode in ("intra", "dds"):
        r = subprocess.run([sys.executable, "-c", BAD, mode], env=ros_env(domain()), capture_output=True, text=True,
                           timeout=90)
        assert r.returncode == 0, r.stderr[-2000:]
        out[mode] = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["intra"] == out["dds"]
    assert out["intra"]["rejected"] == 6  # all but the good ones
    assert out["intra"]["held"] == [0, 1_000_000]
    assert out["intra"]["k"] == 1  # it stepped on the good step-0 inputs, and waits for the vehicle's step 1


STOPPER = textwrap.dedent('''
    import sys, time
    from intarder_ros.runtime.graph_node import ModelNode
    from intarder_ros.runtime.runner import run
    class Stopper(ModelNode):
        def __init__(self, **kw):
            super().__init__("stopper", **kw)
            self.t0 = time.monotonic()
            self.create_timer(0.05, self.check)
        def check(self):
            if time.monotonic() - self.t0 > 2.0 and not self.stop_requested:
                print("stop requested", time.monotonic(), flush=True)
                self.stop_requested = True
    sys.exit(run(Stopper))
''')


def _times_to_exit(cmds, sigs, wait_s):
    """Start every (command, environment) at once, send each its signal of `sigs` after wait_s:
    [(seconds it took to exit, process)]."""
    ps = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                           start_new_session=True) for cmd, env in cmds]
    try:
        time.sleep(wait_s)
        out = []
        for p, sig in zip(ps, sigs):
            assert p.poll() is None, p.stdout.read()
            t0 = time.monotonic()
            p.send_signal(sig)
            p.wait(timeout=10)
            out.append((time.monotonic() - t0, p))
        return out
    finally:
        for p in ps:
            if p.poll() is None:
                p.kill()


@pytest.mark.wallclock
def test_an_idle_node_and_a_container_stop_within_a_second_of_a_signal():
    # an idle node: sim time, no inputs, so nothing but its 1 s diagnostics timer ever runs
    alone = node_command("cooling_system", {"use_sim_time": True})
    box = container_command({n: ["-p", "use_sim_time:=true"] for n in ("retarder_plant", "cooling_system")})
    # each alone and composed, for SIGINT and SIGTERM: all four at once, each on a domain of its own,
    # built and idle after 8 s (four start-ups on two cores)
    doms = iter(domains(4))
    cmds = [(cmd, ros_env(next(doms))) for _ in (signal.SIGINT, signal.SIGTERM) for cmd in (alone, box)]
    ps = _times_to_exit(cmds, [signal.SIGINT, signal.SIGINT, signal.SIGTERM, signal.SIGTERM], 8.0)
    for (dt, p), what in zip(ps, ["alone, SIGINT", "composed, SIGINT", "alone, SIGTERM", "composed, SIGTERM"]):
        assert dt < 1.0, (what, dt)
        assert p.returncode == 0, (what, p.stdout.read()[-2000:])


@pytest.mark.wallclock
def test_stop_requested_ends_the_spin_at_once():
    r = subprocess.run([sys.executable, "-c", STOPPER], env=ros_env(domain()), capture_output=True, text=True,
                       timeout=60)
    t_end = time.monotonic()
    assert r.returncode == 0, r.stderr[-2000:]
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("stop requested")][-1]
    assert t_end - float(line.split()[-1]) < 1.0  # interpreter shut-down included


FLAT = textwrap.dedent('''
    import array, json, math, sys, time
    from intarder_ros.runtime import intra_process
    from intarder_ros.runtime.process import NodeProcess
    proc = NodeProcess(*intra_process.enable())
    import rclpy
    from sensor_msgs.msg import JointState, Joy
    from intarder_ros import topics
    from intarder_ros.runtime import harness_inputs
    from intarder_ros.runtime.graph_node import ModelNode
    from intarder_ros.runtime.runner import run_nodes
    from intarder_ros.runtime.wall_timer import wall_timer
    from intarder_ros.nodes.retarder_plant import RetarderPlant
    from intarder_ros.nodes.vehicle_dynamics import VehicleDynamics
    from intarder_ros.nodes.bremsomatic_controller import BremsomaticController
    from intarder_ros.nodes.cooling_system import CoolingSystem
    from intarder_ros.sim import scenario as scenario_mod
    STEPS = int(sys.argv[1])
    blocks = array.array("q", bytes(8 * (STEPS // 1000 + 200)))  # filled in place: counting allocates nothing

    class Feeder(ModelNode):
        """The harness's slots without its records: /harness/inputs for slot n once the vehicle is there."""
        def __init__(self, **kw):
            super().__init__("feeder", **kw)
            self.sc = scenario_mod.load("mountain_sine")
            self.pub = self.loop_publisher(Joy, "/harness/inputs")
            self.loop_subscription(JointState, "/vehicle/state", self.on_state, depth=10)
            wall_timer(self, 0.2, self.sample)
            self.n = 0
            self.on_state(None)

        def on_state(self, msg):
            t = -1 if msg is None else msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            while self.n * 100_000_000 <= t + 1 or self.n == 0:
                cmd = scenario_mod.command_state_at(self.sc, self.n * 0.1)
                v = {**cmd, "grade_rad": math.atan(self.sc.road.grade_pct_at(self.n * 0.1, 0.0) / 100.0),
                     "ambient_degC": self.sc.ambient_degC}
                self.pub.publish(harness_inputs.build(v, self.n * 100_000_000))
                self.n += 1

        def sample(self):
            if nodes[1].k >= STEPS:
                self.stop_requested = True

    class Vehicle(VehicleDynamics):
        """Counts the live blocks every 1000 steps, at the same points of the lockstep every run."""
        def publish(self, k, t_ns):
            super().publish(k, t_ns)
            if k % 1000 == 0 and k // 1000 < len(blocks):
                blocks[k // 1000] = sys.getallocatedblocks()

    nodes = []
    args = ["x", "--ros-args", "-p", "use_sim_time:=true", "-p", "scenario:=mountain_sine", "-p", "join_running:=false"]
    def build(cls):
        def f(**kw):
            n = cls(**kw)
            nodes.append(n)
            return n
        return f
    code = run_nodes([build(RetarderPlant), build(Vehicle), build(BremsomaticController), build(CoolingSystem),
                      Feeder], args=args, process=proc)
    print(json.dumps({"code": code, "blocks": list(blocks), "steps": nodes[1].k}), flush=True)
''')


@pytest.mark.wallclock
def test_a_composed_step_allocates_nothing_that_stays():
    """Sim time, the four model nodes and a feeder in one process with in-process delivery: after
    warm-up the number of live allocated blocks stays flat while the steps go on (no per-step growth:
    every buffer is bounded, no statistics object is made per step)."""
    r = subprocess.run([sys.executable, "-c", FLAT, "62000"], env=ros_env(domain()), capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["code"] == 0
    # after warm-up: caches made, the inputs' buffers full (4 s of a 10 Hz topic), the transient-local
    # publishers' history full (200 messages: 20 s of a 10 Hz topic)
    assert out["steps"] >= 60_000
    b = out["blocks"]  # live blocks at every 1000th step
    # the means of two 10-step stretches: the bounded buffers fill and halve (a saw of some 100 blocks).
    # One object that stayed per step would be 1000 blocks per 1000 steps; what does stay (about 5 per
    # 1000 steps on a loaded host) goes with the wall clock, not the steps: rclpy keeps a few objects of
    # the 1 Hz /diagnostics publishes and graph queries (tracemalloc: rclpy/publisher.py, node.py)
    early, late = sum(b[20:30]) / 10, sum(b[50:60]) / 10
    growth = (late - early) / 30  # blocks per 1000 steps
    assert growth < 50.0, (growth, b[20:30], b[50:60])


FOREIGN = textwrap.dedent('''
    import json, time
    from intarder_ros.runtime import cdr, intra_process, period_stats
    from intarder_ros.runtime.process import NodeProcess
    proc = NodeProcess(*intra_process.enable())
    import rclpy
    from sensor_msgs.msg import JointState
    from intarder_ros.runtime.graph_node import ModelNode
    from intarder_ros.nodes.retarder_plant import RetarderPlant
    from intarder_ros.runtime.runner import make_executor
    rclpy.init(args=["x", "--ros-args", "-p", "use_sim_time:=false"])
    rp = RetarderPlant(process=proc)
    inj = ModelNode("foreign_graph", process=proc)
    vpub = inj.loop_publisher(JointState, "/vehicle/joint_states")
    ex = make_executor()
    ex.add_node(rp)
    ex.add_node(inj)
    proc.intra.start()
    lay = cdr.layout("/vehicle/joint_states")
    def js(t):
        return lay.encode(t, position=(0, 0, 0), velocity=(10.0, 50.0, 100.0), effort=(0, 0, 0))
    now = period_stats.ros_ns(period_stats.mono_ns())
    vpub.publish(js(5_000_000_000))  # a sim-time graph's stamp (5 s since 0) on our domain
    vpub.publish(js(now))  # the pacer's step 0 and 1, a millisecond apart
    vpub.publish(js(now + 1_000_000))
    vpub.publish(js(4_000_000_000))
    for _ in range(20):
        ex.spin_once(timeout_sec=0.01)
    print(json.dumps({"rejected": rp.health.rejected.get("/vehicle/joint_states", 0), "k": rp.k,
                      "skipped": rp.skipped_steps, "reason": rp.health.last_reason.get("/vehicle/joint_states")}))
''')


@pytest.mark.wallclock
def test_real_time_refuses_stamps_far_behind_the_clock():
    """Another graph in sim time on the same ROS domain (stamps of seconds since 0) neither steps a
    follower nor counts as skipped model time."""
    r = subprocess.run([sys.executable, "-c", FOREIGN], env=ros_env(domain()), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["rejected"] == 2 and "behind the clock" in out["reason"]
    assert out["k"] == 1 and out["skipped"] == 0  # stepped once, on the real pacer's second message


def test_what_comes_from_outside_on_a_topic_written_inside_is_refused_unparsed():
    """A composed node's DDS subscription hears only writers outside the process: on a topic a composed
    node writes, each such message is a second writer's, refused and counted before the node's callback
    (which would parse it) runs; a topic nobody inside writes is taken from DDS."""
    from types import SimpleNamespace

    from intarder_ros.runtime import intra_process

    class Health:
        def __init__(self):
            self.rejected = []

        def reject(self, topic, reason):
            self.rejected.append((topic, reason))

    mgr = intra_process.Manager()
    node = SimpleNamespace(health=Health())
    got = []
    written = mgr.outside_gate(node, "/vehicle/joint_states", got.append)
    outside = mgr.outside_gate(node, "/cooling/state", got.append)
    written("before a composed node writes it")  # nothing inside writes it yet: taken
    mgr.publishers["/vehicle/joint_states"] = [object()]  # a composed vehicle_dynamics's publisher
    written("a second writer's")
    outside("from the cooling system in another process")
    assert got == ["before a composed node writes it", "from the cooling system in another process"]
    assert node.health.rejected == [("/vehicle/joint_states", "published outside the process on a topic a "
                                     "composed node writes (a second publisher?): refused")]
