"""Engine speed benchmark: realtime factor of one vehicle, batch throughput with workers,
and what the engine brake and the blending cost where a run uses them."""
from __future__ import annotations

import dataclasses
import os
import platform
import statistics
import time
from concurrent.futures import ProcessPoolExecutor

from . import engine, scenario

VARIANT_S = 2000.0  # each batch variant: 2000 s of the sine road (long enough that start-up does not count)


def _variant(i: int):
    sc = scenario.load("mountain_sine")
    mass = 30000.0 + 2000.0 * (i % 8)
    return dataclasses.replace(sc, name=f"mountain_sine_m{int(mass)}", mass_kg=mass, duration_s=VARIANT_S,
                               ambient_degC=10.0 + 2.0 * (i % 5))


def _run_variant(i: int) -> dict:
    res = engine.run(_variant(i), progress=False)
    return {"name": res.scenario.name, "wall_s": res.wall_time_s,
            "max_temp": res.summary["max_retarder_outlet_temp_degC"]}


def _batch(n: int, workers: int) -> float:
    """Wall time [s] for n variants on `workers` processes (pool already warm)."""
    t0 = time.perf_counter()
    if workers == 1:
        for i in range(n):
            _run_variant(i)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            list(pool.map(_run_variant, range(workers)))  # warm: import + load compiled cache
            t0 = time.perf_counter()
            list(pool.map(_run_variant, range(n)))
    return time.perf_counter() - t0


def _rtfs(sc, repeats: int, **kw) -> tuple[list[float], list[float]]:
    """Real-time factors of repeated runs: by the loop's wall time and by the process's CPU time
    over the whole run (this one is the steadier figure on a shared host)."""
    wall, cpu = [], []
    for _ in range(repeats):
        c0 = time.process_time()
        r = engine.run(sc, progress=False, summary=False, **kw)
        cpu.append(sc.duration_s / (time.process_time() - c0))
        wall.append(sc.duration_s / r.wall_time_s)
    return wall, cpu


def engine_brake_figures(repeats: int) -> dict:
    """What the engine brake and the blending cost: mountain_sine (which never requests the
    engine brake, so the engine skips both) with their step forced on, and a run that uses
    them (descent_55t_lever_c, 600 s at stage C)."""
    sc = scenario.load("mountain_sine")
    plain, forced = _rtfs(sc, repeats)[1], _rtfs(sc, repeats, engine_brake_path=True)[1]
    steps = sc.duration_s * 1000.0
    cost = (sc.duration_s / statistics.median(forced) - sc.duration_s / statistics.median(plain)) / steps
    used = scenario.load("descent_55t_lever_c")
    engine.run(used, progress=False, summary=False)
    wall, cpu = _rtfs(used, repeats)
    return {"mountain_sine_realtime_factor_cpu_median": statistics.median(plain),
            "mountain_sine_engine_brake_path_realtime_factor_cpu_median": statistics.median(forced),
            "engine_brake_path_cost_ns_per_step": cost * 1e9,
            "descent_55t_lever_c_realtime_factor_median": statistics.median(wall),
            "descent_55t_lever_c_realtime_factor_cpu_median": statistics.median(cpu)}


def run_bench(workers: int = 2, batch: int = 8, repeats: int = 5) -> dict:
    sc = scenario.load("mountain_sine")
    t0 = time.perf_counter()
    engine.run(sc, progress=False)  # compile (or load the numba cache)
    warmup = time.perf_counter() - t0
    rtfs, rtfs_cpu = _rtfs(sc, repeats)
    eb = engine_brake_figures(repeats)
    c0 = time.process_time()
    one = _batch(batch, 1)
    one_cpu = time.process_time() - c0
    many = _batch(batch, workers)
    sim_s = batch * VARIANT_S
    return {
        "benchmark": "intarder bench sim",
        "scenario": sc.name,
        "sim_time_s": sc.duration_s,
        "repeats": repeats,
        "realtime_factor_median": statistics.median(rtfs),
        "realtime_factor_min": min(rtfs),
        "realtime_factor_max": max(rtfs),
        "realtime_factor_cpu_median": statistics.median(rtfs_cpu),
        "first_run_s_incl_compile_or_cache_load": warmup,
        "batch_variants": batch,
        "batch_wall_s_1_worker": one,
        f"batch_wall_s_{workers}_workers": many,
        "throughput_sim_s_per_wall_s_1_worker": sim_s / one,
        "throughput_sim_s_per_cpu_s_1_worker": sim_s / one_cpu,
        f"throughput_sim_s_per_wall_s_{workers}_workers": sim_s / many,
        "speedup": one / many,
        "engine_brake": eb,
        "targets": {"realtime_factor_min": 300, "realtime_factor_aim": 1000, "speedup_2_workers": 1.8},
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
    }
