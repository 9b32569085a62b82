"""bremsomatic_controller: the EST42 ECU emulator (intarder_ros.models.ecu) at 1 kHz.

Inputs: /vehicle/joint_states (speed, driveshaft speed), /cooling/state (the
retarder sensor's NTC resistance), /harness/inputs (lever, demand, set speed,
controller type).
Outputs: /retarder/command (1 kHz: Ip, Ib), /controller/state (10 Hz).
Leave this node out (`intarder graph --without bremsomatic_controller`) when a
real ECU drives the retarder through the CAN gateway.
"""
from __future__ import annotations

import sys

import numpy as np
from sensor_msgs.msg import JointState, Joy

from .. import topics
from ..models import blending, cooling, ecu
from ..runtime import cdr, harness_inputs
from ..runtime.loop_node import LoopNode, fast_resume
from ..runtime.messages import joint_values, named_vector
from ..runtime.qos import FAST_NS
from ..runtime.runner import run

AX = topics.AX
NTC = topics.COOLING_STATE.index("ntc_ohm")


def parse_vehicle(msg: JointState) -> tuple[float, float]:
    v = joint_values(msg, ("vehicle", "driveshaft"), "velocity", -100.0, 1000.0)
    return float(v[0]), float(v[1])


def parse_ntc(msg: JointState) -> float:
    r = float(named_vector(msg, topics.COOLING_STATE)[NTC])
    if not 1.0 <= r <= 1e7:
        raise ValueError(f"ntc_ohm = {r!r} outside 1 .. 1e7")
    return r


class BremsomaticController(LoopNode):
    model_sections = (("ecu", "model"), ("blending", "blending"))
    trigger = "/vehicle/joint_states"  # real time: each vehicle step steps this node (one pacing clock)
    consumers = (("/retarder/joint_states", fast_resume),)

    def __init__(self, **node_kwargs):
        super().__init__("bremsomatic_controller", **node_kwargs)
        self.dt = FAST_NS * 1e-9
        self.x = ecu.make_state()
        self.y = np.zeros(ecu.N_Y)
        self.u = np.zeros(ecu.N_U)  # the step's inputs, filled every step
        sc = self.load_scenario()
        self.mapping = blending.mapping_code(sc.lever_mapping if sc else "daf")
        t0 = sc.initial_coolant_degC if sc else 80.0
        pe = self.vectors["ecu"]
        r0 = cooling.ntc_resistance(pe[ecu.P_R25], pe[ecu.P_BETA], t0)
        self.pub_cmd = self.loop_publisher(JointState, "/retarder/command")
        self.pub_state = self.loop_publisher(JointState, "/controller/state")
        self.inputs.add("/vehicle/joint_states", JointState, parse_vehicle,
                        raw_layout=cdr.layout("/vehicle/joint_states"))
        self.inputs.add("/cooling/state", JointState, parse_ntc, default=r0,
                        raw_layout=cdr.named_layout(topics.COOLING_STATE))
        self.inputs.add("/harness/inputs", Joy, harness_inputs.parse)
        self.cmd = cdr.layout("/retarder/command")
        self.start()

    def warm_up(self):
        u = np.zeros(ecu.N_U)
        u[ecu.U_NTC_OHM] = 1e4
        ecu.step(self.x.copy(), self.vectors["ecu"], u, self.dt, self.y.copy())
        blending.lever_retarder_pct(self.vectors["blending"], 0.0, self.mapping)

    def required(self, k):
        return {"/vehicle/joint_states": (k - 1) * FAST_NS, "/cooling/state": self.slot(k),
                "/harness/inputs": self.slot(k)}

    safe_state = "command zero while any input is stale (the ECU's own input timeout)"

    def step(self, k, v):
        speed, w_ds = v["/vehicle/joint_states"]
        h = v["/harness/inputs"]
        u = self.u
        u[ecu.U_V_MPS], u[ecu.U_W_DS_RAD_S], u[ecu.U_NTC_OHM] = speed, w_ds, v["/cooling/state"]
        u[ecu.U_LEVER_PCT], u[ecu.U_DEMAND_PCT] = self._lever_retarder_pct(h), h[AX["demand_pct"]]
        u[ecu.U_SET_MPS], u[ecu.U_LINEAR] = h[AX["bremsomatic_set_mps"]], h[AX["controller_linear"]]
        ecu.step(self.x, self.vectors["ecu"], u, self.dt, self.y)
        if self.stale:
            self.y[ecu.Y_IP] = 0.0
            self.y[ecu.Y_IB] = 0.0

    def _lever_retarder_pct(self, h):
        """The lever stage's retarder demand [%]: DAF stages or the thesis lever (models/blending.py)."""
        return blending.lever_retarder_pct(self.vectors["blending"], h[AX["lever_pct"]], self.mapping)

    def publish(self, k, t_ns):
        self.pub_cmd.publish(self.cmd.encode(t_ns, effort=(self.y[ecu.Y_IP], self.y[ecu.Y_IB])))
        if self.slot_due(k):
            self.pub_state.publish(cdr.named_vector(topics.CONTROLLER_STATE, self.y, t_ns))

    def update_diagnostics(self):
        self.health.values["Ip [A]"] = f"{self.y[ecu.Y_IP]:.3f}"
        self.health.values["mode"] = ("off", "lever/demand", "Bremsomatic")[int(self.y[ecu.Y_MODE])]
        self.health.values["temperature derate"] = f"{self.y[ecu.Y_DERATE]:.3f}"


def main(args=None):
    return run(BremsomaticController, args)


if __name__ == "__main__":
    sys.exit(main())
