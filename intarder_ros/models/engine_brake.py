"""Engine brake: exhaust brake plus compression-release brake of the PACCAR
MX-13 class (the thesis names it as left out of its model, 5.2).

Braking torque at the crankshaft, on top of the engine's own motoring
friction (vehicle.py, fuel cut):

    T_eb = level * (T_exhaust(n) + T_compression(n))   gear engaged and clutch closed, else 0
    active = gear engaged and clutch closed and the speed window open

- Speed window with hysteresis: it closes when n falls below `min_engine_rpm`
  (the cut-off, so the engine cannot stall) and opens again only above
  `min_engine_rpm + cut_in_hysteresis_rpm` (the cut-in), so an engine
  speed hovering at the cut-off cannot switch the brake on and off.
- Low-speed fade: between the cut-in and the cut-off the engine ECU lets
  through a share of the torque falling linearly to 0 at the cut-off
  (low_speed_fade), so an engine slowing into its cut-off meets no torque
  step, and a truck held at full request settles above the cut-off.

- Tables against engine speed n (piecewise linear, clamped), shaped so that
  T_eb + |T_motoring| reaches the MX-13's 360 kW maximum (doc/parameters.md §2)
  at `max_braking_rpm`.
- Response: every switching of the valves, on or off, whether the request
  changes or the speed window opens or closes, reaches the brake after the
  valve dead time `valve_delay_s` (solenoid, oil pressure at the rocker
  actuators, air cylinder of the exhaust flap); level changes while it is on
  pass at once. While the clutch is open (a shift) there is no torque. `level` follows the command as a first-order lag,
  `build_up_tau_s` rising (exhaust back pressure, cylinder charge) and
  `release_tau_s` falling. The request is a fraction [0..1] (continuous;
  the real brake switches cylinder groups).
- Heat: the absorbed power T_eb * w_eng leaves as hot compressed air with
  the exhaust, a share `coolant_heat_share` through the cylinder walls into
  the engine coolant (cooling.py, the `U_P_EB_COOLANT_W` input).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..units import RPM_PER_RAD_S
from .jit import njit
from .params import index, param

N_TABLE = 8

_CURVE = ("assumed shape (rises with speed: air mass per cycle and cylinder pressure grow); "
          "scaled so that exhaust + compression + motoring friction give the MX-13's 360 kW maximum "
          "(doc/parameters.md §2, engine brake row, H) at 2,300 rpm")


@dataclass(frozen=True)
class EngineBrakeParams:
    speed_table_rpm: tuple = param("rpm", 0.0, 4000.0, "assumed: table speeds from near idle to above the 2,300 rpm no-load speed (DAF XE, doc/parameters.md §2, H)", length=N_TABLE)
    exhaust_torque_Nm: tuple = param("Nm", 0.0, 3000.0, "exhaust flap (back pressure) part: " + _CURVE, length=N_TABLE)
    compression_torque_Nm: tuple = param("Nm", 0.0, 5000.0, "compression-release part: " + _CURVE, length=N_TABLE)
    valve_delay_s: float = param("s", 0.0, 2.0, "assumed, because n/f: solenoid + oil pressure at the rocker actuators and exhaust flap cylinder, about 0.15 s")
    build_up_tau_s: float = param("s", 0.01, 5.0, "assumed, because n/f: exhaust back pressure and cylinder charge build up within about 1 s (like the Intarder's 'within one second', doc/parameters.md §1)")
    release_tau_s: float = param("s", 0.01, 5.0, "assumed: release is faster than build-up (flap and valves open, no fill)")
    min_engine_rpm: float = param("rpm", 0.0, 2000.0, "cut-off: 900 rpm, the minimum operating speed of a DDEC engine brake (doc/parameters.md §6, M; the MX-13's own is n/f), well above idle (525-575 rpm, §2) so the engine cannot stall")
    cut_in_hysteresis_rpm: float = param("rpm", 0.0, 1000.0, "cut-in 200 rpm above the cut-off: an exhaust brake active only from 1,100 rpm with the DDEC 900 rpm cut-off (doc/parameters.md §6, M); between them the engine ECU fades the torque out linearly: assumed, because the MX-13's low-speed control is n/f (a DDEC modulates braking power progressively, §6, M)")
    max_braking_rpm: float = param("rpm", 1000.0, 3500.0, "speed of the 360 kW maximum in this curve (assumed 2,300 rpm = DAF XE no-load speed, doc/parameters.md §2); the gearbox holds a gear below it while the engine brake is on")
    coolant_heat_share: float = param("-", 0.0, 1.0, "assumed, because n/f: most compression-release work leaves with the exhaust air; the DAF brochure's 'independent of engine temperature' (doc/parameters.md §2, H) fits a small coolant share, 10 %")
    reference_torque_Nm: float = param("Nm", 100.0, 10000.0, "100 % of the engine retarder's ERC1 torque (RC SPN 556): the curve's maximum 1,180 Nm at 2,300 rpm, rounded up (derived)")


P = index(EngineBrakeParams)
P_N = P["speed_table_rpm"]
P_T_EXH = P["exhaust_torque_Nm"]
P_T_CMP = P["compression_torque_Nm"]
P_DELAY = P["valve_delay_s"]
P_TAU_UP = P["build_up_tau_s"]
P_TAU_DOWN = P["release_tau_s"]
P_MIN_RPM = P["min_engine_rpm"]
P_CUT_IN = P["cut_in_hysteresis_rpm"]
P_MAX_RPM = P["max_braking_rpm"]
P_COOL = P["coolant_heat_share"]
P_MREF = P["reference_torque_Nm"]

X_PENDING = 0  # latest valve command (request inside the speed window) [0..1]
X_TIMER = 1  # time since the valve command last switched on/off [s]
X_CMD = 2  # valve command after the dead time [0..1]
X_LEVEL = 3  # lagged level [0..1]
X_E = 4  # absorbed work at the crankshaft [J]
X_E_EXH = 5  # heat to the exhaust [J]
X_E_COOL = 6  # heat to the coolant [J]
X_WINDOW = 7  # engine speed window open (hysteresis between cut-off and cut-in) [0/1]
X_A_UP = 8  # the level lag's step factors 1 - exp(-dt/tau), rising ...
X_A_DOWN = 9  # ... and falling, ...
X_A_DT = 10  # ... for this step [s] ...
X_A_TAU_UP = 11  # ... and these time constants [s] (recomputed when one changes)
X_A_TAU_DOWN = 12
N_X = 13

Y_TORQUE = 0  # braking torque at the crankshaft [Nm] (positive = braking)
Y_POWER = 1  # absorbed power [W]
Y_LEVEL = 2  # level [0..1]
Y_REQUEST = 3  # request [0..1]
Y_ACTIVE = 4  # conditions met: gear engaged, clutch closed, speed window open [0/1]
Y_AVAILABLE = 5  # full-level torque at the present speed [Nm] (0 when not active)
Y_HEAT_EXH = 6  # heat to exhaust [W]
Y_HEAT_COOL = 7  # heat to coolant [W]
Y_E = 8  # absorbed work [J]
Y_E_COOL = 9  # heat to coolant [J]
N_Y = 10
OUTPUT_NAMES = (
    "torque_Nm", "power_W", "level", "request", "active", "available_torque_Nm",
    "heat_to_exhaust_W", "heat_to_coolant_W", "energy_J", "energy_to_coolant_J",
)


def make_state() -> np.ndarray:
    x = np.zeros(N_X)
    x[X_TIMER] = 1e9
    x[X_WINDOW] = 1.0  # a running engine: the window closes once it falls below the cut-off
    return x


@njit(cache=True)
def table(p, col, rpm):
    """Torque table lookup at rpm (clamped)."""
    if rpm <= p[P_N]:
        return p[col]
    for i in range(1, N_TABLE):
        if rpm <= p[P_N + i]:
            f = (rpm - p[P_N + i - 1]) / (p[P_N + i] - p[P_N + i - 1])
            return p[col + i - 1] + f * (p[col + i] - p[col + i - 1])
    return p[col + N_TABLE - 1]


@njit(cache=True)
def full_torque(p, rpm):
    """Exhaust + compression-release torque at full level [Nm]."""
    return table(p, P_T_EXH, rpm) + table(p, P_T_CMP, rpm)


@njit(cache=True)
def speed_window(x, p, rpm):
    """The engine-speed window with hysteresis: closes below the cut-off, opens above the cut-in."""
    if rpm < p[P_MIN_RPM]:
        x[X_WINDOW] = 0.0
    elif rpm >= p[P_MIN_RPM] + p[P_CUT_IN]:
        x[X_WINDOW] = 1.0
    return x[X_WINDOW] > 0.5


@njit(cache=True)
def low_speed_fade(p, rpm):
    """Share of the torque the engine ECU allows near the cut-off: 0 at the cut-off,
    rising linearly to 1 at the cut-in."""
    band = p[P_CUT_IN]
    if band <= 0.0:
        return 1.0
    return min(max((rpm - p[P_MIN_RPM]) / band, 0.0), 1.0)


@njit(cache=True)
def _valves(x, p, cmd, dt_s):
    """The valve command after the dead time: switching on or off waits `valve_delay_s`,
    a level change while on passes at once."""
    if (cmd > 0.0) != (x[X_PENDING] > 0.0):
        x[X_TIMER] = 0.0  # switching on or off: the valves need their dead time
    x[X_PENDING] = cmd
    x[X_TIMER] += dt_s
    if x[X_TIMER] >= p[P_DELAY] - 1e-12:
        x[X_CMD] = cmd
    elif x[X_CMD] > 0.0 and cmd > 0.0:
        x[X_CMD] = cmd  # on, level change: no switching delay


@njit(cache=True)
def _lag_factors(x, p, dt_s):
    """1 - exp(-dt/tau) of the build-up and release lags, kept while dt and tau stay."""
    if dt_s != x[X_A_DT] or p[P_TAU_UP] != x[X_A_TAU_UP] or p[P_TAU_DOWN] != x[X_A_TAU_DOWN]:
        x[X_A_UP] = 1.0 - math.exp(-dt_s / p[P_TAU_UP])
        x[X_A_DOWN] = 1.0 - math.exp(-dt_s / p[P_TAU_DOWN])
        x[X_A_DT] = dt_s
        x[X_A_TAU_UP] = p[P_TAU_UP]
        x[X_A_TAU_DOWN] = p[P_TAU_DOWN]


@njit(cache=True)
def step_unrequested(x, p, w_eng_rad_s, gear, clutch_closed, dt_s, y):
    """step() for a brake that is never requested (its level, torque, heat and energies stay 0):
    only the speed window, the valve timer and the active flag move; `available_torque_Nm`
    is not computed (left 0). For runs that cannot request the engine brake."""
    window = speed_window(x, p, abs(w_eng_rad_s) * RPM_PER_RAD_S)
    _valves(x, p, 0.0, dt_s)
    y[Y_ACTIVE] = 1.0 if (gear >= 1.0 and clutch_closed > 0.5 and window) else 0.0


@njit(cache=True)
def step(x, p, request, w_eng_rad_s, gear, clutch_closed, dt_s, y):
    """Advance by dt_s. request [0..1]; gear 0 = neutral or shifting; clutch_closed 0/1."""
    req = min(max(request, 0.0), 1.0)
    rpm = abs(w_eng_rad_s) * RPM_PER_RAD_S
    window = speed_window(x, p, rpm)
    _valves(x, p, req if window else 0.0, dt_s)
    coupled = gear >= 1.0 and clutch_closed > 0.5
    target = x[X_CMD] if coupled else 0.0
    _lag_factors(x, p, dt_s)
    x[X_LEVEL] += (target - x[X_LEVEL]) * (x[X_A_UP] if target > x[X_LEVEL] else x[X_A_DOWN])
    full = full_torque(p, rpm) * low_speed_fade(p, rpm) if coupled else 0.0
    active = coupled and window
    avail = full if active else 0.0
    t_eb = x[X_LEVEL] * full
    power = t_eb * abs(w_eng_rad_s)
    q_cool = p[P_COOL] * power
    x[X_E] += power * dt_s
    x[X_E_COOL] += q_cool * dt_s
    x[X_E_EXH] += (power - q_cool) * dt_s
    y[Y_TORQUE] = t_eb
    y[Y_POWER] = power
    y[Y_LEVEL] = x[X_LEVEL]
    y[Y_REQUEST] = req
    y[Y_ACTIVE] = 1.0 if active else 0.0
    y[Y_AVAILABLE] = avail
    y[Y_HEAT_EXH] = power - q_cool
    y[Y_HEAT_COOL] = q_cool
    y[Y_E] = x[X_E]
    y[Y_E_COOL] = x[X_E_COOL]
