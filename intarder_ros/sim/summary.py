"""Run summary: the figures `summary.json` holds, from logged signals.

Shared by `intarder sim` (engine result) and the node graph's test harness
(its own recorded signals), so both write the same keys with the same meaning.
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Mapping

import numpy as np

from ..units import G_MPS2, KMH_PER_MPS
from .checks import check_expect, run_duration

MODE_LEVER = 1.0
MODE_BREMSOMATIC = 2.0
DERATE_CUT = 0.999  # derate below this = temperature cutback acting
# what ended a full-torque period (summary `full_torque_ended_by`)
FULL_TORQUE_CUTBACK, FULL_TORQUE_BRAKING_END, FULL_TORQUE_RUN_END = "cutback", "braking ended", "run ended"


def _intervals(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index pairs of the True runs of a boolean array."""
    if mask.size == 0:
        return []
    m = np.concatenate(([False], mask.astype(bool), [False]))
    d = np.diff(m.astype(np.int8))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    return list(zip(starts.tolist(), ends.tolist()))


def oscillation(t: np.ndarray, v: np.ndarray) -> tuple[float | None, float | None]:
    """Peak-to-peak [same unit as v] and mean period [s] (upward mean crossings)."""
    if len(v) < 10:
        return None, None
    pp = float(np.max(v) - np.min(v))
    # remove a linear trend so a slow drift does not hide crossings
    coef = np.polyfit(t - t[0], v, 1)
    r = v - np.polyval(coef, t - t[0])
    # hysteresis of 10 % of the p-p against noise
    h = 0.1 * (np.max(r) - np.min(r))
    ups, state = [], 0
    for i in range(len(r)):
        if state <= 0 and r[i] > h:
            if state == -1:
                ups.append(t[i])
            state = 1
        elif state >= 0 and r[i] < -h:
            state = -1
    if len(ups) < 2:
        return pp, None
    return pp, float(np.mean(np.diff(ups)))


def _clean(v):
    if v is None or isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    v = float(v)
    return v if math.isfinite(v) else None


def figures(sig: Mapping[str, np.ndarray], energy_retarder_J: float, energy_into_coolant_J: float,
            energy_stored_J: float, nan_detected: bool) -> dict:
    """The summary figures of a run from its signals (names as engine.LOG_COLUMNS)."""
    t = np.asarray(sig["t"])
    v = np.asarray(sig["speed"])
    mode = np.asarray(sig["mode"])
    derate = np.asarray(sig["derate"])
    out: dict = {}
    out["max_speed_kmh"] = np.max(v)
    out["mean_speed_kmh"] = np.mean(v)
    out["min_speed_kmh"] = np.min(v)
    out["final_speed_kmh"] = v[-1]
    out["max_retarder_outlet_temp_degC"] = np.max(sig["retarder_outlet_temp"])
    out["max_torque_ds_Nm"] = np.max(sig["torque_ds"])
    cut = (mode > 0.5) & (derate < DERATE_CUT)
    out["cutback_first_s"] = t[np.argmax(cut)] if cut.any() else None
    # braking episodes with the lever/demand; full torque until cutback
    episodes = _intervals(mode == MODE_LEVER)
    full, ends = [], []
    for a, b in episodes:
        c = np.flatnonzero(cut[a:b])
        full.append(float(t[a + c[0]] - t[a]) if c.size else float(t[b - 1] - t[a]))
        ends.append(FULL_TORQUE_CUTBACK if c.size else FULL_TORQUE_RUN_END if b == len(t) else FULL_TORQUE_BRAKING_END)
    out["braking_count"] = len(episodes)
    out["full_torque_durations_s"] = full
    # what ended each full-torque period: only a cutback makes its duration the time to the cutback; the
    # others are censored (a lower bound: the run or the braking ended first)
    out["full_torque_ended_by"] = ends
    out["full_torque_first_s"] = full[0] if len(full) > 0 else None
    out["full_torque_second_s"] = full[1] if len(full) > 1 else None
    out["energy_retarder_driveshaft_J"] = energy_retarder_J
    out["energy_into_coolant_J"] = energy_into_coolant_J
    out["energy_stored_hx_J"] = energy_stored_J
    if energy_retarder_J > 0.0:
        out["energy_balance_rel_error"] = abs(
            energy_retarder_J - energy_into_coolant_J - energy_stored_J) / energy_retarder_J
    else:
        out["energy_balance_rel_error"] = 0.0
    bremso = _intervals(mode == MODE_BREMSOMATIC)
    pp = per = None
    if bremso:
        a, b = max(bremso, key=lambda ab: ab[1] - ab[0])
        half = a + (b - a) // 2
        if b - half > 10:
            pp, per = oscillation(t[half:b], v[half:b])
    out["speed_oscillation_pp_kmh"] = pp
    out["speed_oscillation_period_s"] = per
    out["nan_detected"] = bool(nan_detected)
    return {k: ([_clean(x) for x in val] if isinstance(val, list) else _clean(val)) for k, val in out.items()}


class OverspeedWarning(UserWarning):
    """A run left the envelope: engine above its maximum speed or vehicle above the limit."""


def _excursion(t: np.ndarray, x: np.ndarray, limit: float) -> dict | None:
    """When and how far x exceeded limit: first time, total time above, maximum, excess."""
    above = x > limit
    if not above.any():
        return None
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    i = int(np.argmax(above))
    return {"first_s": float(t[i]), "duration_s": round(float(above.sum() * dt), 6), "max": float(np.max(x)),
            "limit": float(limit), "excess": float(np.max(x) - limit)}


def overspeed(sig: Mapping[str, np.ndarray], engine_max_rpm: float, max_speed_kmh: float) -> dict | None:
    """`overspeed`: None inside the envelope, else the engine and/or vehicle excursion."""
    t = np.asarray(sig["t"])
    eng = _excursion(t, np.asarray(sig["engine_speed"]), engine_max_rpm) if engine_max_rpm > 0 else None
    veh = _excursion(t, np.asarray(sig["speed"]), max_speed_kmh)
    if eng is None and veh is None:
        return None
    out = {}
    if eng is not None:
        out["engine"] = {"first_s": eng["first_s"], "duration_s": eng["duration_s"], "max_rpm": eng["max"],
                         "limit_rpm": eng["limit"], "over_rpm": eng["excess"]}
    if veh is not None:
        out["vehicle"] = {"first_s": veh["first_s"], "duration_s": veh["duration_s"], "max_kmh": veh["max"],
                          "limit_kmh": veh["limit"], "over_kmh": veh["excess"]}
    return out


def overspeed_message(name: str, ov: dict) -> str:
    parts = []
    if "engine" in ov:
        e = ov["engine"]
        parts.append(f"engine {e['max_rpm']:.0f} rpm, {e['over_rpm']:.0f} rpm above its {e['limit_rpm']:.0f} rpm "
                     f"maximum (from t = {e['first_s']:.1f} s, {e['duration_s']:.1f} s in all)")
    if "vehicle" in ov:
        v = ov["vehicle"]
        parts.append(f"vehicle {v['max_kmh']:.1f} km/h, {v['over_kmh']:.1f} km/h above the {v['limit_kmh']:.0f} km/h "
                     f"limit (from t = {v['first_s']:.1f} s, {v['duration_s']:.1f} s in all)")
    return f"{name}: the run left the envelope: " + "; ".join(parts)


def warn_overspeed(summary: dict) -> None:
    """Warn (OverspeedWarning) when a summary reports `overspeed`."""
    ov = summary.get("overspeed")
    if ov:
        warnings.warn(overspeed_message(str(summary.get("scenario")), ov), OverspeedWarning, stacklevel=3)


# work at the wheels (cumulative log columns [MJ]) of each brake, and of the engine's drive
WHEEL_WORK = {"retarder": "energy_retarder_wheel", "engine_brake": "energy_engine_brake_wheel",
              "engine_drag": "energy_engine_drag_wheel", "service_brake": "energy_service_brake_wheel",
              "engine_drive": "energy_engine_drive_wheel"}
CRANK_WORK = {"engine_brake": "energy_engine_brake_crank", "engine_drag": "energy_engine_drag_crank"}


def _work(sig: Mapping[str, np.ndarray], col: str, i0: int, i1: int) -> float | None:
    """Work [J] between log rows i0 and i1 from a cumulative column [MJ] (None if not logged:
    the node graph's signals carry no per-brake energies)."""
    x = np.asarray(sig[col]) if col in sig else None
    if x is None or not (math.isfinite(x[i0]) and math.isfinite(x[i1])):
        return None
    return float((x[i1] - x[i0]) * 1e6)


def brake_energies(sig: Mapping[str, np.ndarray], i0: int, i1: int) -> dict:
    """Each brake's work between log rows i0 and i1, named by where it is measured."""
    out = {f"energy_{name}_wheel_J": _work(sig, col, i0, i1) for name, col in WHEEL_WORK.items()
           if name != "engine_drive"}
    out.update({f"energy_{name}_crank_J": _work(sig, col, i0, i1) for name, col in CRANK_WORK.items()})
    return out


def road_energy(sig: Mapping[str, np.ndarray], vp, i0: int, i1: int) -> dict | None:
    """Energy balance at the wheels between log rows i0 and i1 from road terms (vp: VehicleParams).

    What the grade releases (m g sin(theta) over the distance, positive downhill) against
    rolling resistance, air drag and the kinetic energy of the truck and of the parts
    coupled to its wheels (the engine with the clutch closed, per row's gear), plus the
    brakes' work at the wheels (retarder, engine brake, engine drag, service brake, less
    the engine's drive). The road terms come from the logged speed, distance, grade and
    gear, the brakes' work from the vehicle model's own integrals: the two meet only if
    the brake forces, their energies and the motion agree.
    """
    if vp is None or i1 <= i0 or any(k not in sig for k in ("grade", "distance", "speed", "gear", *WHEEL_WORK.values())):
        return None
    sl = slice(i0, i1 + 1)
    v = np.asarray(sig["speed"])[sl] / KMH_PER_MPS
    ds = np.diff(np.asarray(sig["distance"])[sl])
    theta = np.arctan(np.asarray(sig["grade"])[sl][1:] / 100.0)
    v_mid = 0.5 * (v[1:] + v[:-1])
    m, r = vp.mass_kg, vp.wheel_radius_m
    gear = np.asarray(sig["gear"])[sl][1:].astype(int)
    ratio = np.where(gear >= 1, np.asarray(vp.gear_ratios)[np.clip(gear, 1, len(vp.gear_ratios)) - 1], 0.0)
    m_eff = m + vp.wheel_inertia_kg_m2 / r ** 2 + vp.engine_inertia_kg_m2 * (ratio * vp.axle_ratio / r) ** 2
    terms = {
        "grade_J": float(-np.sum(m * G_MPS2 * np.sin(theta) * ds)),
        "rolling_J": float(np.sum(m * G_MPS2 * np.cos(theta) * vp.rolling_coeff * np.tanh(v_mid / 0.05) * ds)),
        "air_J": float(np.sum(0.5 * vp.air_density_kg_m3 * vp.drag_area_m2 * v_mid ** 2 * ds)),
        "kinetic_J": float(np.sum(m_eff * 0.5 * (v[1:] ** 2 - v[:-1] ** 2))),
    }
    work = {f"{name}_wheel_J": _work(sig, col, i0, i1) or 0.0 for name, col in WHEEL_WORK.items()}
    brakes = sum(w for k, w in work.items() if k != "engine_drive_wheel_J") - work["engine_drive_wheel_J"]
    residual = terms["grade_J"] - terms["rolling_J"] - terms["air_J"] - terms["kinetic_J"] - brakes
    scale = max(abs(terms["grade_J"]), abs(brakes), 1.0)
    return {**terms, **work, "brakes_wheel_J": brakes, "residual_J": residual, "rel_error": abs(residual) / scale}


def judged_rows(sig: Mapping[str, np.ndarray], test) -> tuple[int, int] | None:
    """First and last log row of an R13 test's judged distance (None: not reached)."""
    s = np.asarray(sig["distance"])
    idx = np.flatnonzero((s >= test.start_distance_m) & (s <= test.start_distance_m + test.distance_m))
    return (int(idx[0]), int(idx[-1])) if idx.size else None


def r13_type_2a(sig: Mapping[str, np.ndarray], test, engine_max_rpm: float = 0.0) -> dict:
    """UN ECE R13 Type II-A judgement over the test distance (doc/r13.md).

    Pass: the vehicle covered the whole distance, the service brake did no
    work there, the speed stayed within target +/- tolerance (mean) and
    never rose above target + tolerance (the endurance brakes alone held it),
    and the engine stayed at or below its maximum speed (engine_max_rpm > 0).
    The lead-in before the judged distance is reported, not judged.
    """
    t = np.asarray(sig["t"])
    s = np.asarray(sig["distance"])
    v = np.asarray(sig["speed"])
    a, b = test.start_distance_m, test.start_distance_m + test.distance_m
    covered = float(min(s[-1], b) - a) if len(s) and s[-1] > a else 0.0
    out = {"test": "type_II_A", "target_speed_kmh": test.target_speed_kmh, "tolerance_kmh": test.tolerance_kmh,
           "distance_m": test.distance_m, "start_distance_m": a, "distance_covered_m": covered}
    lead = s < a
    if lead.any():
        out["lead_in_max_speed_kmh"] = float(np.max(v[lead]))
        out["lead_in_overshoot_kmh"] = max(out["lead_in_max_speed_kmh"] - test.target_speed_kmh, 0.0)
    rows = judged_rows(sig, test)
    if rows is None:
        out.update(passed=False, reason="the test distance was not reached")
        return out
    i0, i1 = rows
    win = slice(i0, i1 + 1)
    out["mean_speed_kmh"] = float(np.mean(v[win]))
    out["max_speed_kmh"] = float(np.max(v[win]))
    out["min_speed_kmh"] = float(np.min(v[win]))
    out["duration_s"] = float(t[i1] - t[i0])
    out.update(brake_energies(sig, i0, i1))
    if "engine_speed" in sig:
        out["max_engine_speed_rpm"] = float(np.max(np.asarray(sig["engine_speed"])[win]))
    out["engine_max_rpm"] = engine_max_rpm
    out["max_retarder_outlet_temp_degC"] = float(np.max(np.asarray(sig["retarder_outlet_temp"])[win]))
    out["max_engine_outlet_temp_degC"] = float(np.max(np.asarray(sig["engine_outlet_temp"])[win]))
    reasons = _r13_reasons(out, test, covered)
    out["passed"] = not reasons
    out["reason"] = "; ".join(reasons) if reasons else "speed held by the endurance brakes over the distance"
    return out


def _r13_reasons(out: dict, test, covered: float) -> list[str]:
    """Why an R13 Type II-A run fails (empty: it passes)."""
    reasons = []
    if covered < test.distance_m - 1.0:
        reasons.append(f"covered {covered:.0f} m of {test.distance_m:.0f} m")
    if (out["energy_service_brake_wheel_J"] or 0.0) > 0.0:
        reasons.append("the service brake was used")
    hi = test.target_speed_kmh + test.tolerance_kmh
    lo = test.target_speed_kmh - test.tolerance_kmh
    if out["max_speed_kmh"] > hi:
        reasons.append(f"speed rose to {out['max_speed_kmh']:.1f} km/h, above {hi:.1f} km/h")
    if not lo <= out["mean_speed_kmh"] <= hi:
        reasons.append(f"mean speed {out['mean_speed_kmh']:.1f} km/h outside {lo:.1f} .. {hi:.1f} km/h")
    n_max = out["engine_max_rpm"]
    if n_max > 0.0 and out.get("max_engine_speed_rpm", 0.0) > n_max:
        reasons.append(f"engine at {out['max_engine_speed_rpm']:.0f} rpm, above its {n_max:.0f} rpm maximum")
    return reasons


def summarize(res) -> dict:
    """summary.json content for an engine Result."""
    sc = res.scenario
    sim_time = float(res.signals["t"][-1]) if len(res.signals["t"]) else 0.0
    out = {
        "scenario": sc.name,
        "engine": "in-process",
        "sim_time_s": sim_time,
        "wall_time_s": res.wall_time_s,
        "realtime_factor": sim_time / res.wall_time_s if res.wall_time_s > 0 else None,
    }
    out.update(figures(res.signals, res.energy_retarder_driveshaft_J, res.energy_into_coolant_J,
                       res.energy_stored_hx_J, res.nan_detected))
    out.update(endurance_figures(res))
    out["expect"] = check_expect(sc.expect, out, sc, sc.duration_s)
    out.update(run_duration(sc, out["expect"]))
    return out


def endurance_figures(res) -> dict:
    """Each brake's energy (named by where it is measured) and the balances, the envelope
    (`overspeed`), the R13 verdict (engine Result)."""
    sc, sig = res.scenario, res.signals
    out: dict = {}
    out["max_engine_speed_rpm"] = float(np.max(sig["engine_speed"])) if len(sig["t"]) else None
    # the dyno holds the shaft: the vehicle is not simulated, its envelope not judged
    ov = None if sc.dyno_rpm else overspeed(sig, res.engine_max_rpm, sc.max_speed_kmh)
    out["overspeed"] = ov
    out["overspeed_detected"] = ov is not None
    out["energy_retarder_wheel_J"] = res.energy_retarder_wheel_J
    out["energy_engine_brake_crank_J"] = res.energy_engine_brake_crank_J
    out["energy_engine_brake_wheel_J"] = res.energy_engine_brake_wheel_J
    out["energy_engine_brake_exhaust_J"] = res.energy_engine_brake_exhaust_J
    out["energy_engine_brake_coolant_J"] = res.energy_engine_brake_coolant_J
    out["energy_engine_drag_crank_J"] = res.energy_engine_drag_crank_J
    out["energy_engine_drag_wheel_J"] = res.energy_engine_drag_wheel_J
    out["energy_service_brake_wheel_J"] = res.energy_service_brake_wheel_J
    # the engine brake's heat paths: absorbed at the crankshaft against the exhaust's share
    # and what the cooling model received (per 100 ms period)
    e_eb = res.energy_engine_brake_crank_J
    out["energy_engine_brake_balance_rel_error"] = (
        abs(e_eb - res.energy_engine_brake_exhaust_J - res.energy_engine_brake_coolant_J) / e_eb if e_eb > 0.0 else 0.0)
    road = None if sc.dyno_rpm or not len(sig["t"]) else road_energy(sig, res.vehicle_params, 0, len(sig["t"]) - 1)
    out["road_energy"] = road
    out["road_energy_balance_rel_error"] = road["rel_error"] if road else None
    if sc.r13 is not None:
        r = r13_type_2a(sig, sc.r13, res.engine_max_rpm)
        rows = judged_rows(sig, sc.r13)
        r["road_energy"] = road_energy(sig, res.vehicle_params, *rows) if rows else None
        out["r13"] = r
        out["r13_passed"] = r["passed"]
    return out
