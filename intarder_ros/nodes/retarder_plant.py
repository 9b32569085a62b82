"""retarder_plant: the ZF-Intarder model (intarder_ros.models.retarder) at 1 kHz.

Inputs: /vehicle/joint_states (driveshaft speed), /retarder/command (Ip, Ib).
Outputs: /retarder/joint_states (1 kHz: rotor/driveshaft speed and torque),
/retarder/state (10 Hz named vector: pressures, fill, power, cumulative energy).
"""
from __future__ import annotations

import sys

import numpy as np
from sensor_msgs.msg import JointState

from .. import topics
from ..models import retarder
from ..runtime import cdr
from ..runtime.loop_node import LoopNode, fast_resume
from ..runtime.messages import joint_values
from ..runtime.qos import FAST_NS
from ..runtime.runner import run

W_MAX = 1000.0  # |driveshaft speed| accepted [rad/s] (~9,500 rpm)
IP_MAX = 5.0  # proportional valve current accepted [A]


def parse_driveshaft(msg: JointState) -> float:
    return float(joint_values(msg, ("driveshaft",), "velocity", -W_MAX, W_MAX)[0])


def parse_command(msg: JointState) -> tuple[float, float]:
    ip, ib = joint_values(msg, topics.COMMAND_JOINTS, "effort", -0.0, IP_MAX)
    if ib not in (0.0, 1.0):
        raise ValueError(f"booster_valve.effort = {ib!r}: valid 0 or 1")
    return float(ip), float(ib)


class RetarderPlant(LoopNode):
    model_sections = (("retarder", "model"),)
    restart_only = ("switching_dead_time_s", "booster_dead_time_s")
    trigger = "/vehicle/joint_states"  # real time: each vehicle step steps this node (one pacing clock)
    consumers = (("/vehicle/joint_states", fast_resume),)
    latency_input = "/retarder/command"  # real time: command -> torque, measured here (LATENCY_KEY)

    def __init__(self, **node_kwargs):
        super().__init__("retarder_plant", **node_kwargs)
        # not looked up at 1 kHz
        self.air_bar = self.declare_double("air_pressure_bar", 8.0, 0.0, 20.0, "bar", "vehicle air pressure on the booster")
        self.dt = FAST_NS * 1e-9
        self.p = self.vectors["retarder"]
        self.x = retarder.make_state(self.p, self.dt)
        self.y = np.zeros(retarder.N_Y)
        self.pub_js = self.loop_publisher(JointState, "/retarder/joint_states")
        self.pub_state = self.loop_publisher(JointState, "/retarder/state")
        self.inputs.add("/vehicle/joint_states", JointState, parse_driveshaft,
                        raw_layout=cdr.layout("/vehicle/joint_states"))
        self.inputs.add("/retarder/command", JointState, parse_command, default=(0.0, 0.0),
                        raw_layout=cdr.layout("/retarder/command"))
        self.js = cdr.layout("/retarder/joint_states")
        self.last_state_k = -1
        self.start()

    def on_parameter(self, name, value):
        if name == "air_pressure_bar":
            self.air_bar = float(value)

    def warm_up(self):
        retarder.step(self.x.copy(), self.p, 0.0, 0.0, self.air_bar, 0.0, self.dt, self.y.copy())

    def required(self, k):
        t = (k - 1) * FAST_NS
        return {"/vehicle/joint_states": t, "/retarder/command": t}

    safe_state = "a stale /retarder/command counts as zero: the retarder empties, like a J1939 command timeout"

    def step(self, k, v):
        self.p = self.vectors["retarder"]
        ip, ib = (0.0, 0.0) if "/retarder/command" in self.stale else v["/retarder/command"]
        retarder.step(self.x, self.p, ip, ib, self.air_bar, v["/vehicle/joint_states"], self.dt, self.y)

    def publish(self, k, t_ns):
        y = self.y
        self.pub_js.publish(self.js.encode(
            t_ns, velocity=(y[retarder.Y_W_R], y[retarder.Y_W_R] / self.p[retarder.P_IR]),
            effort=(y[retarder.Y_MR], y[retarder.Y_MR_DS])))
        if self.slot_due(k):
            self.pub_state.publish(cdr.named_vector(topics.RETARDER_STATE, y, t_ns))

    def update_diagnostics(self):
        self.health.values["torque at driveshaft [Nm]"] = f"{self.y[retarder.Y_MR_DS]:.0f}"
        self.health.values["fill"] = f"{self.y[retarder.Y_FILL]:.3f}"


def main(args=None):
    return run(RetarderPlant, args)


if __name__ == "__main__":
    sys.exit(main())
