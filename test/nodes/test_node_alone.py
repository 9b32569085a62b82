"""A model node started alone, with no producers of its inputs (issue 33): its /diagnostics say WARN,
waiting, and name the inputs, in both time modes; before, it said OK with 0 steps and a rate of 0.0."""
from __future__ import annotations

import os
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from helpers.rosutil import spawn, stop

from intarder_ros.runtime.graph_node import DIAG_PREFIX, WARN

INPUTS = {  # node -> (sim time: every input it steps on, real time: those without a default)
    "retarder_plant": (("/vehicle/joint_states", "/retarder/command"), ("/vehicle/joint_states",)),
    "cooling_system": (("/retarder/state", "/vehicle/state", "/harness/inputs"), ("/retarder/state", "/vehicle/state")),
}


def first_status(name: str, timeout_s: float = 40.0):
    """The first /diagnostics status of node `name` after 2 s of its statuses (its start has settled)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("alone_listener", context=ctx)
    seen = []
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: seen.extend(s for s in m.status if s.name == DIAG_PREFIX + name), 10)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end and len(seen) < 3:
            ex.spin_once(timeout_sec=0.2)
    finally:
        node.destroy_node()
        ctx.try_shutdown()
    assert len(seen) >= 3, f"{name}: {len(seen)} /diagnostics statuses in {timeout_s} s"
    return seen[-1]


@pytest.mark.parametrize("sim_time", [True, False], ids=["sim_time", "real_time"])
@pytest.mark.parametrize("name", sorted(INPUTS))
def test_a_node_alone_says_warn_waiting_naming_its_inputs(tmp_path, name, sim_time):
    log = tmp_path / f"{name}.log"
    proc = spawn(name, {"use_sim_time": sim_time}, log, int(os.environ["ROS_DOMAIN_ID"]))
    try:
        st = first_status(name)
    finally:
        stop(proc)
    values = {kv.key: kv.value for kv in st.values}
    assert st.level == WARN and st.message.startswith("waiting for inputs: "), (st.level, st.message)
    named = st.message[len("waiting for inputs: "):].split(" (")[0].split(", ")
    assert tuple(named) == INPUTS[name][0 if sim_time else 1], st.message
    assert values["steps"] == "0"
