"""The fmu_node takes FMUs that are not ours: a supplier-style first-order lag built with pythonfmu's own
builder (third_party.py), with names of its own, driven through a mapping in sim time (in this process:
the node and a probe node on one executor). Its outputs, stamped step by step, are the lag's exact
response to what the probe sent, a message out of the FMU's range is rejected and counted, and the
mapping's parameters reach the FMU."""
from __future__ import annotations

import math
import time

import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from third_party import lag_fmu, lag_mapping, lag_response

from intarder_ros.nodes.fmu_node import FmuNode
from intarder_ros.runtime.messages import make_named_vector, stamp_ns
from intarder_ros.runtime.qos import loop_qos

TAU_S = 0.5
POWER_W = [0.0, 1e5, 2e5, 2e5, -5e4, 3e5, 3e5, 3e5, 1e4, 0.0]  # the engine's power, step 1 .. 10


def test_a_supplier_fmu_driven_through_a_mapping_steps_in_the_lockstep(ros_context, tmp_path):
    fmu = lag_fmu(tmp_path / "supplier")
    node = FmuNode(context=ros_context, cli_args=["--ros-args", "-r", "__node:=supplier_lag"], parameter_overrides=[
        Parameter("use_sim_time", value=True), Parameter("mapping", value=str(lag_mapping(tmp_path / "lag.yaml", fmu, TAU_S)))])
    probe = rclpy.create_node("lag_probe", context=ros_context)
    ex = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    got: dict[int, float] = {}
    try:
        assert node.get_name() == "supplier_lag" and node.fmu.md.modelName == "SupplierLag"
        pub = probe.create_publisher(JointState, "/vehicle/state", loop_qos(True))
        probe.create_subscription(JointState, "/supplier/lag_state",
                                  lambda m: got.setdefault(stamp_ns(m), m.position[0]), loop_qos(True, 100))
        ex.add_node(node)
        ex.add_node(probe)
        _spin(ex, lambda: 0 in got)  # the initial output, step 0
        for k, p in enumerate(POWER_W, start=1):
            pub.publish(make_named_vector(("engine_power_W", "speed_mps"), (p, 10.0), k * 100_000_000))
            if k == 4:  # a NaN for the next stamp: the node rejects it, the FMU never sees it
                pub.publish(make_named_vector(("engine_power_W",), (math.nan,), 5 * 100_000_000))
        _spin(ex, lambda: len(got) > len(POWER_W))
    finally:
        node.destroy_node()
        probe.destroy_node()
    assert [got[k * 100_000_000] for k in range(len(POWER_W) + 1)] == [0.0] + lag_response(POWER_W, TAU_S)
    assert node.health.rejected.get("/vehicle/state") == 1  # the NaN: rejected and counted, never stepped on


def _spin(ex, done, timeout_s: float = 20.0) -> None:
    end = time.monotonic() + timeout_s
    while not done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert done(), "the fmu_node did not answer"
