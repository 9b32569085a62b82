"""Open-loop replay of one model from recorded inputs.

Each function drives one model's compiled step function (the very code the
engine and the nodes run; no physics here) with input arrays recorded
elsewhere, a run's signals.csv, a rosbag or a test rig, and returns that
model's outputs at the input time stamps. Uses: parameter identification
(`intarder fit`), validation of a recording against the model, and unit tests.

Conventions shared by all three functions
-----------------------------------------
- Inputs are 1-D numpy arrays of equal length on one strictly increasing
  time base `t_s` [s] (need not be uniform: bag messages, a 100 Hz log);
  scalars are broadcast. Units are SI (rad/s, m/s, W, rad), temperatures in
  degC, as REP 103 and the models; :func:`inputs_from_signals` converts
  a run's logged signals (km/h, rpm, %, kW) once.
- The model runs on its own fixed step `dt_s` (retarder and vehicle 1 ms,
  cooling 0.1 s: the engine's rates) on a grid aligned to multiples of
  dt_s: step j ends at te_j = (k0 + j) dt_s, k0 = ceil(t_s[0] / dt_s),
  up to t_s[-1]. Step j consumes the inputs at its end time te_j, either
  held (``interp="hold"``: the latest sample at or before te_j, as a node
  sees the latest message) or linearly interpolated (``interp="linear"``).
  This is the engine's log convention: a row at time t holds the input the
  step ending at t used, and that step's output.
- Outputs are returned at the input time stamps: the output of the latest
  step ending at or before t (sample-and-hold); before the first step
  ends, the initial output.
- Replaying an engine log exactly needs the engine's Jacobi order (each
  model's step k sees the other models' outputs of step k-1): with
  ``engine_log=True`` :func:`inputs_from_signals` delays those inputs by
  one 1 ms step. A 1 kHz log (`intarder sim --log-hz 1000`) then replays
  to float precision; a 100 Hz log replays to within the error of holding
  inputs for 10 ms.
- Returned: dict output name -> array (len(t_s)), names from the model's
  OUTPUT_NAMES (retarder: "torque_ds_Nm", ...), plus "t_s".
- `params`: the model's parameter dataclass (RetarderParams, ...), its
  float vector, or None for the package defaults
  (`intarder_ros.models.parameter_set.load()`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ..models import cooling, retarder, vehicle
from ..models.jit import njit
from ..models.params import vector
from ..units import KMH_PER_MPS, RPM_PER_RAD_S

RETARDER_DT_S = 1e-3
VEHICLE_DT_S = 1e-3
COOLING_DT_S = 0.1


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------

def _param_vector(params, section: str) -> np.ndarray:
    if params is None:
        from ..models.parameter_set import section as load_section

        return vector(load_section(section))
    if isinstance(params, np.ndarray):
        return np.asarray(params, dtype=np.float64)
    return vector(params)


def _time_base(t_s) -> np.ndarray:
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError("t_s must be a 1-D array of at least 2 time stamps [s]")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        raise ValueError("t_s must be finite and strictly increasing")
    return t


def _as_input(x, t: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        return np.full(t.size, float(a))
    if a.shape != t.shape:
        raise ValueError(f"{name}: expected {t.size} samples like t_s, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains NaN or inf")
    return a


def _grid(t: np.ndarray, dt_s: float) -> np.ndarray:
    """Step end times: multiples of dt_s from the first at or after t[0] up to t[-1]."""
    k0 = math.ceil(t[0] / dt_s - 1e-9)
    k1 = math.floor(t[-1] / dt_s + 1e-9)
    if k1 < k0:
        raise ValueError(f"the record ({t[0]} .. {t[-1]} s) is shorter than one model step of {dt_s} s")
    return dt_s * np.arange(k0, k1 + 1)


def resample(t: np.ndarray, x: np.ndarray, tq: np.ndarray, interp: str = "hold") -> np.ndarray:
    """x(t) at times tq: 'hold' (latest sample at or before tq) or 'linear'."""
    if interp == "linear":
        return np.interp(tq, t, x)
    if interp != "hold":
        raise ValueError(f"interp = {interp!r}: valid 'hold', 'linear'")
    i = np.searchsorted(t, tq + 1e-9, side="right") - 1
    return x[np.clip(i, 0, t.size - 1)]


def _outputs_at(t: np.ndarray, t_end_steps: np.ndarray, y_steps: np.ndarray, y0: np.ndarray,
                names, strict: bool = False) -> dict:
    """Sample-and-hold of step outputs (ending at t_end_steps) at the times t.

    strict: a step's output is visible only after its end time, not at it.
    """
    tol = 1e-6 * (t_end_steps[1] - t_end_steps[0]) if t_end_steps.size > 1 else 1e-9
    i = np.searchsorted(t_end_steps, t + (-tol if strict else tol), side="right") - 1
    ys = np.vstack([y0[None, :], y_steps])
    rows = ys[i + 1]
    out = {"t_s": t.copy()}
    for k, name in enumerate(names):
        out[name] = rows[:, k].copy()
    return out


# --------------------------------------------------------------------------
# retarder
# --------------------------------------------------------------------------

@njit(cache=True)
def _retarder_loop(x, p, ins, dt_s, y, ys):
    """One retarder step of dt_s [s] a sample of ins, the arrays (Ip [A], Ib [0/1], air pressure
    [bar], driveshaft speed [rad/s]); ys gets each step's outputs."""
    ip, ib, psys, w_ds = ins
    for k in range(ip.size):
        retarder.step(x, p, ip[k], ib[k], psys[k], w_ds[k], dt_s, y)
        ys[k, :] = y


def replay_retarder(t_s, ip_A, ib, psys_bar, w_ds_rad_s, *, params=None, dt_s: float = RETARDER_DT_S,
                    interp: str = "hold", full_booster: bool = True) -> dict:
    """Retarder outputs from recorded valve currents, air pressure and shaft speed.

    Parameters
    ----------
    t_s : (n,) time stamps [s], strictly increasing.
    ip_A : (n,) or scalar: proportional-valve current Ip into the retarder [A]
        (the engine's logged `ip`, i.e. u after the summing node).
    ib : (n,) or scalar: booster valve signal [0/1].
    psys_bar : (n,) or scalar: vehicle air pressure on the booster [bar].
    w_ds_rad_s : (n,) or scalar: driveshaft speed [rad/s].
    params : RetarderParams, its vector, or None (package defaults).
    dt_s : model step [s] (1 ms: the plant rate the model is written for).
    interp : "hold" or "linear" sampling of the inputs (see module doc).
    full_booster : start with the booster accumulator full (as the engine).

    Returns
    -------
    dict: "t_s" and every name of retarder.OUTPUT_NAMES at t_s, e.g.
    "torque_ds_Nm" (braking torque at the driveshaft [Nm]), "power_W",
    "steering_pressure_bar", "fill". The circuit starts empty.
    """
    t = _time_base(t_s)
    p = _param_vector(params, "retarder")
    tg = _grid(t, dt_s)
    ins = [resample(t, _as_input(v, t, n), tg, interp) for v, n in
           ((ip_A, "ip_A"), (ib, "ib"), (psys_bar, "psys_bar"), (w_ds_rad_s, "w_ds_rad_s"))]
    x = retarder.make_state(p, dt_s, full_booster=full_booster)
    y = np.zeros(retarder.N_Y)
    ys = np.zeros((tg.size, retarder.N_Y))
    _retarder_loop(x, p, tuple(ins), dt_s, y, ys)
    return _outputs_at(t, tg, ys, np.zeros(retarder.N_Y), retarder.OUTPUT_NAMES)


# --------------------------------------------------------------------------
# cooling
# --------------------------------------------------------------------------

@njit(cache=True)
def _cooling_loop(x, p, us, dt_s, y, ys):
    """One cooling step of dt_s [s] a row of the input table us (its columns cooling.U_*);
    ys gets each step's outputs."""
    for k in range(us.shape[0]):
        cooling.step(x, p, us[k], dt_s, y)
        ys[k, :] = y


def mean_over_steps(t: np.ndarray, x: np.ndarray, t_end: np.ndarray, dt_s: float) -> np.ndarray:
    """Mean of x(t) over each step (t_end - dt, t_end], from its trapezoidal integral.

    The record is extended at both ends with its first and last value.
    """
    e = np.concatenate(([0.0], np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t))))

    def energy(tq):
        return np.interp(tq, t, e) + np.where(tq < t[0], (tq - t[0]) * x[0], 0.0) \
            + np.where(tq > t[-1], (tq - t[-1]) * x[-1], 0.0)

    return (energy(t_end) - energy(t_end - dt_s)) / dt_s


def replay_cooling(t_s, retarder_power_W, engine_speed_rad_s, engine_power_W, engine_load,
                   vehicle_speed_mps, ambient_degC, initial_temp_degC: float, *, params=None,
                   dt_s: float = COOLING_DT_S, interp: str = "linear",
                   outputs_after_step_end: bool = False) -> dict:
    """Cooling-circuit temperatures from recorded heat sources and speeds.

    Parameters
    ----------
    t_s : (n,) time stamps [s], strictly increasing.
    retarder_power_W : (n,) retarder braking power Pr = Mr w_r [W]; each
        model step gets its mean over the step (energy preserved), as the
        engine hands the cooling model the mean power of its 0.1 s period.
    engine_speed_rad_s : (n,) engine speed [rad/s] (coolant pump, fan drive).
    engine_power_W : (n,) engine power [W], negative while motoring.
    engine_load : (n,) engine load, fraction of full-load torque [0..1].
    vehicle_speed_mps : (n,) vehicle speed [m/s] (ram air on the radiator).
    ambient_degC : (n,) or scalar ambient temperature [degC].
    initial_temp_degC : uniform circuit temperature at t_s[0] [degC].
    params : CoolingParams, its vector, or None (package defaults).
    dt_s : model step [s] (0.1 s: the engine's thermal rate).
    interp : sampling of the non-power inputs at each step's end.
    outputs_after_step_end : a step's output shows only after its end time
        (the engine logs a row at a 0.1 s boundary before the cooling step
        of that boundary); :func:`inputs_from_signals` sets it for engine logs.

    Returns
    -------
    dict: "t_s" and every name of cooling.OUTPUT_NAMES at t_s, e.g.
    "retarder_outlet_degC" (T_ret_out), "engine_outlet_degC",
    "radiator_degC", "retarder_sensor_degC", "ntc_ohm".
    """
    t = _time_base(t_s)
    p = _param_vector(params, "cooling")
    tg = _grid(t, dt_s)
    p_ret = mean_over_steps(t, _as_input(retarder_power_W, t, "retarder_power_W"), tg, dt_s)
    rest = [resample(t, _as_input(v, t, n), tg, interp) for v, n in
            ((engine_speed_rad_s, "engine_speed_rad_s"), (engine_power_W, "engine_power_W"),
             (engine_load, "engine_load"), (vehicle_speed_mps, "vehicle_speed_mps"),
             (ambient_degC, "ambient_degC"))]
    x = cooling.make_state(p, dt_s, float(initial_temp_degC))
    y0 = cooling.initial_outputs(p, float(initial_temp_degC))
    y = y0.copy()
    ys = np.zeros((tg.size, cooling.N_Y))
    us = np.zeros((tg.size, cooling.N_U))  # no engine-brake heat (U_P_EB_COOLANT_W 0)
    us[:, cooling.U_P_RET_W] = p_ret
    for col, values in zip((cooling.U_W_ENG_RAD_S, cooling.U_P_ENG_W, cooling.U_LOAD, cooling.U_V_MPS,
                            cooling.U_T_AMB_DEGC), rest):
        us[:, col] = values
    _cooling_loop(x, p, us, dt_s, y, ys)
    return _outputs_at(t, tg, ys, y0, cooling.OUTPUT_NAMES, strict=outputs_after_step_end)


# --------------------------------------------------------------------------
# vehicle
# --------------------------------------------------------------------------

@njit(cache=True)
def _vehicle_loop(x, p, us, dt_s, y, ys):
    """One vehicle step of dt_s [s] a row of the input table us (its columns vehicle.U_*);
    ys gets each step's outputs."""
    for k in range(us.shape[0]):
        vehicle.step(x, p, us[k], dt_s, y)
        ys[k, :] = y


def held_gear(gear) -> np.ndarray:
    """Gear request from a logged gear signal that reads 0 while shifting.

    A shift starts when the driver requests a new gear, and the log shows 0
    until it ends, then the new gear: so a 0 is replaced by the next gear
    >= 1 (the target), trailing zeros by the last gear.
    """
    g = np.asarray(gear, dtype=float).copy()
    nxt = next((v for v in g[::-1] if v >= 1), vehicle.N_GEARS)
    for i in range(g.size - 1, -1, -1):
        if g[i] >= 1:
            nxt = g[i]
        else:
            g[i] = nxt
    return g


def replay_vehicle(t_s, accel, brake, gear, grade_rad, retarder_torque_ds_Nm, initial_speed_mps: float,
                   *, params=None, dt_s: float = VEHICLE_DT_S, interp: str = "hold") -> dict:
    """Vehicle speed and engine operating point from recorded driver inputs and retarder torque.

    Parameters
    ----------
    t_s : (n,) time stamps [s], strictly increasing.
    accel : (n,) accelerator [0..1].
    brake : (n,) service brake [0..1].
    gear : (n,) requested gear 1..12 (values < 1, e.g. a logged 0 while
        shifting, become the gear shifted to: see :func:`held_gear`).
    grade_rad : (n,) or scalar road slope angle [rad], positive uphill.
    retarder_torque_ds_Nm : (n,) retarder braking torque at the driveshaft [Nm].
    initial_speed_mps : vehicle speed at t_s[0] [m/s]; the initial gear is
        gear[0] (the engine speed follows from it).
    params : VehicleParams, its vector, or None (package defaults).
    dt_s : model step [s] (1 ms).
    interp : sampling of the inputs (see module doc).

    Returns
    -------
    dict: "t_s" and every name of vehicle.OUTPUT_NAMES at t_s, e.g.
    "speed_mps", "driveshaft_rad_s", "engine_rad_s", "engine_power_W",
    "engine_load", "accel_mps2".
    """
    t = _time_base(t_s)
    p = _param_vector(params, "vehicle")
    tg = _grid(t, dt_s)
    g = held_gear(_as_input(gear, t, "gear"))
    ins = [resample(t, _as_input(v, t, n), tg, interp) for v, n in
           ((accel, "accel"), (brake, "brake"), (g, "gear"), (grade_rad, "grade_rad"),
            (retarder_torque_ds_Nm, "retarder_torque_ds_Nm"))]
    ins[2] = np.round(ins[2])
    x = vehicle.make_state(p, float(initial_speed_mps))
    x[vehicle.X_GEAR] = min(max(int(g[0]), 1), vehicle.N_GEARS)
    ig = vehicle.gear_ratio(p, x[vehicle.X_GEAR])
    w_ds0 = float(initial_speed_mps) / p[vehicle.P_R] * p[vehicle.P_IA]
    x[vehicle.X_W_ENG] = max(w_ds0 * ig, p[vehicle.P_IDLE] / RPM_PER_RAD_S)
    y0 = np.zeros(vehicle.N_Y)
    y0[vehicle.Y_V] = x[vehicle.X_V]
    y0[vehicle.Y_W_DS] = w_ds0
    y0[vehicle.Y_W_ENG] = x[vehicle.X_W_ENG]
    y0[vehicle.Y_GEAR] = x[vehicle.X_GEAR]
    y = y0.copy()
    ys = np.zeros((tg.size, vehicle.N_Y))
    us = np.zeros((tg.size, vehicle.N_U))  # no engine brake (U_T_EB_NM 0)
    for col, values in zip((vehicle.U_ACCEL, vehicle.U_BRAKE, vehicle.U_GEAR_REQ, vehicle.U_GRADE_RAD,
                            vehicle.U_M_RET_DS_NM), ins):
        us[:, col] = values
    _vehicle_loop(x, p, us, dt_s, y, ys)
    return _outputs_at(t, tg, ys, y0, vehicle.OUTPUT_NAMES)


# --------------------------------------------------------------------------
# inputs from a run's logged signals (names and units of engine.LOG_COLUMNS)
# --------------------------------------------------------------------------


ENGINE_STEP_S = 1e-3


def _delayed(t: np.ndarray, x: np.ndarray, delay_s: float, x0: float) -> np.ndarray:
    """x(t - delay) on the time base t (held), x0 before the record starts."""
    tq = t - delay_s
    out = resample(t, x, tq, "hold")
    return np.where(tq < t[0] - 1e-9, x0, out)


def _cooling_inputs(sig, t, ambient_degC, engine_log, initial_speed_mps, params) -> dict:
    """replay_cooling's inputs (see inputs_from_signals); engine power and load
    from a vehicle replay when the signals do not carry them."""
    if ambient_degC is None:
        raise ValueError("cooling replay needs the ambient temperature (not in the log)")
    if "engine_power" in sig and "engine_load" in sig:
        p_eng = np.asarray(sig["engine_power"], float) * 1e3
        load = np.asarray(sig["engine_load"], float)
    else:
        kw = inputs_from_signals(sig, "vehicle", engine_log=engine_log, initial_speed_mps=initial_speed_mps)
        veh = replay_vehicle(**kw, params=None if params is None else params.vehicle)
        p_eng, load = veh["engine_power_W"], veh["engine_load"]
    return {"t_s": t, "retarder_power_W": np.asarray(sig["retarder_power"], float) * 1e3,
            "engine_speed_rad_s": np.asarray(sig["engine_speed"], float) / RPM_PER_RAD_S,
            "engine_power_W": p_eng, "engine_load": load,
            "vehicle_speed_mps": np.asarray(sig["speed"], float) / KMH_PER_MPS,
            "ambient_degC": float(ambient_degC),
            "initial_temp_degC": float(np.asarray(sig["retarder_outlet_temp"], float)[0]),
            "outputs_after_step_end": bool(engine_log)}


def inputs_from_signals(sig: Mapping[str, np.ndarray], model: str, air_pressure_bar: float = 8.0,
                        ambient_degC: float | None = None, engine_log: bool = True,
                        initial_speed_mps: float | None = None, params=None) -> dict:
    """Keyword arguments for replay_<model> from logged signals (signals.csv names and units).

    Parameters
    ----------
    sig : mapping name -> array with the engine's log names and units
        (t [s], ip [A], ib [-], driveshaft_speed [rpm], retarder_power [kW],
        engine_speed [rpm], speed [km/h], accelerator [-], service_brake [-],
        gear [-], grade [%], torque_ds [Nm], retarder_outlet_temp [degC]).
    model : "retarder" | "cooling" | "vehicle".
    air_pressure_bar : booster air pressure (not logged) [bar].
    ambient_degC : ambient temperature (not logged) [degC]; required for cooling.
    engine_log : the signals come from the in-process engine (or the
        lockstep node graph): delay the inputs that are other models'
        outputs by one 1 ms step (Jacobi order, see the module doc). False
        for measurements, where no such order exists.
    initial_speed_mps : vehicle speed at the start [m/s] (default: the
        first logged speed, which is already one step old).
    params : ModelSet for the cooling inputs' vehicle replay (None: defaults).

    Returns
    -------
    dict of SI inputs named as the replay function's parameters (no
    params; for cooling also outputs_after_step_end = engine_log). The engine does not log engine power and load, which the
    cooling model needs: unless the signals carry "engine_power" [kW] and
    "engine_load" [-], they come from :func:`replay_vehicle` on the same
    signals (open loop, so they follow the logged speed only as closely as
    the vehicle replay does).
    """
    t = np.asarray(sig["t"], dtype=float)
    d = ENGINE_STEP_S if engine_log else 0.0
    if model == "retarder":
        w_ds = np.asarray(sig["driveshaft_speed"], float) / RPM_PER_RAD_S
        ib = np.asarray(sig["ib"], float)
        return {"t_s": t, "ip_A": np.asarray(sig["ip"], float),
                "ib": _delayed(t, ib, d, 0.0) if d else ib,
                "psys_bar": air_pressure_bar,
                "w_ds_rad_s": _delayed(t, w_ds, d, w_ds[0]) if d else w_ds}
    if model == "vehicle":
        m_ret = np.asarray(sig["torque_ds"], float)
        v0 = float(np.asarray(sig["speed"], float)[0]) / KMH_PER_MPS if initial_speed_mps is None \
            else float(initial_speed_mps)
        return {"t_s": t, "accel": np.asarray(sig["accelerator"], float),
                "brake": np.asarray(sig["service_brake"], float), "gear": np.asarray(sig["gear"], float),
                "grade_rad": np.arctan(np.asarray(sig["grade"], float) / 100.0),
                "retarder_torque_ds_Nm": _delayed(t, m_ret, d, 0.0) if d else m_ret,
                "initial_speed_mps": v0}
    if model == "cooling":
        return _cooling_inputs(sig, t, ambient_degC, engine_log, initial_speed_mps, params)
    raise ValueError(f"model = {model!r}: valid retarder, cooling, vehicle")


REPLAY = {"retarder": replay_retarder, "cooling": replay_cooling, "vehicle": replay_vehicle}
