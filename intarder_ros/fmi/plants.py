"""What each FMU steps: the models of one node (or of the truck), at the model's own step, on the
same compiled kernels as the engine and the nodes (models/), in the order the node steps them.

Bundled into every FMU (with models/ and units.py), so it imports nothing but them and numpy. A
plant has
- STEP_S: the model step [s]; a communication step of n whole steps runs n model steps on the same inputs;
- SECTIONS: (parameter section, FMI name prefix) of its model parameters, e.g. ("cooling",
  "cooling_system.model"): the FMI parameter `cooling_system.model.substeps` is the ROS parameter
  `model.substeps` of the node cooling_system;
- SETTINGS: its other parameters (Setting: name, unit, valid range, what it is), e.g. the
  scenario's initial coolant temperature;
- INPUTS, OUTPUTS: the FMI names of its inputs and outputs, named as on the graph's topics: `<topic
  without the leading slash, '/' as '.'>.<field>`, a field being a named-vector entry
  (`cooling.state.ntc_ohm`), a harness axis (`harness.inputs.ambient_degC`) or `<joint>.<velocity|
  effort|position>` (`vehicle.joint_states.driveshaft.velocity`);
- `__init__(p, s)` with the section vectors p ({section: vector}) and the settings s ({name: value});
  `outputs()` the output vector (in OUTPUTS order; before the first step, the initial outputs);
  `step(u)` one model step on the input vector u (INPUTS order).
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from ..models import blending, cooling, driver, ecu, engine_brake, retarder, vehicle

#: the parameter dataclass of each section
SECTION_CLASSES = {
    "retarder": retarder.RetarderParams, "cooling": cooling.CoolingParams, "vehicle": vehicle.VehicleParams,
    "driver": driver.DriverParams, "ecu": ecu.EcuParams, "engine_brake": engine_brake.EngineBrakeParams,
    "blending": blending.BlendingParams,
}

#: a plant's own parameter: name, unit, valid range, what it is (its default is the builder's)
Setting = namedtuple("Setting", "name unit lo hi description")

FAST_S = 1e-3  # the 1 kHz models' step [s] (the engine's FAST_DT_S, the nodes' FAST_NS)
SLOW_S = 0.1  # the cooling circuit's step [s] (the engine's SLOW_DT_S, the nodes' SLOW_NS)
LEVER_MAPPING = Setting("lever_mapping", "", 0.0, 1.0, "the stalk's lever mapping: 0 DAF stages, 1 the thesis lever "
                        "(scenario brakes.lever_mapping)")
INITIAL_COOLANT = Setting("initial_coolant_degC", "degC", -40.0, 130.0,
                          "coolant temperature at the start, the whole circuit (scenario initial.coolant_temperature_degC)")
INITIAL_SPEED = Setting("initial_speed_mps", "m/s", 0.0, 40.0, "vehicle speed at the start (scenario initial.speed_kmh)")
AIR = Setting("air_pressure_bar", "bar", 0.0, 20.0, "vehicle air pressure on the booster (retarder_plant.air_pressure_bar)")

VEHICLE_JS = ("vehicle.joint_states.vehicle.position", "vehicle.joint_states.vehicle.velocity",
              "vehicle.joint_states.driveshaft.velocity", "vehicle.joint_states.engine.velocity",
              "vehicle.joint_states.driveshaft.effort", "vehicle.joint_states.engine.effort")
RETARDER_JS = ("retarder.joint_states.retarder_rotor.velocity", "retarder.joint_states.driveshaft.velocity",
               "retarder.joint_states.retarder_rotor.effort", "retarder.joint_states.driveshaft.effort")
COMMAND = ("retarder.command.proportional_valve.effort", "retarder.command.booster_valve.effort")
VEHICLE_STATE = tuple(f"vehicle.state.{n}" for n in vehicle.OUTPUT_NAMES + ("accelerator", "service_brake",
                                                                             "gear_request"))
RETARDER_STATE = tuple(f"retarder.state.{n}" for n in retarder.OUTPUT_NAMES)
COOLING_STATE = tuple(f"cooling.state.{n}" for n in cooling.OUTPUT_NAMES)
CONTROLLER_STATE = tuple(f"controller.state.{n}" for n in ecu.OUTPUT_NAMES)
ENGINE_BRAKE_STATE = tuple(f"engine_brake.state.{n}" for n in engine_brake.OUTPUT_NAMES)
HARNESS_VEHICLE = tuple(f"harness.inputs.{n}" for n in ("grade_rad", "driver_speed_mps", "lever_pct", "demand_pct",
                                                         "service_brake"))
TSC1 = "engine_brake.request.request"


class RetarderPlantFmu:
    """retarder_plant: the Intarder on the driveshaft speed and the valve command (1 kHz)."""

    STEP_S = FAST_S
    SECTIONS = (("retarder", "retarder_plant.model"),)
    SETTINGS = (AIR,)
    INPUTS = ("vehicle.joint_states.driveshaft.velocity",) + COMMAND
    OUTPUTS = RETARDER_JS + RETARDER_STATE

    def __init__(self, p: dict, s: dict):
        self.p, self.air = p["retarder"], float(s["air_pressure_bar"])
        self.x = retarder.make_state(self.p, FAST_S)
        self.y = np.zeros(retarder.N_Y)

    def step(self, u) -> None:
        retarder.step(self.x, self.p, u[1], u[2], self.air, u[0], FAST_S, self.y)

    def outputs(self) -> np.ndarray:
        y = self.y
        return np.concatenate(((y[retarder.Y_W_R], y[retarder.Y_W_R] / self.p[retarder.P_IR], y[retarder.Y_MR],
                                y[retarder.Y_MR_DS]), y))


class CoolingSystemFmu:
    """cooling_system: the cooling circuit (10 Hz) on the retarder's and the engine brake's cumulative energy
    (each step takes their mean power over the step, as the node does), the vehicle's state and the ambient."""

    STEP_S = SLOW_S
    SECTIONS = (("cooling", "cooling_system.model"),)
    SETTINGS = (INITIAL_COOLANT,)
    INPUTS = ("retarder.state.energy_J", "vehicle.state.engine_rad_s", "vehicle.state.engine_power_W",
              "vehicle.state.engine_load", "vehicle.state.speed_mps", "harness.inputs.ambient_degC",
              "engine_brake.state.energy_to_coolant_J")
    OUTPUTS = COOLING_STATE

    def __init__(self, p: dict, s: dict):
        self.p = p["cooling"]
        t0 = float(s["initial_coolant_degC"])
        self.x = cooling.make_state(self.p, SLOW_S, t0)
        self.y = cooling.initial_outputs(self.p, t0)
        self.u = np.zeros(cooling.N_U)
        self.e_prev = self.eb_prev = 0.0

    def step(self, u) -> None:
        uc = self.u
        uc[cooling.U_P_RET_W] = max((u[0] - self.e_prev) / SLOW_S, 0.0)
        uc[cooling.U_P_EB_COOLANT_W] = max((u[6] - self.eb_prev) / SLOW_S, 0.0)
        self.e_prev, self.eb_prev = u[0], u[6]
        uc[cooling.U_W_ENG_RAD_S], uc[cooling.U_P_ENG_W], uc[cooling.U_LOAD] = u[1], u[2], u[3]
        uc[cooling.U_V_MPS], uc[cooling.U_T_AMB_DEGC] = u[4], u[5]
        cooling.step(self.x, self.p, uc, SLOW_S, self.y)

    def outputs(self) -> np.ndarray:
        return self.y.copy()


class VehicleDynamicsFmu:
    """vehicle_dynamics: the truck with its driver and engine brake (1 kHz) on the retarder's torque, the
    harness's road and driver inputs and a TSC1 engine-brake request; as the node, without the dyno."""

    STEP_S = FAST_S
    SECTIONS = (("vehicle", "vehicle_dynamics.model"), ("driver", "vehicle_dynamics.driver"),
                ("engine_brake", "vehicle_dynamics.engine_brake"), ("blending", "vehicle_dynamics.blending"))
    SETTINGS = (INITIAL_SPEED, LEVER_MAPPING)
    INPUTS = ("retarder.joint_states.driveshaft.effort",) + HARNESS_VEHICLE + (TSC1,)
    OUTPUTS = VEHICLE_JS + VEHICLE_STATE + ENGINE_BRAKE_STATE

    def __init__(self, p: dict, s: dict):
        self.pv, self.pd, self.pb, self.pl = p["vehicle"], p["driver"], p["engine_brake"], p["blending"]
        self.x = vehicle.make_state(self.pv, float(s["initial_speed_mps"]))
        self.y = vehicle.initial_outputs(self.pv, self.x)
        self.xd, self.yd = driver.make_state(int(self.x[vehicle.X_GEAR])), np.zeros(driver.N_Y)
        self.xb, self.yb = engine_brake.make_state(), np.zeros(engine_brake.N_Y)
        self.uv, self.ud = np.zeros(vehicle.N_U), np.zeros(driver.N_U)
        self.mapping = float(s["lever_mapping"])
        self.eb_request = 0.0  # this step's request, used by the next step (as the node and the engine)

    def step(self, u) -> None:
        """VehicleDynamics.step: engine brake on the previous request, driver, vehicle."""
        m_ret, grade, target, lever, demand, brake_on, tsc1 = u
        y, ud, uv, yd = self.y, self.ud, self.uv, self.yd
        req = self.eb_request
        engine_brake.step(self.xb, self.pb, req, y[vehicle.Y_W_ENG], y[vehicle.Y_GEAR], y[vehicle.Y_CLUTCH], FAST_S,
                          self.yb)
        self.eb_request = max(blending.lever_engine_brake(self.pl, lever, self.mapping), min(tsc1, 1.0))
        applied = 1.0 if (lever > 0.0 or demand > 0.0 or req > 0.0) else 0.0
        ud[driver.U_TARGET_MPS], ud[driver.U_RETARDER_APPLIED] = target, applied
        ud[driver.U_BRAKE_ENABLED], ud[driver.U_BRAKE_GEAR] = brake_on, 1.0 if req > 0.0 else 0.0
        driver.step(self.xd, self.pd, self.pv, y, ud, FAST_S, yd)
        uv[vehicle.U_ACCEL], uv[vehicle.U_BRAKE] = yd[driver.Y_ACCEL], yd[driver.Y_BRAKE]
        uv[vehicle.U_GEAR_REQ], uv[vehicle.U_GRADE_RAD] = yd[driver.Y_GEAR_REQ], grade
        uv[vehicle.U_M_RET_DS_NM], uv[vehicle.U_T_EB_NM] = m_ret, self.yb[engine_brake.Y_TORQUE]
        vehicle.step(self.x, self.pv, uv, FAST_S, y)

    def outputs(self) -> np.ndarray:
        y, yd = self.y, self.yd
        js = (y[vehicle.Y_S], y[vehicle.Y_V], y[vehicle.Y_W_DS], y[vehicle.Y_W_ENG], y[vehicle.Y_T_DS], y[vehicle.Y_T_ENG])
        return np.concatenate((js, y, (yd[driver.Y_ACCEL], yd[driver.Y_BRAKE], yd[driver.Y_GEAR_REQ]), self.yb))


class BremsomaticControllerFmu:
    """bremsomatic_controller: the EST42 ECU (1 kHz) on the vehicle's speeds, the NTC reading and the
    harness's lever, demand and Bremsomatic inputs; its lever stage as the node maps it (blending)."""

    STEP_S = FAST_S
    SECTIONS = (("ecu", "bremsomatic_controller.model"), ("blending", "bremsomatic_controller.blending"))
    SETTINGS = (LEVER_MAPPING,)
    INPUTS = ("vehicle.joint_states.vehicle.velocity", "vehicle.joint_states.driveshaft.velocity", "cooling.state.ntc_ohm",
              "harness.inputs.lever_pct", "harness.inputs.demand_pct", "harness.inputs.bremsomatic_set_mps",
              "harness.inputs.controller_linear")
    OUTPUTS = COMMAND + CONTROLLER_STATE

    def __init__(self, p: dict, s: dict):
        self.pe, self.pl = p["ecu"], p["blending"]
        self.mapping = float(s["lever_mapping"])
        self.x, self.y, self.u = ecu.make_state(), np.zeros(ecu.N_Y), np.zeros(ecu.N_U)

    def step(self, u) -> None:
        ue = self.u
        ue[ecu.U_V_MPS], ue[ecu.U_W_DS_RAD_S], ue[ecu.U_NTC_OHM] = u[0], u[1], u[2]
        ue[ecu.U_LEVER_PCT] = blending.lever_retarder_pct(self.pl, u[3], self.mapping)
        ue[ecu.U_DEMAND_PCT], ue[ecu.U_SET_MPS], ue[ecu.U_LINEAR] = u[4], u[5], u[6]
        ecu.step(self.x, self.pe, ue, FAST_S, self.y)

    def outputs(self) -> np.ndarray:
        return np.concatenate(((self.y[ecu.Y_IP], self.y[ecu.Y_IB]), self.y))


class TruckFmu:
    """The plant a real or virtual ECU closes the loop around: retarder, cooling and the vehicle with its
    driver and engine brake, on the ECU's valve command and the harness's inputs, coupled as the graph
    couples them (each 1 kHz model on the other's output of the step before; the cooling circuit after
    every 100th step, on that period's mean retarder power)."""

    STEP_S = FAST_S
    SECTIONS = RetarderPlantFmu.SECTIONS + VehicleDynamicsFmu.SECTIONS + CoolingSystemFmu.SECTIONS
    SETTINGS = (AIR, INITIAL_SPEED, INITIAL_COOLANT, LEVER_MAPPING)
    INPUTS = COMMAND + HARNESS_VEHICLE + ("harness.inputs.ambient_degC", TSC1)
    OUTPUTS = VEHICLE_JS + RETARDER_JS + VEHICLE_STATE + RETARDER_STATE + COOLING_STATE + ENGINE_BRAKE_STATE

    def __init__(self, p: dict, s: dict):
        self.retarder, self.vehicle, self.cooling = RetarderPlantFmu(p, s), VehicleDynamicsFmu(p, s), CoolingSystemFmu(p, s)
        self.k = 0
        self.u_r, self.u_v, self.u_c = np.zeros(3), np.zeros(7), np.zeros(7)
        self._cooling_out = self.cooling.outputs()

    def step(self, u) -> None:
        r, v = self.retarder, self.vehicle
        u_r, u_v = self.u_r, self.u_v
        u_r[0], u_r[1], u_r[2] = v.y[vehicle.Y_W_DS], u[0], u[1]
        u_v[0] = r.y[retarder.Y_MR_DS]
        u_v[1:6] = u[2:7]
        u_v[6] = u[8]
        r.step(u_r)
        v.step(u_v)
        self.k += 1
        if self.k % 100 == 0:
            uc, yv = self.u_c, v.y
            uc[0], uc[1], uc[2] = r.y[retarder.Y_ENERGY], yv[vehicle.Y_W_ENG], yv[vehicle.Y_P_ENG]
            uc[3], uc[4], uc[5] = yv[vehicle.Y_LOAD], yv[vehicle.Y_V], u[7]
            uc[6] = v.yb[engine_brake.Y_E_COOL]
            self.cooling.step(uc)
            self._cooling_out = self.cooling.outputs()

    def outputs(self) -> np.ndarray:
        vo, ro = self.vehicle.outputs(), self.retarder.outputs()
        nj, nr = len(VEHICLE_JS), len(RETARDER_JS)
        return np.concatenate((vo[:nj], ro[:nr], vo[nj:nj + len(VEHICLE_STATE)], ro[nr:], self._cooling_out,
                               vo[nj + len(VEHICLE_STATE):]))


#: the models `intarder fmu build` builds, by name
PLANTS = {"retarder": RetarderPlantFmu, "cooling": CoolingSystemFmu, "vehicle": VehicleDynamicsFmu,
          "est42": BremsomaticControllerFmu, "truck": TruckFmu}
