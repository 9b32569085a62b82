"""The garbage flood of the fault tests (test_faults, doc/faults.md): a 10 kHz stream of NaN commands
on /retarder/command, stamped over the run's own milliseconds, sent while a sim-time run steps and a
core is kept busy. The shared mountain runs (conftest.MountainRuns) make one flooded run per mode:
test_faults compares each with the clean run, and test_graph and test_compose read them as the
second run of their reproducibility checks."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

from intarder_ros.graph.plan import GraphOptions
from intarder_ros.graph.processes import ros_env
from intarder_ros.graph.supervisor import run_graph

FLOOD = textwrap.dedent('''
    import math, sys, time
    import rclpy
    from sensor_msgs.msg import JointState
    from intarder_ros.runtime.qos import LOOP_QOS  # the graph's own sim-time QoS: its nodes take these messages
    topic, seconds, rate = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    rclpy.init()
    node = rclpy.create_node("flood")
    pub = node.create_publisher(JointState, topic, LOOP_QOS)
    from rosgraph_msgs.msg import Clock
    started = []
    node.create_subscription(Clock, "/clock", lambda c: started.append(1), 10)
    m = JointState()
    m.name = ["proportional_valve", "booster_valve"]
    m.effort = [math.nan, math.nan]
    print("ready", flush=True)

    def retarder_hears_us():  # the retarder's subscription is in the graph and every listed one matched
        subs = node.get_subscriptions_info_by_topic(topic)
        return any(s.node_name == "retarder_plant" for s in subs) and pub.get_subscription_count() >= len(subs)

    # the run has started and the retarder hears us (another subscriber matched first: on a loaded
    # host the retarder matched seconds later and got only the last message of the flood)
    while not started or not retarder_hears_us():
        rclpy.spin_once(node, timeout_sec=0.01)
    t0 = time.monotonic()
    n = 0
    while time.monotonic() - t0 < seconds:
        t = (n % 12_000) * 1_000_000  # stamps over the run's own milliseconds: the stamps the lockstep needs
        m.header.stamp.sec, m.header.stamp.nanosec = t // 1_000_000_000, t % 1_000_000_000
        pub.publish(m)
        n += 1
        while time.monotonic() - t0 < n / rate and time.monotonic() - t0 < seconds:
            pass
    print(f"sent {n}", flush=True)
    end = time.monotonic() + 5.0  # the publisher stays a while: the harness looks for second publishers once a second
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()
''')


class BusyCore:
    """A busy process for the duration of a test (a loaded CI machine, made on purpose). One, not one per
    core: beside the other test worker of `scripts/test` that loads the host fully, and one per core
    starved the neighbouring tests (CI: a restarted node that did not rejoin in time)."""

    def __enter__(self):
        self.procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])]
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.kill()
            p.wait(timeout=5)


def flooded_run(folder: Path, compose: bool, duration_s: float, dom: int) -> tuple[int, int]:
    """A sim-time run of mountain_sine cut to duration_s with the flood while it steps and a core busy;
    (exit code, messages sent). Not the 12 s step: composed, it stepped in about 1.3 s and ended before
    the flood had matched (CI)."""
    flood = subprocess.Popen([sys.executable, "-c", FLOOD, "/retarder/command", "3.0", "10000"], env=ros_env(dom),
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with BusyCore():
            assert flood.stdout.readline().strip() == "ready"
            code = run_graph("mountain_sine", folder, GraphOptions(plots=False, sim_time=True, duration_s=duration_s,
                                                                   quiet=True, domain_id=dom, compose=compose))
        flood.wait(timeout=30)
        sent = int(flood.stdout.read().split("sent ")[-1])
    finally:
        if flood.poll() is None:
            flood.kill()
    return code, sent
