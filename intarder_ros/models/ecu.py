"""EST42 retarder ECU emulator (thesis Fig. 2.9, 6.5, 6.10).

Runs every `cycle_s` (values held in between). Per cycle:
1. Coolant temperature from the NTC resistance (the ECU's own calibration),
   derate = 1 below `cutback_start_degC`, falling linearly to 0 at
   `cutback_end_degC` (torque limiting on retarder-outlet coolant temperature).
2. Torque limit M_lim = min(M_ref, P_max / w_ds) * derate (maximum power).
3. Mode:
   - lever (0/33/66/100 %) or a direct torque demand [%]: feed-forward
     M = min(demand * M_ref, M_lim) -> Ip through the static valve map
     Ip = Ip0 + k * M (an ECU calibration, consistent with the retarder's
     stationary characteristic at a mid rotor speed);
   - Bremsomatic (set speed > 0, no lever): speed control on e = v - v_set,
     output Ip, either
       nonlinear (the EST42 behaviour the thesis found, Fig. 6.10):
         I += ramp * sign(e) * cycle;  Ip = kp_nl * e + I
         (constant-slope ramps that switch sign at the set speed, so the
         loop gain grows as the error shrinks -> limit cycle), or
       linear PI:  I += ki * e * cycle;  Ip = kp * e + I.
     Integrator and output clipped to [0, Ip(M_lim)] (anti-windup).
4. Booster Ib (feed-forward): on for `booster_pulse_s` after the retarder
   engages when the commanded torque exceeds `booster_min_torque_Nm`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cooling import ntc_temperature
from .jit import njit
from .params import index, param


@dataclass(frozen=True)
class EcuParams:
    cycle_s: float = param("s", 1e-3, 0.1, "assumed, because the EST42 cycle is n/f: 10 ms, common for transmission ECUs")
    reference_torque_Nm: float = param("Nm", 100.0, 10000.0, "ZF Intarder 4,000 Nm maximum braking torque (doc/parameters.md §1, H); = 100 % of ERC1")
    max_power_W: float = param("W", 1e4, 2e6, "ZF Intarder on DAF: 500 kW 'if not reduced due to high engine temperatures' (doc/parameters.md §1, H)")
    ip_zero_torque_A: float = param("A", 0.0, 1.0, "assumed ECU calibration: Ip at the start of torque, from the default retarder map at 200 rad/s rotor speed")
    ip_per_torque_A_per_Nm: float = param("A/Nm", 1e-6, 1e-2, "assumed ECU calibration: slope of the default retarder map (0.93 A at 4 kNm)")
    ip_max_A: float = param("A", 0.1, 5.0, "assumed: proportional valve current range 0-1 A (valve current n/f, doc/parameters.md §1)")
    booster_min_torque_Nm: float = param("Nm", 0.0, 10000.0, "assumed: booster only for large torque steps")
    booster_pulse_s: float = param("s", 0.0, 10.0, "assumed: booster valve held for the fill transient")
    cutback_start_degC: float = param("degC", 60.0, 140.0, "assumed, because the Intarder threshold is n/f (doc/parameters.md §1, temperature management): between the 99 degC engine limit and the 104-110 degC amber warning (doc/parameters.md §2)")
    cutback_end_degC: float = param("degC", 60.0, 150.0, "assumed: zero torque below the boiling point of pressurised 50/50 glycol (0.7 bar cap, doc/parameters.md §2)")
    bremso_ramp_A_per_s: float = param("A/s", 0.0, 10.0, "assumed: EST42 constant-slope Ip ramp (thesis 6.2, Fig. 6.10), tuned to a limit cycle of about 1 km/h (Fig. 6.3)")
    bremso_kp_nl_A_s_per_m: float = param("A*s/m", 0.0, 10.0, "assumed: proportional part of the nonlinear controller (thesis: 'PI-type')")
    pi_kp_A_s_per_m: float = param("A*s/m", 0.0, 10.0, "assumed: linear PI gain (the thesis's proposed replacement experiment)")
    pi_ki_A_per_m: float = param("A/m", 0.0, 10.0, "assumed: linear PI integral gain")
    ntc_r25_ohm: float = param("ohm", 10.0, 1e6, "ECU calibration of the sensor; equals the sensor's value in cooling_system (assumed NTC)")
    ntc_beta_K: float = param("K", 1000.0, 10000.0, "ECU calibration of the sensor B constant")


P = index(EcuParams)
P_CYCLE = P["cycle_s"]
P_MREF = P["reference_torque_Nm"]
P_PMAX = P["max_power_W"]
P_IP0 = P["ip_zero_torque_A"]
P_KIP = P["ip_per_torque_A_per_Nm"]
P_IPMAX = P["ip_max_A"]
P_B_MIN = P["booster_min_torque_Nm"]
P_B_PULSE = P["booster_pulse_s"]
P_T_START = P["cutback_start_degC"]
P_T_END = P["cutback_end_degC"]
P_RAMP = P["bremso_ramp_A_per_s"]
P_KP_NL = P["bremso_kp_nl_A_s_per_m"]
P_KP = P["pi_kp_A_s_per_m"]
P_KI = P["pi_ki_A_per_m"]
P_R25 = P["ntc_r25_ohm"]
P_BETA = P["ntc_beta_K"]

X_TIMER = 0  # time since the last cycle [s]
X_IP = 1
X_IB = 2
X_INT = 3  # Bremsomatic integrator [A]
X_ENGAGED_T = 4  # time since engagement [s]
X_M_CMD = 5
X_M_LIM = 6
X_DERATE = 7
X_T_MEAS = 8
X_MODE = 9
N_X = 10

MODE_OFF = 0.0
MODE_LEVER = 1.0
MODE_BREMSOMATIC = 2.0

# inputs u (step's input vector)
U_V_MPS = 0  # vehicle speed [m/s]
U_W_DS_RAD_S = 1  # driveshaft speed [rad/s]
U_NTC_OHM = 2  # retarder-outlet sensor resistance [ohm]
U_LEVER_PCT = 3  # the lever's retarder demand [%] (blending.Y_RET_PCT)
U_DEMAND_PCT = 4  # direct torque demand [%]
U_SET_MPS = 5  # Bremsomatic set speed [m/s] (0: off)
U_LINEAR = 6  # Bremsomatic controller: 1 the linear PI, 0 the EST42's nonlinear one
N_U = 7

Y_IP = 0  # proportional valve current command v [A]
Y_IB = 1  # booster valve [0/1]
Y_M_CMD = 2  # intended braking torque [Nm]
Y_M_LIM = 3  # available torque after limits [Nm]
Y_DERATE = 4  # temperature derate [0..1]
Y_T_MEAS = 5  # coolant temperature the ECU reads [degC]
Y_MODE = 6  # 0 off, 1 lever/demand, 2 Bremsomatic
N_Y = 7
OUTPUT_NAMES = ("ip_A", "ib", "torque_cmd_Nm", "torque_limit_Nm", "derate", "coolant_ecu_degC", "mode")


def make_state() -> np.ndarray:
    x = np.zeros(N_X)
    x[X_TIMER] = 1e9  # compute on the first call
    x[X_DERATE] = 1.0
    return x


@njit(cache=True)
def ip_of_torque(p, m_Nm):
    if m_Nm <= 0.0:
        return 0.0
    return min(p[P_IP0] + p[P_KIP] * m_Nm, p[P_IPMAX])


@njit(cache=True)
def torque_of_ip(p, ip_A):
    return max((ip_A - p[P_IP0]) / p[P_KIP], 0.0)


@njit(cache=True)
def step(x, p, u, dt_s, y):
    """One 1 kHz tick of dt_s [s] of the ECU, recomputing every cycle_s: state x (X_*), parameters
    p (P_*), inputs u (U_*: speeds, sensor, demands, set speed, controller kind), outputs y (Y_*)."""
    v_mps, w_ds_rad_s, ntc_ohm = u[U_V_MPS], u[U_W_DS_RAD_S], u[U_NTC_OHM]
    lever_pct, demand_pct, set_mps, linear = u[U_LEVER_PCT], u[U_DEMAND_PCT], u[U_SET_MPS], u[U_LINEAR]
    x[X_TIMER] += dt_s
    cyc = p[P_CYCLE]
    if x[X_TIMER] >= cyc - 1e-9:
        x[X_TIMER] = 0.0 if x[X_TIMER] > 2.0 * cyc else x[X_TIMER] - cyc
        t_meas = ntc_temperature(p[P_R25], p[P_BETA], max(ntc_ohm, 1e-3))
        derate = (p[P_T_END] - t_meas) / (p[P_T_END] - p[P_T_START])
        derate = min(max(derate, 0.0), 1.0)
        m_lim = min(p[P_MREF], p[P_PMAX] / max(abs(w_ds_rad_s), 1.0)) * derate
        ip_lim = ip_of_torque(p, m_lim)
        demand = max(lever_pct, demand_pct)
        if demand > 0.0:
            mode = MODE_LEVER
            m_cmd = min(demand * 0.01 * p[P_MREF], m_lim)
            ip = ip_of_torque(p, m_cmd)
            x[X_INT] = ip
        elif set_mps > 0.0:
            mode = MODE_BREMSOMATIC
            e = v_mps - set_mps
            if linear > 0.5:
                x[X_INT] += p[P_KI] * e * cyc
                x[X_INT] = min(max(x[X_INT], 0.0), ip_lim)
                ip = p[P_KP] * e + x[X_INT]
            else:
                s = 1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0)
                x[X_INT] += p[P_RAMP] * s * cyc
                x[X_INT] = min(max(x[X_INT], 0.0), ip_lim)
                ip = p[P_KP_NL] * e + x[X_INT]
            ip = min(max(ip, 0.0), ip_lim)
            m_cmd = torque_of_ip(p, ip) if ip > 0.0 else 0.0
        else:
            mode = MODE_OFF
            ip = 0.0
            m_cmd = 0.0
            x[X_INT] = 0.0
        if ip > 0.0:
            if x[X_IP] <= 0.0:
                x[X_ENGAGED_T] = 0.0
            x[X_ENGAGED_T] += cyc
        ib = 1.0 if (ip > 0.0 and x[X_ENGAGED_T] <= p[P_B_PULSE] and m_cmd >= p[P_B_MIN]) else 0.0
        x[X_IP] = ip
        x[X_IB] = ib
        x[X_M_CMD] = m_cmd
        x[X_M_LIM] = m_lim
        x[X_DERATE] = derate
        x[X_T_MEAS] = t_meas
        x[X_MODE] = mode
    y[Y_IP] = x[X_IP]
    y[Y_IB] = x[X_IB]
    y[Y_M_CMD] = x[X_M_CMD]
    y[Y_M_LIM] = x[X_M_LIM]
    y[Y_DERATE] = x[X_DERATE]
    y[Y_T_MEAS] = x[X_T_MEAS]
    y[Y_MODE] = x[X_MODE]
