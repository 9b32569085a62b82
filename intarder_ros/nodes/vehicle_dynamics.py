"""vehicle_dynamics: truck longitudinal dynamics and driver at 1 kHz.

Inputs: /retarder/joint_states (driveshaft braking torque), /harness/inputs
(grade, driver set speed, lever/demand, service brake enable).
Outputs: /vehicle/joint_states (1 kHz), /vehicle/state (10 Hz named vector),
/engine_brake/state (10 Hz named vector of the engine brake it runs beside
the vehicle: requested by the lever stage (scenario `brakes.lever_mapping`)
or by /engine_brake/request, a TSC1 to SA 0x0F through can_gateway).
With a scenario whose `dyno` holds the driveshaft speed, the vehicle is not
simulated: the node publishes the held speed (test-bench mode).
"""
from __future__ import annotations

import sys

import numpy as np
from sensor_msgs.msg import JointState, Joy

from .. import topics
from ..models import blending, driver, engine_brake, vehicle
from ..models.params import replace
from ..models.vehicle import initial_speed_mps
from ..runtime import cdr, harness_inputs
from ..runtime.graph_node import WARN, Condition
from ..runtime.loop_node import LoopNode, fast_resume
from ..runtime.messages import joint_values, named_vector
from ..runtime.qos import FAST_NS
from ..runtime.runner import run
from ..units import KMH_PER_MPS
from ..units import RPM_PER_RAD_S as RPM

AX = topics.AX
TORQUE_MAX = 20000.0  # retarder torque accepted [Nm]


def parse_retarder(msg: JointState) -> float:
    return float(joint_values(msg, ("driveshaft",), "effort", -TORQUE_MAX, TORQUE_MAX)[0])


def parse_engine_brake_request(msg: JointState) -> float:
    r = float(named_vector(msg, topics.ENGINE_BRAKE_REQUEST)[0])
    if not 0.0 <= r <= 1.25:
        raise ValueError(f"engine-brake request {r!r} outside 0 .. 1.25")
    return min(r, 1.0)


class VehicleDynamics(LoopNode):
    model_sections = (("vehicle", "model"), ("driver", "driver"), ("engine_brake", "engine_brake"),
                      ("blending", "blending"))
    consumers = (("/retarder/joint_states", fast_resume), ("/retarder/command", fast_resume))

    def __init__(self, **node_kwargs):
        super().__init__("vehicle_dynamics", **node_kwargs)
        self.scenario = self.load_scenario()
        if self.scenario is not None and self.scenario.mass_kg is not None:
            self._rebuild("vehicle", "model")
        self.dt = FAST_NS * 1e-9
        pv = self.vectors["vehicle"]
        self.dyno_w = (self.scenario.dyno_rpm / RPM) if self.scenario and self.scenario.dyno_rpm else 0.0
        v0 = initial_speed_mps(self.scenario, pv) if self.scenario else 0.0
        self.x = vehicle.make_state(pv, v0)
        self.y = vehicle.initial_outputs(pv, self.x)
        self.xd = driver.make_state(int(self.x[vehicle.X_GEAR]))
        self.yd = np.zeros(driver.N_Y)
        self.uv, self.ud = np.zeros(vehicle.N_U), np.zeros(driver.N_U)  # the steps' inputs, filled every step
        self.pub_js = self.loop_publisher(JointState, "/vehicle/joint_states")
        self.pub_state = self.loop_publisher(JointState, "/vehicle/state")
        self.inputs.add("/retarder/joint_states", JointState, parse_retarder, default=0.0,
                        raw_layout=cdr.layout("/retarder/joint_states"))
        self.inputs.add("/harness/inputs", Joy, harness_inputs.parse)
        self.js = cdr.layout("/vehicle/joint_states")
        self._setup_engine_brake()
        self.start()

    def _setup_engine_brake(self):
        """The engine brake beside the vehicle: its state on its own topic, a TSC1 request input."""
        self.xb = engine_brake.make_state()
        self.yb = np.zeros(engine_brake.N_Y)
        self.eb_request = 0.0  # this step's request, used by the next step (as the in-process engine)
        self.mapping = blending.mapping_code(self.scenario.lever_mapping if self.scenario else "daf")
        self.pub_eb = self.loop_publisher(JointState, "/engine_brake/state")
        # not in required(): a bench input (TSC1 through can_gateway, real time only), the newest value
        # counts; in sim time it is not taken at all: a value by arrival would depend on the wall clock
        if not self.sim_time:
            self.inputs.add("/engine_brake/request", JointState, parse_engine_brake_request)
        # the envelope (as the summary's `overspeed`): engine maximum speed, the scenario's speed limit
        self.w_eng_max = self.params["vehicle"].engine_max_rpm / RPM
        self.v_max = (self.scenario.max_speed_kmh if self.scenario else 100.0) / KMH_PER_MPS
        self.overspeed_at: float | None = None

    def _engine_brake_step(self, h):
        """Step the engine brake on the previous request; returns its torque [Nm] and the
        request for the next step (lever stage or TSC1, the larger)."""
        y = self.y
        req = self.eb_request
        engine_brake.step(self.xb, self.vectors["engine_brake"], req, y[vehicle.Y_W_ENG], y[vehicle.Y_GEAR],
                          y[vehicle.Y_CLUTCH], self.dt, self.yb)
        lever = blending.lever_engine_brake(self.vectors["blending"], h[AX["lever_pct"]], self.mapping)
        self.eb_request = max(lever, float(self.inputs.latest.get("/engine_brake/request") or 0.0))
        return self.yb[engine_brake.Y_TORQUE], req

    def adjust_params(self, section, obj):
        sc = getattr(self, "scenario", None)
        if section == "vehicle" and sc is not None and sc.mass_kg is not None:
            return replace(obj, "scenario.vehicle", mass_kg=sc.mass_kg)
        return obj

    def warm_up(self):
        pv, pd = self.vectors["vehicle"], self.vectors["driver"]
        x, y = self.x.copy(), self.y.copy()
        ud, uv = np.zeros(driver.N_U), np.zeros(vehicle.N_U)
        driver.step(self.xd.copy(), pd, pv, y, ud, self.dt, self.yd.copy())
        ud[driver.U_BRAKE_GEAR] = 1.0
        driver.step(self.xd.copy(), pd, pv, y, ud, self.dt, self.yd.copy())
        uv[vehicle.U_GEAR_REQ] = y[vehicle.Y_GEAR]
        vehicle.step(x, pv, uv, self.dt, y)
        engine_brake.step(self.xb.copy(), self.vectors["engine_brake"], 0.0, 100.0, 1.0, 1.0, self.dt, self.yb.copy())
        blending.lever_engine_brake(self.vectors["blending"], 0.0, self.mapping)

    def required(self, k):
        return {"/retarder/joint_states": (k - 1) * FAST_NS, "/harness/inputs": self.slot(k)}

    def step(self, k, v):
        pv, pd = self.vectors["vehicle"], self.vectors["driver"]
        h = v["/harness/inputs"]
        y = self.y
        if self.dyno_w > 0.0:  # test-bench mode: the shaft speed is held, the vehicle not simulated
            vehicle.dyno_hold(y, pv, self.dyno_w)
            return
        t_eb, eb_req = self._engine_brake_step(h)
        applied = 1.0 if (h[AX["lever_pct"]] > 0.0 or h[AX["demand_pct"]] > 0.0 or eb_req > 0.0) else 0.0
        ud, uv, yd = self.ud, self.uv, self.yd
        ud[driver.U_TARGET_MPS], ud[driver.U_RETARDER_APPLIED] = h[AX["driver_speed_mps"]], applied
        ud[driver.U_BRAKE_ENABLED], ud[driver.U_BRAKE_GEAR] = h[AX["service_brake"]], 1.0 if eb_req > 0.0 else 0.0
        driver.step(self.xd, pd, pv, y, ud, self.dt, yd)
        uv[vehicle.U_ACCEL], uv[vehicle.U_BRAKE] = yd[driver.Y_ACCEL], yd[driver.Y_BRAKE]
        uv[vehicle.U_GEAR_REQ], uv[vehicle.U_GRADE_RAD] = yd[driver.Y_GEAR_REQ], h[AX["grade_rad"]]
        uv[vehicle.U_M_RET_DS_NM], uv[vehicle.U_T_EB_NM] = v["/retarder/joint_states"], t_eb
        vehicle.step(self.x, pv, uv, self.dt, y)
        if self.overspeed_at is None and (y[vehicle.Y_W_ENG] > self.w_eng_max or y[vehicle.Y_V] > self.v_max):
            self._overspeed(k)

    def _overspeed(self, k):
        """The run left the envelope: warn once, and WARN on /diagnostics from then on."""
        self.overspeed_at = k * self.dt
        y = self.y
        self.health.set(Condition.NODE, WARN,
                        f"overspeed from t = {self.overspeed_at:.1f} s: engine {y[vehicle.Y_W_ENG] * RPM:.0f} rpm "
                        f"(max {self.w_eng_max * RPM:.0f}), vehicle {y[vehicle.Y_V] * KMH_PER_MPS:.1f} km/h "
                        f"(limit {self.v_max * KMH_PER_MPS:.0f})")
        self.get_logger().warning(f"the run left the envelope: {self.health.message}")

    def publish(self, k, t_ns):
        y = self.y
        self.pub_js.publish(self.js.encode(
            t_ns, position=(y[vehicle.Y_S], 0.0, 0.0), velocity=(y[vehicle.Y_V], y[vehicle.Y_W_DS], y[vehicle.Y_W_ENG]),
            effort=(0.0, y[vehicle.Y_T_DS], y[vehicle.Y_T_ENG])))
        if self.slot_due(k):
            values = list(y) + [self.yd[driver.Y_ACCEL], self.yd[driver.Y_BRAKE], self.yd[driver.Y_GEAR_REQ]]
            self.pub_state.publish(cdr.named_vector(topics.VEHICLE_STATE, values, t_ns))
            self.pub_eb.publish(cdr.named_vector(topics.ENGINE_BRAKE_STATE, self.yb, t_ns))

    def update_diagnostics(self):
        self.health.values["speed [km/h]"] = f"{self.y[vehicle.Y_V] * KMH_PER_MPS:.2f}"
        self.health.values["gear"] = f"{self.y[vehicle.Y_GEAR]:.0f}"
        self.health.values["engine brake [Nm]"] = f"{self.yb[engine_brake.Y_TORQUE]:.0f}"


def main(args=None):
    return run(VehicleDynamics, args)


if __name__ == "__main__":
    sys.exit(main())
