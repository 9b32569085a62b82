"""Endurance-brake blending: lever stage -> retarder demand + engine-brake request,
and the engine brake as a further Bremsomatic stage.

Lever positions are 0 / 33 / 66 / 100 % (OFF and three stages, as the
scenario's `lever_pct`). Two mappings (scenario `brakes.lever_mapping`):
- `daf` (default): DAF's blended stalk, OFF, A about 40 %, B about 80 %,
  C 100 % with the engine brake also on (doc/parameters.md §1, DAF CF manual);
- `thesis`: the thesis's retarder-only lever 0/33/66/100 % (thesis 6.1,
  Fig. 6.1), no engine brake, so the thesis figures reproduce.
A direct engine-brake request (`engine_brake_pct`, or TSC1 to SA 0x0F on the
bus) adds to the lever's: the larger one wins.

Bremsomatic engine-brake stage (scenario `brakes.bremsomatic_engine_brake`,
off by default): while the speed is more than `bremso_eb_on_mps` above the
set speed and still rising although the retarder already gives all the ECU
allows (its torque command at its limit: maximum power or temperature
cutback), the engine-brake request ramps up at `bremso_eb_ramp_per_s`;
below the set speed it ramps down at the same rate; otherwise it holds. The retarder stays the
first stage; the engine brake only fills what it cannot give.

Brake gear (output `brake_gear`, to the gearbox, driver.py): on while the
engine brake is requested, and while the Bremsomatic stage is about to be
used: armed, the retarder at its limit and the speed above the set speed
and still rising (the condition of the ramp, short of its margin), or the
stage ramped in; held `bremso_eb_preselect_hold_s` after that ends. So the gearbox pre-selects
the engine brake's gear just before the stage ramps in, and an armed stage
that is never needed leaves the gearbox (and the whole run) as unarmed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .jit import njit
from .params import index, param

N_STAGES = 4
MAPPING_DAF = 0.0
MAPPING_THESIS = 1.0


@dataclass(frozen=True)
class BlendingParams:
    daf_retarder_pct: tuple = param("%", 0.0, 100.0, "DAF stalk OFF, A about 40 %, B about 80 %, C 100 % (doc/parameters.md §1, driver lever stages, H)", length=N_STAGES)
    daf_engine_brake: tuple = param("-", 0.0, 1.0, "DAF stalk: engine brake also active in C (doc/parameters.md §1, driver lever stages, H)", length=N_STAGES)
    thesis_retarder_pct: tuple = param("%", 0.0, 100.0, "thesis lever 0/33/66/100 % constant torque demand (thesis 6.1, Fig. 2.9)", length=N_STAGES)
    thesis_engine_brake: tuple = param("-", 0.0, 1.0, "thesis: no engine brake in the model (thesis 5.2)", length=N_STAGES)
    bremso_eb_on_mps: float = param("m/s", 0.0, 10.0, "assumed: the engine brake joins at about 1 km/h over the set speed, above the EST42 limit cycle (thesis Fig. 6.3)")
    bremso_eb_ramp_per_s: float = param("1/s", 0.01, 100.0, "assumed: full engine brake within 2 s, slower than the retarder's fill (about 1 s) so the two do not fight")
    bremso_eb_saturated: float = param("-", 0.5, 1.0, "assumed: retarder counts as saturated at 98 % of its torque limit")
    bremso_eb_preselect_hold_s: float = param("s", 0.0, 300.0, "assumed: the pre-selection is held 20 s after its condition ends, so a retarder command hovering at its limit does not switch the gearbox's strategy back and forth")


P = index(BlendingParams)
P_DAF_RET = P["daf_retarder_pct"]
P_DAF_EB = P["daf_engine_brake"]
P_TH_RET = P["thesis_retarder_pct"]
P_TH_EB = P["thesis_engine_brake"]
P_ON = P["bremso_eb_on_mps"]
P_RAMP = P["bremso_eb_ramp_per_s"]
P_SAT = P["bremso_eb_saturated"]
P_PRESEL_HOLD = P["bremso_eb_preselect_hold_s"]

X_BREMSO_EB = 0  # Bremsomatic engine-brake stage [0..1]
X_PRESEL_T = 1  # time since the stage was last about to be used [s]
X_V_PREV = 2  # the previous step's vehicle speed [m/s]
N_X = 3

# inputs u (step's input vector)
U_LEVER_PCT = 0  # lever position [%] (0/33/66/100)
U_MAPPING = 1  # lever mapping: MAPPING_DAF (0) or MAPPING_THESIS (1)
U_EB_DEMAND_PCT = 2  # direct engine-brake request [%]
U_BREMSO_EB_ON = 3  # the Bremsomatic engine-brake stage armed [0/1]
U_SET_MPS = 4  # Bremsomatic set speed [m/s] (0: off)
U_V_MPS = 5  # vehicle speed [m/s]
U_M_CMD_NM = 6  # the ECU's torque command [Nm]
U_M_LIM_NM = 7  # the ECU's torque limit [Nm]
N_U = 8

Y_RET_PCT = 0  # retarder lever demand to the ECU [%]
Y_EB_REQ = 1  # engine-brake request [0..1]
Y_BREMSO_EB = 2  # of which the Bremsomatic stage [0..1]
Y_BRAKE_GEAR = 3  # the gearbox holds the engine brake's gear [0/1]
N_Y = 4
OUTPUT_NAMES = ("retarder_lever_pct", "engine_brake_request", "bremsomatic_engine_brake", "brake_gear")


def make_state() -> np.ndarray:
    x = np.zeros(N_X)
    x[X_PRESEL_T] = 1e9
    return x


def mapping_code(name: str) -> float:
    """Scenario `brakes.lever_mapping` -> the step's mapping input."""
    return MAPPING_THESIS if name == "thesis" else MAPPING_DAF


@njit(cache=True)
def stage_of(lever_pct):
    """Lever position 0/33/66/100 % -> stage 0..3."""
    s = int(lever_pct / 33.0 + 0.01)
    return min(max(s, 0), N_STAGES - 1)


@njit(cache=True)
def lever_retarder_pct(p, lever_pct, mapping):
    """The lever's retarder demand [%] (mapping 0 = daf, 1 = thesis)."""
    if lever_pct <= 0.0:
        return 0.0
    s = stage_of(lever_pct)
    return p[P_TH_RET + s] if mapping > 0.5 else p[P_DAF_RET + s]


@njit(cache=True)
def lever_engine_brake(p, lever_pct, mapping):
    """The lever's engine-brake request [0..1] (mapping 0 = daf, 1 = thesis)."""
    if lever_pct <= 0.0:
        return 0.0
    s = stage_of(lever_pct)
    return p[P_TH_EB + s] if mapping > 0.5 else p[P_DAF_EB + s]


@njit(cache=True)
def step(x, p, u, dt_s, y):
    """One tick of dt_s [s]: state x (X_*), parameters p (P_*), inputs u (U_*: lever, mapping,
    direct engine-brake request, Bremsomatic stage and set speed, vehicle speed, the ECU's torque
    command and limit), outputs y (Y_*)."""
    lever_pct, mapping, eb_demand_pct = u[U_LEVER_PCT], u[U_MAPPING], u[U_EB_DEMAND_PCT]
    bremso_eb_on, set_mps, v_mps = u[U_BREMSO_EB_ON], u[U_SET_MPS], u[U_V_MPS]
    m_cmd_Nm, m_lim_Nm = u[U_M_CMD_NM], u[U_M_LIM_NM]
    ret = lever_retarder_pct(p, lever_pct, mapping)
    eb = lever_engine_brake(p, lever_pct, mapping)
    x[X_PRESEL_T] += dt_s
    if bremso_eb_on > 0.5 and set_mps > 0.0 and lever_pct <= 0.0:
        _bremsomatic_stage(x, p, v_mps - set_mps, v_mps >= x[X_V_PREV], m_cmd_Nm, m_lim_Nm, dt_s)
    else:
        x[X_BREMSO_EB] = 0.0
        x[X_PRESEL_T] = 1e9
    x[X_V_PREV] = v_mps
    eb = max(eb, min(max(eb_demand_pct * 0.01, 0.0), 1.0), x[X_BREMSO_EB])
    y[Y_RET_PCT] = ret
    y[Y_EB_REQ] = eb
    y[Y_BREMSO_EB] = x[X_BREMSO_EB]
    y[Y_BRAKE_GEAR] = 1.0 if (eb > 0.0 or x[X_PRESEL_T] < p[P_PRESEL_HOLD]) else 0.0


@njit(cache=True)
def _bremsomatic_stage(x, p, e_mps, rising, m_cmd_Nm, m_lim_Nm, dt_s):
    """The engine-brake stage on the speed error e (over the set speed > 0), whether the speed
    is rising, and the retarder's command against its limit; notes when the stage is about
    to be used (the brake gear's pre-selection)."""
    saturated = m_lim_Nm <= 0.0 or m_cmd_Nm >= p[P_SAT] * m_lim_Nm
    if e_mps > p[P_ON] and saturated and rising:
        x[X_BREMSO_EB] = min(x[X_BREMSO_EB] + p[P_RAMP] * dt_s, 1.0)
    elif e_mps < 0.0:
        x[X_BREMSO_EB] = max(x[X_BREMSO_EB] - p[P_RAMP] * dt_s, 0.0)
    if x[X_BREMSO_EB] > 0.0 or (e_mps > 0.0 and saturated and rising):
        x[X_PRESEL_T] = 0.0
