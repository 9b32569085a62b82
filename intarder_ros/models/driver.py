"""Driver: accelerator to hold a target speed, gear shifting, optional service brake.

- Accelerator: PI on speed error, output in [0, 1], integrator clamped to
  [0, 1] (anti-windup); the driver keeps off the pedal while the retarder
  lever or a torque demand is applied (thesis 6.1: accelerator uphill,
  retarder downhill).
- Gears: one gear up above `upshift_rpm`, one down below `downshift_rpm`,
  at least `shift_interval_s` between shift requests (thesis 6.1 "with gear
  shifting uphill"; the same rule keeps the engine, hence the coolant pump,
  in its working range during retarder braking).
- Service brake: only when the scenario enables it (`service_brake: true`),
  proportional to the excess over target + margin. By default the speed runs
  away once the retarder is cut back, as in thesis Fig. 6.1.
- Brake gear (the automated gearbox's engine-brake strategy, doc/r13.md):
  while the engine brake is requested or about to be used (`U_BRAKE_GEAR`
  input), the gearbox keeps the engine in one band. It holds its gear while
  the engine runs between `brake_gear_low_rpm` and the engine's maximum
  less `overspeed_margin_rpm` (or falls back into it by the end of a shift).
  Below the band it shifts down, to the lowest
  gear whose engine speed *when the shift ends* stays at or below
  `engine_brake_gear_rpm - brake_gear_hysteresis_rpm`, but not below
  `lowest_brake_gear`; above it, it shifts up to a gear that ends the shift
  at or below `engine_brake_gear_rpm`. The speed at the end of the shift is
  the present speed plus the shift time times the acceleration the truck
  will have with the clutch open (the present one without the engine's drag
  and engine-brake force, which the open clutch takes away; speed_after_shift).
  So no shift ends above the engine's maximum, a downshift ends inside the
  band below the upshift point and an upshift ends above the downshift point:
  the two rules cannot hunt. In the lowest braking gear the engine speed may
  fall below the band (the engine brake fades out near its cut-off,
  engine_brake.py); only below idle does the gearbox shift down further.
- Engine speed limit (driving, no brake gear): above `engine_max_rpm -
  overspeed_margin_rpm` the driver shifts up (if a gear is left) and, where
  the service brake is allowed, brakes on the excess (in the brake band too).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..units import RPM_PER_RAD_S
from . import vehicle as veh
from .jit import njit
from .params import index, param


@dataclass(frozen=True)
class DriverParams:
    accel_kp_s_per_m: float = param("s/m", 0.0, 10.0, "assumed: full pedal at about 3 m/s below target")
    accel_ki_1_per_m: float = param("1/m", 0.0, 10.0, "assumed: integral action removes the steady error within about 20 s")
    brake_kp_s_per_m: float = param("s/m", 0.0, 10.0, "assumed: service brake gain above target + margin")
    brake_margin_mps: float = param("m/s", 0.0, 10.0, "assumed: driver tolerates about 5 km/h over target before braking")
    upshift_rpm: float = param("rpm", 800.0, 2500.0, "assumed: economy upshift point, below the 1,000-1,400 rpm torque plateau end (doc/parameters.md §2)")
    downshift_rpm: float = param("rpm", 500.0, 2000.0, "assumed: downshift at the lower end of the torque plateau (doc/parameters.md §2)")
    shift_interval_s: float = param("s", 0.0, 30.0, "assumed: at least 3 s between shift requests (shift itself 2 s)")
    engine_brake_gear_rpm: float = param("rpm", 1000.0, 3500.0, "the engine brake's maximum braking speed (engine_brake.max_braking_rpm, 2,300 rpm): a brake shift ends at or below it; 'Keep the engine speed high!' (DAF CF manual, doc/parameters.md §6, H)")
    brake_gear_hysteresis_rpm: float = param("rpm", 0.0, 1000.0, "assumed, because the AMT's margin is n/f: a brake downshift ends 100 rpm below the maximum braking speed, room for the error of the speed predicted over the shift")
    brake_gear_low_rpm: float = param("rpm", 500.0, 3000.0, "below it the gearbox shifts down for the engine brake: 'recommended engine braking speed is above 1,800 rpm and below the rated speed' (doc/parameters.md §6, M)")
    lowest_brake_gear: float = param("-", 1.0, 12.0, "assumed, because the TraXon's limit is n/f: 4th; a DAF LF-based truck's automatic shifts down for the engine brake no lower than 2nd (doc/parameters.md §6, M), a gear of about half its 1st's ratio; half this gearbox's 1st (14.93) lies between 3rd and 4th")
    overspeed_margin_rpm: float = param("rpm", 0.0, 1000.0, "assumed: the driver acts 100 rpm below the engine's maximum speed (vehicle.engine_max_rpm)")


P = index(DriverParams)
P_KP = P["accel_kp_s_per_m"]
P_KI = P["accel_ki_1_per_m"]
P_KB = P["brake_kp_s_per_m"]
P_MARGIN = P["brake_margin_mps"]
P_UP = P["upshift_rpm"]
P_DOWN = P["downshift_rpm"]
P_INTERVAL = P["shift_interval_s"]
P_EB_RPM = P["engine_brake_gear_rpm"]
P_EB_HYST = P["brake_gear_hysteresis_rpm"]
P_BAND_LOW = P["brake_gear_low_rpm"]
P_LOWEST = P["lowest_brake_gear"]
P_OVER_MARGIN = P["overspeed_margin_rpm"]

X_INT = 0  # accelerator integrator [0..1]
X_SINCE_SHIFT = 1  # time since the last shift request [s]
X_GEAR_REQ = 2  # requested gear
N_X = 3

# inputs u (step's input vector)
U_TARGET_MPS = 0  # the speed the driver holds [m/s]
U_RETARDER_APPLIED = 1  # retarder lever, torque demand or engine brake applied: off the pedal [0/1]
U_BRAKE_ENABLED = 2  # the service brake may be used [0/1]
U_BRAKE_GEAR = 3  # the engine brake requested or about to be used (blending.Y_BRAKE_GEAR) [0/1]
N_U = 4

Y_ACCEL = 0
Y_BRAKE = 1
Y_GEAR_REQ = 2
N_Y = 3


def make_state(gear: int) -> np.ndarray:
    x = np.zeros(N_X)
    x[X_GEAR_REQ] = gear
    x[X_SINCE_SHIFT] = 1e9
    return x


@njit(cache=True)
def step(x, p, pv, yv, u, dt_s, y):
    """One driver decision over dt_s [s] on the vehicle's previous outputs yv (vehicle.Y_*): state
    x (X_*), parameters p (P_*), pv the vehicle parameter vector (gear ratios), inputs u (U_*:
    target speed, retarder applied, service brake enabled, brake gear), outputs y (Y_*)."""
    target_mps, retarder_applied = u[U_TARGET_MPS], u[U_RETARDER_APPLIED]
    brake_enabled, brake_gear = u[U_BRAKE_ENABLED], u[U_BRAKE_GEAR]
    v_mps = yv[veh.Y_V]
    gear_now = yv[veh.Y_GEAR]
    e = target_mps - v_mps
    if retarder_applied > 0.5:
        x[X_INT] = 0.0
        accel = 0.0
    else:
        x[X_INT] = min(max(x[X_INT] + p[P_KI] * e * dt_s, 0.0), 1.0)
        accel = min(max(p[P_KP] * e + x[X_INT], 0.0), 1.0)
    brake = 0.0
    if brake_enabled > 0.5:
        over = v_mps - target_mps - p[P_MARGIN]
        if over > 0.0:
            brake = min(p[P_KB] * over, 1.0)
            accel = 0.0
            x[X_INT] = 0.0

    x[X_SINCE_SHIFT] += dt_s
    gear = int(x[X_GEAR_REQ])
    w_ds = v_mps / pv[veh.P_R] * pv[veh.P_IA]
    rpm_now = w_ds * veh.gear_ratio(pv, gear) * RPM_PER_RAD_S
    rpm_limit = pv[veh.P_ENG_MAX] - p[P_OVER_MARGIN]
    if gear_now >= 1 and x[X_SINCE_SHIFT] >= p[P_INTERVAL]:
        if brake_gear > 0.5:
            g = brake_gear_for(p, pv, v_mps, speed_after_shift(pv, yv), gear)
        else:
            g = _driving_gear(p, pv, w_ds, rpm_now, rpm_limit, gear)
        if g != gear:
            gear = g
            x[X_SINCE_SHIFT] = 0.0
    if brake_enabled > 0.5 and rpm_now > rpm_limit and gear_now >= 1:
        # keep the engine inside its speed range with the service brake
        over_mps = (rpm_now - rpm_limit) / max(rpm_now, 1.0) * v_mps
        brake = max(brake, min(p[P_KB] * over_mps, 1.0))
        accel = 0.0
        x[X_INT] = 0.0
    x[X_GEAR_REQ] = gear
    y[Y_ACCEL] = accel
    y[Y_BRAKE] = brake
    y[Y_GEAR_REQ] = gear


@njit(cache=True)
def _driving_gear(p, pv, w_ds, rpm, rpm_limit, gear):
    """Driving (no brake gear): up above the engine speed limit or `upshift_rpm`, one
    down below `downshift_rpm`."""
    if rpm > rpm_limit and gear < veh.N_GEARS:
        return _lowest_gear_below(pv, w_ds, rpm_limit, rpm_limit - p[P_EB_HYST], gear)
    if rpm > p[P_UP] and gear < veh.N_GEARS:
        return gear + 1
    if rpm < p[P_DOWN] and gear > 1:
        return gear - 1
    return gear


@njit(cache=True)
def _lowest_gear_below(pv, w_ds_rad_s, rpm_max, rpm_max_down, gear):
    """The lowest gear (highest ratio) whose engine speed is at most rpm_max, or
    rpm_max_down for a gear below `gear`."""
    for g in range(1, veh.N_GEARS + 1):
        rpm = w_ds_rad_s * veh.gear_ratio(pv, g) * RPM_PER_RAD_S
        if rpm <= (rpm_max if g >= gear else rpm_max_down):
            return g
    return veh.N_GEARS


@njit(cache=True)
def rpm_in_gear(pv, v_mps, gear):
    """Engine speed [rpm] at vehicle speed v_mps in `gear` (clutch closed)."""
    return v_mps / pv[veh.P_R] * pv[veh.P_IA] * veh.gear_ratio(pv, gear) * RPM_PER_RAD_S


@njit(cache=True)
def speed_after_shift(pv, yv):
    """The speed [m/s] at which a shift started now would end: the present acceleration
    without the engine's force at the wheels (drag or drive, and the engine brake), which
    the open clutch takes away for the shift time; the AMT knows acceleration and engine
    torque (the engine sends its torque on the bus)."""
    r = pv[veh.P_R]
    ia = pv[veh.P_IA]
    i_tot = veh.gear_ratio(pv, yv[veh.Y_GEAR]) * ia
    m_gap = pv[veh.P_MASS] + pv[veh.P_JW] / (r * r)
    m_eff = m_gap + pv[veh.P_JE] * (i_tot / r) ** 2
    f_engine = yv[veh.Y_T_DS] * ia / r - yv[veh.Y_F_EB]
    a_gap = (yv[veh.Y_ACC] * m_eff - f_engine) / m_gap
    return max(yv[veh.Y_V] + a_gap * pv[veh.P_T_SHIFT], 0.0)


@njit(cache=True)
def brake_gear_for(p, pv, v_now, v_after, gear):
    """The gear for the engine brake (one band, module docstring): hold `gear` while its
    engine speed is inside [brake_gear_low_rpm, engine max - overspeed margin]; above it
    (and still above it at v_after, the speed [m/s] a shift started now would end at)
    shift up to a gear ending the shift at most at engine_brake_gear_rpm;
    below it shift down to the lowest gear, not below lowest_brake_gear, ending the shift
    at most hysteresis below that; below idle one gear down."""
    rpm = rpm_in_gear(pv, v_now, gear)
    up = pv[veh.P_ENG_MAX] - p[P_OVER_MARGIN]
    if rpm > up and rpm_in_gear(pv, v_after, gear) > up and gear < veh.N_GEARS:
        g = gear + 1
        while g < veh.N_GEARS and rpm_in_gear(pv, v_after, g) > p[P_EB_RPM]:
            g += 1
        return g
    lowest = int(p[P_LOWEST])
    g = gear
    if rpm < p[P_BAND_LOW]:
        while g > lowest and rpm_in_gear(pv, v_after, g - 1) <= p[P_EB_RPM] - p[P_EB_HYST]:
            g -= 1
    if g == gear and rpm < pv[veh.P_IDLE] and gear > 1:
        g = gear - 1  # below idle even in the lowest braking gear: down, as when driving
    return g
