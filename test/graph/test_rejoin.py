"""A node started into a sim-time graph (join_running) finds its step from its consumers' history, however
late that history arrives, when something says a graph runs: a checkpoint to restart from, or a discovered
publisher of a consumer topic. With neither it starts at step 0 after CONSUMER_WAIT_S.

CI showed the failure these guard: a restarted cooling_system, slowed beside a flood test, did not see the
controller's /retarder/command within the 3 s it waited, started at step 0 and stalled the graph (exit 4)."""
import json
import subprocess
import sys
import textwrap

import pytest
from helpers.rosutil import domain, ros_env

JOIN = textwrap.dedent('''
    import json, sys, time
    import numpy as np
    import rclpy
    from sensor_msgs.msg import JointState
    from intarder_ros import topics
    from sensor_msgs.msg import Joy
    from intarder_ros.runtime import cdr, harness_inputs, loop_node
    from intarder_ros.nodes.cooling_system import CoolingSystem, write_checkpoint
    from intarder_ros.runtime.messages import make_named_vector
    from intarder_ros.runtime.graph_node import ModelNode
    from intarder_ros.runtime.runner import make_executor
    loop_node.CONSUMER_WAIT_S = 0.3  # the short wait, so that a history arriving after 1 s is "late"
    ckpt, case = sys.argv[1], sys.argv[2]
    rclpy.init(args=["x", "--ros-args", "-p", "use_sim_time:=true", "-p", "scenario:=mountain_sine"])
    if case == "checkpoint":  # the state after steps 64 and 65, as the killed instance left it
        a = CoolingSystem()
        write_checkpoint(ckpt, (65, a.x, a.y, 1.0), (64, a.x, a.y, 0.5))
        a.destroy_node()
    node = CoolingSystem(cli_args=["--ros-args", "-p", f"checkpoint_file:={ckpt}"] if case == "checkpoint" else [])
    inj = ModelNode("injector")
    ex = make_executor()
    ex.add_node(node)
    ex.add_node(inj)
    t_ns = 6_550_000_000  # the controller is at step 6550, on cooling's slot 65 (slot_resume)
    rs, vs = inj.loop_publisher(JointState, "/retarder/state"), inj.loop_publisher(JointState, "/vehicle/state")
    rs.publish(make_named_vector(topics.RETARDER_STATE, np.zeros(len(topics.RETARDER_STATE)), t_ns))
    vs.publish(make_named_vector(topics.VEHICLE_STATE, np.zeros(len(topics.VEHICLE_STATE)), t_ns))
    hs = inj.loop_publisher(Joy, "/harness/inputs")
    hs.publish(harness_inputs.build(dict(zip(topics.HARNESS_AXES, harness_inputs.default_inputs())), t_ns - 100_000_000))
    cmd = inj.loop_publisher(JointState, "/retarder/command") if case == "announced" else None
    t0 = time.monotonic()
    waiting = ""  # what /diagnostics said while the node waited
    while time.monotonic() - t0 < 8.0 and not node._resolved:
        if time.monotonic() - t0 > 1.0 and case != "fresh":  # the controller's history arrives late
            waiting = waiting or node.health.message
            cmd = cmd or inj.loop_publisher(JointState, "/retarder/command")
            cmd.publish(cdr.layout("/retarder/command").encode(t_ns, effort=(0.0, 0.0)))
        ex.spin_once(timeout_sec=0.02)
    print(json.dumps({"resolved": node._resolved, "k": node.k, "after_s": time.monotonic() - t0, "waiting": waiting,
                      "after": node.health.message}), flush=True)
''')


@pytest.mark.parametrize("case, k", [("checkpoint", 65), ("announced", 65), ("fresh", 0)])
def test_a_joining_node_waits_for_late_history_when_a_graph_runs(tmp_path, case, k):
    r = subprocess.run([sys.executable, "-c", JOIN, str(tmp_path / "cooling.ckpt"), case], env=ros_env(domain()),
                       capture_output=True, text=True, timeout=90)
    assert r.returncode == 0, r.stderr[-3000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["resolved"] and got["k"] == k, (got, r.stderr[-2000:])
    if case == "fresh":  # nothing says a graph runs: the short wait, not JOIN_WAIT_S
        assert got["after_s"] < 5.0, got
    else:  # the long wait is said on /diagnostics, and cleared once the node knows its step
        assert got["waiting"] == "joining a running graph: waiting for /retarder/command", got
        assert not got["after"].startswith("joining"), got
