"""Every FMU's inputs and outputs at its own step, logged from an in-process engine run (the reference
the FMUs are compared with): the engine's models (its Models vectors and parameters, the compiled
kernels) stepped here in run_period's order, one fast step at a time with the vectors read between
steps (run_period itself, one step a call, costs 0.75 ms a step in argument unboxing); each 100 ms
period sampled and closed (grade, cooling) as run_periods does.

`trace(scenario, duration_s)` checks itself against `engine.run` of the same cut (the same final
energies and speed, to the last digit), so a drift of this stepping from the engine's fails loudly.
The engine runs with engine_brake_path=True: it then steps the engine brake as vehicle_dynamics does
(requested, not `step_unrequested`), which is what the vehicle and truck FMUs step.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from intarder_ros.fmi import plants
from intarder_ros.models import blending, cooling, driver, ecu, engine_brake, retarder, vehicle
from intarder_ros.sim import engine as E
from intarder_ros.sim import scenario as scenario_mod


def _setup(sc):
    ps = E.effective_params(sc)
    vec = ps.vectors()
    models, dyno_w = E.initial_models(sc, ps, vec, E.FAST_DT_S)
    n_periods = int(round(sc.duration_s / E.SLOW_DT_S))
    cmds = E.command_table(sc, vec["blending"], n_periods)
    cmds[:, E.C_EB_USED] = 1.0
    inp = E.Inputs(cmds, *E.road_inputs(sc.road), np.zeros(E.N_I), float(dyno_w), float(ps.air_pressure_bar))
    return ps, models, inp, n_periods


class Recorder:
    """Rows of inputs (the values step k used, at t = (k-1) dt) and outputs (after step k, row 0 the initial)."""

    def __init__(self, plant):
        self.plant = plant
        self.inputs: list = []
        self.outputs: list = []

    def arrays(self, dt: float):
        n = len(self.inputs)
        t = np.arange(n) * dt
        names = ("time",) + self.plant.INPUTS
        table = np.zeros(n, dtype=[(nm, np.float64) for nm in names])
        table["time"] = t
        rows = np.array(self.inputs)
        for i, nm in enumerate(self.plant.INPUTS):
            table[nm] = rows[:, i]
        outs = np.array(self.outputs)
        return table, {nm: outs[:, i] for i, nm in enumerate(self.plant.OUTPUTS)}


def _js(yv, yr, pr):
    vehicle_js = [yv[vehicle.Y_S], yv[vehicle.Y_V], yv[vehicle.Y_W_DS], yv[vehicle.Y_W_ENG], yv[vehicle.Y_T_DS],
                  yv[vehicle.Y_T_ENG]]
    retarder_js = [yr[retarder.Y_W_R], yr[retarder.Y_W_R] / pr[retarder.P_IR], yr[retarder.Y_MR], yr[retarder.Y_MR_DS]]
    return vehicle_js, retarder_js


def _outputs(m):
    """Each FMU's output row from the engine's model vectors."""
    yr, yv, yd, ye, yc, yb = m.retarder.y, m.vehicle.y, m.driver.y, m.ecu.y, m.cooling.y, m.engine_brake.y
    vjs, rjs = _js(yv, yr, m.retarder.p)
    vstate = list(yv) + [yd[driver.Y_ACCEL], yd[driver.Y_BRAKE], yd[driver.Y_GEAR_REQ]]
    return {"retarder": rjs + list(yr), "vehicle": vjs + vstate + list(yb), "est42": [ye[ecu.Y_IP], ye[ecu.Y_IB]] + list(ye),
            "truck": vjs + rjs + vstate + list(yr) + list(yc) + list(yb), "cooling": list(yc)}


def _fast_inputs(cmd, pre, m):
    """The fast FMUs' input rows for one step: pre = the outputs the step read (of the step before)."""
    ip, ib, w_ds, v, m_ret = pre
    harness = [cmd[E.C_GRADE_RAD], cmd[E.C_DRIVER_MPS], cmd[E.C_LEVER], cmd[E.C_DEMAND], cmd[E.C_BRAKE_EN]]
    return {"retarder": [w_ds, ip, ib], "vehicle": [m_ret] + harness + [0.0],
            "est42": [v, w_ds, m.ecu.u[ecu.U_NTC_OHM], cmd[E.C_LEVER], cmd[E.C_DEMAND], cmd[E.C_SET_MPS], cmd[E.C_LINEAR]],
            "truck": [ip, ib] + harness + [cmd[E.C_AMBIENT], 0.0]}


def _fast_step(cmd, m, air_bar) -> None:
    """One fast step of run_period (the engine-brake path, no injection, no dyno), on the engine's vectors."""
    dt = E.FAST_DT_S
    (xr, pr, _, yr), (xv, pv, uv, yv), (xd, pd, ud, yd) = m.retarder, m.vehicle, m.driver
    (xe, pe, ue, ye), (xb, pb, _, yb), (xl, pl, ul, yl) = m.ecu, m.engine_brake, m.blending
    ip_prev, ib_prev, mr_ds_prev = ye[ecu.Y_IP], ye[ecu.Y_IB], yr[retarder.Y_MR_DS]
    eb_req, brake_gear = yl[blending.Y_EB_REQ], yl[blending.Y_BRAKE_GEAR]
    ul[blending.U_V_MPS] = yv[vehicle.Y_V]
    ul[blending.U_M_CMD_NM], ul[blending.U_M_LIM_NM] = ye[ecu.Y_M_CMD], ye[ecu.Y_M_LIM]
    blending.step(xl, pl, ul, dt, yl)
    ue[ecu.U_V_MPS], ue[ecu.U_W_DS_RAD_S] = yv[vehicle.Y_V], yv[vehicle.Y_W_DS]
    ue[ecu.U_LEVER_PCT] = yl[blending.Y_RET_PCT]
    ecu.step(xe, pe, ue, dt, ye)
    retarder.step(xr, pr, max(ip_prev + 0.0, 0.0), ib_prev, air_bar, yv[vehicle.Y_W_DS], dt, yr)
    engine_brake.step(xb, pb, eb_req, yv[vehicle.Y_W_ENG], yv[vehicle.Y_GEAR], yv[vehicle.Y_CLUTCH], dt, yb)
    applied = 1.0 if (cmd[E.C_LEVER] > 0.0 or cmd[E.C_DEMAND] > 0.0 or eb_req > 0.0) else 0.0
    ud[driver.U_RETARDER_APPLIED], ud[driver.U_BRAKE_GEAR] = applied, brake_gear
    driver.step(xd, pd, pv, yv, ud, dt, yd)
    uv[vehicle.U_ACCEL], uv[vehicle.U_BRAKE] = yd[driver.Y_ACCEL], yd[driver.Y_BRAKE]
    uv[vehicle.U_GEAR_REQ], uv[vehicle.U_M_RET_DS_NM] = yd[driver.Y_GEAR_REQ], mr_ds_prev
    uv[vehicle.U_T_EB_NM] = yb[engine_brake.Y_TORQUE]
    vehicle.step(xv, pv, uv, dt, yv)


def _close_period(m, acc, cmd):
    """run_periods after a period's fast steps: the cooling on the period's mean powers; its input row."""
    xr, yv, xb = m.retarder.x, m.vehicle.y, m.engine_brake.x
    xc, pc, uc, yc = m.cooling
    e_now, eb_now = xr[retarder.X_ENERGY], xb[engine_brake.X_E_COOL]
    uc[cooling.U_P_RET_W], uc[cooling.U_P_EB_COOLANT_W] = (e_now - acc[0]) / E.SLOW_DT_S, (eb_now - acc[1]) / E.SLOW_DT_S
    acc[0], acc[1] = e_now, eb_now
    uc[cooling.U_W_ENG_RAD_S], uc[cooling.U_P_ENG_W] = yv[vehicle.Y_W_ENG], yv[vehicle.Y_P_ENG]
    uc[cooling.U_LOAD], uc[cooling.U_V_MPS] = yv[vehicle.Y_LOAD], yv[vehicle.Y_V]
    uc[cooling.U_T_AMB_DEGC] = cmd[E.C_AMBIENT]
    cooling.step(xc, pc, uc, E.SLOW_DT_S, yc)
    return [e_now, yv[vehicle.Y_W_ENG], yv[vehicle.Y_P_ENG], yv[vehicle.Y_LOAD], yv[vehicle.Y_V], cmd[E.C_AMBIENT], eb_now]


def start_values(sc, ps) -> dict:
    """The FMU parameters the scenario sets (as the mappings' `scenario:` sections do)."""
    mapping = 1.0 if sc.lever_mapping == "thesis" else 0.0
    return {
        "retarder": {}, "est42": {"lever_mapping": mapping}, "cooling": {"initial_coolant_degC": sc.initial_coolant_degC},
        "vehicle": {"vehicle_dynamics.model.mass_kg": ps.vehicle.mass_kg, "initial_speed_mps": sc.initial_speed_mps,
                    "lever_mapping": mapping},
        "truck": {"vehicle_dynamics.model.mass_kg": ps.vehicle.mass_kg, "initial_speed_mps": sc.initial_speed_mps,
                  "initial_coolant_degC": sc.initial_coolant_degC, "lever_mapping": mapping},
    }


def trace(name: str, duration_s: float) -> dict:
    """{model: (input table for fmpy's simulate_fmu, {output name: values at t = 0, dt, 2 dt, ...}, start values)}."""
    sc = dataclasses.replace(scenario_mod.load(name), duration_s=duration_s)
    ps, m, inp, n_periods = _setup(sc)
    rec = {k: Recorder(p) for k, p in plants.PLANTS.items()}
    for k, row in _outputs(m).items():
        rec[k].outputs.append(row)
    acc, cmd = [0.0, 0.0], np.empty(E.N_C)
    for n in range(n_periods):
        cmd[:] = inp.cmds[n]
        grade = E.road_grade_pct(inp.road, inp.road_x, inp.road_g, n * E.SLOW_DT_S, m.vehicle.y[vehicle.Y_S])
        cmd[E.C_GRADE_RAD] = math.atan(grade / 100.0)
        E._period_inputs(cmd, m)
        for i in range(E.STEPS_PER_SLOW):
            pre = (m.ecu.y[ecu.Y_IP], m.ecu.y[ecu.Y_IB], m.vehicle.y[vehicle.Y_W_DS], m.vehicle.y[vehicle.Y_V],
                   m.retarder.y[retarder.Y_MR_DS])
            _fast_step(cmd, m, inp.air_bar)
            if i == E.STEPS_PER_SLOW - 1:
                rec["cooling"].inputs.append(_close_period(m, acc, cmd))
            for k, row in _fast_inputs(cmd, pre, m).items():
                rec[k].inputs.append(row)
            for k, row in _outputs(m).items():
                if k != "cooling" or i == E.STEPS_PER_SLOW - 1:
                    rec[k].outputs.append(row)
    _check_against_engine(sc, m)
    sv = start_values(sc, ps)
    return {k: (*r.arrays(plants.PLANTS[k].STEP_S), sv[k]) for k, r in rec.items()}


def _check_against_engine(sc, m) -> None:
    res = E.run(sc, summary=False, engine_brake_path=True, progress=False)
    assert float(m.retarder.x[retarder.X_ENERGY]) == res.energy_retarder_driveshaft_J
    assert float(m.cooling.x[cooling.X_E_COOL]) == res.energy_into_coolant_J
    assert float(m.vehicle.y[vehicle.Y_V]) * 3.6 == res.signals["speed"][-1]
