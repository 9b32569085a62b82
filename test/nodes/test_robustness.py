"""NaN, inf, out-of-range and malformed messages on every input topic of every
model node: rejected, counted, logged at most once a second, reported on
/diagnostics; the node keeps running and its outputs stay finite."""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from helpers.rosutil import domains, log_lines, spawn, stop
from sensor_msgs.msg import JointState, Joy

from intarder_ros import topics
from intarder_ros.models import cooling, parameter_set
from intarder_ros.models.params import vector
from intarder_ros.runtime import harness_inputs
from intarder_ros.runtime.messages import set_stamp
from intarder_ros.runtime.qos import LOOP_QOS, loop_qos

pytestmark = pytest.mark.wallclock  # real-time nodes


def js(names, position=None, velocity=None, effort=None):
    m = JointState()
    m.name = list(names)
    m.position = [float(v) for v in (position or [])]
    m.velocity = [float(v) for v in (velocity or [])]
    m.effort = [float(v) for v in (effort or [])]
    return m


def good(topic):
    n = len
    if topic == "/vehicle/joint_states":
        return js(topics.VEHICLE_JOINTS, [0, 0, 0], [16.0, 86.0, 140.0], [0, 0, 0])
    if topic == "/retarder/command":
        return js(topics.COMMAND_JOINTS, effort=[0.5, 0.0])
    if topic == "/retarder/joint_states":
        return js(topics.RETARDER_JOINTS, velocity=[170.0, 86.0], effort=[1000.0, 2000.0])
    if topic == "/harness/inputs":
        v = {a: 0.0 for a in topics.HARNESS_AXES}
        v.update(driver_speed_mps=16.0, ambient_degC=20.0, lever_pct=33.0)
        return harness_inputs.build(v, 0)
    if topic == "/cooling/state":
        return js(topics.COOLING_STATE, list(cooling.initial_outputs(vector(parameter_set.section("cooling")), 90.0)))
    if topic == "/retarder/state":
        return js(topics.RETARDER_STATE, [0.0] * n(topics.RETARDER_STATE))
    if topic == "/vehicle/state":
        vals = [0.0] * n(topics.VEHICLE_STATE)
        vals[topics.VEHICLE_STATE.index("engine_rad_s")] = 140.0
        vals[topics.VEHICLE_STATE.index("speed_mps")] = 16.0
        return js(topics.VEHICLE_STATE, vals)
    raise KeyError(topic)


def bad_variants(topic):
    """NaN, inf, out of range, malformed layout of a good message."""
    out = []
    for value in (math.nan, math.inf, -1e9):
        m = good(topic)
        if isinstance(m, Joy):
            axes = list(m.axes)
            axes[topics.AX["grade_rad"]] = value
            m.axes = axes
        else:
            for field in ("velocity", "effort", "position"):
                vals = list(getattr(m, field))
                if vals:
                    vals = [value] * len(vals)
                    setattr(m, field, vals)
        out.append(m)
    m = good(topic)
    if isinstance(m, Joy):
        m.axes = list(m.axes)[:3]
    else:
        m.name = list(m.name)[:-1]
    out.append(m)
    return out


NODES = {
    "retarder_plant": (("/vehicle/joint_states", "/retarder/command"), "/retarder/joint_states"),
    "vehicle_dynamics": (("/retarder/joint_states", "/harness/inputs"), "/vehicle/joint_states"),
    "bremsomatic_controller": (("/vehicle/joint_states", "/cooling/state", "/harness/inputs"), "/retarder/command"),
    "cooling_system": (("/retarder/state", "/vehicle/state", "/harness/inputs"), "/cooling/state"),
}


BAD_ROUNDS = 12  # rounds of bad input, 0.2 s each: over two seconds, so "logged at most once a second" is judged


def _probe(node_name: str, folder, dom: int) -> dict:
    """Start one node on ROS domain dom, send it good and bad input for BAD_ROUNDS rounds, and return
    what it said: /diagnostics counts, its outputs, its log, whether it survived."""
    inputs, output = NODES[node_name]
    log = folder / f"{node_name}.log"
    proc = spawn(node_name, {"scenario": "mountain_sine"}, log, dom)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=dom)
    node = rclpy.create_node("robustness_probe", context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    pubs = {t: node.create_publisher(Joy if t == "/harness/inputs" else JointState, t, LOOP_QOS) for t in inputs}
    r = {"outputs": [], "diag": {}, "sent": {t: 0 for t in inputs}, "log": log}

    def on_out(m):
        r["outputs"].append(np.array(list(m.position) + list(m.velocity) + list(m.effort), dtype=float))

    def on_diag(m):
        for st in m.status:
            if st.name.endswith(node_name):
                r["diag"].update({kv.key: kv.value for kv in st.values})

    node.create_subscription(JointState, output, on_out, loop_qos(False, 100))  # the node runs in real time
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)

    def spin(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)

    try:
        t0 = time.monotonic()
        while not all(p.get_subscription_count() > 0 for p in pubs.values()) and time.monotonic() - t0 < 20:
            spin(0.1)
        # stamped with the wall clock, as the node runs in real time: an input stamped far from it is
        # refused for its stamp before it is parsed, and these must reach the NaN, range and layout checks
        for t, p in pubs.items():
            m = good(t)
            set_stamp(m, time.time_ns())
            p.publish(m)
        spin(0.5)
        t_bad = time.monotonic()
        for _ in range(BAD_ROUNDS):  # 2.4 s of bad input at 20 Hz per topic
            for t, p in pubs.items():
                # a good message each round: a following node (pacing: input) steps on it
                now = time.time_ns()
                m = good(t)
                set_stamp(m, now)
                p.publish(m)
                for m in bad_variants(t):
                    set_stamp(m, now)
                    p.publish(m)
                    r["sent"][t] += 1
            # 0.2 s a round: the node (INPUT_DEPTH 10 a topic, newest wins) takes a round's 5 messages
            # a topic before the next come, even after a catch-up burst on a loaded host (0.1 s lost 12 of 100)
            spin(0.2)
        r["bad_s"] = time.monotonic() - t_bad
        end = time.monotonic() + 10.0  # until /diagnostics (1 Hz) has counted every rejected message
        while time.monotonic() < end and any(int(r["diag"].get(f"rejected {t}", 0)) < r["sent"][t] for t in inputs):
            spin(0.1)
        spin(0.2)  # nothing more is counted than was sent
        r["alive"] = proc.poll() is None
    finally:
        node.destroy_node()
        ctx.try_shutdown()
        stop(proc)
    return r


@pytest.fixture(scope="module")
def probes(tmp_path_factory):
    """The four nodes probed two at a time, each in its own domain (one after another took 23 s of the
    wall-clock part). Not all four at once: with a core kept busy beside them, four starved nodes
    lost bad messages from their input queues (44 of 48 counted), and two did not (a node's rejection
    count must equal what was sent)."""
    folder = tmp_path_factory.mktemp("robustness")
    results, errors = {}, {}
    doms = dict(zip(NODES, domains(len(NODES))))  # all different: no probe hears another's node

    def run(names):
        for name in names:
            try:
                results[name] = _probe(name, folder, doms[name])
            except Exception as e:  # reported by the node's test
                errors[name] = e

    names = list(NODES)
    threads = [threading.Thread(target=run, args=(names[i::2],)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return results, errors


@pytest.mark.parametrize("node_name", list(NODES))
def test_bad_inputs_are_rejected_counted_and_reported(node_name, probes):
    results, errors = probes
    if node_name in errors:
        raise errors[node_name]
    r = results[node_name]
    log = r["log"]
    assert r["alive"], f"{node_name} died:\n{log.read_text()[-2000:]}"
    for t in NODES[node_name][0]:
        assert int(r["diag"].get(f"rejected {t}", 0)) == r["sent"][t], (t, r["diag"])
    assert r["outputs"], "no output seen"
    assert all(np.all(np.isfinite(o)) for o in r["outputs"])
    # logged at most once a second
    warnings = log_lines(log, "rejected input")
    assert 1 <= len(warnings) <= r["bad_s"] + 4.0, len(warnings)
