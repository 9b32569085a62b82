"""Truck longitudinal dynamics (thesis ch. 6; force terms as python-control's
cruise-control example).

m_eff dv/dt = F_engine - F_grade - F_roll - F_aero - F_retarder - F_brake

- F_engine = T_eng i_g i_a eta / r   (T_eng > 0; / eta when motoring), 0 while shifting
- F_grade  = m g sin(theta)          (theta road slope [rad], positive uphill)
- F_roll   = m g cos(theta) c_rr     (smoothed through zero speed)
- F_aero   = 0.5 rho_air CdA v |v|
- F_ret    = Mr_ds i_a / r           (retarder on the driveshaft, after the gearbox)
- F_eb     = T_eb i_g i_a / (r eta)  (engine brake torque at the crankshaft, engine_brake.py;
                                      0 while shifting)
- F_brake  = b F_brake_max           (service brake command b in [0, 1])
The state keeps the work of each force at the wheels (retarder, engine brake,
service brake, the engine's drag and its drive) and the motoring friction's
work at the crankshaft (summary: the road-terms energy balance).
- m_eff    = m + J_wheels / r^2 + J_eng (i_g i_a / r)^2 (clutch closed)
Engine torque = a T_full(n) + (1 - a) T_motoring(n) for accelerator a in
[0, 1] (fuel cut at a = 0, so motoring friction brakes). A gear change takes
`shift_time_s` without drive torque. The vehicle does not roll backwards.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..units import G_MPS2, RPM_PER_RAD_S
from .jit import njit
from .params import index, param

N_GEARS = 12
N_ENGINE_TABLE = 9


@dataclass(frozen=True)
class VehicleParams:
    mass_kg: float = param("kg", 1000.0, 80000.0, "40 t gross (thesis Fig. 6.1); VECTO 40 t generic curb 7,100 + load 32,900 kg (doc/parameters.md §3, H)")
    wheel_radius_m: float = param("m", 0.2, 1.0, "315/70 R22.5 dynamic radius 0.492 m (doc/parameters.md §3, H)")
    wheel_inertia_kg_m2: float = param("kg*m^2", 0.0, 1000.0, "12 tyres x 14.9 kg m^2 (315/70 R22.5, doc/parameters.md §3, H)")
    axle_ratio: float = param("-", 1.0, 10.0, "VECTO Class 5 generic rear axle 2.64 (doc/parameters.md §3, H)")
    gear_ratios: tuple = param("-", 0.5, 20.0, "VECTO generic 12-speed AMT, direct drive (doc/parameters.md §3, H)", length=N_GEARS, order="decreasing")
    shift_time_s: float = param("s", 0.0, 5.0, "VECTO generic AMT shift time 2 s (doc/parameters.md §3, H)")
    gearbox_efficiency: float = param("-", 0.5, 1.0, "assumed: 98 % for a direct-drive AMT")
    axle_efficiency: float = param("-", 0.5, 1.0, "assumed: 96 % for a hypoid rear axle")
    rolling_coeff: float = param("-", 0.0, 0.05, "VECTO Class 5: 0.0055 steer, 0.0065 drive, 0.0055 trailer, load-weighted about 0.006 (doc/parameters.md §3, H)")
    drag_area_m2: float = param("m^2", 0.5, 15.0, "VECTO Class 5 example CdA 5.3 m^2 (doc/parameters.md §3, H)")
    air_density_kg_m3: float = param("kg/m^3", 0.8, 1.5, "physics: air at about 20 degC, sea level")
    engine_inertia_kg_m2: float = param("kg*m^2", 0.0, 50.0, "VECTO 40 t generic engine 5.147 kg m^2 (doc/parameters.md §2, H)")
    engine_idle_rpm: float = param("rpm", 300.0, 1000.0, "VECTO 40 t generic idle 560 rpm (doc/parameters.md §2, H)")
    engine_speed_table_rpm: tuple = param("rpm", 0.0, 4000.0, "BharatVECTO 325 kW / 12.7 L engine curve speeds (doc/parameters.md §2, H)", length=N_ENGINE_TABLE, order="increasing")
    engine_full_load_Nm: tuple = param("Nm", 0.0, 5000.0, "BharatVECTO 325 kW full-load torque (doc/parameters.md §2, H)", length=N_ENGINE_TABLE)
    engine_motoring_Nm: tuple = param("Nm", -2000.0, 0.0, "BharatVECTO motoring torque, interpolated to the same speeds; 600 and 800 rpm extrapolated (assumed)", length=N_ENGINE_TABLE)
    service_brake_force_max_N: float = param("N", 0.0, 1e6, "assumed: about 0.6 g for 40 t")
    engine_max_rpm: float = param("rpm", 1500.0, 4000.0, "assumed, because the MX-13 overrun limit is n/f: 200 rpm above the 2,300 rpm no-load governor speed (DAF XE, doc/parameters.md §2, H); above it the run leaves the engine's envelope")


P = index(VehicleParams)
P_MASS = P["mass_kg"]
P_R = P["wheel_radius_m"]
P_JW = P["wheel_inertia_kg_m2"]
P_IA = P["axle_ratio"]
P_GEARS = P["gear_ratios"]
P_T_SHIFT = P["shift_time_s"]
P_ETA_G = P["gearbox_efficiency"]
P_ETA_A = P["axle_efficiency"]
P_CRR = P["rolling_coeff"]
P_CDA = P["drag_area_m2"]
P_RHO_AIR = P["air_density_kg_m3"]
P_JE = P["engine_inertia_kg_m2"]
P_IDLE = P["engine_idle_rpm"]
P_ENG_N = P["engine_speed_table_rpm"]
P_ENG_FULL = P["engine_full_load_Nm"]
P_ENG_MOTOR = P["engine_motoring_Nm"]
P_BRAKE_MAX = P["service_brake_force_max_N"]
P_ENG_MAX = P["engine_max_rpm"]

X_V = 0  # speed [m/s]
X_S = 1  # distance [m]
X_GEAR = 2  # engaged gear 1..12 (target gear while shifting)
X_SHIFT = 3  # remaining shift time [s]
X_W_ENG = 4  # engine speed [rad/s]
X_E_RET = 5  # work of the retarder force at the wheels [J]
X_E_EB = 6  # work of the engine-brake force at the wheels [J]
X_E_BRAKE = 7  # work of the service brake at the wheels [J]
X_E_DRAG = 8  # work of the engine's drag (motoring friction, fuel cut) at the wheels [J]
X_E_DRIVE = 9  # work of the engine's drive at the wheels [J]
X_E_DRAG_CRANK = 10  # motoring friction work at the crankshaft [J]
X_GRADE = 11  # road slope of the last step [rad] ...
X_SIN = 12  # ... its sine ...
X_COS = 13  # ... and cosine (recomputed when the slope changes)
N_X = 14

# inputs u (step's input vector)
U_ACCEL = 0  # accelerator [0..1]
U_BRAKE = 1  # service brake [0..1]
U_GEAR_REQ = 2  # requested gear 1..12
U_GRADE_RAD = 3  # road slope [rad], positive uphill
U_M_RET_DS_NM = 4  # retarder braking torque at the driveshaft [Nm]
U_T_EB_NM = 5  # engine-brake torque at the crankshaft [Nm] (>= 0)
N_U = 6

Y_V = 0  # speed [m/s]
Y_S = 1  # distance [m]
Y_W_DS = 2  # driveshaft speed [rad/s]
Y_W_ENG = 3  # engine speed [rad/s]
Y_T_ENG = 4  # engine torque [Nm]
Y_P_ENG = 5  # engine power [W] (negative motoring)
Y_LOAD = 6  # engine load, fraction of full-load torque [0..1]
Y_GEAR = 7  # gear (0 while shifting)
Y_ACC = 8  # acceleration [m/s^2]
Y_F_RET = 9  # retarder force at the wheels [N]
Y_T_DS = 10  # drive torque at the driveshaft [Nm]
Y_T_EB = 11  # engine-brake torque applied at the crankshaft [Nm]
Y_F_EB = 12  # engine-brake force at the wheels [N]
Y_CLUTCH = 13  # clutch closed (engine coupled to the wheels) [0/1]
N_Y = 14
OUTPUT_NAMES = (
    "speed_mps", "distance_m", "driveshaft_rad_s", "engine_rad_s", "engine_torque_Nm",
    "engine_power_W", "engine_load", "gear", "accel_mps2", "retarder_force_N", "drive_torque_ds_Nm",
    "engine_brake_torque_Nm", "engine_brake_force_N", "clutch_closed",
)


@njit(cache=True)
def engine_table(p, col, rpm):
    """Engine torque table lookup (clamped) at rpm; col = P_ENG_FULL or P_ENG_MOTOR."""
    n = N_ENGINE_TABLE
    if rpm <= p[P_ENG_N]:
        return p[col]
    for i in range(1, n):
        if rpm <= p[P_ENG_N + i]:
            f = (rpm - p[P_ENG_N + i - 1]) / (p[P_ENG_N + i] - p[P_ENG_N + i - 1])
            return p[col + i - 1] + f * (p[col + i] - p[col + i - 1])
    return p[col + n - 1]


@njit(cache=True)
def gear_ratio(p, gear):
    g = min(max(int(gear), 1), N_GEARS)
    return p[P_GEARS + g - 1]


def choose_gear(p: np.ndarray, speed_mps: float, rpm_target: float = 1300.0) -> int:
    """Gear that puts the engine nearest rpm_target at speed_mps (for initial states)."""
    w_ds = speed_mps / p[P_R] * p[P_IA]
    best, err = N_GEARS, 1e9
    for g in range(1, N_GEARS + 1):
        rpm = w_ds * p[P_GEARS + g - 1] * RPM_PER_RAD_S
        if abs(rpm - rpm_target) < err:
            best, err = g, abs(rpm - rpm_target)
    return best


def make_state(p: np.ndarray, speed_mps: float) -> np.ndarray:
    x = np.zeros(N_X)
    x[X_COS] = 1.0  # the level road's (X_GRADE 0)
    x[X_V] = speed_mps
    x[X_GEAR] = choose_gear(p, speed_mps)
    x[X_W_ENG] = max(speed_mps / p[P_R] * p[P_IA] * gear_ratio(p, x[X_GEAR]), p[P_IDLE] / RPM_PER_RAD_S)
    return x


def initial_speed_mps(scenario, p: np.ndarray) -> float:
    """Initial vehicle speed [m/s] of a scenario (anything with `dyno_rpm` and
    `initial_speed_mps`); on the dyno, the speed that matches the held shaft speed."""
    if scenario.dyno_rpm:
        return scenario.dyno_rpm / RPM_PER_RAD_S / p[P_IA] * p[P_R]
    return scenario.initial_speed_mps


@njit(cache=True)
def dyno_hold(y, p, dyno_w):
    """The dyno holds the driveshaft at dyno_w [rad/s]: outputs of a vehicle that is
    not integrated (speed to match, engine at least idle, top gear)."""
    y[Y_W_DS] = dyno_w
    y[Y_V] = dyno_w / p[P_IA] * p[P_R]
    y[Y_W_ENG] = max(dyno_w, p[P_IDLE] / RPM_PER_RAD_S)
    y[Y_GEAR] = N_GEARS


def initial_outputs(p: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Outputs matching a state from make_state (before the first step)."""
    y = np.zeros(N_Y)
    y[Y_V] = x[X_V]
    y[Y_S] = x[X_S]
    y[Y_W_DS] = x[X_V] / p[P_R] * p[P_IA]
    y[Y_W_ENG] = x[X_W_ENG]
    y[Y_GEAR] = x[X_GEAR]
    y[Y_CLUTCH] = 1.0 if y[Y_W_DS] * gear_ratio(p, x[X_GEAR]) >= p[P_IDLE] / RPM_PER_RAD_S else 0.0
    return y


@njit(cache=True)
def _shift(x, p, gear_request, dt_s):
    """Start a shift when the driver asks for another gear; True while shifting
    (clutch open for the shift time)."""
    if x[X_SHIFT] <= 0.0 and int(gear_request) != int(x[X_GEAR]) and gear_request >= 1:
        x[X_GEAR] = min(max(int(gear_request), 1), N_GEARS)
        x[X_SHIFT] = p[P_T_SHIFT]
    shifting = x[X_SHIFT] > 0.0
    if shifting:
        x[X_SHIFT] -= dt_s
    return shifting


@njit(cache=True)
def _road_loads(x, p, m, v, grade_rad):
    """Grade, rolling and aerodynamic resistance [N] (positive against forward
    motion) and the smooth direction of motion used for rolling resistance."""
    # tanh(v / 0.05) is 1.0 to the last bit from v = 1 m/s (v / 0.05 >= 20) on
    direction = 1.0 if v >= 1.0 else math.tanh(v / 0.05)
    if grade_rad != x[X_GRADE] or math.copysign(1.0, grade_rad) != math.copysign(1.0, x[X_GRADE]):  # -0.0 too
        x[X_GRADE] = grade_rad
        x[X_SIN] = math.sin(grade_rad)
        x[X_COS] = math.cos(grade_rad)
    f_grade = m * G_MPS2 * x[X_SIN]
    f_roll = m * G_MPS2 * x[X_COS] * p[P_CRR] * direction
    f_aero = 0.5 * p[P_RHO_AIR] * p[P_CDA] * v * abs(v)
    return direction, f_grade, f_roll, f_aero


@njit(cache=True)
def _engine_torque(p, rpm, a):
    """Engine torque [Nm] at accelerator a in [0, 1] (a T_full + (1 - a) T_motoring) and the
    full-load torque (looked up only when a > 0: with a = 0 the torque is T_motoring to the
    last bit and the full-load torque does not count)."""
    t_mot = engine_table(p, P_ENG_MOTOR, rpm)
    if a > 0.0:
        t_full = engine_table(p, P_ENG_FULL, rpm)
        return a * t_full + (1.0 - a) * t_mot, t_full
    return t_mot, 0.0


@njit(cache=True)
def _work(x, v, dt_s, f_ret, f_eb, f_brake, f_eng, p_eng):
    """The work of each force at the wheels over the step (speed v at its start), and the
    motoring friction's at the crankshaft (engine power p_eng < 0 when motoring)."""
    x[X_E_RET] += f_ret * v * dt_s
    x[X_E_EB] += f_eb * v * dt_s
    x[X_E_BRAKE] += f_brake * v * dt_s
    if f_eng < 0.0:
        x[X_E_DRAG] -= f_eng * v * dt_s
        x[X_E_DRAG_CRANK] -= p_eng * dt_s
    else:
        x[X_E_DRIVE] += f_eng * v * dt_s


@njit(cache=True)
def step(x, p, u, dt_s, y):
    """Advance by dt_s [s]: state x (X_*), parameters p (P_*), inputs u (U_*: accelerator, brake, gear
    request, road slope, retarder torque, engine-brake torque at the crank), outputs y (Y_*)."""
    accel, brake, gear_request = u[U_ACCEL], u[U_BRAKE], u[U_GEAR_REQ]
    grade_rad, m_ret_ds_Nm, t_eb_Nm = u[U_GRADE_RAD], u[U_M_RET_DS_NM], u[U_T_EB_NM]
    v = x[X_V]
    r = p[P_R]
    ia = p[P_IA]
    m = p[P_MASS]
    shifting = _shift(x, p, gear_request, dt_s)
    ig = gear_ratio(p, x[X_GEAR])
    w_ds = v / r * ia
    w_idle = p[P_IDLE] / RPM_PER_RAD_S
    w_eng = max(w_ds * ig, w_idle)
    rpm = w_eng * RPM_PER_RAD_S
    a = min(max(accel, 0.0), 1.0)
    t_full = 0.0  # looked up only where it counts: driving (a > 0), not while shifting
    t_eb = 0.0
    f_eb = 0.0
    if shifting:
        t_eng = 0.0
        f_eng = 0.0
        m_eff = m + p[P_JW] / (r * r)
    else:
        t_eng, t_full = _engine_torque(p, rpm, a)
        i_tot = ig * ia
        eta = p[P_ETA_G] * p[P_ETA_A]
        f_eng = t_eng * i_tot / r * (eta if t_eng > 0.0 else 1.0 / eta)
        m_eff = m + p[P_JW] / (r * r) + p[P_JE] * (i_tot / r) ** 2
        if t_eb_Nm > 0.0:
            t_eb = t_eb_Nm
            f_eb = t_eb * i_tot / r / eta
    direction, f_grade, f_roll, f_aero = _road_loads(x, p, m, v, grade_rad)
    f_ret = m_ret_ds_Nm * ia / r * direction
    f_brake = min(max(brake, 0.0), 1.0) * p[P_BRAKE_MAX] * direction
    f_eb = f_eb * direction
    acc = (f_eng - f_grade - f_roll - f_aero - f_ret - f_brake - f_eb) / m_eff
    v_new = v + acc * dt_s
    if v_new < 0.0:  # no rolling back: a holding brake at standstill
        v_new = 0.0
        acc = -v / dt_s
    x[X_V] = v_new
    x[X_S] += 0.5 * (v + v_new) * dt_s
    x[X_W_ENG] = w_eng
    _work(x, v, dt_s, f_ret, f_eb, f_brake, f_eng, t_eng * w_eng)

    y[Y_V] = v_new
    y[Y_S] = x[X_S]
    y[Y_W_DS] = v_new / r * ia
    y[Y_W_ENG] = w_eng
    y[Y_T_ENG] = t_eng
    y[Y_P_ENG] = t_eng * w_eng
    y[Y_LOAD] = max(t_eng, 0.0) / max(t_full, 1.0)
    y[Y_GEAR] = 0.0 if shifting else x[X_GEAR]
    y[Y_ACC] = acc
    y[Y_F_RET] = f_ret
    y[Y_T_DS] = f_eng * r / ia
    y[Y_T_EB] = t_eb
    y[Y_F_EB] = f_eb
    y[Y_CLUTCH] = 0.0 if (shifting or w_ds * ig < w_idle) else 1.0
