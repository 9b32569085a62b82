"""Summing-node open-loop frequency response of the Bremsomatic loop (thesis 6.2).

The experiment of thesis Fig. 6.6-6.8, on the in-process engine:

1. Run the scenario closed loop. Once the Bremsomatic has settled
   (`settle_s`), add an excitation w to the ECU's valve current at the
   summing node: u = v + w (u: Ip into the retarder, v: ECU output Ip). The
   engine clips u at 0 A (a valve current cannot be negative). w is a
   repeating linear sweep f0 -> f1 (thesis: 0.02 - 1 Hz, 4000 s per
   measurement, amplitudes 0.1, 0.05, 0.025, 0.0125 A).
2. Downsample u and v from 1 kHz in two steps with 8th-order Butterworth
   low-pass filters (50 Hz cut-off -> 200 Hz, then 10 Hz cut-off -> 50 Hz;
   thesis Fig. 6.7). Both signals pass the same filters, so their ratio is
   unaffected by the filters' phase.
3. Estimate the loop transfer function from Hann-windowed Welch cross and
   auto spectra (scipy.signal.csd / welch) and the coherence; drop the
   points whose coherence is below a threshold.

Sign convention (derivation in doc/analysis.md). In the loop, v = C(y) and
y = P(u); linearised, V = -L U, where L = C P is the loop transfer function
of the negative-feedback loop (thesis eq. 6.1: H_ol = -V_f / U_f = C P). From
u = v + w follows U = W / (1 + L): the loop is unstable when L encircles -1,
so margins are measured against -1 + 0j. This module returns L = -V/U
everywhere it says "H" (with our ECU's e = v_vehicle - v_set the raw V/U is
C P with P < 0 at DC; the minus sign moves the critical point to -1).

Two estimators:
- ``direct`` (the thesis: MATLAB tfe on u_f, v_f): H = -P_uv / P_uu. In closed
  loop it is biased towards -1 at frequencies where a signal not caused by
  w (the limit cycle!) dominates u and v, since there u = v;
- ``instrument`` (w as the instrument, w = u - v): H = -P_wv / P_wu. Unbiased
  by anything uncorrelated with w; it is the best linear approximation of
  the loop at the excitation's amplitude.
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from ..units import KMH_PER_MPS

THESIS_AMPLITUDES_A = (0.1, 0.05, 0.025, 0.0125)
FAST_HZ = 1000.0
# (Butterworth cut-off [Hz], decimation factor) per stage (thesis Fig. 6.7)
STAGES = ((50.0, 5), (10.0, 4))
FILTER_ORDER = 8
ESTIMATORS = ("direct", "instrument")
LOW_FREQ_REF = 1.5  # the low-frequency gain is reported at 1.5 f0 (0.03 Hz for the thesis sweep)
CONTROLLERS = ("nonlinear", "linear")


# --------------------------------------------------------------------------
# signal processing (pure functions on arrays)
# --------------------------------------------------------------------------

def decimate_two_stage(x: np.ndarray, fs_hz: float = FAST_HZ, stages=STAGES,
                       order: int = FILTER_ORDER) -> tuple[np.ndarray, float]:
    """Low-pass and downsample `x` in stages (thesis Fig. 6.7).

    Parameters
    ----------
    x : 1-D array sampled at `fs_hz` [any unit].
    fs_hz : sampling rate of x [Hz] (1 kHz: the engine's plant rate).
    stages : sequence of (cut-off [Hz], integer decimation factor); default
        8th-order Butterworth 50 Hz -> 200 Hz, then 10 Hz -> 50 Hz.
    order : Butterworth order of every stage.

    Returns
    -------
    (y, fs_out_hz): the filtered, downsampled signal and its rate [Hz].

    Each stage is a causal ``sosfilt`` started in steady state at x[0] (no
    start-up step), then every q-th sample is kept.
    """
    y = np.asarray(x, dtype=float)
    fs = float(fs_hz)
    for fc, q in stages:
        if not 0.0 < fc < 0.5 * fs:
            raise ValueError(f"cut-off {fc} Hz must be below Nyquist {0.5 * fs} Hz")
        if fc >= 0.5 * fs / q:
            raise ValueError(f"cut-off {fc} Hz aliases after decimating {fs} Hz by {q}")
        sos = signal.butter(order, fc, btype="low", fs=fs, output="sos")
        zi = signal.sosfilt_zi(sos) * (y[0] if y.size else 0.0)
        y, _ = signal.sosfilt(sos, y, zi=zi)
        y = y[::q]
        fs /= q
    return y, fs


@dataclass
class FrfEstimate:
    """A loop frequency response L(j 2 pi f) = -V/U with its coherence."""
    f_hz: np.ndarray
    H: np.ndarray  # complex loop transfer function L = -V/U [-] (critical point -1)
    coherence: np.ndarray  # [0..1], estimator-specific (see estimate_loop_frf)
    keep: np.ndarray  # bool: inside f_range and coherence >= coherence_min
    estimator: str
    fs_hz: float
    nperseg: int
    n_segments: int
    coherence_min: float

    def kept(self) -> tuple[np.ndarray, np.ndarray]:
        return self.f_hz[self.keep], self.H[self.keep]


def estimate_loop_frf(u: np.ndarray, v: np.ndarray, fs_hz: float, nperseg: int,
                      f_range: tuple[float, float], coherence_min: float = 0.6,
                      estimator: str = "direct", w: np.ndarray | None = None,
                      noverlap: int | None = None) -> FrfEstimate:
    """Summing-node loop FRF L = -V/U from u (retarder input) and v (ECU output).

    Parameters
    ----------
    u, v : equally long arrays [A] at `fs_hz` (u = v + w, thesis Fig. 6.6).
    fs_hz : sampling rate [Hz] (50 Hz after :func:`decimate_two_stage`).
    nperseg : Welch segment length [samples]; one sweep period is a good choice.
    f_range : (f_lo, f_hi) [Hz] of the excitation; points outside are dropped.
    coherence_min : points with coherence below this are dropped [0..1].
    estimator : ``"direct"``: H = -P_uv / P_uu, coherence of (u, v) (thesis
        6.2); ``"instrument"``: H = -P_wv / P_wu with w = u - v (or `w`),
        coherence min(coh(w, u), coh(w, v)).
    w : the excitation [A]; default u - v (the excitation that reached the
        valve, after the engine's clip of u at 0 A).
    noverlap : segment overlap [samples], default nperseg // 2.

    Returns
    -------
    FrfEstimate (all frequencies; `keep` marks the usable ones).
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator = {estimator!r}: valid {ESTIMATORS}")
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    if u.shape != v.shape or u.ndim != 1:
        raise ValueError("u and v must be 1-D arrays of equal length")
    nperseg = int(min(nperseg, u.size))
    kw = dict(fs=fs_hz, window="hann", nperseg=nperseg, noverlap=noverlap, detrend="constant")
    if estimator == "direct":
        f, p_uv = signal.csd(u, v, **kw)  # conj(U) V
        _, p_uu = signal.welch(u, **kw)
        _, coh = signal.coherence(u, v, **kw)
        H = -p_uv / p_uu
    else:
        w = (u - v) if w is None else np.asarray(w, dtype=float)
        f, p_wv = signal.csd(w, v, **kw)
        _, p_wu = signal.csd(w, u, **kw)
        _, c_wu = signal.coherence(w, u, **kw)
        _, c_wv = signal.coherence(w, v, **kw)
        H = -p_wv / p_wu
        coh = np.minimum(c_wu, c_wv)
    step = nperseg - (nperseg // 2 if noverlap is None else noverlap)
    n_seg = 1 + max(u.size - nperseg, 0) // step
    coh = np.nan_to_num(coh, nan=0.0)
    lo, hi = f_range
    keep = (f >= lo) & (f <= hi) & (coh >= coherence_min) & np.isfinite(H)
    return FrfEstimate(f_hz=f, H=H, coherence=coh, keep=keep, estimator=estimator, fs_hz=fs_hz,
                       nperseg=nperseg, n_segments=n_seg, coherence_min=coherence_min)


def smooth_frf(f_hz: np.ndarray, H: np.ndarray, coherence: np.ndarray,
               decades: float) -> np.ndarray:
    """Coherence-weighted local-linear smoothing of a measured FRF over log frequency.

    Parameters
    ----------
    f_hz : increasing frequencies [Hz] (the kept points).
    H : complex FRF at f_hz [-].
    coherence : coherence at f_hz [0..1]; weight gamma^2 / (1 - gamma^2),
        the inverse of the relative variance of a Welch FRF estimate.
    decades : standard deviation of the Gaussian kernel in log10(f); 0 = no
        smoothing.

    Returns
    -------
    Smoothed H at f_hz. log|H| and the phase are each fitted by a weighted
    straight line in log10(f) around every point (exact for power laws and
    for phases linear in log f, also at the ends of the range); the phase
    is taken relative to the local mean phasor, so no unwrapping is needed.
    """
    H = np.asarray(H, dtype=complex)
    if decades <= 0.0 or H.size < 3:
        return H.copy()
    lf = np.log10(np.asarray(f_hz, dtype=float))
    c = np.clip(np.asarray(coherence, dtype=float), 1e-6, 0.999)
    wts = c / (1.0 - c)
    mag = np.maximum(np.abs(H), 1e-300)
    lm = np.log(mag)
    ph = H / mag
    d = lf[None, :] - lf[:, None]  # row i: offsets from point i
    k = np.exp(-0.5 * (d / decades) ** 2) * wts[None, :]

    def local_linear(y):  # y: (n, n) values per row, or (n,) shared
        y = np.broadcast_to(y, k.shape)
        s0 = k.sum(1)
        s1 = (k * d).sum(1)
        s2 = (k * d * d).sum(1)
        t0 = (k * y).sum(1)
        t1 = (k * d * y).sum(1)
        det = s0 * s2 - s1 * s1
        ok = det > 1e-12 * np.maximum(s0 * s2, 1e-300)
        return np.where(ok, (s2 * t0 - s1 * t1) / np.where(ok, det, 1.0), t0 / s0)

    ref = np.angle(k @ ph)  # local mean phase
    dev = np.angle(ph[None, :] * np.exp(-1j * ref)[:, None])  # (n, n) in (-pi, pi]
    return np.exp(local_linear(lm[None, :])) * np.exp(1j * (ref + local_linear(dev)))


def phase_deg(H: np.ndarray) -> np.ndarray:
    """Unwrapped phase [deg], shifted so the first point lies in (-360, 0]."""
    if H.size == 0:
        return np.zeros(0)
    ph = np.degrees(np.unwrap(np.angle(H)))
    k = math.ceil(ph[0] / 360.0)  # smallest k with ph[0] - 360 k <= 0
    return ph - 360.0 * k


def _wrap180(a_deg: float) -> float:
    return (a_deg + 180.0) % 360.0 - 180.0


def margins(f_hz: np.ndarray, H: np.ndarray) -> dict:
    """Stability margins of a measured loop L(j w) against -1 (no model fit).

    Parameters
    ----------
    f_hz : increasing frequencies [Hz] of the usable points.
    H : loop transfer function L at f_hz (complex) [-].

    Returns
    -------
    dict with
    - crossover_hz: gain crossover (|L| = 1; log-log interpolation) with the
      smallest phase margin, or None if |L| never crosses 1;
    - phase_margin_deg: angle(L) + 180 deg at that crossover, wrapped to
      (-180, 180]; negative means the linearised loop is unstable;
    - gain_margin_db: -20 log10 |L| where L crosses the negative real axis,
      at the first such crossing above the gain crossover (how much the gain
      may grow), else at the highest one below it; None if none;
    - phase_crossover_hz: the frequency of that crossing;
    - gain_crossings / phase_crossings: every crossing found, as lists of
      {f_hz, phase_margin_deg} and {f_hz, gain_margin_db}.
    """
    f = np.asarray(f_hz, dtype=float)
    H = np.asarray(H, dtype=complex)
    out = {"crossover_hz": None, "phase_margin_deg": None, "gain_margin_db": None,
           "phase_crossover_hz": None, "gain_crossings": [], "phase_crossings": []}
    if f.size < 2:
        return out
    mag = np.abs(H)
    lm = np.log(np.maximum(mag, 1e-300))
    lf = np.log(f)
    gains = []
    for i in range(f.size - 1):
        a, b = lm[i], lm[i + 1]
        if a == 0.0 or (a > 0.0) != (b > 0.0):
            t = a / (a - b) if a != b else 0.0
            fc = math.exp(lf[i] + t * (lf[i + 1] - lf[i]))
            hc = H[i] + t * (H[i + 1] - H[i])
            gains.append({"f_hz": fc, "phase_margin_deg": _wrap180(math.degrees(np.angle(hc)) + 180.0)})
    phases = []
    for i in range(f.size - 1):
        a, b = H[i].imag, H[i + 1].imag
        if (a > 0.0) != (b > 0.0) or a == 0.0:
            t = a / (a - b) if a != b else 0.0
            re = H[i].real + t * (H[i + 1].real - H[i].real)
            if re < 0.0:
                fp = math.exp(lf[i] + t * (lf[i + 1] - lf[i]))
                phases.append({"f_hz": fp, "gain_margin_db": -20.0 * math.log10(-re)})
    out["gain_crossings"] = gains
    out["phase_crossings"] = phases
    if gains:
        worst = min(gains, key=lambda g: g["phase_margin_deg"])
        out["crossover_hz"] = worst["f_hz"]
        out["phase_margin_deg"] = worst["phase_margin_deg"]
    if phases:
        fc = out["crossover_hz"]
        above = [p for p in phases if fc is not None and p["f_hz"] >= fc]
        below = [p for p in phases if fc is None or p["f_hz"] < fc]
        pick = above[0] if above else below[-1]
        out["gain_margin_db"] = pick["gain_margin_db"]
        out["phase_crossover_hz"] = pick["f_hz"]
    return out


# --------------------------------------------------------------------------
# experiments on the in-process engine
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class FrfConfig:
    """One FRF measurement series (one engine run per amplitude)."""
    scenario: str = "bremsomatic_descent"  # scenario name or YAML path
    amplitudes_A: tuple = THESIS_AMPLITUDES_A  # excitation amplitudes |w| [A]
    f0_hz: float = 0.02  # sweep start [Hz]
    f1_hz: float = 1.0  # sweep end [Hz]
    duration_s: float = 4000.0  # measurement length T after settling [s] (thesis: 4000 s)
    settle_s: float = 120.0  # closed loop without excitation before the measurement [s]
    sweep_s: float = 200.0  # period of the repeating sweep [s]
    segment_s: float | None = None  # Welch segment [s], default one sweep (resolution 1 / segment)
    controller: str | None = None  # "nonlinear" | "linear" | None (as the scenario says)
    coherence_min: float = 0.5  # drop points below this coherence
    estimator: str = "direct"  # "direct" (thesis) | "instrument"
    smooth_decades: float = 0.05  # kernel width for the margins (0: raw points)
    param_folder: str | None = None  # folder with alternative <node>.param.yaml files

    def segment(self) -> float:
        """Welch segment length [s]."""
        return float(self.segment_s or self.sweep_s)

    def validate(self) -> None:
        if not self.amplitudes_A or any(a <= 0.0 for a in self.amplitudes_A):
            raise ValueError("amplitudes must be > 0 A")
        if not 0.0 < self.f0_hz < self.f1_hz <= 5.0:
            raise ValueError(f"f-range {self.f0_hz} .. {self.f1_hz} Hz: need 0 < f0 < f1 <= 5 Hz "
                             "(the second decimation stage cuts off at 10 Hz)")
        if self.controller not in (None, *CONTROLLERS):
            raise ValueError(f"controller = {self.controller!r}: valid {CONTROLLERS}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator = {self.estimator!r}: valid {ESTIMATORS}")
        seg = self.segment()
        if seg * self.f0_hz < 1.0:
            raise ValueError(f"Welch segment of {seg} s does not resolve f0 = {self.f0_hz} Hz "
                             f"(need segment >= 1 / f0 = {1.0 / self.f0_hz:g} s)")
        ratio = self.sweep_s / seg
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(f"segment {seg} s must divide the sweep period {self.sweep_s} s: the periodic "
                             "excitation has spectral lines only at multiples of 1 / sweep period")
        if self.duration_s < seg:
            raise ValueError(f"duration {self.duration_s} s is shorter than one Welch segment ({seg} s)")
        if self.sweep_s * self.f0_hz < 1.0:
            raise ValueError(f"sweep of {self.sweep_s} s is shorter than one period of f0 = {self.f0_hz} Hz")
        if not 0.0 <= self.coherence_min <= 1.0:
            raise ValueError("coherence threshold must be in 0..1")
        if self.settle_s < 0.0 or self.smooth_decades < 0.0:
            raise ValueError("settle time and smoothing must be >= 0")


def with_controller(sc, controller: str | None):
    """The scenario with every command's Bremsomatic controller set (None: unchanged)."""
    if controller is None:
        return sc
    lin = 1.0 if controller == "linear" else 0.0
    cmds = tuple(dataclasses.replace(c, changes={**c.changes, "controller_linear": lin}) for c in sc.commands)
    return dataclasses.replace(sc, commands=cmds)


def load_param_folder(folder: str | None):
    """ModelSet from a folder of <node>.param.yaml files (None: package defaults)."""
    if folder is None:
        return None
    from pathlib import Path

    from ..models.parameter_set import load

    return load(Path(folder))


def analyse_record(u: np.ndarray, v: np.ndarray, fs_hz: float, cfg: FrfConfig,
                   estimator: str | None = None) -> dict:
    """FRF, smoothed FRF and margins of one decimated record (u, v at fs_hz).

    Returns a dict: estimator, f_hz, H (raw complex), coherence, keep,
    f_kept, H_smooth (at f_kept), margins (of H_smooth), coherence_mean
    (over the excitation band), points_kept, points_in_range, n_segments.
    """
    est_name = estimator or cfg.estimator
    nper = int(round(cfg.segment() * fs_hz))
    est = estimate_loop_frf(u, v, fs_hz, nper, (cfg.f0_hz, cfg.f1_hz), cfg.coherence_min, est_name)
    fk, hk = est.kept()
    hs = smooth_frf(fk, hk, est.coherence[est.keep], cfg.smooth_decades)
    in_band = (est.f_hz >= cfg.f0_hz) & (est.f_hz <= cfg.f1_hz)
    i_ref = int(np.argmin(np.abs(est.f_hz - LOW_FREQ_REF * cfg.f0_hz)))
    ref = {"f_hz": float(est.f_hz[i_ref]), "gain_db": float(20.0 * math.log10(max(abs(est.H[i_ref]), 1e-300))),
           "phase_deg": float(math.degrees(np.angle(est.H[i_ref]))), "coherence": float(est.coherence[i_ref])}
    return {
        "estimator": est_name, "low_freq": ref, "f_hz": est.f_hz, "H": est.H, "coherence": est.coherence,
        "keep": est.keep, "f_kept": fk, "H_smooth": hs, "margins": margins(fk, hs),
        "coherence_min": cfg.coherence_min,
        "coherence_mean": float(np.mean(est.coherence[in_band])) if in_band.any() else None,
        "points_kept": int(est.keep.sum()), "points_in_range": int(in_band.sum()),
        "n_segments": est.n_segments,
    }


def run_experiment(cfg: FrfConfig, amplitude_A: float, params=None) -> dict:
    """One summing-node measurement: run, decimate, estimate, margins.

    Returns a picklable dict: amplitude_A, controller, `analyses` (one
    :func:`analyse_record` result per estimator, the configured one first),
    the 50 Hz record (t_s, u_A, v_A, speed_mps from the start of the
    excitation), run diagnostics and wall times [s].
    """
    from ..sim import engine, scenario

    t_wall = time.perf_counter()
    sc = with_controller(scenario.load(cfg.scenario), cfg.controller)
    sc = dataclasses.replace(sc, duration_s=cfg.settle_s + cfg.duration_s)
    inj = engine.Injection(amplitude_A, cfg.f0_hz, cfg.f1_hz, cfg.sweep_s, cfg.settle_s)
    ps = params if params is not None else load_param_folder(cfg.param_folder)
    res = engine.run(sc, params=ps, injection=inj, log_hz=10.0, record_fast=True, progress=False)
    t_sim = time.perf_counter() - t_wall
    fast = res.fast
    res.fast = None
    uf, fs = decimate_two_stage(fast[:, 0])
    vf, _ = decimate_two_stage(fast[:, 1])
    yf, _ = decimate_two_stage(fast[:, 2])
    del fast
    # fast row k is the step ending at (k + 1) ms; decimated sample j is fast row j * q
    q = int(round(FAST_HZ / fs))
    i0 = int(round(cfg.settle_s * fs))
    uf, vf, yf = uf[i0:], vf[i0:], yf[i0:]
    t = ((i0 + np.arange(uf.size)) * q + 1) / FAST_HZ
    names = [cfg.estimator] + [e for e in ESTIMATORS if e != cfg.estimator]
    analyses = [analyse_record(uf, vf, fs, cfg, e) for e in names]
    sg = res.signals
    meas = sg["t"] > cfg.settle_s
    bremso = meas & (sg["mode"] > 1.5)
    limited = bremso & (sg["torque_cmd"] >= 0.999 * sg["torque_limit"])
    s = res.summary
    return {
        "amplitude_A": float(amplitude_A),
        "controller": cfg.controller or ("linear" if _scenario_linear(sc) else "nonlinear"),
        "analyses": analyses,
        "record": {"fs_hz": fs, "t_s": t, "u_A": uf, "v_A": vf, "speed_mps": yf},
        "diagnostics": {
            "max_retarder_outlet_temp_degC": s.get("max_retarder_outlet_temp_degC"),
            "min_derate": float(np.min(sg["derate"][meas])) if meas.any() else None,
            "ecu_at_limit_fraction": float(limited.sum() / max(bremso.sum(), 1)),
            "u_clipped_fraction": float(np.mean(uf <= 1e-9)),
            "speed_min_kmh": float(np.min(sg["speed"][meas])) if meas.any() else None,
            "speed_max_kmh": float(np.max(sg["speed"][meas])) if meas.any() else None,
            "v_pp_A": float(np.ptp(vf)) if vf.size else None,
            "nan_detected": s.get("nan_detected"),
        },
        "wall_sim_s": t_sim,
        "wall_total_s": time.perf_counter() - t_wall,
    }


def _scenario_linear(sc) -> bool:
    from ..sim.scenario import command_state_at

    return any(command_state_at(sc, c.t_s)["controller_linear"] > 0.5 for c in sc.commands)


def _run_one(args):
    cfg, amp = args
    return run_experiment(cfg, amp)


def run_frf(cfg: FrfConfig, workers: int = 2) -> list[dict]:
    """All amplitudes of `cfg`, one engine run each, on `workers` processes (1: in this process).

    Results come back in the order of cfg.amplitudes_A.
    """
    cfg.validate()
    jobs = [(cfg, float(a)) for a in cfg.amplitudes_A]
    if workers <= 1 or len(jobs) == 1:
        return [_run_one(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
        return list(pool.map(_run_one, jobs))


def _margin_keys(a: dict) -> dict:
    m = a["margins"]
    return {
        "phase_margin_deg": m["phase_margin_deg"],
        "gain_margin_db": m["gain_margin_db"],
        "crossover_hz": m["crossover_hz"],
        "phase_crossover_hz": m["phase_crossover_hz"],
        "coherence_mean": a["coherence_mean"],
        "points_kept": a["points_kept"],
        "points_in_range": a["points_in_range"],
        "low_freq_gain_db": a["low_freq"]["gain_db"],
        "low_freq_hz": a["low_freq"]["f_hz"],
        "low_freq_coherence": a["low_freq"]["coherence"],
    }


def margins_table(results: Sequence[dict]) -> list[dict]:
    """margins.json content: one object per amplitude (None where not found).

    Top-level margins are from the configured estimator (`estimator`); the
    other estimator's figures are under its name.
    """
    rows = []
    for r in results:
        main, *others = r["analyses"]
        row = {"amplitude_A": r["amplitude_A"], "controller": r["controller"],
               "estimator": main["estimator"], **_margin_keys(main),
               "n_segments": main["n_segments"],
               "gain_crossings": main["margins"]["gain_crossings"],
               "phase_crossings": main["margins"]["phase_crossings"]}
        for o in others:
            row[o["estimator"]] = _margin_keys(o)
        row["diagnostics"] = r["diagnostics"]
        rows.append(row)
    return rows


# --------------------------------------------------------------------------
# limit cycle and phase plane (thesis Fig. 6.3, 6.9, 6.10)
# --------------------------------------------------------------------------

@dataclass
class PhaseRun:
    controller: str
    initial_speed_kmh: float
    t_s: np.ndarray
    speed_kmh: np.ndarray
    set_kmh: np.ndarray
    accel_mps2: np.ndarray
    ip_A: np.ndarray
    summary: dict = field(default_factory=dict)

    @property
    def error_mps(self) -> np.ndarray:
        return (self.speed_kmh - self.set_kmh) / KMH_PER_MPS


def phase_plane_runs(scenario_name: str = "bremsomatic_descent", controllers=CONTROLLERS,
                     initial_offsets_kmh: Sequence[float] = (0.0, -1.5, 2.5),
                     duration_s: float | None = None, params=None) -> list[PhaseRun]:
    """The plain scenario (no excitation) per controller and initial speed.

    The first offset (0: the scenario's own initial speed) is the nominal run
    whose summary gives the limit cycle; the others add initial conditions
    to the phase plane as thesis Fig. 6.9 does (three responses).
    """
    from ..sim import engine, scenario

    base = scenario.load(scenario_name)
    runs = []
    for ctl in controllers:
        for off in initial_offsets_kmh:
            sc = with_controller(base, ctl)
            v0 = max(base.initial_speed_mps + off / KMH_PER_MPS, 0.0)
            sc = dataclasses.replace(sc, initial_speed_mps=v0,
                                     duration_s=duration_s or base.duration_s)
            res = engine.run(sc, params=params, log_hz=100.0, progress=False)
            sg = res.signals
            v = sg["speed"] / KMH_PER_MPS
            acc = np.gradient(v, sg["t"])
            runs.append(PhaseRun(ctl, v0 * KMH_PER_MPS, sg["t"], sg["speed"], sg["set_speed"], acc, sg["ip"],
                                 res.summary))
    return runs


def limit_cycle(runs: Sequence[PhaseRun], pp_threshold_kmh: float = 0.1) -> list[dict]:
    """Limit cycle figures per controller from its nominal run.

    amplitude = half the peak-to-peak speed over the second half of the
    Bremsomatic interval (the engine summary's speed_oscillation_pp_kmh),
    period = its mean period; present when pp > pp_threshold_kmh and a
    period was found.
    """
    out = []
    seen = set()
    for r in runs:
        if r.controller in seen:
            continue
        seen.add(r.controller)
        pp = r.summary.get("speed_oscillation_pp_kmh")
        per = r.summary.get("speed_oscillation_period_s")
        present = bool(pp is not None and pp > pp_threshold_kmh and per is not None)
        n = len(r.t_s) // 2
        ip = r.ip_A[n:]
        out.append({
            "controller": r.controller,
            "limit_cycle": present,
            "speed_pp_kmh": pp,
            "speed_amplitude_kmh": None if pp is None else 0.5 * pp,
            "period_s": per if present else None,
            "frequency_hz": (1.0 / per) if present and per else None,
            "ip_pp_A": float(np.ptp(ip)) if ip.size else None,
            "mean_speed_kmh": r.summary.get("mean_speed_kmh"),
            "set_speed_kmh": float(r.set_kmh[-1]),
            "threshold_pp_kmh": pp_threshold_kmh,
        })
    return out


# --------------------------------------------------------------------------
# the whole `intarder frf` measurement, written to a folder
# --------------------------------------------------------------------------

def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_frf_csv(results: Sequence[dict], path) -> None:
    """Every estimate as CSV: amplitude, frequency, L (re, im), coherence, kept."""
    rows = []
    for r in results:
        a = r["analyses"][0]
        n = a["f_hz"].size
        rows.append(np.column_stack([np.full(n, r["amplitude_A"]), a["f_hz"], a["H"].real, a["H"].imag,
                                     a["coherence"], a["keep"].astype(float)]))
    data = np.vstack(rows) if rows else np.zeros((0, 6))
    header = "amplitude [A],f [Hz],L_re [-],L_im [-],coherence [-],kept [-]"
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.6g")


def measure(cfg: FrfConfig, out_dir, workers: int = 2, phase_plane: bool = True,
            phase_duration_s: float | None = None) -> dict:
    """Run the FRF series and the phase-plane runs; write every file to out_dir.

    Files: margins.json (one object per amplitude), frf.json (settings,
    limit cycle, timings), frf.csv, nyquist.png, bode.png, margins.png and,
    with phase_plane, limit_cycle.json, phase_plane.png, limit_cycle.png.
    Returns the frf.json content.
    """
    import json
    from pathlib import Path

    from . import plots

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = run_frf(cfg, workers=workers)
    t_frf = time.perf_counter() - t0
    rows = margins_table(results)
    (out / "margins.json").write_text(json.dumps(_jsonable(rows), indent=2) + "\n", encoding="utf-8")
    write_frf_csv(results, out / "frf.csv")
    ctl = results[0]["controller"] if results else cfg.controller
    title = f"{cfg.scenario}, {ctl} controller"
    files = [out / "margins.json", out / "frf.csv",
             plots.plot_nyquist(results, out / "nyquist.png", title),
             plots.plot_bode(results, out / "bode.png", title),
             plots.plot_margins(rows, out / "margins.png", title)]
    lc = None
    t_pp = 0.0
    if phase_plane:
        t1 = time.perf_counter()
        runs = phase_plane_runs(cfg.scenario, duration_s=phase_duration_s,
                                params=load_param_folder(cfg.param_folder))
        lc = limit_cycle(runs)
        t_pp = time.perf_counter() - t1
        (out / "limit_cycle.json").write_text(json.dumps(_jsonable(lc), indent=2) + "\n", encoding="utf-8")
        files += [out / "limit_cycle.json",
                  plots.plot_phase_plane(runs, out / "phase_plane.png", cfg.scenario),
                  plots.plot_limit_cycle(runs, out / "limit_cycle.png", cfg.scenario)]
    info = {
        "command": "intarder frf",
        "config": dataclasses.asdict(cfg),
        "controller": ctl,
        "sign_convention": "L = -V/U (thesis eq. 6.1, H_ol = -V_f/U_f = C P); margins against -1",
        "limit_cycle": lc,
        "wall_frf_s": t_frf,
        "wall_phase_plane_s": t_pp,
        "wall_per_run_s": [r["wall_total_s"] for r in results],
        "workers": workers,
        "files": [p.name for p in files] + ["frf.json"],
    }
    (out / "frf.json").write_text(json.dumps(_jsonable(info), indent=2) + "\n", encoding="utf-8")
    info["margins"] = rows
    return info
