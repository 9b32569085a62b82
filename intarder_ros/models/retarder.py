"""ZF-Intarder hydrodynamic retarder (thesis ch. 3, Fig. 3.1).

Inputs: proportional-valve current Ip [A], booster valve signal Ib (0/1),
vehicle air pressure psys [bar], driveshaft speed w_ds [rad/s].
Output: braking torque at the driveshaft Mr_ds [Nm] (positive brakes), plus
pressures, oil volumes, power and cumulative energy.

Sub-models, in the order the step evaluates them:
1. Step-up gear: w_r = i_r * w_ds, Mr_ds = i_r * Mr.
2. Proportional valve: p_st -> p_st0 + K_pr * Ip, first-order lag tau_pr.
3. Switching valves close the turbine circuit once p_st > p_sw; a constant
   dead time tau_d_sw on torque generation (a ring buffer of the flag).
4. Oil pump + pressure limiting valve: p_p = min(p_p_max, k_pp * w_r),
   maximum pump flow q_p = k_qp * w_r; gearbox sump at 0 bar.
5. Torque (eq. 2.1 with the inertia-to-viscous transition):
   Mr = lambda * rho_mix * D^5 * g(w_r), g(w) = w0 * w * (1 - exp(-w / w0))
   (g ~ w^2 for w << w0, ~ w0 * w for w >> w0); rho_mix = rho_oil * V_t / V_t_max
   (air density zero); plus the empty-running (air) loss k_e * w_r^2 * (1 - fill).
6. Turbine outlet pressure p_ro = C_r1 Mr + C_r2 w_r + C_r3 w_r^2 + C_r4.
7. Volume control valve: opening a = clip((K_v p_st - p_ro) / band, -1, 1);
   fills from the pump (orifice eq. 3.1 across p_p - p_ro, limited by pump
   flow) or drains to the sump (across p_ro). Open switching valves drain.
8. Booster: Ib on pushes its oil out through an orifice driven by psys
   against the booster outlet pressure p_b (the thesis assumes p_b = 0, its
   main model error, Fig. 3.7); the flow reaches the turbine after the dead
   time tau_d_b. Ib off refills it from what the pump has left.
9. Turbine oil volume V_t integrates valve and booster flow, clipped to
   [0, V_t_max].

Orifice law (eq. 3.1): q = Cd * A * sqrt(2 |dp| / rho) * sign(dp).
The step is explicit Euler at the 1 kHz plant rate (valve/fill loop time
constants are >= 7 ms with the default parameters).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..units import PA_PER_BAR
from .jit import njit
from .params import index, param


@dataclass(frozen=True)
class RetarderParams:
    step_up_ratio: float = param("-", 1.0, 4.0, "assumed, because the Intarder ratio is n/f: Voith's step-up 'a good double' of cardan speed (doc/parameters.md §1, step-up row, M)")
    prop_valve_tau_s: float = param("s", 1e-3, 1.0, "assumed, because thesis 3.4 gives a first-order valve but no value; tens of ms is typical of pilot pressure valves")
    prop_valve_p0_bar: float = param("bar", -2.0, 2.0, "assumed: steering pressure offset so Ip of about 0.07 A starts the valve (thesis 3.4: stationary p_st linear in Ip)")
    prop_valve_gain_bar_per_A: float = param("bar/A", 0.1, 10.0, "assumed: 0-1.3 bar steering range over 0-1 A, after Voith VHBK 0-1.2 bar control air (doc/parameters.md §1, control pressure row, H for Voith)")
    steering_pressure_max_bar: float = param("bar", 0.1, 10.0, "assumed: valve supply limit, slightly above the 1.2 bar control range")
    switching_pressure_bar: float = param("bar", 0.0, 2.0, "assumed: switching valves close at a small steering pressure (thesis 3.4)")
    switching_dead_time_s: float = param("s", 0.0, 1.0, "assumed, because thesis 3.4 models a constant dead time from measurements but its value (appendix) is not public")
    pump_pressure_max_bar: float = param("bar", 1.0, 30.0, "assumed: pressure-limiting valve setting (thesis 3.4); caps the torque the valve can hold")
    pump_pressure_gain_bar_s_per_rad: float = param("bar*s/rad", 0.0, 1.0, "assumed: pump pressure rises with rotor speed until the limiting valve opens (thesis 3.4)")
    pump_flow_gain_m3_per_rad: float = param("m^3/rad", 0.0, 1e-3, "assumed: 3.8 L/s at 314 rad/s rotor (1500 rpm driveshaft); pump on the rotor shaft (thesis 3.4)")
    oil_density_kg_m3: float = param("kg/m^3", 700.0, 1000.0, "physics: gearbox/ATF oil 850-880 kg/m^3 at 80 degC")
    discharge_coeff: float = param("-", 0.3, 1.0, "physics: sharp-edged orifice Cd about 0.6-0.7 (Streeter, cited in thesis 3.3)")
    control_valve_area_m2: float = param("m^2", 1e-6, 1e-2, "assumed: volume control valve full opening; fills about as fast as the pump delivers and drains about 6 L/s at 6 bar, slower than the booster empties (hence the Fig. 3.7 overshoot)")
    control_valve_gain: float = param("-", 0.5, 20.0, "assumed: stationary p_ro = K_v * p_st (thesis 3.4: linear p_st-p_ro relation); 1.2 bar p_st holds about 4 kNm at the driveshaft")
    control_valve_band_bar: float = param("bar", 0.01, 5.0, "assumed: pressure error that opens the valve fully")
    booster_volume_max_m3: float = param("m^3", 0.0, 0.01, "assumed: 1.5 L accumulator, a quarter of the 6 L circuit (oil volumes 5-10 L, doc/parameters.md §1, L)")
    booster_area_m2: float = param("m^2", 1e-6, 1e-2, "assumed: empties 1.5 L in about 0.2 s at 8 bar, matching '4000 Nm within one second' (ZF press, doc/parameters.md §1)")
    booster_refill_area_m2: float = param("m^2", 1e-7, 1e-2, "assumed: refill orifice, refill limited by pump flow (thesis 3.4)")
    booster_outlet_pressure_bar: float = param("bar", 0.0, 20.0, "thesis 3.4: assumed 0 bar for lack of measurements (source of the Fig. 3.7 overshoot error)")
    booster_dead_time_s: float = param("s", 0.0, 1.0, "assumed, because thesis 3.4 names a booster-to-turbine transport delay without a public value")
    turbine_volume_max_m3: float = param("m^3", 1e-4, 0.05, "assumed: 6 L working circuit (retarder oil 5-10 L, doc/parameters.md §1, L)")
    shape_factor: float = param("-", 1e-4, 1.0, "assumed, fitted so full fill gives about 3.2 kNm at the driveshaft at 500 rpm (no public lambda, doc/parameters.md §4)")
    rotor_diameter_m: float = param("m", 0.1, 1.0, "assumed: 0.38 m profile diameter, compact unit of 65 kg (doc/parameters.md §1); only lambda*D^5 matters")
    viscous_transition_rad_s: float = param("rad/s", 10.0, 5000.0, "assumed: torque flattens from w^2 towards w over the working range (thesis 3.4, exponential transition)")
    outlet_c1_bar_per_Nm: float = param("bar/Nm", 1e-5, 0.1, "assumed: p_ro about 6 bar at 2 kNm rotor torque (thesis 3.4: p_ro about linear in torque)")
    outlet_c2_bar_s_per_rad: float = param("bar*s/rad", 0.0, 0.1, "assumed: p_ro rises with speed so torque falls slightly with speed at fixed Ip (thesis 3.4)")
    outlet_c3_bar_s2_per_rad2: float = param("bar*s^2/rad^2", 0.0, 1e-3, "assumed: quadratic speed term, 0 by default")
    outlet_c4_bar: float = param("bar", 0.0, 5.0, "assumed: residual outlet pressure that drains the circuit at standstill")
    empty_loss_Nm_s2_per_rad2: float = param("Nm*s^2/rad^2", 0.0, 0.1, "assumed: air loss of about 30 Nm rotor torque at 300 rad/s when empty (thesis 2.3 empty losses)")


P = index(RetarderParams)
P_IR = P["step_up_ratio"]
P_TAU_PR = P["prop_valve_tau_s"]
P_PST0 = P["prop_valve_p0_bar"]
P_KPR = P["prop_valve_gain_bar_per_A"]
P_PST_MAX = P["steering_pressure_max_bar"]
P_PSW = P["switching_pressure_bar"]
P_TD_SW = P["switching_dead_time_s"]
P_PP_MAX = P["pump_pressure_max_bar"]
P_KPP = P["pump_pressure_gain_bar_s_per_rad"]
P_KQP = P["pump_flow_gain_m3_per_rad"]
P_RHO = P["oil_density_kg_m3"]
P_CD = P["discharge_coeff"]
P_AV = P["control_valve_area_m2"]
P_KV = P["control_valve_gain"]
P_BAND = P["control_valve_band_bar"]
P_VB_MAX = P["booster_volume_max_m3"]
P_AB = P["booster_area_m2"]
P_AB_FILL = P["booster_refill_area_m2"]
P_PB = P["booster_outlet_pressure_bar"]
P_TD_B = P["booster_dead_time_s"]
P_VT_MAX = P["turbine_volume_max_m3"]
P_LAMBDA = P["shape_factor"]
P_D = P["rotor_diameter_m"]
P_W0 = P["viscous_transition_rad_s"]
P_CR1 = P["outlet_c1_bar_per_Nm"]
P_CR2 = P["outlet_c2_bar_s_per_rad"]
P_CR3 = P["outlet_c3_bar_s2_per_rad2"]
P_CR4 = P["outlet_c4_bar"]
P_KE = P["empty_loss_Nm_s2_per_rad2"]

# state vector: scalars, then two ring buffers (switching flag, booster flow)
X_PST = 0  # steering pressure [bar]
X_VT = 1  # turbine circuit oil volume [m^3]
X_VB = 2  # booster oil volume [m^3]
X_ENERGY = 3  # cumulative retarder energy [J]
X_PTR = 4  # write position in the switching buffer
X_NSW = 5  # switching dead-time buffer length [steps]
X_NB = 6  # booster dead-time buffer length [steps]
X_MR = 7  # last rotor torque [Nm]
X_PTR_B = 8  # write position in the booster buffer
X_A_PR = 9  # the valve lag's step factor 1 - exp(-dt/tau) ...
X_A_DT = 10  # ... for this step [s] ...
X_A_TAU = 11  # ... and this time constant [s] (recomputed when either changes)
N_X_HEAD = 12

# outputs
Y_MR_DS = 0  # braking torque at driveshaft [Nm]
Y_MR = 1  # rotor torque [Nm]
Y_W_R = 2  # rotor speed [rad/s]
Y_PST = 3  # steering pressure [bar]
Y_PRO = 4  # turbine outlet pressure [bar]
Y_PP = 5  # pump pressure [bar]
Y_VT = 6  # turbine oil volume [m^3]
Y_VB = 7  # booster oil volume [m^3]
Y_FILL = 8  # fill fraction [-]
Y_ENGAGED = 9  # switching valves closed, after dead time [0/1]
Y_POWER = 10  # retarder power [W]
Y_ENERGY = 11  # cumulative energy [J]
Y_QV = 12  # control valve flow into circuit [m^3/s]
Y_QB = 13  # booster flow reaching the turbine [m^3/s]
N_Y = 14
OUTPUT_NAMES = (
    "torque_ds_Nm", "torque_rotor_Nm", "rotor_speed_rad_s", "steering_pressure_bar",
    "outlet_pressure_bar", "pump_pressure_bar", "turbine_volume_m3", "booster_volume_m3",
    "fill", "engaged", "power_W", "energy_J", "valve_flow_m3_s", "booster_flow_m3_s",
)


def make_state(p: np.ndarray, dt_s: float, full_booster: bool = True) -> np.ndarray:
    """Initial state (empty circuit, booster full) with delay buffers sized for dt_s."""
    n_sw = max(1, int(round(p[P_TD_SW] / dt_s)))
    n_b = max(1, int(round(p[P_TD_B] / dt_s)))
    x = np.zeros(N_X_HEAD + n_sw + n_b)
    x[X_NSW] = n_sw
    x[X_NB] = n_b
    x[X_VB] = p[P_VB_MAX] if full_booster else 0.0
    return x


@njit(cache=True)
def orifice_flow(cd, area_m2, dp_bar, rho):
    """Eq. 3.1: turbulent orifice flow [m^3/s], sign of dp."""
    if dp_bar >= 0.0:
        return cd * area_m2 * math.sqrt(2.0 * dp_bar * PA_PER_BAR / rho)
    return -cd * area_m2 * math.sqrt(-2.0 * dp_bar * PA_PER_BAR / rho)


@njit(cache=True)
def fill_torque(p, fill, w_r):
    """Torque of a circuit with fill fraction `fill` at rotor speed w_r [Nm]."""
    w = abs(w_r)
    w0 = p[P_W0]
    g = w0 * w * (1.0 - math.exp(-w / w0))
    return p[P_LAMBDA] * p[P_RHO] * fill * p[P_D] ** 5 * g


@njit(cache=True)
def _volume_valve(p, engaged, pst, p_ro, p_p, q_pump):
    """Volume control valve flow into the circuit [m^3/s] (thesis 3.4); open
    switching valves (not engaged) drain the circuit."""
    if engaged > 0.5:
        a = (p[P_KV] * pst - p_ro) / p[P_BAND]
        a = min(max(a, -1.0), 1.0)
    else:
        a = -1.0
    rho = p[P_RHO]
    if a > 0.0:
        q_v = a * orifice_flow(p[P_CD], p[P_AV], max(p_p - p_ro, 0.0), rho)
        q_v = min(q_v, q_pump)
    else:
        q_v = a * orifice_flow(p[P_CD], p[P_AV], max(p_ro, 0.0), rho)
    return q_v


@njit(cache=True)
def _booster(x, p, ib, psys_bar, p_p, q_pump, q_v, dt_s):
    """Booster accumulator: emptied by air pressure while ib is on, refilled from
    the pump's spare flow otherwise; returns its volume and outflow."""
    rho = p[P_RHO]
    vb = x[X_VB]
    q_b_out = 0.0
    if ib > 0.5:
        if vb > 0.0:
            q_b_out = orifice_flow(p[P_CD], p[P_AB], max(psys_bar - p[P_PB], 0.0), rho)
            q_b_out = min(q_b_out, vb / dt_s)
        vb -= q_b_out * dt_s
    else:
        room = p[P_VB_MAX] - vb
        if room > 0.0:
            q_in = orifice_flow(p[P_CD], p[P_AB_FILL], p_p, rho)
            q_in = min(q_in, max(q_pump - max(q_v, 0.0), 0.0), room / dt_s)
            vb += q_in * dt_s
    x[X_VB] = vb
    return vb, q_b_out


@njit(cache=True)
def _next(ptr, n):
    """The next write position of a ring buffer of n slots."""
    return ptr + 1.0 if ptr + 1.0 < n else 0.0


@njit(cache=True)
def step(x, p, ip_A, ib, psys_bar, w_ds_rad_s, dt_s, y):
    """Advance the retarder by dt_s; write outputs into y (see Y_*)."""
    w_r = p[P_IR] * abs(w_ds_rad_s)

    # proportional valve (exact first-order discretisation)
    pst_ss = min(max(p[P_PST0] + p[P_KPR] * ip_A, 0.0), p[P_PST_MAX])
    if dt_s != x[X_A_DT] or p[P_TAU_PR] != x[X_A_TAU]:
        x[X_A_PR] = 1.0 - math.exp(-dt_s / p[P_TAU_PR])
        x[X_A_DT] = dt_s
        x[X_A_TAU] = p[P_TAU_PR]
    pst = x[X_PST] + (pst_ss - x[X_PST]) * x[X_A_PR]
    x[X_PST] = pst

    # ring buffers: switching flag (dead time) and booster flow (transport delay)
    n_sw = int(x[X_NSW])
    n_b = int(x[X_NB])
    i_sw = N_X_HEAD + int(x[X_PTR])
    engaged = x[i_sw]  # written n_sw steps ago
    x[i_sw] = 1.0 if pst > p[P_PSW] else 0.0

    # oil pump with pressure limiting valve
    p_p = min(p[P_PP_MAX], p[P_KPP] * w_r)
    q_pump = p[P_KQP] * w_r

    # torque from the present fill, outlet pressure
    fill = x[X_VT] / p[P_VT_MAX]
    m_fill = fill_torque(p, fill, w_r)
    m_r = m_fill + p[P_KE] * w_r * w_r * (1.0 - fill)
    p_ro = p[P_CR1] * m_fill + p[P_CR2] * w_r + p[P_CR3] * w_r * w_r + p[P_CR4]

    q_v = _volume_valve(p, engaged, pst, p_ro, p_p, q_pump)
    vb, q_b_out = _booster(x, p, ib, psys_bar, p_p, q_pump, q_v, dt_s)
    i_b = N_X_HEAD + n_sw + int(x[X_PTR_B])
    q_b_turbine = x[i_b]
    x[i_b] = q_b_out
    x[X_PTR] = _next(x[X_PTR], n_sw)
    x[X_PTR_B] = _next(x[X_PTR_B], n_b)

    # turbine circuit volume (excess returns to the sump)
    vt = x[X_VT] + (q_v + q_b_turbine) * dt_s
    x[X_VT] = min(max(vt, 0.0), p[P_VT_MAX])

    power = m_r * w_r
    x[X_ENERGY] += power * dt_s
    x[X_MR] = m_r

    y[Y_MR_DS] = p[P_IR] * m_r
    y[Y_MR] = m_r
    y[Y_W_R] = w_r
    y[Y_PST] = pst
    y[Y_PRO] = p_ro
    y[Y_PP] = p_p
    y[Y_VT] = x[X_VT]
    y[Y_VB] = vb
    y[Y_FILL] = fill
    y[Y_ENGAGED] = engaged
    y[Y_POWER] = power
    y[Y_ENERGY] = x[X_ENERGY]
    y[Y_QV] = q_v
    y[Y_QB] = q_b_turbine


def stationary_torque_ds(p: np.ndarray, ip_A: float, w_ds_rad_s: float,
                         t_s: float = 20.0, dt_s: float = 1e-3) -> float:
    """Driveshaft torque after holding Ip at a fixed speed for t_s (booster off) [Nm]."""
    x = make_state(p, dt_s, full_booster=False)
    y = np.zeros(N_Y)
    for _ in range(int(t_s / dt_s)):
        step(x, p, ip_A, 0.0, 8.0, w_ds_rad_s, dt_s, y)
    return float(y[Y_MR_DS])
