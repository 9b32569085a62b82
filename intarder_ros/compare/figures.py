"""Summary figures and event times of two runs, each within its tolerance (tolerances.py).

A figure passes when |run - reference| <= max(abs, rel * |reference|); true/false figures must be
equal; a figure that is null in both (no oscillation, no cutback) passes, null in one fails. The
figures that are statistics of one signal's samples (GRID_FIGURES: maxima, minima, means, the last
value) are taken from both runs' signals on the common grid, where both carry the signal: a 10 Hz
graph log misses the 1500 rpm bench step's torque peak by 374 Nm against a 1 kHz engine log, and on
the grid both see the same instants. The others come from summary.json. An event
passes when the run has as many of it as the reference and each lies within +-dt_s of the
reference's: `cutback_first_s` from summary.json, `gear_shifts` (every change of `gear`) and
`braking_starts` (every time `mode` leaves 0) from the signals, between two of each run's own samples
inside the span the two runs share.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import CompareError

SIGNAL_EVENTS = {"gear_shifts": "gear", "braking_starts": "mode"}
# summary figure -> (signal, statistic): computed on the common grid (module docstring)
GRID_FIGURES = {
    "max_speed_kmh": ("speed", np.max), "mean_speed_kmh": ("speed", np.mean), "min_speed_kmh": ("speed", np.min),
    "final_speed_kmh": ("speed", lambda x: x[-1]), "max_retarder_outlet_temp_degC": ("retarder_outlet_temp", np.max),
    "max_torque_ds_Nm": ("torque_ds", np.max), "max_engine_speed_rpm": ("engine_speed", np.max),
}


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def judge_figure(key: str, ref, run, tol) -> dict:
    out = {"figure": key, "reference": ref, "run": run, "tolerance": {"abs": tol.abs, "rel": tol.rel}}
    if ref is None or run is None:
        out.update(passed=ref is None and run is None, note="null in both" if ref is None and run is None
                   else f"null in the {'reference' if ref is None else 'run'} only")
    elif isinstance(ref, bool) or isinstance(run, bool):
        out.update(passed=ref is run, note="true/false: must be equal")
    elif _is_number(ref) and _is_number(run):
        allowed = max(tol.abs, tol.rel * abs(ref))
        out.update(difference=run - ref, allowed=allowed, passed=abs(run - ref) <= allowed * (1 + 1e-12))
    else:
        out.update(passed=False, note="not a number in both summaries")
    return out


def _on_grid(key: str, ref, run, on_grid):
    """(reference, run) values of a GRID_FIGURES figure on the common grid; None where it is not one, or a
    run lacks its signal. on_grid(name) -> (reference samples, run samples)."""
    if key not in GRID_FIGURES or on_grid is None:
        return None
    name, stat = GRID_FIGURES[key]
    if not (ref.has(name) and run.has(name)):
        return None
    a, b = on_grid(name)
    ok = np.isfinite(a) & np.isfinite(b)
    return (float(stat(a[ok])), float(stat(b[ok]))) if ok.any() else None


def compare_figures(ref, run, tolerances, on_grid=None) -> list[dict]:
    """One entry per figure of the tolerances (on_grid: see _on_grid); CompareError for a figure the
    reference's summary has and the run's lacks (a summary of another kind or version)."""
    out = []
    for key, tol in tolerances.figures.items():
        grid = _on_grid(key, ref, run, on_grid)
        if grid is not None:
            out.append(judge_figure(key, *grid, tol) | {"on": "the common grid"})
            continue
        if key not in ref.summary:
            out.append({"figure": key, "passed": True, "skipped": True,
                        "note": f"not in the reference's summary ({ref.label})"})
            continue
        if key not in run.summary:
            raise CompareError(f"{run.label}: summary figure {key} is missing; the reference {ref.label} has it "
                               f"(the tolerances file {tolerances.path} asks for it)")
        out.append(judge_figure(key, ref.summary[key], run.summary[key], tol))
    return out


def event_times(run, name: str, start_s: float, end_s: float) -> list[float] | None:
    """The times of a signal event (SIGNAL_EVENTS) in [start_s, end_s]; None if the run lacks the signal."""
    sig = SIGNAL_EVENTS[name]
    if not run.has(sig):
        return None
    t, x = run.signals["t"], run.signals[sig]
    ok = np.isfinite(x) & (t >= start_s - 1e-9) & (t <= end_s + 1e-9)  # a change from a sample before the span
    t, x = t[ok], x[ok]  # is none: the graph's row 0 (the state before the first step) against the engine's log
    if name == "gear_shifts":
        k = np.flatnonzero(np.diff(x) != 0.0) + 1
    else:
        active = x > 0.5
        k = np.flatnonzero(active[1:] & ~active[:-1]) + 1
    return [float(v) for v in t[k]]


def judge_event(key: str, ref_times, run_times, tol) -> dict:
    out = {"event": key, "reference": ref_times, "run": run_times, "dt_s": tol.dt_s}
    if ref_times is None or run_times is None:
        out.update(passed=ref_times == run_times,
                   note="in neither" if ref_times == run_times else
                   f"none in the {'reference' if ref_times is None else 'run'}")
        return out
    if isinstance(ref_times, list):
        if len(ref_times) != len(run_times):
            out.update(passed=False, note=f"{len(ref_times)} in the reference, {len(run_times)} in the run")
            return out
        shifts = [b - a for a, b in zip(ref_times, run_times)]
    else:
        shifts = [run_times - ref_times]
    worst = max(shifts, key=abs) if shifts else 0.0
    out.update(worst_shift_s=worst, passed=abs(worst) <= tol.dt_s + 1e-9)
    return out


def compare_events(ref, run, tolerances, grid) -> list[dict]:
    out = []
    for key, tol in tolerances.events.items():
        if key in SIGNAL_EVENTS:
            a, b = (event_times(r, key, grid.start_s, grid.end_s) for r in (ref, run))
        else:
            a, b = ref.summary.get(key), run.summary.get(key)
        out.append(judge_event(key, a, b, tol))
    return out
