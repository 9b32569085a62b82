"""`intarder bench sweep`: sweep throughput on 1 and 2 local workers and on Dask (2 loopback workers).

Each measurement runs the same sweep (mountain_sine cut to `case_s`, one case
per vehicle mass) into a fresh folder. Figures:
- `sim_s_per_wall_s`: simulated seconds per wall second, start-up included
  (pool spawn, model cache load);
- `steady_sim_s_per_wall_s`: the same from the moment every worker has
  written its first chunk to the last chunk written (the rate a long sweep
  runs at: no pool start or model-cache load, no final table);
- `per_case_overhead_1_worker`: on one worker, (steady wall per case -
  engine wall per case) / engine wall per case, where the engine figure is
  `engine.run` of the same cases in this process; it holds the task round
  trip, pickling, the row and the table writes. With 64 cases (8 chunks of 8
  on one worker) the first chunk's timing error is a few per cent of it.
Targets (issue 12): 2 local workers >= 1.8x one, Dask within 10 % of local
on the same cores, per-case overhead <= 10 % for 60 s cases.
"""
from __future__ import annotations

import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

from ..sim import engine
from . import execute, spec
from .cases import build_cases
from .cluster import LoopbackCluster
from .evaluate import warm


def bench_spec(cases: int, case_s: float):
    doc = {"name": "bench_sweep", "base": "mountain_sine", "design": "grid",
           "overrides": {"duration_s": case_s},
           "axes": {"vehicle.mass_kg": {"min": 20000.0, "max": 60000.0, "n": cases}},
           "outputs": ["max_speed_kmh", "max_retarder_outlet_temp_degC", "full_torque_first_s"]}
    return spec.parse(doc, "bench_sweep.yaml")


def _steady(folder: Path, case_s: float) -> float | None:
    """Simulated s per wall s once every worker has written its first chunk, to the last chunk written.

    From the parts' write times (in their names) and the rows' workers: a worker that
    warms up later than the others (spawn, model cache) does not count as slow cases.
    """
    import pyarrow.parquet as pq

    parts = []
    for p in sorted((folder / "parts").glob("part-*.parquet")):
        rows = pq.read_table(p, columns=["worker"]).to_pylist()
        parts.append((int(p.name.split("-")[1]), len(rows), {r["worker"] for r in rows}))
    if not parts:
        return None
    first = {}
    for t, _n, workers in parts:
        for w in workers:
            first.setdefault(w, t)
    t1 = max(first.values())
    t2 = parts[-1][0]
    after = sum(n for t, n, _w in parts if t > t1)
    if t2 <= t1 or after == 0:
        return None
    return after * case_s / ((t2 - t1) * 1e-9)


def run_bench(quick: bool = False, cases: int = 64, case_s: float = 60.0) -> dict:
    if quick:
        cases, case_s = 8, 10.0
    sp = bench_spec(cases, case_s)
    sim_total = cases * case_s
    warm()
    t0 = time.perf_counter()
    for c in build_cases(sp):
        engine.run(c.scenario, params=c.params, progress=False)
    engine_wall = time.perf_counter() - t0
    engine_per_case = engine_wall / cases
    tmp = Path(tempfile.mkdtemp(prefix="intarder-bench-sweep-"))
    results = {}
    try:
        for name, kw in (("local_1_worker", {"workers": 1}), ("local_2_workers", {"workers": 2})):
            fig = execute.run_sweep(sp, tmp / name, progress=False, **kw)
            fig["steady_sim_s_per_wall_s"] = _steady(tmp / name, case_s)
            results[name] = fig

        with LoopbackCluster(n_workers=2) as cluster:
            execute.run_sweep(bench_spec(2, 1.0), tmp / "dask_warm", cluster=cluster.address, progress=False)
            fig = execute.run_sweep(sp, tmp / "dask_2_workers", cluster=cluster.address, progress=False)
            fig["steady_sim_s_per_wall_s"] = _steady(tmp / "dask_2_workers", case_s)
            results["dask_2_workers"] = fig
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    def rate(name, key="steady_sim_s_per_wall_s"):
        return results[name][key]

    steady_wall_per_case = case_s / rate("local_1_worker") if rate("local_1_worker") else None
    out = {
        "benchmark": "intarder bench sweep",
        "quick": quick,
        "note": ("quick: a check that it runs; start-up dominates, the figures mean nothing" if quick else
                 "steady figures: from every worker's first chunk to the last chunk written"),
        "cases": cases,
        "case_sim_s": case_s,
        "engine_in_process": {"wall_s": engine_wall, "wall_per_case_s": engine_per_case,
                              "sim_s_per_wall_s": sim_total / engine_wall},
        **{k: {kk: v[kk] for kk in ("wall_s", "sim_s_per_wall_s", "steady_sim_s_per_wall_s", "chunk",
                                    "first_rows_s", "first_rows_n", "last_rows_s", "ok", "failed")}
           for k, v in results.items()},
        "speedup_2_local_vs_1": (rate("local_2_workers") / rate("local_1_worker")
                                 if rate("local_2_workers") and rate("local_1_worker") else None),
        "dask_2_vs_local_2": (rate("dask_2_workers") / rate("local_2_workers")
                              if rate("dask_2_workers") and rate("local_2_workers") else None),
        "steady_wall_per_case_1_worker_s": steady_wall_per_case,
        "per_case_overhead_1_worker": (steady_wall_per_case - engine_per_case) / engine_per_case
        if steady_wall_per_case else None,
        "targets": {"speedup_2_local_vs_1": ">= 1.8", "dask_2_vs_local_2": ">= 0.9",
                    "per_case_overhead_1_worker": "<= 0.10 (60 s cases)"},
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
    }
    return out
