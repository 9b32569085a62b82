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
- Brake gear (the automated gearbox, issue 13): while the engine brake is
  requested (`brake_gear` input), the gearbox holds the lowest gear that
  keeps the engine below `engine_brake_gear_rpm` (its maximum braking
  speed), shifting down only when the lower gear stays `brake_gear_hysteresis_rpm`
  below it, so the engine brake has its power.
- Engine speed limit: above `engine_max_rpm - overspeed_margin_rpm` the
  driver shifts up (if a gear is left) and, where the service brake is
  allowed, brakes on the excess.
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
    engine_brake_gear_rpm: float = param("rpm", 1000.0, 3500.0, "the engine brake's maximum braking speed (engine_brake.max_braking_rpm, 2,300 rpm): automated truck gearboxes hold the engine brake near it")
    brake_gear_hysteresis_rpm: float = param("rpm", 0.0, 1000.0, "assumed: a brake downshift must leave 100 rpm below the limit, so the gearbox does not hunt")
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
P_OVER_MARGIN = P["overspeed_margin_rpm"]

X_INT = 0  # accelerator integrator [0..1]
X_SINCE_SHIFT = 1  # time since the last shift request [s]
X_GEAR_REQ = 2  # requested gear
N_X = 3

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
def step(x, p, pv, v_mps, gear_now, target_mps, retarder_applied, brake_enabled, dt_s, y, brake_gear=0.0):
    """One driver decision; pv is the vehicle parameter vector (gear ratios);
    brake_gear > 0.5 while the engine brake is requested."""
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
        rpm = rpm_now
        if rpm > rpm_limit and gear < veh.N_GEARS:
            gear = brake_gear_for(p, pv, w_ds, rpm_limit, gear)
            x[X_SINCE_SHIFT] = 0.0
        elif brake_gear > 0.5:
            g = brake_gear_for(p, pv, w_ds, p[P_EB_RPM], gear)
            if g != gear:
                gear = g
                x[X_SINCE_SHIFT] = 0.0
        elif rpm > p[P_UP] and gear < veh.N_GEARS:
            gear += 1
            x[X_SINCE_SHIFT] = 0.0
        elif rpm < p[P_DOWN] and gear > 1:
            gear -= 1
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
def brake_gear_for(p, pv, w_ds_rad_s, rpm_max, gear):
    """The lowest gear (highest ratio) that keeps the engine at or below rpm_max.

    A downshift (to a lower gear than `gear`) must stay a hysteresis below
    rpm_max; an upshift happens as soon as `gear` itself is above it.
    """
    best = veh.N_GEARS
    for g in range(1, veh.N_GEARS + 1):
        rpm = w_ds_rad_s * veh.gear_ratio(pv, g) * RPM_PER_RAD_S
        limit = rpm_max if g >= gear else rpm_max - p[P_EB_HYST]
        if rpm <= limit:
            best = g
            break
    return best
