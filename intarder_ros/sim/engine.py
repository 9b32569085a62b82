"""In-process engine: the whole loop in one process, far faster than real time.

Rates and order match the node graph exactly (Jacobi at the fast rate: every
model's step k uses the other models' outputs of step k-1, which is what the
lockstep node graph does):
- every 1 ms: ECU, retarder, driver + vehicle;
- every 100 ms (after the fast step that ends the period): cooling with the
  mean retarder power of the period; then the road grade and the scenario
  commands for the next period are sampled (the harness's 10 Hz).

The whole loop runs compiled (numba, run_periods): the commands are laid out
on the 100 ms grid beforehand (command_table), the grade is computed inside
(road_grade_pct). Python only prepares, writes progress (the loop then runs
in chunks of 5 s) and collects the 100 Hz log.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np

from ..models import blending, cooling, driver, ecu, engine_brake, retarder, vehicle
from ..models.jit import njit
from ..models.parameter_set import ModelSet
from ..models.parameter_set import load as load_params
from ..models.params import replace
from ..models.vehicle import VehicleParams
from ..units import KMH_PER_MPS, RPM_PER_RAD_S
from .scenario import DEFAULT_COMMAND_STATE, SLOW_DT_S, Scenario

FAST_DT_S = 1e-3
STEPS_PER_SLOW = 100

# command vector (slow inputs, SI)
C_DRIVER_MPS = 0
C_LEVER = 1
C_DEMAND = 2
C_SET_MPS = 3
C_LINEAR = 4
C_BRAKE_EN = 5
C_AMBIENT = 6
C_GRADE_RAD = 7
C_EB_DEMAND = 8  # direct engine-brake request [%]
C_MAPPING = 9  # lever mapping: 0 daf, 1 thesis
C_BREMSO_EB = 10  # Bremsomatic engine-brake stage enabled [0/1]
C_EB_USED = 11  # the run can request the engine brake [0/1]; if not, its step and the blending are skipped
N_C = 12

# road vector (compiled grade lookup, scenario.Road)
ROAD_CONSTANT = 0.0
ROAD_SINE = 1.0
ROAD_TABLE_TIME = 2.0
ROAD_TABLE_DISTANCE = 3.0
ROAD_KINDS = {"constant": ROAD_CONSTANT, "sine": ROAD_SINE, "table_time": ROAD_TABLE_TIME,
              "table_distance": ROAD_TABLE_DISTANCE}
R_KIND = 0
R_OFFSET = 1
R_AMP = 2
R_PERIOD = 3
R_PHASE = 4  # [rad]
N_R = 5
COMMAND_INDEX = {
    "driver_speed_mps": C_DRIVER_MPS, "lever_pct": C_LEVER, "demand_pct": C_DEMAND,
    "bremsomatic_set_mps": C_SET_MPS, "controller_linear": C_LINEAR, "service_brake": C_BRAKE_EN,
    "engine_brake_pct": C_EB_DEMAND,
}

# summing-node injection (thesis Fig. 6.6): w added to Ip, u = v + w
I_AMP = 0
I_F0 = 1
I_F1 = 2
I_SWEEP = 3
I_START = 4
N_I = 5

# log columns (name, unit)
LOG_COLUMNS = (
    ("t", "s"), ("speed", "km/h"), ("grade", "%"), ("distance", "m"), ("gear", "-"),
    ("engine_speed", "rpm"), ("accelerator", "-"), ("service_brake", "-"),
    ("ip_cmd", "A"), ("ip", "A"), ("ib", "-"), ("torque_ds", "Nm"), ("torque_cmd", "Nm"),
    ("torque_limit", "Nm"), ("derate", "-"), ("mode", "-"), ("steering_pressure", "bar"),
    ("outlet_pressure", "bar"), ("fill", "-"), ("retarder_power", "kW"),
    ("retarder_outlet_temp", "degC"), ("retarder_inlet_temp", "degC"), ("engine_outlet_temp", "degC"),
    ("radiator_temp", "degC"), ("retarder_sensor_temp", "degC"), ("thermostat", "-"),
    ("fan_speed", "rpm"), ("heat_to_air", "kW"), ("lever", "%"), ("set_speed", "km/h"),
    ("driver_speed", "km/h"), ("driveshaft_speed", "rpm"),
    ("retarder_lever", "%"), ("engine_brake_request", "-"), ("engine_brake_level", "-"),
    ("engine_brake_torque", "Nm"), ("engine_brake_power", "kW"), ("engine_brake_active", "-"),
    ("energy_retarder_wheel", "MJ"), ("energy_engine_brake_wheel", "MJ"), ("energy_service_brake_wheel", "MJ"),
    ("energy_engine_drag_wheel", "MJ"), ("energy_engine_drive_wheel", "MJ"), ("energy_engine_brake_crank", "MJ"),
    ("energy_engine_drag_crank", "MJ"),
)
L = {name: i for i, (name, _) in enumerate(LOG_COLUMNS)}
N_LOG = len(LOG_COLUMNS)


@njit(cache=True)
def injection_at(inj, t):
    """Repeating linear sweep f0 -> f1 over `sweep` seconds, amplitude A [A]."""
    if inj[I_AMP] == 0.0 or t < inj[I_START]:
        return 0.0
    period = inj[I_SWEEP]
    tau = (t - inj[I_START]) % period
    phase = 2.0 * math.pi * (inj[I_F0] * tau + 0.5 * (inj[I_F1] - inj[I_F0]) / period * tau * tau)
    return inj[I_AMP] * math.sin(phase)


@njit(cache=True)
def _log_row(log, row, t, cmd, y, u, xv):
    """Log row `row`: the log is column-major (one contiguous row per LOG_COLUMNS signal). y: the
    models' outputs (vehicle, driver, ECU, retarder, cooling, blending, engine brake); u the valve
    current command, xv the vehicle's state."""
    yv, yd, ye, yr, yc, yb, yl = y
    log[0, row] = t
    log[1, row] = yv[vehicle.Y_V] * KMH_PER_MPS
    log[2, row] = math.tan(cmd[C_GRADE_RAD]) * 100.0
    log[3, row] = yv[vehicle.Y_S]
    log[4, row] = yv[vehicle.Y_GEAR]
    log[5, row] = yv[vehicle.Y_W_ENG] * RPM_PER_RAD_S
    log[6, row] = yd[driver.Y_ACCEL]
    log[7, row] = yd[driver.Y_BRAKE]
    log[8, row] = ye[ecu.Y_IP]
    log[9, row] = u
    log[10, row] = ye[ecu.Y_IB]
    log[11, row] = yr[retarder.Y_MR_DS]
    log[12, row] = ye[ecu.Y_M_CMD]
    log[13, row] = ye[ecu.Y_M_LIM]
    log[14, row] = ye[ecu.Y_DERATE]
    log[15, row] = ye[ecu.Y_MODE]
    log[16, row] = yr[retarder.Y_PST]
    log[17, row] = yr[retarder.Y_PRO]
    log[18, row] = yr[retarder.Y_FILL]
    log[19, row] = yr[retarder.Y_POWER] * 1e-3
    log[20, row] = yc[cooling.Y_T_RET_OUT]
    log[21, row] = yc[cooling.Y_T_RET_IN]
    log[22, row] = yc[cooling.Y_T_ENG_OUT]
    log[23, row] = yc[cooling.Y_T_RAD]
    log[24, row] = yc[cooling.Y_T_SENS_RET]
    log[25, row] = yc[cooling.Y_TH_POS]
    log[26, row] = yc[cooling.Y_FAN] * RPM_PER_RAD_S
    log[27, row] = yc[cooling.Y_P_RAD] * 1e-3
    log[28, row] = cmd[C_LEVER]
    log[29, row] = cmd[C_SET_MPS] * KMH_PER_MPS
    log[30, row] = cmd[C_DRIVER_MPS] * KMH_PER_MPS
    log[31, row] = yv[vehicle.Y_W_DS] * RPM_PER_RAD_S
    log[32, row] = yl[blending.Y_RET_PCT]
    log[33, row] = yl[blending.Y_EB_REQ]
    log[34, row] = yb[engine_brake.Y_LEVEL]
    log[35, row] = yv[vehicle.Y_T_EB]
    log[36, row] = yb[engine_brake.Y_POWER] * 1e-3
    log[37, row] = yb[engine_brake.Y_ACTIVE]
    log[38, row] = xv[vehicle.X_E_RET] * 1e-6
    log[39, row] = xv[vehicle.X_E_EB] * 1e-6
    log[40, row] = xv[vehicle.X_E_BRAKE] * 1e-6
    log[41, row] = xv[vehicle.X_E_DRAG] * 1e-6
    log[42, row] = xv[vehicle.X_E_DRIVE] * 1e-6
    log[43, row] = yb[engine_brake.Y_E] * 1e-6
    log[44, row] = xv[vehicle.X_E_DRAG_CRANK] * 1e-6


# what run_period works on, grouped (numba compiles named tuples of arrays):
# one model's state x, parameter vector p, input vector u (its U_* entries; empty for the retarder
# and the engine brake, which take their few inputs as scalars) and outputs y ...
Model = namedtuple("Model", "x p u y")
# ... the seven fast-rate models (cooling is stepped per period, outside) ...
Models = namedtuple("Models", "retarder vehicle driver ecu cooling engine_brake blending")
# ... and where the log rows (every log_every steps) and the 1 kHz record (if fast_on) go
Output = namedtuple("Output", "log log_every fast fast_on")


@njit(cache=True)
def _period_inputs(cmd, m):
    """The models' inputs that hold for a whole period: its commands, and the NTC reading (the
    cooling steps between periods); run_period fills the rest every step."""
    ul, ue, ud, uv = m.blending.u, m.ecu.u, m.driver.u, m.vehicle.u
    ul[blending.U_LEVER_PCT] = cmd[C_LEVER]
    ul[blending.U_MAPPING] = cmd[C_MAPPING]
    ul[blending.U_EB_DEMAND_PCT] = cmd[C_EB_DEMAND]
    ul[blending.U_BREMSO_EB_ON] = cmd[C_BREMSO_EB]
    ul[blending.U_SET_MPS] = cmd[C_SET_MPS]
    ue[ecu.U_NTC_OHM] = m.cooling.y[cooling.Y_NTC_OHM]
    ue[ecu.U_DEMAND_PCT] = cmd[C_DEMAND]
    ue[ecu.U_SET_MPS] = cmd[C_SET_MPS]
    ue[ecu.U_LINEAR] = cmd[C_LINEAR]
    ud[driver.U_TARGET_MPS] = cmd[C_DRIVER_MPS]
    ud[driver.U_BRAKE_ENABLED] = cmd[C_BRAKE_EN]
    uv[vehicle.U_GRADE_RAD] = cmd[C_GRADE_RAD]


@njit(cache=True)
def run_period(k0, n, dt, cmd, inp, m, out, log_row0):
    """n fast steps of dt [s] from step k0 on `m` (Models of Model(x, p, u, y)), the period's commands
    cmd and the run's inputs inp (Inputs); returns the log rows written from row log_row0. Controller
    side: blending, ECU; vehicle side: engine brake on the previous request, driver, vehicle (eb_used
    false: no engine brake request possible, only the lever's retarder demand and the brake's active
    flag). If out.fast_on, out.fast gets u, v and vehicle speed of every step from row k0 (FRF)."""
    (xr, pr, _, yr), (xv, pv, uv, yv), (xd, pd, ud, yd) = m.retarder, m.vehicle, m.driver
    (xe, pe, ue, ye), (xb, pb, _, yb), (xl, pl, ul, yl) = m.ecu, m.engine_brake, m.blending
    log, log_every, fast, fast_on = out
    _period_inputs(cmd, m)
    # The k-1 outputs each model reads: the vehicle steps last, so yv holds step k-1 for all before it; of the
    # others only the values read after their own model stepped are kept (copying whole vectors cost a tenth).
    eb_used = cmd[C_EB_USED] > 0.5
    rows = 0
    u = 0.0
    to_log = log_every - 1 - k0 % log_every  # steps until (k + 1) % log_every == 0
    for i in range(n):
        k = k0 + i
        t = (k + 1) * dt
        ip_prev, ib_prev, mr_ds_prev = ye[ecu.Y_IP], ye[ecu.Y_IB], yr[retarder.Y_MR_DS]
        eb_req, brake_gear = yl[blending.Y_EB_REQ], yl[blending.Y_BRAKE_GEAR]
        # blending + ECU on the previous vehicle outputs and the latest sensor reading
        if eb_used:
            ul[blending.U_V_MPS] = yv[vehicle.Y_V]
            ul[blending.U_M_CMD_NM], ul[blending.U_M_LIM_NM] = ye[ecu.Y_M_CMD], ye[ecu.Y_M_LIM]
            blending.step(xl, pl, ul, dt, yl)
        else:  # what blending.step gives when no engine brake can be requested: the lever's retarder demand
            yl[blending.Y_RET_PCT] = blending.lever_retarder_pct(pl, cmd[C_LEVER], cmd[C_MAPPING])
        ue[ecu.U_V_MPS], ue[ecu.U_W_DS_RAD_S] = yv[vehicle.Y_V], yv[vehicle.Y_W_DS]
        ue[ecu.U_LEVER_PCT] = yl[blending.Y_RET_PCT]
        ecu.step(xe, pe, ue, dt, ye)
        # retarder on the previous ECU command and driveshaft speed (summing node u = v + w)
        u = max(ip_prev + injection_at(inp.inj, t - dt), 0.0)
        retarder.step(xr, pr, u, ib_prev, inp.air_bar, yv[vehicle.Y_W_DS], dt, yr)
        # engine brake, driver + vehicle on the previous retarder torque
        if inp.dyno_w > 0.0:
            vehicle.dyno_hold(yv, pv, inp.dyno_w)
            engine_brake.step_unrequested(xb, pb, yv[vehicle.Y_W_ENG], 0.0, 0.0, dt, yb)
        else:
            if eb_used:
                engine_brake.step(xb, pb, eb_req, yv[vehicle.Y_W_ENG], yv[vehicle.Y_GEAR],
                                  yv[vehicle.Y_CLUTCH], dt, yb)
            else:
                engine_brake.step_unrequested(xb, pb, yv[vehicle.Y_W_ENG], yv[vehicle.Y_GEAR],
                                              yv[vehicle.Y_CLUTCH], dt, yb)
            applied = 1.0 if (cmd[C_LEVER] > 0.0 or cmd[C_DEMAND] > 0.0 or eb_req > 0.0) else 0.0
            ud[driver.U_RETARDER_APPLIED], ud[driver.U_BRAKE_GEAR] = applied, brake_gear
            driver.step(xd, pd, pv, yv, ud, dt, yd)
            uv[vehicle.U_ACCEL], uv[vehicle.U_BRAKE] = yd[driver.Y_ACCEL], yd[driver.Y_BRAKE]
            uv[vehicle.U_GEAR_REQ], uv[vehicle.U_M_RET_DS_NM] = yd[driver.Y_GEAR_REQ], mr_ds_prev
            uv[vehicle.U_T_EB_NM] = yb[engine_brake.Y_TORQUE]
            vehicle.step(xv, pv, uv, dt, yv)
        if fast_on:
            fast[k, 0], fast[k, 1], fast[k, 2] = u, ip_prev, yv[vehicle.Y_V]
        if to_log == 0:
            _log_row(log, log_row0 + rows, t, cmd, (yv, yd, ye, yr, m.cooling.y, yb, yl), u, xv)
            rows += 1
            to_log = log_every
        to_log -= 1
    return rows


# everything a run is driven by: the command table (one row per 100 ms period), the road
# (vector + table), the injection, the dyno's shaft speed [rad/s] (0: none), the air pressure
Inputs = namedtuple("Inputs", "cmds road road_x road_g inj dyno_w air_bar")


@njit(cache=True)
def road_grade_pct(road, road_x, road_g, t_s, s_m):
    """Road grade [%] at time t_s and distance s_m (the arithmetic of scenario.Road.grade_pct_at)."""
    kind = road[R_KIND]
    if kind == ROAD_CONSTANT:
        return road[R_OFFSET]
    if kind == ROAD_SINE:
        return road[R_OFFSET] + road[R_AMP] * math.sin(2.0 * math.pi * t_s / road[R_PERIOD] + road[R_PHASE])
    return np.interp(t_s if kind == ROAD_TABLE_TIME else s_m, road_x, road_g)


@njit(cache=True)
def run_periods(n0, n1, inp, m, out, acc):
    """The 100 ms periods n0 .. n1-1: each samples its commands and the grade, runs its 100
    fast steps (run_period), then steps the cooling on the period's mean retarder power
    and engine-brake heat. acc holds [log rows written, retarder energy and engine-brake
    heat to coolant at the end of the last period]; returns the log rows written."""
    xr = m.retarder.x
    yv = m.vehicle.y
    xc, pc, uc, yc = m.cooling
    xb = m.engine_brake.x
    cmd = np.empty(N_C)
    rows = int(acc[0])
    for n in range(n0, n1):
        cmd[:] = inp.cmds[n]
        grade = road_grade_pct(inp.road, inp.road_x, inp.road_g, n * SLOW_DT_S, yv[vehicle.Y_S])
        cmd[C_GRADE_RAD] = math.atan(grade / 100.0)
        rows += run_period(n * STEPS_PER_SLOW, STEPS_PER_SLOW, FAST_DT_S, cmd, inp, m, out, rows)
        e_now = xr[retarder.X_ENERGY]
        p_mean = (e_now - acc[1]) / SLOW_DT_S
        acc[1] = e_now
        eb_now = xb[engine_brake.X_E_COOL]
        p_eb_cool = (eb_now - acc[2]) / SLOW_DT_S
        acc[2] = eb_now
        uc[cooling.U_P_RET_W], uc[cooling.U_P_EB_COOLANT_W] = p_mean, p_eb_cool
        uc[cooling.U_W_ENG_RAD_S], uc[cooling.U_P_ENG_W] = yv[vehicle.Y_W_ENG], yv[vehicle.Y_P_ENG]
        uc[cooling.U_LOAD], uc[cooling.U_V_MPS] = yv[vehicle.Y_LOAD], yv[vehicle.Y_V]
        uc[cooling.U_T_AMB_DEGC] = cmd[C_AMBIENT]
        cooling.step(xc, pc, uc, SLOW_DT_S, yc)
    acc[0] = rows
    return rows


@dataclass
class Injection:
    """Summing-node excitation w at Ip (thesis 6.2): repeating sweep f0 -> f1."""
    amplitude_A: float
    f0_hz: float = 0.02
    f1_hz: float = 1.0
    sweep_s: float = 200.0
    start_s: float = 0.0

    def vector(self) -> np.ndarray:
        return np.array([self.amplitude_A, self.f0_hz, self.f1_hz, self.sweep_s, self.start_s])


@dataclass
class Result:
    scenario: Scenario
    signals: dict  # name -> array at the log rate
    units: dict  # name -> unit
    log_hz: float
    wall_time_s: float
    energy_retarder_driveshaft_J: float  # absorbed by the retarder (its shaft power), the heat into its oil
    energy_into_coolant_J: float
    energy_stored_hx_J: float
    nan_detected: bool
    energy_engine_brake_crank_J: float = 0.0  # absorbed at the crankshaft
    energy_engine_brake_exhaust_J: float = 0.0
    energy_engine_brake_coolant_J: float = 0.0  # received by the cooling model
    energy_engine_brake_wheel_J: float = 0.0  # work of its force at the wheels
    energy_engine_drag_crank_J: float = 0.0  # motoring friction (fuel cut) at the crankshaft
    energy_engine_drag_wheel_J: float = 0.0  # work of the engine's drag at the wheels
    energy_retarder_wheel_J: float = 0.0  # work of the retarder's force at the wheels
    energy_service_brake_wheel_J: float = 0.0
    engine_max_rpm: float = 0.0
    vehicle_params: VehicleParams | None = None  # for the road-terms energy balance
    fast: np.ndarray | None = None  # columns u [A], v [A], speed [m/s] at 1 kHz
    summary: dict = field(default_factory=dict)


def effective_params(scenario: Scenario, params: ModelSet | None = None) -> ModelSet:
    """The parameter set with the scenario's overrides (vehicle mass)."""
    ps = params or load_params()
    if scenario.mass_kg is not None:
        ps = dataclasses.replace(ps, vehicle=replace(ps.vehicle, "scenario.vehicle", mass_kg=scenario.mass_kg))
    return ps


class Progress:
    """A one-line progress bar on stderr for runs longer than a few seconds."""

    def __init__(self, total_s: float, label: str, enabled: bool):
        self.total = total_s
        self.label = label
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.last = 0.0

    def update(self, sim_s: float, force: bool = False):
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self.last < 0.5:
            return
        self.last = now
        frac = min(sim_s / self.total, 1.0)
        bar = "#" * int(30 * frac)
        wall = now - self.t0
        rtf = sim_s / wall if wall > 0 else 0.0
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}%  sim {sim_s:7.1f} s  {rtf:6.0f}x real time")
        sys.stderr.flush()

    def done(self, sim_s: float):
        if self.enabled:
            self.update(sim_s, force=True)
            sys.stderr.write("\n")


def initial_models(scenario: Scenario, ps: ModelSet, vec: dict, dt: float) -> tuple[Models, float]:
    """Every model's initial state and outputs for a scenario, and the dyno shaft speed [rad/s] (0: no dyno)."""
    pr, pc, pv, pd, pe = vec["retarder"], vec["cooling"], vec["vehicle"], vec["driver"], vec["ecu"]
    pb, pl = vec["engine_brake"], vec["blending"]
    xr = retarder.make_state(pr, dt)
    yr = np.zeros(retarder.N_Y)
    xc = cooling.make_state(pc, SLOW_DT_S, scenario.initial_coolant_degC)
    yc = cooling.initial_outputs(pc, scenario.initial_coolant_degC)
    dyno_w = (scenario.dyno_rpm / RPM_PER_RAD_S) if scenario.dyno_rpm else 0.0
    xv = vehicle.make_state(pv, vehicle.initial_speed_mps(scenario, pv))
    yv = vehicle.initial_outputs(pv, xv)
    xd = driver.make_state(int(xv[vehicle.X_GEAR]))
    yd = np.zeros(driver.N_Y)
    xe = ecu.make_state()
    ye = np.zeros(ecu.N_Y)
    xb = engine_brake.make_state()
    yb = np.zeros(engine_brake.N_Y)
    xl = blending.make_state()
    yl = np.zeros(blending.N_Y)
    none = np.zeros(0)  # the retarder's and the engine brake's inputs are scalars
    models = Models(Model(xr, pr, none, yr), Model(xv, pv, np.zeros(vehicle.N_U), yv),
                    Model(xd, pd, np.zeros(driver.N_U), yd), Model(xe, pe, np.zeros(ecu.N_U), ye),
                    Model(xc, pc, np.zeros(cooling.N_U), yc), Model(xb, pb, none, yb),
                    Model(xl, pl, np.zeros(blending.N_U), yl))
    return models, dyno_w


def initial_commands(scenario: Scenario, blending_params: np.ndarray) -> np.ndarray:
    """The command vector's constant entries (ambient, lever mapping, Bremsomatic engine-brake stage,
    whether the engine brake can be requested)."""
    cmd = np.zeros(N_C)
    cmd[C_AMBIENT] = scenario.ambient_degC
    cmd[C_MAPPING] = blending.MAPPING_THESIS if scenario.lever_mapping == "thesis" else blending.MAPPING_DAF
    cmd[C_BREMSO_EB] = 1.0 if scenario.bremsomatic_engine_brake else 0.0
    cmd[C_EB_USED] = 1.0 if engine_brake_used(scenario, blending_params) else 0.0
    return cmd


def engine_brake_used(scenario: Scenario, blending_params: np.ndarray) -> bool:
    """Whether the run can ever request the engine brake: a lever stage that includes it (in
    the scenario's mapping), a direct request, or an armed Bremsomatic stage with a set speed.
    A run that cannot does not step the engine brake or the blending (run_period)."""
    if scenario.dyno_rpm:
        return False
    mapping = blending.mapping_code(scenario.lever_mapping)
    levers = {0.0} | {c.changes["lever_pct"] for c in scenario.commands if "lever_pct" in c.changes}
    if any(blending.lever_engine_brake(blending_params, float(lv), mapping) > 0.0 for lv in levers):
        return True
    if any(c.changes.get("engine_brake_pct", 0.0) > 0.0 for c in scenario.commands):
        return True
    return scenario.bremsomatic_engine_brake and any(
        c.changes.get("bremsomatic_set_mps", 0.0) > 0.0 for c in scenario.commands)


def command_table(scenario: Scenario, blending_params: np.ndarray, n_periods: int) -> np.ndarray:
    """One command vector per 100 ms period: what command_state_at gives at n * SLOW_DT_S
    (each entry from the first period at or after its time, later entries of the list over
    earlier ones), the constant entries in every row; the grade column is left to the loop."""
    table = np.tile(initial_commands(scenario, blending_params), (n_periods, 1))
    for key, idx in COMMAND_INDEX.items():
        table[:, idx] = DEFAULT_COMMAND_STATE[key]
    for c in scenario.commands:
        first = max(int(math.floor(c.t_s / SLOW_DT_S)) - 1, 0)
        while first < n_periods and not c.t_s <= first * SLOW_DT_S + 1e-9:
            first += 1
        for key, value in c.changes.items():
            table[first:, COMMAND_INDEX[key]] = value
    return table


def road_inputs(road) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """scenario.Road as the compiled lookup's vector and table (x, grade [%])."""
    vec = np.zeros(N_R)
    vec[R_KIND] = ROAD_KINDS[road.kind]
    vec[R_OFFSET] = road.offset_pct
    vec[R_AMP] = road.amplitude_pct
    vec[R_PERIOD] = road.period_s
    vec[R_PHASE] = math.radians(road.phase_deg)
    x = np.asarray(road.x, dtype=float) if road.x else np.zeros(1)
    g = np.asarray(road.grade_pct, dtype=float) if road.grade_pct else np.zeros(1)
    return vec, x, g


def _result(scenario: Scenario, ps: ModelSet, log: np.ndarray, log_hz: float, wall: float, models: Models,
            fast: np.ndarray | None) -> Result:
    """A run's Result (no summary yet) from its log rows and the models' final states."""
    xr, xv, xb = models.retarder.x, models.vehicle.x, models.engine_brake.x
    xc, pc = models.cooling.x, models.cooling.p
    signals = {name: log[i] for i, (name, _) in enumerate(LOG_COLUMNS)}  # contiguous rows of one array
    units = dict(LOG_COLUMNS)
    nan = bool(not np.all(np.isfinite(log)) or not np.all(np.isfinite(xr)) or not np.all(np.isfinite(xc)))
    return Result(
        scenario=scenario, signals=signals, units=units, log_hz=log_hz, wall_time_s=wall,
        energy_retarder_driveshaft_J=float(xr[retarder.X_ENERGY]),
        energy_into_coolant_J=float(xc[cooling.X_E_COOL]),
        energy_stored_hx_J=cooling.stored_hx_energy_J(xc, pc),
        nan_detected=nan, fast=fast,
        energy_engine_brake_crank_J=float(xb[engine_brake.X_E]),
        energy_engine_brake_exhaust_J=float(xb[engine_brake.X_E_EXH]),
        energy_engine_brake_coolant_J=float(xc[cooling.X_E_EB_IN]),
        energy_engine_brake_wheel_J=float(xv[vehicle.X_E_EB]),
        energy_engine_drag_crank_J=float(xv[vehicle.X_E_DRAG_CRANK]),
        energy_engine_drag_wheel_J=float(xv[vehicle.X_E_DRAG]),
        energy_retarder_wheel_J=float(xv[vehicle.X_E_RET]),
        energy_service_brake_wheel_J=float(xv[vehicle.X_E_BRAKE]),
        vehicle_params=ps.vehicle,
        engine_max_rpm=float(ps.vehicle.engine_max_rpm),
    )


def run(scenario: Scenario, params: ModelSet | None = None, injection: Injection | None = None,
        log_hz: float = 100.0, record_fast: bool = False, progress: bool | None = None,
        summary: bool = True, engine_brake_path: bool | None = None) -> Result:
    """Run a scenario closed loop in this process and return its signals and summary.

    engine_brake_path: None steps the engine brake and the blending only if the scenario can
    request the engine brake (engine_brake_used); True always (the same results, at their
    cost: `intarder bench sim` measures it).
    """
    ps = effective_params(scenario, params)
    vec = ps.vectors()
    dt = FAST_DT_S
    if log_hz <= 0 or (1000.0 / log_hz) != int(1000.0 / log_hz) or log_hz > 1000.0:
        raise ValueError(f"log_hz = {log_hz}: must divide 1000 (e.g. 1000, 100, 50, 10)")
    log_every = int(round(1000.0 / log_hz))
    n_periods = int(round(scenario.duration_s / SLOW_DT_S))
    n_steps = n_periods * STEPS_PER_SLOW

    models, dyno_w = initial_models(scenario, ps, vec, dt)
    inj = injection.vector() if injection else np.zeros(N_I)
    log = np.zeros((N_LOG, n_steps // log_every + 1))
    fast = np.zeros((n_steps, 3)) if record_fast else np.zeros((1, 3))
    out = Output(log, log_every, fast, bool(record_fast))
    cmds = command_table(scenario, vec["blending"], n_periods)
    if engine_brake_path:
        cmds[:, C_EB_USED] = 1.0
    inp = Inputs(cmds, *road_inputs(scenario.road), inj, float(dyno_w), float(ps.air_pressure_bar))
    acc = np.zeros(3)

    show = progress if progress is not None else (scenario.duration_s > 600.0 and sys.stderr.isatty())
    bar = Progress(scenario.duration_s, scenario.name, show)
    chunk = 50 if show else max(n_periods, 1)  # periods per compiled call: 5 s when the bar shows
    t_wall = time.perf_counter()
    for n0 in range(0, n_periods, chunk):
        n1 = min(n0 + chunk, n_periods)
        run_periods(n0, n1, inp, models, out, acc)
        bar.update(n1 * SLOW_DT_S)
    bar.done(scenario.duration_s)
    wall = time.perf_counter() - t_wall
    rows = int(acc[0])
    res = _result(scenario, ps, log[:, :rows], log_hz, wall, models, fast if record_fast else None)
    if summary:
        from .summary import summarize, warn_overspeed

        res.summary = summarize(res)
        warn_overspeed(res.summary)
    return res
