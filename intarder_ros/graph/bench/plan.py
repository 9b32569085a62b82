"""`intarder bench graph`: the node graph's timing and CPU against the platform's floor, as JSON.

In one run, on the same scenario and span (default 60 s of bench_descent_60s, whose checks hold over
those 60 s):
1. the floor: a bare 1 kHz timer on the graph's executor and spin loop, doing no work (floor.py),
   with the graph's real-time settings;
2. real time, composed (in-process delivery) and one process per node; the composed graph with every
   message through DDS (`--dds-only`, the layout before in-process delivery); both layouts again with a
   CPU hog (a busy process on a CPU the loop does not use when `--cpus` is given, else the last one);
   composed with a bag recording every topic; composed with the live view (live_view.py) and one
   client, then with no client (its CPU, and the loop's misses against the composed run without it);
3. sim time, composed and separate: the lockstep's real-time factor.
During each real-time run this process listens to /diagnostics (1 Hz) and reads each process's CPU
time from /proc. The nodes measure themselves: period p50/p99/max and deadline misses (period over
2 ms) over the last 30 s, model time skipped, the age of each input, the command -> torque latency
(the retarder, from the controller's publish of a new command to its own publish of the first torque
computed from it; in-process exact, from another process from the command's arrival), and where the
container's loop thread spends its time (costs.py: model steps, in-process delivery, DDS publishing
for outside subscribers, input parsing and checks, the rest). Misses and p99 are also given as a ratio
to the floor's.
"""
from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

from ...benchjson import write_bench_json
from ..plan import MODEL_NODES
from .live import _with_live
from .runs import BENCH_SCENARIO, TARGETS, floor_run, realtime_run, simtime_run


def plan(modes=("separate", "composed"), hog: bool = True, bag: bool = True, dds_only: bool = True,
         live: bool = True) -> list[dict]:
    """The runs, in order: the floor first, then real time, then sim time."""
    runs = [{"label": "floor: bare 1 kHz timer", "kind": "floor"}]
    for m in modes:
        runs.append({"label": f"{m} real time", "kind": "real", "mode": m})
    if dds_only and "composed" in modes:
        runs.append({"label": "composed real time, every message through DDS", "kind": "real", "mode": "composed",
                     "in_process": False})
    if hog:
        runs += [{"label": f"{m} real time + CPU hog", "kind": "real", "mode": m, "hog": True} for m in modes]
    if bag and "composed" in modes:
        runs.append({"label": "composed real time + bag of every topic", "kind": "real", "mode": "composed",
                     "bag": True})
    if live and "composed" in modes:
        runs += [{"label": "composed real time + live view, one client", "kind": "live", "client": True},
                 {"label": "composed real time + live view, no client", "kind": "live", "client": False}]
    runs += [{"label": f"{m} sim time", "kind": "sim", "mode": m} for m in modes]
    return runs


def _one(spec: dict, work: Path, duration_s: float, sim_duration_s: float, rt: dict | None) -> dict:
    folder = work / spec["label"].replace(" ", "_").replace(":", "").replace(",", "").replace("+", "with")
    if spec["kind"] == "floor":
        return floor_run(duration_s, folder, rt)
    if spec["kind"] == "sim":
        return simtime_run(sim_duration_s, folder, spec["mode"] == "composed")
    if spec["kind"] == "live":
        r = _with_live(duration_s, folder, spec["client"], rt, BENCH_SCENARIO)
        return {**r, "time": "live", "mode": "composed", "with_client": spec["client"]}
    return realtime_run(duration_s, folder, spec["mode"] == "composed", hog=spec.get("hog", False), rt=rt,
                        bag=spec.get("bag", False), in_process=spec.get("in_process", True))


def _said(r: dict) -> str:
    if r["time"] == "floor":
        return (f"misses {r.get('deadline_miss_fraction')}, p99 {r.get('period_p99_ms')} ms, "
                f"cpu {r.get('cpu_cores')}, exit {r['exit_code']}")
    if r["time"] == "sim":
        return f"{r['realtime_factor']}x real time, exit {r['exit_code']}"
    if r["time"] == "live":
        return (f"live view {r['live_view_cpu_cores']:.3f} cores, misses {r['worst_fast_miss_fraction']}, "
                f"exit {r['exit_code']}")
    return (f"cpu {r['total_cpu_cores']:.2f} cores (container {r['container_cpu_cores']}), p99 "
            f"{r['worst_fast_period_p99_ms']} ms, misses {r['worst_fast_miss_fraction']}, latency p50/p99 "
            f"{r['latency']['command_to_torque_p50_ms']}/{r['latency']['command_to_torque_p99_ms']} ms, "
            f"exit {r['exit_code']}")


def ratio(a, b):
    """a / b for figures that may be 0 or missing: 0 / 0 is 1 (as good as the reference), x / 0 has none."""
    if a is None or b is None:
        return None
    if b == 0:
        return 1.0 if a == 0 else None
    return a / b


def _ratios(runs: list, floor: dict) -> None:
    """Each real-time run's misses and p99 as a ratio to the floor's (None where the floor has none)."""
    fm, fp = floor.get("deadline_miss_fraction"), floor.get("period_p99_ms")
    for r in runs:
        if r["time"] != "real":
            continue
        m, p = r["worst_fast_miss_fraction"], r["worst_fast_period_p99_ms"]
        r["miss_ratio_to_floor"] = ratio(m, fm)
        r["p99_ratio_to_floor"] = ratio(p, fp)


def verdict(runs: list, floor: dict) -> dict:
    """Each issue-17 target with the figure it is judged on and whether it was met."""
    def find(**kw):
        return next((r for r in runs if all(r.get(k) == v for k, v in kw.items())), None)

    comp = find(time="real", mode="composed", cpu_hog=None, bag=False, in_process_delivery=True)
    hog = next((r for r in runs if r["time"] == "real" and r.get("mode") == "composed" and r.get("cpu_hog")), None)
    bag = find(time="real", mode="composed", bag=True)
    sim = find(time="sim", mode="composed")
    out = {}
    if comp:
        lat = comp["latency"]
        out["container_cpu_cores"] = (comp["container_cpu_cores"], TARGETS["container_cpu_cores_max"])
        out["miss_fraction"] = (comp["worst_fast_miss_fraction"], TARGETS["miss_fraction_max"])
        out["miss_ratio_to_floor"] = (comp.get("miss_ratio_to_floor"), TARGETS["miss_ratio_to_floor_max"])
        out["period_p99_ms"] = (comp["worst_fast_period_p99_ms"], TARGETS["period_p99_ms_max"])
        out["latency_p99_ms"] = (lat["command_to_torque_p99_ms"], TARGETS["latency_p99_ms_max"])
        out["model_time_skipped_s"] = (max(comp["model_time_skipped_s"].values(), default=None),
                                       TARGETS["model_time_skipped_s"])
    if hog:
        out["hog_miss_fraction"] = (hog["worst_fast_miss_fraction"], TARGETS["hog_miss_fraction_max"])
    if bag:
        out["bag_miss_fraction"] = (bag["worst_fast_miss_fraction"], TARGETS["bag_miss_fraction_max"])
    judged = {k: {"figure": v, "target_max": t, "met": v is not None and v <= t} for k, (v, t) in out.items()}
    if comp:
        p50 = comp["latency"]["command_to_torque_p50_ms"]
        judged["latency_p50_ms"] = {"figure": p50, "target_min": 0.0, "met": p50 is not None and p50 >= 0.0}
    for r in runs:
        if r["time"] == "live" and comp:
            key = "live_view_one_client" if r["with_client"] else "live_view_no_client"
            limit = 0.1 if r["with_client"] else 0.02
            cpu = r["live_view_cpu_cores"]
            judged[f"{key}_cpu_cores"] = {"figure": cpu, "target_max": limit, "met": cpu is not None and cpu <= limit}
            base, m = comp["worst_fast_miss_fraction"], r["worst_fast_miss_fraction"]
            q = ratio(m, base)
            judged[f"{key}_miss_ratio"] = {"figure": q, "target_max": 1.2, "met": q is not None and q <= 1.2}
    if sim:
        f = sim["realtime_factor"]
        judged["simtime_realtime_factor"] = {"figure": f, "target_min": TARGETS["simtime_realtime_factor_min"],
                                             "met": f is not None and f >= TARGETS["simtime_realtime_factor_min"]}
    return judged


def run_bench(out_path: Path, *, duration_s: float = 60.0, sim_duration_s: float = 60.0, rt: dict | None = None,
              say=print, modes: tuple = ("separate", "composed"), hog: bool = True, bag: bool = True,
              dds_only: bool = True, live: bool = True) -> dict:
    """The floor, then every run of plan(); one JSON with the per-run figures, ratios and targets."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    # the runs' folders (summaries, logs) go to a temporary folder, not beside the JSON (often in the repo)
    work = Path(tempfile.mkdtemp(prefix="intarder_bench_graph_"))
    say(f"[bench graph] runs in {work}", flush=True)
    runs = []
    specs = plan(modes, hog, bag, dds_only, live)
    for i, spec in enumerate(specs, 1):
        say(f"[bench graph] {i}/{len(specs)}: {spec['label']} ...", flush=True)
        r = _one(spec, work, duration_s, sim_duration_s, rt)
        r["label"] = spec["label"]
        say(f"[bench graph]   {_said(r)}", flush=True)
        runs.append(r)
    floor = runs[0]
    _ratios(runs, floor)
    result = {
        "benchmark": "intarder bench graph",
        "date": time.strftime("%Y-%m-%d"),
        "scenario": BENCH_SCENARIO,
        "floor": floor,
        "runs": runs,
        "targets": verdict(runs, floor),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
                    "executor": os.environ.get("INTARDER_EXECUTOR", "events"), "rt_requested": rt or {},
                    "load_average_at_end": os.getloadavg() if hasattr(os, "getloadavg") else None},
        "model_nodes": list(MODEL_NODES),
    }
    write_bench_json(result, out_path)
    return result
