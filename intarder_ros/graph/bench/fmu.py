"""`intarder bench fmu`: what FMUs cost (figures as JSON).

- doStep cost per model (fmi/bench.py): each of our FMUs, built here, stepped through fmpy at its
  model step, against the plant stepped in-process without FMI;
- the graph with an FMU: the composed real-time graph with the cooling FMU in the fmu_node in place of
  cooling_system, against the native graph, in the same sitting (the native run first, then the FMU run,
  each `duration_s`): the processes' CPU, the 1 kHz loop's deadline misses and period p99, and the
  cooling node's own cost (`cpu in steps`). Target (issue 34): the graph with the FMU node costs at most
  1.5x the CPU of the native graph.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from ...fmi.bench import dostep_cost
from ...fmi.build import build
from ...fmi.plants import PLANTS
from .runs import BENCH_SCENARIO, realtime_run

TARGETS = {"graph_cpu_ratio_fmu_to_native_max": 1.5}


def _graph_figures(run: dict) -> dict:
    cool = run["nodes"].get("cooling_system", {})
    return {"exit_code": run["exit_code"], "graph_cpu_cores": run["total_cpu_cores"],
            "container_cpu_cores": run["container_cpu_cores"], "worst_fast_miss_fraction": run["worst_fast_miss_fraction"],
            "worst_fast_period_p99_ms": run["worst_fast_period_p99_ms"],
            "cooling_cpu_in_steps_cores": cool.get("cpu_in_steps_cores"), "cooling_fmu_dostep_ms": cool.get("fmu_dostep_ms"),
            "model_time_skipped_s": run["model_time_skipped_s"]}


def fmu_cost(duration_s: float = 30.0, steps: int = 5000, graph: bool = True, say=print, work: Path | None = None) -> dict:
    work = Path(work or tempfile.mkdtemp(prefix="intarder_bench_fmu_"))
    fmus = {m: build(m, work / f"{m}.fmu") for m in PLANTS}
    costs = {}
    for m, path in fmus.items():
        costs[m] = dostep_cost(path, m, steps)
        say(f"[bench fmu] {m}: doStep p50 {costs[m]['do_step']['p50_us']} us, set+doStep+get mean "
            f"{costs[m]['set_step_get']['mean_us']} us (plant alone {costs[m]['plant_in_process']['mean_us']} us)")
    result = {"benchmark": "FMU cost: doStep per model, the graph with the cooling FMU against the native graph",
              "date": time.strftime("%Y-%m-%d"), "do_step": costs, "targets": TARGETS,
              "provisional": "measured on a shared 2-core machine; rerun on a quiet one"}
    if not graph:
        return result
    say(f"[bench fmu] composed real time, native cooling_system ({duration_s:g} s) ...")
    native = _graph_figures(realtime_run(duration_s, work / "native", compose=True))
    say(f"[bench fmu] composed real time, the cooling FMU in place of cooling_system ({duration_s:g} s) ...")
    with_fmu = _graph_figures(realtime_run(duration_s, work / "fmu", compose=True,
                                           fmu={"cooling_system": str(fmus["cooling"])}))
    ratio = (with_fmu["graph_cpu_cores"] / native["graph_cpu_cores"]) if native["graph_cpu_cores"] else None
    result["graph"] = {"scenario": BENCH_SCENARIO, "duration_s": duration_s, "native": native, "cooling_fmu": with_fmu,
                       "graph_cpu_ratio_fmu_to_native": ratio,
                       "met": ratio is not None and ratio <= TARGETS["graph_cpu_ratio_fmu_to_native_max"]}
    return result
