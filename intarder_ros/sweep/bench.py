"""`intarder bench sweep`: sweep throughput on 1 and 2 local workers and on Dask (2 loopback workers).

Long enough to measure (issue 20): the case count is chosen from the engine's own speed so
that every configuration runs at least `min_wall_s` of wall time (the 2-worker ones too),
and the whole set is repeated `repeats` times, interleaved (engine, 1 worker, 2 workers,
Dask; again), so a slow spell of a shared machine hits every configuration. Each figure
is given as the median and the range (min, max) over the repeats; the ratios are taken
within each repeat, then their median and range.

Each measurement runs the same sweep (mountain_sine cut to `case_s`, one case per vehicle
mass) into a fresh folder. Figures:
- `steady_sim_s_per_wall_s`: simulated seconds per wall second from the moment every
  worker has written its first chunk to the last chunk written (the rate a long sweep runs
  at: no pool start or model-cache load, no final table); `sim_s_per_wall_s` with them;
- `engine_in_process`: `engine.run` of the same cases in this process, for at least
  `min_wall_s`: the engine's own wall time per case;
- `per_case_overhead_1_worker`: (one worker's steady wall per case - the engine's wall per
  case) / the engine's: the task round trip, pickling, the row and the table writes;
- `coordinator_cpu_share`: CPU time of this (the coordinating) process over the run's wall
  time: what it takes from the cores the workers share;
- `dask_background_cpu_share_idle`: CPU share of one core that an idle cluster's scheduler,
  nannies and workers take, with cluster.QUIET_DASK and with Dask's defaults;
- `machine.load_avg_*`: the host's load before and after (a shared machine: other work
  skews every figure; the repeats' range shows by how much).
Targets (issues 12, 20): 2 local workers >= 1.8x one, Dask >= 0.9x local on the same
cores, per-case overhead <= 10 % for 60 s cases.
"""
from __future__ import annotations

import math
import os
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from ..sim import engine
from . import execute, spec
from .cases import build_cases
from .cluster import LoopbackCluster
from .evaluate import warm

TARGETS = {"speedup_2_local_vs_1": 1.8, "dask_2_vs_local_2": 0.9, "per_case_overhead_1_worker": 0.10}
CONFIGS = (("local_1_worker", {"workers": 1}), ("local_2_workers", {"workers": 2}), ("dask_2_workers", {}))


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


def spread(values) -> dict:
    """median, min, max (and n) of the figures that exist."""
    v = [x for x in values if x is not None]
    if not v:
        return {"median": None, "min": None, "max": None, "n": 0}
    return {"median": statistics.median(v), "min": min(v), "max": max(v), "n": len(v)}


def _engine_per_case(cases: list, min_wall_s: float) -> dict:
    """engine.run of the cases in this process, in turn, until min_wall_s has passed (all of them at most)."""
    t0 = time.perf_counter()
    n = 0
    for c in cases:
        engine.run(c.scenario, params=c.params, progress=False)
        n += 1
        if time.perf_counter() - t0 >= min_wall_s:
            break
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "cases": n, "wall_per_case_s": wall / n}


def case_count(case_s: float, min_wall_s: float, workers: int = 2, margin: float = 1.3) -> int:
    """Cases enough for `workers` workers to take min_wall_s (with a margin), from a short engine probe."""
    per_case = _engine_per_case(build_cases(bench_spec(16, case_s)), 2.0)["wall_per_case_s"]
    return max(8, math.ceil(margin * min_wall_s * workers / per_case))


def _measure(sp, name: str, kw: dict, folder: Path, case_s: float) -> dict:
    cpu0 = time.process_time()
    fig = execute.run_sweep(sp, folder / name, progress=False, **kw)
    # what the coordinating process takes from the cores the workers share (rows, table, pool or client)
    fig["coordinator_cpu_share"] = (time.process_time() - cpu0) / fig["wall_s"]
    fig["steady_sim_s_per_wall_s"] = _steady(folder / name, case_s)
    keep = ("wall_s", "sim_s_per_wall_s", "steady_sim_s_per_wall_s", "coordinator_cpu_share", "chunk",
            "first_rows_s", "first_rows_n", "last_rows_s", "ok", "failed")
    shutil.rmtree(folder / name, ignore_errors=True)
    return {k: fig[k] for k in keep}


def _repeat(sp, cluster, tmp: Path, case_s: float, min_wall_s: float, r: int) -> dict:
    """One round: the engine alone, then each configuration once."""
    out = {"engine_in_process": _engine_per_case(build_cases(sp), min_wall_s)}
    for name, kw in CONFIGS:
        kw = kw or {"cluster": cluster.address}
        out[name] = _measure(sp, name, kw, tmp / f"r{r}", case_s)
    return out


def background_cpu(settings: dict | None, seconds: float = 10.0) -> dict:
    """CPU share of one core that an idle 2-worker loopback cluster's processes take, by role.

    CPU time, not wall time: a loaded machine slows it little, so it shows what Dask's own
    background work costs the engine beside it (settings None: cluster.QUIET_DASK; {}: Dask's defaults)."""
    import psutil

    def cpu(procs):
        return sum(p.cpu_times().user + p.cpu_times().system for p in procs)

    with LoopbackCluster(n_workers=2, settings=settings) as cluster:
        time.sleep(3.0)  # start-up done
        nannies = [psutil.Process(p.pid) for p in cluster.procs[1:]]
        roles = {"scheduler": [psutil.Process(cluster.procs[0].pid)], "nannies": nannies,
                 "workers": [c for n in nannies for c in n.children(recursive=True)]}
        before = {k: cpu(v) for k, v in roles.items()}
        time.sleep(seconds)
        share = {k: (cpu(v) - before[k]) / seconds for k, v in roles.items()}
    return {**share, "total": sum(share.values())}


def _rounds(cases: int, cluster, tmp: Path, case_s: float, min_wall_s: float, repeats: int, max_resizes: int = 2):
    """`repeats` rounds of `cases` cases; a round with a run shorter than min_wall_s (the machine got
    faster than the first probe said) starts over with more cases, at most max_resizes times."""
    resized = 0
    rounds: list[dict] = []
    sp = bench_spec(cases, case_s)
    while len(rounds) < repeats:
        r = _repeat(sp, cluster, tmp, case_s, min_wall_s, len(rounds))
        shortest = min([r["engine_in_process"]["wall_s"] if r["engine_in_process"]["cases"] < cases else math.inf]
                       + [r[n]["wall_s"] for n, _ in CONFIGS])
        if shortest < min_wall_s and resized < max_resizes:
            cases = math.ceil(cases * 1.3 * min_wall_s / shortest)
            sp, rounds, resized = bench_spec(cases, case_s), [], resized + 1
            continue
        rounds.append(r)
    return rounds, cases, resized


def _ratio(a, b):
    return a / b if a and b else None


def summarize(rounds: list[dict], case_s: float, min_wall_s: float) -> dict:
    """Median and range of every figure over the rounds; the ratios per round, then their spread."""
    out = {"engine_in_process": {"runs": [r["engine_in_process"] for r in rounds],
                                 "wall_per_case_s": spread(r["engine_in_process"]["wall_per_case_s"] for r in rounds)}}
    for name, _kw in CONFIGS:
        runs = [r[name] for r in rounds]
        out[name] = {"runs": runs, **{k: spread(x[k] for x in runs)
                                      for k in ("steady_sim_s_per_wall_s", "sim_s_per_wall_s", "wall_s",
                                                "coordinator_cpu_share")}}
    rate = [{n: r[n]["steady_sim_s_per_wall_s"] for n, _ in CONFIGS} for r in rounds]
    overhead = []
    for r, x in zip(rounds, rate):
        steady_per_case = case_s / x["local_1_worker"] if x["local_1_worker"] else None
        engine_per_case = r["engine_in_process"]["wall_per_case_s"]
        overhead.append((steady_per_case - engine_per_case) / engine_per_case if steady_per_case else None)
    out["speedup_2_local_vs_1"] = spread(_ratio(x["local_2_workers"], x["local_1_worker"]) for x in rate)
    out["dask_2_vs_local_2"] = spread(_ratio(x["dask_2_workers"], x["local_2_workers"]) for x in rate)
    out["per_case_overhead_1_worker"] = spread(overhead)
    walls = [r["engine_in_process"]["wall_s"] for r in rounds] + [r[n]["wall_s"] for r in rounds for n, _ in CONFIGS]
    out["shortest_run_wall_s"] = min(walls)
    out["every_run_at_least_min_wall_s"] = min(walls) >= min_wall_s
    med = {k: out[k]["median"] for k in TARGETS}
    out["targets_met"] = {k: (None if v is None else (v <= TARGETS[k] if k.startswith("per_case") else v >= TARGETS[k]))
                          for k, v in med.items()}
    return out


def run_bench(quick: bool = False, cases: int | None = None, case_s: float = 60.0, repeats: int = 3,
              min_wall_s: float = 20.0) -> dict:
    if quick:
        cases, case_s, repeats, min_wall_s = 8, 10.0, 1, 0.0
    warm()
    load_before = os.getloadavg()
    cases = cases or case_count(case_s, min_wall_s)
    tmp = Path(tempfile.mkdtemp(prefix="intarder-bench-sweep-"))
    t0 = time.perf_counter()
    try:
        with LoopbackCluster(n_workers=2) as cluster:
            execute.run_sweep(bench_spec(2, 1.0), tmp / "dask_warm", cluster=cluster.address, progress=False)
            rounds, cases, resized = _rounds(cases, cluster, tmp, case_s, min_wall_s, repeats)
        background = {"quiet_settings": background_cpu(None), "dask_defaults": background_cpu({})}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {
        "benchmark": "intarder bench sweep",
        "date": time.strftime("%Y-%m-%d"),
        "quick": quick,
        "note": ("quick: a check that it runs; start-up dominates, the figures mean nothing" if quick else
                 "steady figures: from every worker's first chunk to the last chunk written; "
                 "median and range over the repeats"),
        "cases": cases, "case_sim_s": case_s, "repeats": repeats, "min_wall_s": min_wall_s,
        "resized": resized,  # rounds started over with more cases: runs came out shorter than min_wall_s
        **summarize(rounds, case_s, min_wall_s),
        "dask_background_cpu_share_idle": background,
        "targets": {"speedup_2_local_vs_1": ">= 1.8", "dask_2_vs_local_2": ">= 0.9",
                    "per_case_overhead_1_worker": "<= 0.10 (60 s cases)"},
        "bench_wall_s": time.perf_counter() - t0,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
                    "load_avg_1_5_15_before": load_before, "load_avg_1_5_15_after": os.getloadavg()},
    }
