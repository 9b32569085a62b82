"""The common time grid of two runs and the tolerance tube of one signal.

The grid is the coarser run's own sample times inside the span both runs cover (a 10 Hz graph run
against a 100 Hz engine run: the graph's 0.1 s rows); the finer run is read at those times, exactly
where it has a sample there (0.1 s is a multiple of 0.01 s), else linearly between its two samples.

The tube around the reference r(t), with the band b = max(abs, rel * |r|) and the time shift dt_s:
    lower(t) = min r(t + s) - max b(t + s),   upper(t) = max r(t + s) + max b(t + s),   over |s| <= dt_s,
so a run that is right but up to dt_s early or late stays inside (the shift is resolved to the grid:
a dt_s below one grid step allows none), and the band is the widest it is over that window. A sample
of the run is outside when it is above upper, below lower, or not a number where the reference is
one. The first and last dt_s of the span are not judged: their window reaches past the span, where a
run one slot late (the engine's cooling rows against the graph's) has no reference value to match. Per signal: the largest deviation |run - r| at the same time and when, the RMS of run - r, the
time outside the tube and the first time outside, the largest excess beyond the tube, and the tube
use: the run's distance from the nearest reference value within the shift, as a fraction of the band
(0: on the reference; 1: on the tube's edge; above 1: outside).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from .errors import CompareError

EXACT_S = 1e-6  # [s] a sample this close to a grid time is read as it is


@dataclass(frozen=True)
class Grid:
    t: np.ndarray  # [s]
    dt_s: float  # the grid step (the coarser run's median sample interval)
    start_s: float
    end_s: float


def step_s(t: np.ndarray) -> float:
    d = np.diff(t)
    return float(np.median(d)) if d.size else 0.0


def common_grid(t_ref: np.ndarray, t_run: np.ndarray) -> Grid:
    start, end = max(t_ref[0], t_run[0]), min(t_ref[-1], t_run[-1])
    if not end > start:
        raise CompareError(f"the runs share no time span: reference {t_ref[0]:g} .. {t_ref[-1]:g} s, "
                           f"run {t_run[0]:g} .. {t_run[-1]:g} s")
    dt_ref, dt_run = step_s(t_ref), step_s(t_run)
    base = t_ref if dt_ref >= dt_run else t_run
    t = base[(base >= start - EXACT_S) & (base <= end + EXACT_S)]
    return Grid(t, max(dt_ref, dt_run), float(start), float(end))


class Resampler:
    """Reads signals of one run at the grid's times; the indices and weights are found once per run."""

    def __init__(self, t: np.ndarray, grid: np.ndarray):
        if np.any(np.diff(t) <= 0.0):
            k = int(np.argmax(np.diff(t) <= 0.0))
            raise CompareError(f"the time column is not increasing at row {k + 2} (t = {t[k + 1]:g} s)")
        i = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 2)
        w = np.clip((grid - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)
        near0, near1 = np.abs(grid - t[i]) <= EXACT_S, np.abs(grid - t[i + 1]) <= EXACT_S
        if np.all(near0 | near1):  # every grid time is one of the run's own samples
            self.pick, self.i, self.w = np.where(near0, i, i + 1), None, None
        else:
            self.pick, self.i, self.w = None, i, w

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.pick is not None:
            return x[self.pick]
        return x[self.i] * (1.0 - self.w) + x[self.i + 1] * self.w


@dataclass(frozen=True)
class Tube:
    ref_lo: np.ndarray  # the smallest reference value within +-dt_s
    ref_hi: np.ndarray  # the largest
    band: np.ndarray  # the widest band within +-dt_s
    valid: np.ndarray  # judged here: the reference is a number, and the window inside the span

    @property
    def lower(self) -> np.ndarray:
        return self.ref_lo - self.band

    @property
    def upper(self) -> np.ndarray:
        return self.ref_hi + self.band


def tube(ref: np.ndarray, tol, dt_grid_s: float) -> Tube:
    """The tube around `ref` on a grid of step dt_grid_s (tol: tolerances.SignalTolerance); its band is a
    number when it is the same everywhere (no relative part)."""
    valid = np.isfinite(ref)
    band = np.maximum(tol.abs, tol.rel * np.abs(ref)) if tol.rel > 0 else float(tol.abs)
    lo = hi = ref
    w = int(math.floor(tol.dt_s / dt_grid_s + 1e-6)) if dt_grid_s > 0 else 0
    if 0 < 2 * w < valid.size:
        known = valid.copy()
        valid[:w] = valid[-w:] = False  # the window would reach past the span
        size = 2 * w + 1
        hi = maximum_filter1d(ref if known.all() else np.where(known, ref, -np.inf), size, mode="nearest")
        lo = minimum_filter1d(ref if known.all() else np.where(known, ref, np.inf), size, mode="nearest")
        if tol.rel > 0:  # the widest band over the window: at its largest |r|, the larger of |max r|, |min r|
            band = np.maximum(tol.abs, tol.rel * np.maximum(np.abs(hi), np.abs(lo)))
    return Tube(lo, hi, band, valid)


def _num(x) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def _use(dist: np.ndarray, band) -> float:
    """The largest dist / band (inf where the band is 0 and dist is not)."""
    if np.isscalar(band):
        top = float(dist.max())
        return top / band if band > 0 else (math.inf if top > 0 else 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.where(band > 0, dist / band, np.where(dist > 0, np.inf, 0.0)).max())


def judge_signal(t: np.ndarray, ref: np.ndarray, run: np.ndarray, tol, dt_grid_s: float) -> dict:
    """The figures of one signal in its tube (module docstring); `passed` when no sample is outside."""
    tb = tube(ref, tol, dt_grid_s)
    valid, missing = tb.valid, tb.valid & ~np.isfinite(run)
    both = valid & ~missing
    dist = run - tb.ref_hi  # the distance to the reference's range within the shift (0 inside it)
    np.maximum(dist, tb.ref_lo - run, out=dist)
    np.maximum(dist, 0.0, out=dist)
    diff = run - ref
    if not both.all():
        dist[~both] = 0.0
        diff[~both] = 0.0
    outside = (dist > tb.band) | missing
    n_out, n_both = int(outside.sum()), int(both.sum())
    k = int(np.argmax(np.abs(diff)))
    return {
        "signal": tol.name, "unit": tol.unit, "passed": n_out == 0,
        "tolerance": {"abs": tol.abs, "rel": tol.rel, "dt_s": tol.dt_s},
        "max_deviation": float(abs(diff[k])), "max_deviation_t_s": float(t[k]),
        "rms": math.sqrt(float(np.dot(diff, diff)) / n_both) if n_both else 0.0,
        "time_outside_s": round(n_out * dt_grid_s, 9),
        "first_outside_s": float(t[int(np.argmax(outside))]) if n_out else None,
        "max_excess": max(0.0, float((dist - tb.band).max())) if n_out else 0.0,
        "tube_use": _num(_use(dist, tb.band)) if n_both else 0.0,
        "not_a_number_s": round(int(missing.sum()) * dt_grid_s, 9),
        "samples": int(valid.sum()),
    }
