"""FRF experiments on the in-process engine (thesis Fig. 6.6-6.8): the excited closed-loop runs per
amplitude, their analysis and margins table, and the limit-cycle / phase-plane runs (Fig. 6.3, 6.9, 6.10)."""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ..units import KMH_PER_MPS
from .frf_signal import (
    CONTROLLERS,
    ESTIMATORS,
    FAST_HZ,
    LOW_FREQ_REF,
    THESIS_AMPLITUDES_A,
    decimate_two_stage,
    estimate_loop_frf,
    margins,
    smooth_frf,
)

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


