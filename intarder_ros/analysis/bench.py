"""FRF benchmark: the thesis's four 4000 s summing-node experiments at 1 kHz.

`run_bench()` times the nonlinear-controller series (four amplitudes, one
in-process engine run each at the 1 kHz plant rate, decimation, spectra,
margins) on a process pool, then the linear-PI series and the plain runs
for the limit cycle, and returns the figures with the margins, so one JSON
holds both the speed and the thesis result. Target: the four experiments
in under 60 s wall time with 2 workers.
"""
from __future__ import annotations

import os
import platform
import time

from intarder_ros.analysis import frf_experiment, frf_io, frf_signal

TARGET_WALL_S = 60.0


def _series(controller: str, duration_s: float, workers: int) -> tuple[dict, list]:
    cfg = frf_experiment.FrfConfig(controller=controller, duration_s=duration_s)
    t0 = time.perf_counter()
    results = frf_experiment.run_frf(cfg, workers=workers)
    wall = time.perf_counter() - t0
    rows = frf_experiment.margins_table(results)
    sim_s = len(results) * (cfg.settle_s + cfg.duration_s)
    figures = {
        "controller": controller,
        "experiments": len(results),
        "measurement_s_each": cfg.duration_s,
        "simulated_s_total": sim_s,
        "plant_steps_total": int(round(sim_s * 1000.0)),
        "wall_s": wall,
        "wall_per_run_s": [r["wall_total_s"] for r in results],
        "engine_wall_per_run_s": [r["wall_sim_s"] for r in results],
        "throughput_sim_s_per_wall_s": sim_s / wall,
        "margins": [{k: r[k] for k in ("amplitude_A", "phase_margin_deg", "gain_margin_db", "crossover_hz",
                                        "coherence_mean", "points_kept", "low_freq_gain_db")}
                    | {"instrument_phase_margin_deg": r["instrument"]["phase_margin_deg"],
                       "instrument_crossover_hz": r["instrument"]["crossover_hz"],
                       "instrument_low_freq_gain_db": r["instrument"]["low_freq_gain_db"],
                       "low_freq_hz": r["low_freq_hz"],
                       "max_retarder_outlet_temp_degC": r["diagnostics"]["max_retarder_outlet_temp_degC"],
                       "min_derate": r["diagnostics"]["min_derate"]}
                    for r in rows],
    }
    return figures, rows


def run_bench(workers: int = 2, duration_s: float = 4000.0, with_linear: bool = True) -> dict:
    """Run the benchmark; returns the figures (see module doc)."""
    t_all = time.perf_counter()
    nl, _ = _series("nonlinear", duration_s, workers)
    out = {
        "benchmark": "intarder bench frf",
        "scenario": "bremsomatic_descent",
        "workers": workers,
        "amplitudes_A": list(frf_signal.THESIS_AMPLITUDES_A),
        "f_range_hz": [0.02, 1.0],
        "plant_rate_hz": 1000.0,
        "target_wall_s": TARGET_WALL_S,
        "wall_s_four_experiments": nl["wall_s"],
        "target_met": nl["wall_s"] < TARGET_WALL_S,
        "nonlinear": nl,
    }
    pm = [m["phase_margin_deg"] for m in nl["margins"]]
    if with_linear:
        lin, _ = _series("linear", duration_s, workers)
        out["linear"] = lin
        pl = [m["phase_margin_deg"] for m in lin["margins"]]
        out["linear_phase_margin_spread_deg"] = (max(pl) - min(pl)) if None not in pl else None
    out["nonlinear_phase_margin_shrinks_with_amplitude"] = (
        None not in pm and all(a >= b for a, b in zip(pm, pm[1:])))
    t0 = time.perf_counter()
    runs = frf_experiment.phase_plane_runs("bremsomatic_descent", initial_offsets_kmh=(0.0,), duration_s=600.0)
    out["limit_cycle"] = frf_experiment.limit_cycle(runs)
    out["wall_s_limit_cycle_runs"] = time.perf_counter() - t0
    out["wall_s_total"] = time.perf_counter() - t_all
    out["machine"] = {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}
    return frf_io._jsonable(out)
