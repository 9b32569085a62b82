"""Engine cooling circuit with the retarder heat exchanger (thesis ch. 4-5).

Lumped heat capacities, constant properties, losses to the surroundings only
at the radiator. Flow path (Fig. 4.1): pump -> engine (a small branch through
the oil cooler back to the pump) -> duct -> retarder heat exchanger ->
thermostat -> radiator or bypass -> pump.

Sub-models (section in brackets):
- retarder heat exchanger (5.1, Fig. 5.4): the retarder power Pr reaches the
  coolant through a first-order lag tau_ret_m (oil + metal); one coolant node
  C_ret_c between T_ret_in and T_ret_out;
- engine (5.2, Fig. 5.6/5.8): fuel power from engine power and a load-
  dependent efficiency, split by a load-dependent heat balance into coolant
  and intercooler shares; the coolant share passes the combustion-chamber
  walls (lag tau_walls) and the block (C_block, conductance to coolant) into
  the engine coolant (C_eng_c); a transport delay V_eng / flow to the outlet.
  Motoring friction heat is an optional share, 0 in the thesis; the engine
  brake's coolant share (engine_brake.py) enters the same way, as the
  `U_P_EB_COOLANT_W` input;
- radiator (5.3, Fig. 5.10): one capacity C_rad; heat to air linear in
  (T_rad - T_amb) with a conductance from ram air (vehicle speed) and fan
  speed, reduced by the lagged intercooler heat in front of it; transport
  delay through the core;
- fan and clutch (5.4): fan speed first-order towards demand, capped by
  i_fan * n_eng; a deceleration demand makes the clutch "stick" at a fixed
  slip ratio for a fixed delay; demand from the engine-outlet temperature;
- coolant pump (5.5): flow linear in engine speed; wax thermostat (5.5,
  Fig. 5.13): first-order position towards an opening between T_th_min and
  T_th_max of a hysteresis-filtered temperature (play operator);
- ducts (5.6): lossless, delay = duct volume / flow;
- sensors (5.7): first-order lags; the retarder sensor is an NTC whose
  resistance R = R25 exp(B (1/T - 1/T25)) the ECU reads.

The step (called at 10 Hz) integrates `substeps` explicit-Euler substeps.
Retarder heat enters as the mean power over the step, so that the energy
balance closes exactly: E_retarder = E_into_coolant + tau_ret_m * P_hx.
"""
from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass

import numpy as np

from ..units import ZERO_C_IN_K
from .jit import njit
from .params import index, param


@dataclass(frozen=True)
class CoolingParams:
    coolant_density_kg_m3: float = param("kg/m^3", 900.0, 1200.0, "50/50 ethylene glycol 1,030-1,042 kg/m^3 at 80 degC (doc/parameters.md §2, M)")
    coolant_cp_J_kgK: float = param("J/(kg*K)", 2000.0, 4500.0, "50/50 ethylene glycol about 3.5 kJ/(kg K) (doc/parameters.md §2, M)")
    pump_flow_gain_m3_per_rad: float = param("m^3/rad", 1e-6, 1e-3, "assumed: 500 L/min at 2000 rpm engine speed (doc/parameters.md §2: 300-500 L/min at rated, L)")
    oil_cooler_fraction: float = param("-", 0.0, 0.5, "assumed: small oil-cooler branch back to the pump (thesis 4, Fig. 4.1)")
    retarder_hx_tau_s: float = param("s", 0.1, 60.0, "assumed: oil + metal lag of a few s (thesis 5.1: first-order with tau_ret_m, value in the unpublished appendix)")
    retarder_hx_coolant_volume_m3: float = param("m^3", 1e-4, 0.02, "assumed: 2 L coolant side of the heat exchanger")
    engine_coolant_volume_m3: float = param("m^3", 1e-3, 0.1, "assumed: 15 L in the engine jacket; whole circuit about 45 L (doc/parameters.md §2: 40-60 L with retarder, L)")
    engine_block_capacity_J_K: float = param("J/K", 1e4, 5e6, "assumed: about 600 kg of 1,050 kg engine metal active at 0.5 kJ/(kg K) (doc/parameters.md §2, engine mass)")
    engine_block_conductance_W_K: float = param("W/K", 100.0, 1e5, "assumed: block follows the coolant within about 40 s")
    engine_walls_tau_s: float = param("s", 0.1, 300.0, "assumed: combustion-chamber walls lag (thesis 5.2, tau_eng_walls)")
    engine_efficiency: float = param("-", 0.1, 0.6, "about 40 % of fuel energy becomes work (doc/parameters.md §2, heat to coolant row, M)")
    engine_idle_fuel_power_W: float = param("W", 0.0, 1e5, "assumed: 8 kW fuel power at idle/no load")
    coolant_share_load: tuple = param("-", 0.0, 1.0, "load points (fraction of full-load torque) of the heat balance table (thesis Fig. 5.6)", length=3, order="increasing")
    coolant_share: tuple = param("-", 0.0, 1.0, "assumed after thesis Fig. 5.6: coolant share of fuel power, higher at part load; about 30 % at full load (doc/parameters.md §2, M)", length=3)
    intercooler_share: tuple = param("-", 0.0, 0.5, "assumed after thesis Fig. 5.6: intercooler share of fuel power", length=3)
    motoring_heat_share: float = param("-", 0.0, 1.0, "assumed: share of engine motoring (friction/engine-brake) power into the coolant; the thesis omitted it (5.2), 0.3 here")
    engine_channel_volume_m3: float = param("m^3", 1e-4, 0.05, "assumed: engine coolant channel volume setting the delay tau_d_eng = V / flow (thesis 5.2)")
    duct_volume_m3: float = param("m^3", 1e-4, 0.05, "assumed: 3 L of hoses engine -> retarder -> thermostat (thesis 5.6)")
    radiator_capacity_J_K: float = param("J/K", 1e3, 1e6, "assumed: 20 kg aluminium core plus 10 L coolant")
    radiator_volume_m3: float = param("m^3", 1e-4, 0.05, "assumed: 10 L coolant in the core, delay tau_d_rad = V / flow (thesis 5.3)")
    radiator_ua_min_W_K: float = param("W/K", 0.0, 1e4, "assumed: natural convection with fan off and vehicle stopped")
    radiator_ua_ram_W_K_per_mps: float = param("W*s/(K*m)", 0.0, 1e3, "assumed: ram-air conductance rise per m/s of vehicle speed (thesis 5.3)")
    radiator_ua_fan_W_K: float = param("W/K", 0.0, 2e4, "assumed: fan at reference speed; about 300 kW at 90 K with ram air, a truck-sized radiator")
    fan_reference_speed_rad_s: float = param("rad/s", 10.0, 1000.0, "assumed: fan speed of radiator_ua_fan_W_K (2000 rpm)")
    fan_ratio: float = param("-", 0.5, 3.0, "assumed: fan drive ratio i_fan (thesis 5.4)")
    fan_tau_s: float = param("s", 0.1, 60.0, "assumed: fan first-order time constant (thesis 5.4)")
    fan_stick_delay_s: float = param("s", 0.0, 120.0, "assumed: clutch purge 'stick' time on deceleration (thesis 5.4: fixed delay)")
    fan_idle_slip_ratio: float = param("-", 0.0, 1.0, "disengaged viscous fan turns at about 33 % of shaft speed (doc/parameters.md §2, viscous fan row, L)")
    fan_on_degC: float = param("degC", 50.0, 130.0, "assumed: engine controller starts the fan (thesis 5.4 after Nevels 2001)")
    fan_full_degC: float = param("degC", 50.0, 130.0, "assumed: full fan demand")
    thermostat_min_degC: float = param("degC", 50.0, 120.0, "assumed between analogues 82/96 and 88/102 degC (doc/parameters.md §2, thermostat, L)")
    thermostat_max_degC: float = param("degC", 50.0, 130.0, "assumed between analogues (doc/parameters.md §2, thermostat, L)")
    thermostat_hysteresis_K: float = param("K", 0.0, 20.0, "assumed: wax element hysteresis width (thesis Fig. 5.13)")
    thermostat_tau_s: float = param("s", 0.1, 300.0, "assumed: wax thermostat lag (thesis 5.5, first order)")
    thermostat_leak: float = param("-", 0.0, 0.5, "assumed: radiator flow fraction with the thermostat closed")
    sensor_tau_s: float = param("s", 0.01, 60.0, "assumed: temperature sensor lag (thesis 5.7)")
    ntc_r25_ohm: float = param("ohm", 10.0, 1e6, "assumed, because the EST 42 sensor table is n/f (doc/parameters.md §1): common automotive NTC")
    ntc_beta_K: float = param("K", 1000.0, 10000.0, "assumed: typical NTC B25/85 constant")
    max_delay_s: float = param("s", 1.0, 600.0, "numerics: longest transport delay kept in the buffers; slower flow is clipped to it")
    substeps: float = param("-", 1.0, 100.0, "numerics: explicit-Euler substeps per call (20 ms at 10 Hz)")


P = index(CoolingParams)
P_RHO = P["coolant_density_kg_m3"]
P_CP = P["coolant_cp_J_kgK"]
P_KPUMP = P["pump_flow_gain_m3_per_rad"]
P_FOC = P["oil_cooler_fraction"]
P_TAU_HX = P["retarder_hx_tau_s"]
P_V_HX = P["retarder_hx_coolant_volume_m3"]
P_V_ENG = P["engine_coolant_volume_m3"]
P_C_BLOCK = P["engine_block_capacity_J_K"]
P_G_BLOCK = P["engine_block_conductance_W_K"]
P_TAU_WALLS = P["engine_walls_tau_s"]
P_ETA = P["engine_efficiency"]
P_P_IDLE = P["engine_idle_fuel_power_W"]
P_SHARE_LOAD = P["coolant_share_load"]
P_SHARE_COOL = P["coolant_share"]
P_SHARE_IC = P["intercooler_share"]
P_MOTOR = P["motoring_heat_share"]
P_V_CHAN = P["engine_channel_volume_m3"]
P_V_DUCT = P["duct_volume_m3"]
P_C_RAD = P["radiator_capacity_J_K"]
P_V_RAD = P["radiator_volume_m3"]
P_UA_MIN = P["radiator_ua_min_W_K"]
P_UA_RAM = P["radiator_ua_ram_W_K_per_mps"]
P_UA_FAN = P["radiator_ua_fan_W_K"]
P_FAN_REF = P["fan_reference_speed_rad_s"]
P_IFAN = P["fan_ratio"]
P_TAU_FAN = P["fan_tau_s"]
P_STICK = P["fan_stick_delay_s"]
P_FAN_IDLE = P["fan_idle_slip_ratio"]
P_FAN_ON = P["fan_on_degC"]
P_FAN_FULL = P["fan_full_degC"]
P_TH_MIN = P["thermostat_min_degC"]
P_TH_MAX = P["thermostat_max_degC"]
P_TH_HYST = P["thermostat_hysteresis_K"]
P_TAU_TH = P["thermostat_tau_s"]
P_TH_LEAK = P["thermostat_leak"]
P_TAU_SENS = P["sensor_tau_s"]
P_R25 = P["ntc_r25_ohm"]
P_BETA = P["ntc_beta_K"]
P_MAX_DELAY = P["max_delay_s"]
P_SUBSTEPS = P["substeps"]

# state
X_P_HX = 0  # heat flow oil -> coolant [W]
X_T_RET = 1  # retarder HX coolant node = T_ret_out [degC]
X_P_WALLS = 2  # heat through the chamber walls [W]
X_T_BLOCK = 3  # engine block [degC]
X_T_ENG = 4  # engine coolant node [degC]
X_P_IC = 5  # lagged intercooler heat [W]
X_T_RAD = 6  # radiator node [degC]
X_TH_POS = 7  # thermostat opening [0..1]
X_TH_TEFF = 8  # hysteresis-filtered thermostat temperature [degC]
X_FAN = 9  # fan speed [rad/s]
X_STICK = 10  # clutch stick: time left [s] (> 0), 0 free, -1 released
X_FAN_SLIP = 11  # slip ratio held while sticking [-]
X_T_SENS_RET = 12  # retarder outlet sensor [degC]
X_T_SENS_ENG = 13  # engine outlet sensor [degC]
X_E_COOL = 14  # cumulative retarder heat into coolant [J]
X_E_RAD = 15  # cumulative heat to air [J]
X_E_ENG = 16  # cumulative engine heat into coolant [J]
X_E_RET_IN = 17  # cumulative retarder energy handed in [J]
X_PTR = 18  # ring-buffer write position
X_NBUF = 19  # buffer length [samples]
X_T_ENG_OUT = 20  # delayed engine outlet [degC]
X_T_RET_IN = 21  # delayed retarder inlet [degC]
X_T_RAD_OUT = 22  # delayed radiator outlet [degC]
X_E_EB_IN = 23  # cumulative engine-brake heat handed in [J]
N_X_HEAD = 24
N_BUFFERS = 3  # engine channel, duct, radiator core

# inputs u (step's input vector)
U_P_RET_W = 0  # retarder power, the mean over the step [W]
U_W_ENG_RAD_S = 1  # engine speed [rad/s] (coolant pump, fan drive)
U_P_ENG_W = 2  # engine power [W] (negative motoring)
U_LOAD = 3  # engine load, fraction of full-load torque [0..1]
U_V_MPS = 4  # vehicle speed [m/s] (ram air)
U_T_AMB_DEGC = 5  # ambient temperature [degC]
U_P_EB_COOLANT_W = 6  # the engine brake's heat into the coolant, the mean over the step [W]
N_U = 7

# what the substeps of one call share (step computes it once): the substep h [s], the coolant's
# rho * cp [J/(m^3 K)], the first-order lag factors 1 - exp(-h / tau) [-] of the heat exchanger,
# the chamber walls, the intercooler, the sensors and the thermostat, the coolant capacities of
# heat exchanger and engine [J/K], the thermostat's half hysteresis [K]
Substep = namedtuple("Substep", "h rho_cp a_hx a_walls a_ic a_sens a_th c_hx c_eng hyst")

Y_T_RET_OUT = 0
Y_T_RET_IN = 1
Y_T_ENG_OUT = 2
Y_T_ENG_IN = 3
Y_T_RAD = 4
Y_T_SENS_RET = 5
Y_T_SENS_ENG = 6
Y_NTC_OHM = 7
Y_P_HX = 8
Y_P_RAD = 9
Y_FLOW = 10
Y_TH_POS = 11
Y_FAN = 12
Y_E_COOL = 13
Y_T_BLOCK = 14
Y_E_STORED = 15
N_Y = 16
OUTPUT_NAMES = (
    "retarder_outlet_degC", "retarder_inlet_degC", "engine_outlet_degC", "engine_inlet_degC",
    "radiator_degC", "retarder_sensor_degC", "engine_sensor_degC", "ntc_ohm",
    "heat_to_coolant_W", "heat_to_air_W", "coolant_flow_m3_s", "thermostat_opening",
    "fan_speed_rad_s", "energy_into_coolant_J", "engine_block_degC", "hx_stored_J",
)


def make_state(p: np.ndarray, dt_s: float, temperature_degC: float) -> np.ndarray:
    """Circuit at one uniform temperature, no heat flowing, fan at rest."""
    dt_sub = dt_s / p[P_SUBSTEPS]
    n_buf = int(math.ceil(p[P_MAX_DELAY] / dt_sub)) + 2
    x = np.zeros(N_X_HEAD + N_BUFFERS * n_buf)
    for i in (X_T_RET, X_T_BLOCK, X_T_ENG, X_T_RAD, X_TH_TEFF, X_T_SENS_RET, X_T_SENS_ENG,
              X_T_ENG_OUT, X_T_RET_IN, X_T_RAD_OUT):
        x[i] = temperature_degC
    x[N_X_HEAD:] = temperature_degC
    x[X_NBUF] = n_buf
    x[X_TH_POS] = thermostat_target(p, temperature_degC)
    return x


def initial_outputs(p: np.ndarray, temperature_degC: float) -> np.ndarray:
    """Outputs of a circuit at one uniform temperature (before the first step)."""
    y = np.zeros(N_Y)
    for i in (Y_T_RET_OUT, Y_T_RET_IN, Y_T_ENG_OUT, Y_T_ENG_IN, Y_T_RAD, Y_T_SENS_RET, Y_T_SENS_ENG, Y_T_BLOCK):
        y[i] = temperature_degC
    y[Y_NTC_OHM] = ntc_resistance(p[P_R25], p[P_BETA], temperature_degC)
    y[Y_TH_POS] = thermostat_target(p, temperature_degC)
    return y


@njit(cache=True)
def thermostat_target(p, t_eff):
    """Stationary thermostat opening of the filtered temperature (Fig. 5.13)."""
    f = (t_eff - p[P_TH_MIN]) / (p[P_TH_MAX] - p[P_TH_MIN])
    return min(max(f, 0.0), 1.0)


@njit(cache=True)
def ntc_resistance(r25, beta, t_degC):
    """NTC resistance [ohm] at t_degC (B-parameter equation)."""
    return r25 * math.exp(beta * (1.0 / (t_degC + ZERO_C_IN_K) - 1.0 / 298.15))


@njit(cache=True)
def ntc_temperature(r25, beta, r_ohm):
    """Inverse of ntc_resistance [degC]."""
    return 1.0 / (1.0 / 298.15 + math.log(r_ohm / r25) / beta) - ZERO_C_IN_K


@njit(cache=True)
def _delayed(x, buf, n_buf, ptr, delay_samples):
    """Value written `delay_samples` (fractional) writes ago, linear interpolation."""
    d = min(max(delay_samples, 0.0), n_buf - 2.0)
    i0 = int(math.floor(d))
    frac = d - i0
    base = N_X_HEAD + buf * n_buf
    a = x[base + (ptr - i0) % n_buf]
    b = x[base + (ptr - i0 - 1) % n_buf]
    return a + (b - a) * frac


@njit(cache=True)
def _table(xs0, ys0, p, n, v):
    """Piecewise-linear table lookup of v in p[xs0:xs0+n] -> p[ys0:ys0+n] (clamped)."""
    if v <= p[xs0]:
        return p[ys0]
    for i in range(1, n):
        if v <= p[xs0 + i]:
            f = (v - p[xs0 + i - 1]) / (p[xs0 + i] - p[xs0 + i - 1])
            return p[ys0 + i - 1] + f * (p[ys0 + i] - p[ys0 + i - 1])
    return p[ys0 + n - 1]


@njit(cache=True)
def _engine_heat(x, p, p_eng_W, load, dt_s, p_eb_coolant_W):
    """Engine heat sources, constant over the step (thesis 5.6): into the coolant
    (fuel share, motoring, engine brake) and into the intercooler [W]."""
    p_fuel = p[P_P_IDLE] + max(p_eng_W, 0.0) / p[P_ETA]
    share_c = _table(P_SHARE_LOAD, P_SHARE_COOL, p, 3, load)
    share_ic = _table(P_SHARE_LOAD, P_SHARE_IC, p, 3, load)
    p_cool_src = share_c * p_fuel + p[P_MOTOR] * max(-p_eng_W, 0.0) + max(p_eb_coolant_W, 0.0)
    x[X_E_EB_IN] += max(p_eb_coolant_W, 0.0) * dt_s
    p_ic_src = share_ic * p_fuel
    return p_cool_src, p_ic_src


@njit(cache=True)
def _fan(x, p, w_eng_rad_s, dt_s):
    """Viscous fan (thesis 5.4): demand from the engine-out sensor, clutch lag and
    stick-slip, once per call; returns the fan speed [rad/s]."""
    fan_frac = (x[X_T_SENS_ENG] - p[P_FAN_ON]) / max(p[P_FAN_FULL] - p[P_FAN_ON], 1e-6)
    fan_frac = min(max(fan_frac, 0.0), 1.0)
    shaft = p[P_IFAN] * abs(w_eng_rad_s)
    fan_target = min(max(fan_frac * p[P_FAN_REF], p[P_FAN_IDLE] * shaft), shaft)
    # X_STICK: > 0 sticking (time left), 0 free, -1 released after a stick
    fan = x[X_FAN]
    if fan_target >= fan - 1.0:
        x[X_STICK] = 0.0  # accelerating or there: the next deceleration sticks again
    elif x[X_STICK] == 0.0 and p[P_STICK] > 0.0 and shaft > 1.0:
        x[X_STICK] = p[P_STICK]
        x[X_FAN_SLIP] = min(fan / shaft, 1.0)
    if x[X_STICK] > 0.0:
        fan = x[X_FAN_SLIP] * shaft
        x[X_STICK] -= dt_s
        if x[X_STICK] <= 0.0:
            x[X_STICK] = -1.0
    else:
        fan += (fan_target - fan) * (1.0 - math.exp(-dt_s / p[P_TAU_FAN]))
        fan = min(fan, shaft)
    x[X_FAN] = fan
    return fan


@njit(cache=True)
def _heat_exchanger(x, p, s, p_ret_W, t_ret_in, q_ret):
    """Retarder heat exchanger (thesis 5.1): oil/metal lag, then the coolant node (s: Substep)."""
    h, a_hx, c_hx, rho_cp = s.h, s.a_hx, s.c_hx, s.rho_cp
    p_hx_old = x[X_P_HX]
    x[X_P_HX] = p_hx_old + (p_ret_W - p_hx_old) * a_hx
    # exact energy into coolant over the substep for a constant input
    e_hx = p_ret_W * h - p[P_TAU_HX] * (x[X_P_HX] - p_hx_old)
    t_ret = x[X_T_RET]
    x[X_T_RET] = t_ret + (e_hx + q_ret * rho_cp * (t_ret_in - t_ret) * h) / c_hx
    x[X_E_COOL] += e_hx
    x[X_E_RET_IN] += p_ret_W * h


@njit(cache=True)
def _thermostat(x, p, s):
    """Thermostat on the retarder outlet temperature with play hysteresis (Fig. 5.13);
    returns the temperature it sees and its open fraction (leak included) (s: Substep)."""
    hyst, a_th = s.hyst, s.a_th
    t_th = x[X_T_RET]
    if t_th > x[X_TH_TEFF] + hyst:
        x[X_TH_TEFF] = t_th - hyst
    elif t_th < x[X_TH_TEFF] - hyst:
        x[X_TH_TEFF] = t_th + hyst
    x[X_TH_POS] += (thermostat_target(p, x[X_TH_TEFF]) - x[X_TH_POS]) * a_th
    open_frac = p[P_TH_LEAK] + (1.0 - p[P_TH_LEAK]) * x[X_TH_POS]
    return t_th, open_frac


@njit(cache=True)
def _radiator(x, p, s, q_rad, t_th, ua, t_amb_degC, p_ic_src):
    """Radiator node with the intercooler's heat on the same air (thesis 5.3);
    returns the heat to air [W] (s: Substep)."""
    h, a_ic, rho_cp = s.h, s.a_ic, s.rho_cp
    t_rad = x[X_T_RAD]
    x[X_P_IC] += (p_ic_src - x[X_P_IC]) * a_ic
    p_rad_air = max(ua * (t_rad - t_amb_degC) - x[X_P_IC], 0.0)
    x[X_T_RAD] = t_rad + (q_rad * rho_cp * (t_th - t_rad) - p_rad_air) * h / p[P_C_RAD]
    x[X_E_RAD] += p_rad_air * h
    return p_rad_air


@njit(cache=True)
def _engine(x, p, s, p_cool_src, t_eng_in, q_pump):
    """Engine (thesis 5.6): walls lag, block, coolant node (s: Substep)."""
    h, a_walls, c_eng, rho_cp = s.h, s.a_walls, s.c_eng, s.rho_cp
    x[X_P_WALLS] += (p_cool_src - x[X_P_WALLS]) * a_walls
    q_block = p[P_G_BLOCK] * (x[X_T_BLOCK] - x[X_T_ENG])
    x[X_T_BLOCK] += (x[X_P_WALLS] - q_block) * h / p[P_C_BLOCK]
    t_eng = x[X_T_ENG]
    x[X_T_ENG] = t_eng + (q_block + q_pump * rho_cp * (t_eng_in - t_eng)) * h / c_eng
    x[X_E_ENG] += x[X_P_WALLS] * h


@njit(cache=True)
def _sensors_and_delays(x, n_buf, ptr, t_eng_out, t_ret_in, t_rad_out, a_sens):
    """Temperature sensors (thesis 5.7), then the transport-delay buffers' inputs."""
    x[X_T_SENS_RET] += (x[X_T_RET] - x[X_T_SENS_RET]) * a_sens
    x[X_T_SENS_ENG] += (t_eng_out - x[X_T_SENS_ENG]) * a_sens
    ptr = (ptr + 1) % n_buf
    x[N_X_HEAD + ptr] = x[X_T_ENG]
    x[N_X_HEAD + n_buf + ptr] = t_eng_out
    x[N_X_HEAD + 2 * n_buf + ptr] = x[X_T_RAD]
    x[X_PTR] = ptr
    x[X_T_ENG_OUT] = t_eng_out
    x[X_T_RET_IN] = t_ret_in
    x[X_T_RAD_OUT] = t_rad_out


@njit(cache=True)
def _outputs(x, p, t_eng_in, p_rad_air, q_pump, y):
    y[Y_T_RET_OUT] = x[X_T_RET]
    y[Y_T_RET_IN] = x[X_T_RET_IN]
    y[Y_T_ENG_OUT] = x[X_T_ENG_OUT]
    y[Y_T_ENG_IN] = t_eng_in
    y[Y_T_RAD] = x[X_T_RAD]
    y[Y_T_SENS_RET] = x[X_T_SENS_RET]
    y[Y_T_SENS_ENG] = x[X_T_SENS_ENG]
    y[Y_NTC_OHM] = ntc_resistance(p[P_R25], p[P_BETA], x[X_T_SENS_RET])
    y[Y_P_HX] = x[X_P_HX]
    y[Y_P_RAD] = p_rad_air
    y[Y_FLOW] = q_pump
    y[Y_TH_POS] = x[X_TH_POS]
    y[Y_FAN] = x[X_FAN]
    y[Y_E_COOL] = x[X_E_COOL]
    y[Y_T_BLOCK] = x[X_T_BLOCK]
    y[Y_E_STORED] = p[P_TAU_HX] * x[X_P_HX]


@njit(cache=True)
def _substep(p, h):
    """What every substep of h [s] shares (Substep), once a call; the intercooler lags as the chamber walls."""
    rho_cp = p[P_RHO] * p[P_CP]
    a_walls = 1.0 - math.exp(-h / p[P_TAU_WALLS])
    return Substep(h, rho_cp, 1.0 - math.exp(-h / p[P_TAU_HX]), a_walls, a_walls,
                   1.0 - math.exp(-h / p[P_TAU_SENS]), 1.0 - math.exp(-h / p[P_TAU_TH]),
                   p[P_V_HX] * rho_cp, p[P_V_ENG] * rho_cp, 0.5 * p[P_TH_HYST])


@njit(cache=True)
def step(x, p, u, dt_s, y):
    """Advance the cooling circuit by dt_s [s]: state x (X_*, then the delay buffers),
    parameters p (P_*), inputs u (U_*: the mean retarder power, engine speed, power and load,
    vehicle speed, ambient, the engine brake's mean heat into the coolant), outputs y (Y_*).

    Per call: engine heat sources and the fan; then n_sub substeps of heat
    exchanger, thermostat, radiator, pump-inlet mixing, engine and sensors."""
    p_ret_W, w_eng_rad_s, p_eng_W, load = u[U_P_RET_W], u[U_W_ENG_RAD_S], u[U_P_ENG_W], u[U_LOAD]
    v_mps, t_amb_degC, p_eb_coolant_W = u[U_V_MPS], u[U_T_AMB_DEGC], u[U_P_EB_COOLANT_W]
    n_sub = int(p[P_SUBSTEPS])
    s = _substep(p, dt_s / n_sub)
    h = s.h
    n_buf = int(x[X_NBUF])

    p_cool_src, p_ic_src = _engine_heat(x, p, p_eng_W, load, dt_s, p_eb_coolant_W)

    # flows
    q_pump = max(p[P_KPUMP] * abs(w_eng_rad_s), 1e-5)
    q_ret = (1.0 - p[P_FOC]) * q_pump

    fan = _fan(x, p, w_eng_rad_s, dt_s)
    ua = p[P_UA_MIN] + p[P_UA_RAM] * abs(v_mps) + p[P_UA_FAN] * fan / p[P_FAN_REF]

    p_rad_air = 0.0
    t_eng_in = x[X_T_ENG]

    for _ in range(n_sub):
        ptr = int(x[X_PTR])
        # transport delays (samples = delay / h)
        t_eng_out = _delayed(x, 0, n_buf, ptr, p[P_V_CHAN] / q_pump / h)
        t_ret_in = _delayed(x, 1, n_buf, ptr, p[P_V_DUCT] / q_ret / h)

        _heat_exchanger(x, p, s, p_ret_W, t_ret_in, q_ret)
        t_th, open_frac = _thermostat(x, p, s)
        q_rad = open_frac * q_ret
        q_byp = q_ret - q_rad
        p_rad_air = _radiator(x, p, s, q_rad, t_th, ua, t_amb_degC, p_ic_src)
        t_rad_out = _delayed(x, 2, n_buf, ptr, p[P_V_RAD] / max(q_rad, 1e-6) / h)

        # pump inlet mixing: radiator + bypass + oil-cooler branch
        q_oc = q_pump - q_ret
        t_eng_in = (q_rad * t_rad_out + q_byp * t_th + q_oc * t_eng_out) / q_pump

        _engine(x, p, s, p_cool_src, t_eng_in, q_pump)
        _sensors_and_delays(x, n_buf, ptr, t_eng_out, t_ret_in, t_rad_out, s.a_sens)

    _outputs(x, p, t_eng_in, p_rad_air, q_pump, y)


def stored_hx_energy_J(x: np.ndarray, p: np.ndarray) -> float:
    """Retarder heat held in the oil/metal lag, not yet in the coolant [J]."""
    return float(p[P_TAU_HX] * x[X_P_HX])
