"""In-process engine: the whole loop in one process, far faster than real time.

Rates and order match the node graph exactly (Jacobi at the fast rate: every
model's step k uses the other models' outputs of step k-1, which is what the
lockstep node graph does):
- every 1 ms: ECU, retarder, driver + vehicle;
- every 100 ms (after the fast step that ends the period): cooling with the
  mean retarder power of the period; then the road grade and the scenario
  commands for the next period are sampled (the harness's 10 Hz).

The loop between two 100 ms boundaries runs compiled (numba); Python only
applies commands, writes progress and collects the 100 Hz log.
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
from .scenario import SLOW_DT_S, Scenario, command_state_at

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
N_C = 11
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
RPM = RPM_PER_RAD_S  # old name, still imported by nodes/vehicle_dynamics.py
initial_speed_mps = vehicle.initial_speed_mps  # moved to models/vehicle.py; nodes/ still imports it from here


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
def _log_row(log, row, t, cmd, yv, yd, ye, yr, yc, u, yb, yl, xv):
    log[row, 0] = t
    log[row, 1] = yv[vehicle.Y_V] * KMH_PER_MPS
    log[row, 2] = math.tan(cmd[C_GRADE_RAD]) * 100.0
    log[row, 3] = yv[vehicle.Y_S]
    log[row, 4] = yv[vehicle.Y_GEAR]
    log[row, 5] = yv[vehicle.Y_W_ENG] * RPM_PER_RAD_S
    log[row, 6] = yd[driver.Y_ACCEL]
    log[row, 7] = yd[driver.Y_BRAKE]
    log[row, 8] = ye[ecu.Y_IP]
    log[row, 9] = u
    log[row, 10] = ye[ecu.Y_IB]
    log[row, 11] = yr[retarder.Y_MR_DS]
    log[row, 12] = ye[ecu.Y_M_CMD]
    log[row, 13] = ye[ecu.Y_M_LIM]
    log[row, 14] = ye[ecu.Y_DERATE]
    log[row, 15] = ye[ecu.Y_MODE]
    log[row, 16] = yr[retarder.Y_PST]
    log[row, 17] = yr[retarder.Y_PRO]
    log[row, 18] = yr[retarder.Y_FILL]
    log[row, 19] = yr[retarder.Y_POWER] * 1e-3
    log[row, 20] = yc[cooling.Y_T_RET_OUT]
    log[row, 21] = yc[cooling.Y_T_RET_IN]
    log[row, 22] = yc[cooling.Y_T_ENG_OUT]
    log[row, 23] = yc[cooling.Y_T_RAD]
    log[row, 24] = yc[cooling.Y_T_SENS_RET]
    log[row, 25] = yc[cooling.Y_TH_POS]
    log[row, 26] = yc[cooling.Y_FAN] * RPM_PER_RAD_S
    log[row, 27] = yc[cooling.Y_P_RAD] * 1e-3
    log[row, 28] = cmd[C_LEVER]
    log[row, 29] = cmd[C_SET_MPS] * KMH_PER_MPS
    log[row, 30] = cmd[C_DRIVER_MPS] * KMH_PER_MPS
    log[row, 31] = yv[vehicle.Y_W_DS] * RPM_PER_RAD_S
    log[row, 32] = yl[blending.Y_RET_PCT]
    log[row, 33] = yl[blending.Y_EB_REQ]
    log[row, 34] = yb[engine_brake.Y_LEVEL]
    log[row, 35] = yv[vehicle.Y_T_EB]
    log[row, 36] = yb[engine_brake.Y_POWER] * 1e-3
    log[row, 37] = yb[engine_brake.Y_ACTIVE]
    log[row, 38] = xv[vehicle.X_E_RET] * 1e-6
    log[row, 39] = xv[vehicle.X_E_EB] * 1e-6
    log[row, 40] = xv[vehicle.X_E_BRAKE] * 1e-6
    log[row, 41] = xv[vehicle.X_E_DRAG] * 1e-6
    log[row, 42] = xv[vehicle.X_E_DRIVE] * 1e-6
    log[row, 43] = yb[engine_brake.Y_E] * 1e-6
    log[row, 44] = xv[vehicle.X_E_DRAG_CRANK] * 1e-6


# what run_period works on, grouped (numba compiles named tuples of arrays):
# one model's state x, parameter vector p and outputs y ...
Model = namedtuple("Model", "x p y")
# ... the seven fast-rate models (cooling is stepped per period, outside) ...
Models = namedtuple("Models", "retarder vehicle driver ecu cooling engine_brake blending")
# ... and where the log rows (every log_every steps) and the 1 kHz record (if fast_on) go
Output = namedtuple("Output", "log log_every fast fast_on")


@njit(cache=True)
def run_period(k0, n, dt, cmd, inj, dyno_w, air_bar, m, out, log_row0):
    """n fast steps from step k0 (Jacobi: each model sees the others' k-1 outputs) on
    `m` (Models of Model(x, p, y)); returns the log rows written from row log_row0.

    Controller side: blending (lever -> retarder demand + engine-brake request), then
    the ECU. Vehicle side: engine brake on the previous request, driver, vehicle. If
    out.fast_on, out.fast gets u, v and vehicle speed of every step from row k0 (FRF).
    """
    xr, pr, yr = m.retarder
    xv, pv, yv = m.vehicle
    xd, pd, yd = m.driver
    xe, pe, ye = m.ecu
    yc = m.cooling.y
    xb, pb, yb = m.engine_brake
    xl, pl, yl = m.blending
    log, log_every, fast, fast_on = out
    yr_prev = yr.copy()
    yv_prev = yv.copy()
    ye_prev = ye.copy()
    yl_prev = yl.copy()
    rows = 0
    u = 0.0
    for i in range(n):
        k = k0 + i
        t = (k + 1) * dt
        yr_prev[:] = yr
        yv_prev[:] = yv
        ye_prev[:] = ye
        yl_prev[:] = yl
        # blending + ECU on the previous vehicle outputs and the latest sensor reading
        blending.step(xl, pl, cmd[C_LEVER], cmd[C_MAPPING], cmd[C_EB_DEMAND], cmd[C_BREMSO_EB],
                      cmd[C_SET_MPS], yv_prev[vehicle.Y_V], ye_prev[ecu.Y_M_CMD], ye_prev[ecu.Y_M_LIM], dt, yl)
        ecu.step(xe, pe, yv_prev[vehicle.Y_V], yv_prev[vehicle.Y_W_DS], yc[cooling.Y_NTC_OHM],
                 yl[blending.Y_RET_PCT], cmd[C_DEMAND], cmd[C_SET_MPS], cmd[C_LINEAR], dt, ye)
        # retarder on the previous ECU command and driveshaft speed (summing node u = v + w)
        u = max(ye_prev[ecu.Y_IP] + injection_at(inj, t - dt), 0.0)
        retarder.step(xr, pr, u, ye_prev[ecu.Y_IB], air_bar, yv_prev[vehicle.Y_W_DS], dt, yr)
        # driver + vehicle on the previous retarder torque
        if dyno_w > 0.0:
            vehicle.dyno_hold(yv, pv, dyno_w)
            engine_brake.step(xb, pb, 0.0, yv[vehicle.Y_W_ENG], 0.0, 0.0, dt, yb)
        else:
            eb_req = yl_prev[blending.Y_EB_REQ]
            engine_brake.step(xb, pb, eb_req, yv_prev[vehicle.Y_W_ENG], yv_prev[vehicle.Y_GEAR],
                              yv_prev[vehicle.Y_CLUTCH], dt, yb)
            applied = 1.0 if (cmd[C_LEVER] > 0.0 or cmd[C_DEMAND] > 0.0 or eb_req > 0.0) else 0.0
            driver.step(xd, pd, pv, yv_prev, cmd[C_DRIVER_MPS], applied, cmd[C_BRAKE_EN], dt, yd,
                        yl_prev[blending.Y_BRAKE_GEAR])
            vehicle.step(xv, pv, yd[driver.Y_ACCEL], yd[driver.Y_BRAKE], yd[driver.Y_GEAR_REQ],
                         cmd[C_GRADE_RAD], yr_prev[retarder.Y_MR_DS], dt, yv, yb[engine_brake.Y_TORQUE])
        if fast_on:
            fast[k0 + i, 0] = u
            fast[k0 + i, 1] = ye_prev[ecu.Y_IP]
            fast[k0 + i, 2] = yv[vehicle.Y_V]
        if (k + 1) % log_every == 0:
            _log_row(log, log_row0 + rows, t, cmd, yv, yd, ye, yr, yc, u, yb, yl, xv)
            rows += 1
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
    models = Models(Model(xr, pr, yr), Model(xv, pv, yv), Model(xd, pd, yd), Model(xe, pe, ye),
                    Model(xc, pc, yc), Model(xb, pb, yb), Model(xl, pl, yl))
    return models, dyno_w


def initial_commands(scenario: Scenario) -> np.ndarray:
    """The command vector's constant entries (ambient, lever mapping, Bremsomatic engine-brake stage)."""
    cmd = np.zeros(N_C)
    cmd[C_AMBIENT] = scenario.ambient_degC
    cmd[C_MAPPING] = blending.MAPPING_THESIS if scenario.lever_mapping == "thesis" else blending.MAPPING_DAF
    cmd[C_BREMSO_EB] = 1.0 if scenario.bremsomatic_engine_brake else 0.0
    return cmd


def _result(scenario: Scenario, ps: ModelSet, log: np.ndarray, log_hz: float, wall: float, models: Models,
            fast: np.ndarray | None) -> Result:
    """A run's Result (no summary yet) from its log rows and the models' final states."""
    xr, xv, xb = models.retarder.x, models.vehicle.x, models.engine_brake.x
    xc, pc = models.cooling.x, models.cooling.p
    signals = {name: log[:, i].copy() for i, (name, _) in enumerate(LOG_COLUMNS)}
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
        summary: bool = True) -> Result:
    """Run a scenario closed loop in this process and return its signals and summary."""
    ps = effective_params(scenario, params)
    vec = ps.vectors()
    dt = FAST_DT_S
    if log_hz <= 0 or (1000.0 / log_hz) != int(1000.0 / log_hz) or log_hz > 1000.0:
        raise ValueError(f"log_hz = {log_hz}: must divide 1000 (e.g. 1000, 100, 50, 10)")
    log_every = int(round(1000.0 / log_hz))
    n_periods = int(round(scenario.duration_s / SLOW_DT_S))
    n_steps = n_periods * STEPS_PER_SLOW

    models, dyno_w = initial_models(scenario, ps, vec, dt)
    xr, yv, xb = models.retarder.x, models.vehicle.y, models.engine_brake.x
    xc, pc, yc = models.cooling
    inj = injection.vector() if injection else np.zeros(N_I)

    log = np.zeros((n_steps // log_every + 1, N_LOG))
    fast = np.zeros((n_steps, 3)) if record_fast else np.zeros((1, 3))
    cmd = initial_commands(scenario)
    out = Output(log, log_every, fast, bool(record_fast))

    def apply_slow(t_s: float):
        state = command_state_at(scenario, t_s)
        for key, idx in COMMAND_INDEX.items():
            cmd[idx] = state[key]
        cmd[C_GRADE_RAD] = math.atan(scenario.road.grade_pct_at(t_s, float(yv[vehicle.Y_S])) / 100.0)

    show = progress if progress is not None else (scenario.duration_s > 600.0 and sys.stderr.isatty())
    bar = Progress(scenario.duration_s, scenario.name, show)
    t_wall = time.perf_counter()
    rows = 0
    e_last = 0.0
    eb_last = 0.0
    for n in range(n_periods):
        apply_slow(n * SLOW_DT_S)
        k0 = n * STEPS_PER_SLOW
        rows += run_period(k0, STEPS_PER_SLOW, dt, cmd, inj, dyno_w, ps.air_pressure_bar, models, out, rows)
        e_now = xr[retarder.X_ENERGY]
        p_mean = (e_now - e_last) / SLOW_DT_S
        e_last = e_now
        eb_now = xb[engine_brake.X_E_COOL]
        p_eb_cool = (eb_now - eb_last) / SLOW_DT_S
        eb_last = eb_now
        cooling.step(xc, pc, p_mean, yv[vehicle.Y_W_ENG], yv[vehicle.Y_P_ENG], yv[vehicle.Y_LOAD],
                     yv[vehicle.Y_V], cmd[C_AMBIENT], SLOW_DT_S, yc, p_eb_cool)
        if n % 50 == 0:
            bar.update((n + 1) * SLOW_DT_S)
    bar.done(scenario.duration_s)
    wall = time.perf_counter() - t_wall
    res = _result(scenario, ps, log[:rows], log_hz, wall, models, fast if record_fast else None)
    if summary:
        from .summary import summarize, warn_overspeed

        res.summary = summarize(res)
        warn_overspeed(res.summary)
    return res
