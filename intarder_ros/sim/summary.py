"""Run summary: the figures `summary.json` holds, from logged signals.

Shared by `intarder sim` (engine result) and the node graph's test harness
(its own recorded signals), so both write the same keys with the same meaning.
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Mapping

import numpy as np

MODE_LEVER = 1.0
MODE_BREMSOMATIC = 2.0
DERATE_CUT = 0.999  # derate below this = temperature cutback acting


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
    if v is None:
        return None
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
    full = []
    for a, b in episodes:
        c = np.flatnonzero(cut[a:b])
        full.append(float(t[a + c[0]] - t[a]) if c.size else float(t[b - 1] - t[a]))
    out["braking_count"] = len(episodes)
    out["full_torque_durations_s"] = full
    out["full_torque_first_s"] = full[0] if len(full) > 0 else None
    out["full_torque_second_s"] = full[1] if len(full) > 1 else None
    out["energy_retarder_J"] = energy_retarder_J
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


def r13_type_2a(sig: Mapping[str, np.ndarray], test) -> dict:
    """UN ECE R13 Type II-A judgement over the test distance (doc/r13.md).

    Pass: the vehicle covered the whole distance, the service brake did no
    work there, and the speed stayed within target +/- tolerance (mean) and
    never rose above target + tolerance: the endurance brakes alone held it.
    """
    t = np.asarray(sig["t"])
    s = np.asarray(sig["distance"])
    v = np.asarray(sig["speed"])
    a, b = test.start_distance_m, test.start_distance_m + test.distance_m
    win = (s >= a) & (s <= b)
    covered = float(min(s[-1], b) - a) if len(s) and s[-1] > a else 0.0
    out = {"test": "type_II_A", "target_speed_kmh": test.target_speed_kmh, "tolerance_kmh": test.tolerance_kmh,
           "distance_m": test.distance_m, "start_distance_m": a, "distance_covered_m": covered}
    if not win.any():
        out.update(passed=False, reason="the test distance was not reached")
        return out
    idx = np.flatnonzero(win)
    i0, i1 = int(idx[0]), int(idx[-1])

    def delta(name):
        x = np.asarray(sig[name]) if name in sig else np.zeros_like(t)
        return float((x[i1] - x[i0]) * 1e6)

    vw = v[win]
    out["mean_speed_kmh"] = float(np.mean(vw))
    out["max_speed_kmh"] = float(np.max(vw))
    out["min_speed_kmh"] = float(np.min(vw))
    out["duration_s"] = float(t[i1] - t[i0])
    out["energy_retarder_J"] = delta("energy_retarder_wheel")
    out["energy_engine_brake_J"] = delta("energy_engine_brake_wheel")
    out["energy_service_brake_J"] = delta("energy_service_brake")
    out["max_retarder_outlet_temp_degC"] = float(np.max(np.asarray(sig["retarder_outlet_temp"])[win]))
    out["max_engine_outlet_temp_degC"] = float(np.max(np.asarray(sig["engine_outlet_temp"])[win]))
    reasons = []
    if covered < test.distance_m - 1.0:
        reasons.append(f"covered {covered:.0f} m of {test.distance_m:.0f} m")
    if out["energy_service_brake_J"] > 0.0:
        reasons.append("the service brake was used")
    hi = test.target_speed_kmh + test.tolerance_kmh
    lo = test.target_speed_kmh - test.tolerance_kmh
    if out["max_speed_kmh"] > hi:
        reasons.append(f"speed rose to {out['max_speed_kmh']:.1f} km/h, above {hi:.1f} km/h")
    if not lo <= out["mean_speed_kmh"] <= hi:
        reasons.append(f"mean speed {out['mean_speed_kmh']:.1f} km/h outside {lo:.1f} .. {hi:.1f} km/h")
    out["passed"] = not reasons
    out["reason"] = "; ".join(reasons) if reasons else "speed held by the endurance brakes over the distance"
    return out


def check_expect(expect, summary: dict) -> list[dict]:
    """Evaluate a scenario's expect list against summary figures."""
    results = []
    for e in expect:
        value = summary.get(e.key)
        ok = True
        if e.equals is not None:
            ok = value == e.equals
        if e.min is not None:
            ok = ok and value is not None and value >= e.min
        if e.max is not None:
            ok = ok and value is not None and value <= e.max
        item = {"key": e.key, "passed": bool(ok), "value": value}
        if e.min is not None:
            item["min"] = e.min
        if e.max is not None:
            item["max"] = e.max
        if e.equals is not None:
            item["equals"] = e.equals
        results.append(item)
    return results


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
    out.update(figures(res.signals, res.energy_retarder_J, res.energy_into_coolant_J,
                       res.energy_stored_hx_J, res.nan_detected))
    out.update(endurance_figures(res))
    out["expect"] = check_expect(sc.expect, out)
    return out


def endurance_figures(res) -> dict:
    """Engine brake energies and balance, envelope (`overspeed`), R13 verdict (engine Result)."""
    sc, sig = res.scenario, res.signals
    out: dict = {}
    out["max_engine_speed_rpm"] = float(np.max(sig["engine_speed"])) if len(sig["t"]) else None
    # the dyno holds the shaft: the vehicle is not simulated, its envelope not judged
    ov = None if sc.dyno_rpm else overspeed(sig, res.engine_max_rpm, sc.max_speed_kmh)
    out["overspeed"] = ov
    out["overspeed_detected"] = ov is not None
    e_eb = res.energy_engine_brake_J
    out["energy_engine_brake_J"] = e_eb
    out["energy_engine_brake_exhaust_J"] = res.energy_engine_brake_exhaust_J
    out["energy_engine_brake_coolant_J"] = res.energy_engine_brake_coolant_J
    out["energy_engine_brake_wheel_J"] = res.energy_engine_brake_wheel_J
    # work taken from the vehicle at the wheels, less the driveline losses, against
    # where the heat went (exhaust + what the cooling model received)
    at_crank = res.energy_engine_brake_wheel_J * res.driveline_efficiency
    out["energy_engine_brake_balance_rel_error"] = (
        abs(at_crank - res.energy_engine_brake_exhaust_J - res.energy_engine_brake_coolant_J) / at_crank
        if at_crank > 0.0 else 0.0)
    if sc.r13 is not None:
        r = r13_type_2a(sig, sc.r13)
        out["r13"] = r
        out["r13_passed"] = r["passed"]
    return out
