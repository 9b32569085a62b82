"""`intarder bench graph`: the node graph's timing and CPU against the platform's floor, as JSON.

The sitting: every configuration below runs once a round, in this order, and the rounds repeat
(`--repeats N`, default 3: A, B, C, ..., then A, B, C again), so a slow minute of the shared host
spreads over the configurations instead of landing on one. Each figure is the median of the N runs
with its [min, max] and the N values (figures.py); the JSON keeps every run. The configurations
(`--only KEY ...` or the `--no-*` flags select them), on the same scenario and span (default 60 s of
bench_descent_60s, whose checks hold over those 60 s):
- floor-timer, floor-thread: the floors of the same sitting (floor_probe.py, each a process of its
  own, no work): a bare 1 kHz rclpy timer on the graph's executor and spin loop, and a bare Python
  thread sleeping to absolute deadlines with the container cycle's sleeper; misses, p99 and CPU;
- separate, composed: real time, one process per node and the model nodes composed in one process;
  composed-rt: composed with `--rt-priority 80 --lock-memory`; dds-only: composed with every message
  through DDS; separate-hog, composed-hog: with a CPU hog (a busy process on a CPU the loop does not use
  when `--cpus` is given, else the last one); composed-hog-rt: the hog with `--rt-priority 80`; bag:
  composed with a bag of every topic (every process's CPU); live-client, live-none: composed with the
  live view (live.py) and one client, then none (its CPU, and the misses against `composed`); can:
  composed with the CAN gateway (`--can virtual`, both bus roles in the container, its frames in a
  --can-log file: ETC1 and EEC1 cycle p50/p99/max, runs.can_cycles);
- sim-separate, sim-composed: sim time; the speed over the whole run (model s / wall s from the
  harness's first slot, summary.json) and in the steady state (runs.steady_speed: model time over wall
  time from 20 % to 90 % of the run, from the harness's progress lines; this process adds nothing to
  the run, where a /clock subscriber of its own would take a share of the 2 cores it measures).
The sitting's real-time settings (`--rt-priority`, `--cpus`, `--lock-memory`) apply to the floors and
every real-time run (the two rt configurations set their own over them; sim time takes none). During each real-time run this process
listens to /diagnostics (1 Hz) and reads each process's CPU time from /proc every 0.5 s: its cores
over the run (start-up included, the figure the targets are judged on, as before) and in the steady
state (`..._steady`: from 20 % to 90 % of the samples' span, runs.steady_rate). The nodes measure
themselves: period p50/p99/max and deadline misses (period over 2 ms) over the last 30 s, model time
skipped, the command -> torque latency (the retarder, from the controller's publish of a new command
to its own publish of the first torque computed from it; in-process exact, from another process from
the command's arrival), and where the container's loop (its cycle thread) spends its time (the cost
split, runtime/cost_split.py: model steps, input checks, in-process hand-over, DDS publishing for
outside subscribers, sleeping and waking, the rest). Misses and p99 are also given as a ratio to
the rclpy-timer floor of the same round (none when `--only` leaves floor-timer out). The targets
(figures.TARGETS) are judged on the medians.
"""
from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

from ...benchjson import write_bench_json
from ..plan import MODEL_NODES
from .figures import floor_ratios, gather, judge

RT_80 = {"rt_priority": 80, "lock_memory": True}  # the rt configuration: `--rt-priority 80 --lock-memory`
CONFIGS = (  # (key, label, run): in round order
    ("floor-timer", "floor: bare rclpy 1 kHz timer", {"kind": "floor", "loop": "timer"}),
    ("floor-thread", "floor: bare Python thread sleeping to absolute deadlines", {"kind": "floor", "loop": "thread"}),
    ("separate", "separate real time", {"kind": "real", "mode": "separate"}),
    ("composed", "composed real time", {"kind": "real", "mode": "composed"}),
    ("composed-rt", "composed real time, --rt-priority 80 --lock-memory", {"kind": "real", "mode": "composed",
                                                                          "rt": RT_80}),
    ("dds-only", "composed real time, every message through DDS", {"kind": "real", "mode": "composed",
                                                                  "in_process": False}),
    ("separate-hog", "separate real time + CPU hog", {"kind": "real", "mode": "separate", "hog": True}),
    ("composed-hog", "composed real time + CPU hog", {"kind": "real", "mode": "composed", "hog": True}),
    ("composed-hog-rt", "composed real time + CPU hog, --rt-priority 80", {"kind": "real", "mode": "composed",
                                                                          "hog": True, "rt": {"rt_priority": 80}}),
    ("bag", "composed real time + bag of every topic", {"kind": "real", "mode": "composed", "bag": True}),
    ("live-client", "composed real time + live view, one client", {"kind": "live", "client": True}),
    ("live-none", "composed real time + live view, no client", {"kind": "live", "client": False}),
    ("can", "composed real time + CAN gateway (--can virtual)", {"kind": "real", "mode": "composed", "can": "virtual"}),
    ("sim-separate", "separate sim time", {"kind": "sim", "mode": "separate"}),
    ("sim-composed", "composed sim time", {"kind": "sim", "mode": "composed"}),
)
KEYS = tuple(k for k, _, _ in CONFIGS)


def _left_out(key: str, spec: dict, modes, keep: dict) -> bool:
    """Whether the flags leave a configuration out (keep: which kinds of run to keep, by flag)."""
    if spec["kind"] == "floor":
        return False
    mode = spec.get("mode", "composed")  # the live view runs beside a composed graph
    return (mode not in modes or (spec.get("hog") and not keep["hog"]) or (spec.get("bag") and not keep["bag"])
            or (key == "dds-only" and not keep["dds_only"]) or (spec["kind"] == "live" and not keep["live"])
            or ("rt" in spec and not keep["rt_runs"]) or (spec.get("can") and not keep["can"]))


def plan(modes=("separate", "composed"), hog: bool = True, bag: bool = True, dds_only: bool = True,
         live: bool = True, rt_runs: bool = True, can: bool = True, only=None) -> list[dict]:
    """One round's runs, in order: `only` (keys of CONFIGS) exactly those, else all but what the flags leave out."""
    if only:
        bad = [k for k in only if k not in KEYS]
        if bad:
            raise ValueError(f"--only {bad[0]}: not a configuration; valid: {', '.join(KEYS)}")
    keep = {"hog": hog, "bag": bag, "dds_only": dds_only, "live": live, "rt_runs": rt_runs, "can": can}
    return [{"key": k, "label": label, **spec} for k, label, spec in CONFIGS
            if (k in only if only else not _left_out(k, spec, modes, keep))]


def rounds(specs: list[dict], repeats: int) -> list[tuple[int, dict]]:
    """(round, spec) in the order they run: each round every spec once, in plan order."""
    return [(i, s) for i in range(1, repeats + 1) for s in specs]


def _one(spec: dict, folder: Path, duration_s: float, sim_duration_s: float, rt: dict | None) -> dict:
    from .live import _with_live  # rclpy and the live view: not at the start of every `intarder` command
    from .runs import BENCH_SCENARIO, floor_run, realtime_run, simtime_run

    rt = {**(rt or {}), **spec.get("rt", {})} or None
    if spec["kind"] == "floor":
        return floor_run(duration_s, folder, rt, loop=spec["loop"])
    if spec["kind"] == "sim":
        return simtime_run(sim_duration_s, folder, spec["mode"] == "composed")
    if spec["kind"] == "live":
        r = _with_live(duration_s, folder, spec["client"], rt, BENCH_SCENARIO)
        return {**r, "time": "live", "mode": "composed", "with_client": spec["client"]}
    return realtime_run(duration_s, folder, spec["mode"] == "composed", hog=spec.get("hog", False), rt=rt,
                        bag=spec.get("bag", False), in_process=spec.get("in_process", True), can=spec.get("can"))


def _g(x, percent: bool = False) -> str:
    """A figure for a progress line: 3 significant digits (a fraction as %), or None."""
    return "None" if x is None else (f"{100 * x:.3g} %" if percent else f"{x:.3g}")


def said(r: dict) -> str:
    """What a run measured, in one line (the progress on stderr)."""
    end = f"exit {r['exit_code']}"
    if r["time"] == "floor":
        return (f"misses {_g(r.get('deadline_miss_fraction'), True)}, p99 {_g(r.get('period_p99_ms'))} ms, "
                f"cpu {_g(r.get('cpu_cores'))}, {end}")
    if r["time"] == "sim":
        return f"{_g(r['realtime_factor'])}x real time (steady state {_g(r['steady_realtime_factor'])}x), {end}"
    misses = _g(r["worst_fast_miss_fraction"], True)
    if r["time"] == "live":
        return f"live view {_g(r['live_view_cpu_cores'])} cores, misses {misses}, {end}"
    lat = r["latency"]
    cycles = "".join(f", {m} cycle p99 {_g(c['cycle_p99_ms'])} ms" for m, c in (r.get("can_cycles") or {}).items())
    return (f"cpu {r['total_cpu_cores']:.2f} cores (container {_g(r['container_cpu_cores'])}), p99 "
            f"{_g(r['worst_fast_period_p99_ms'])} ms, misses {misses}, latency p50/p99 "
            f"{_g(lat['command_to_torque_p50_ms'])}/{_g(lat['command_to_torque_p99_ms'])} ms{cycles}, {end}")


def check_options(duration_s: float, sim_duration_s: float, repeats: int) -> None:
    """ValueError naming the bad option and its valid range."""
    for name, v, lo, hi, unit in (("--duration", duration_s, 1.0, 3600.0, " [s]"),
                                  ("--sim-duration", sim_duration_s, 1.0, 3600.0, " [s]"),
                                  ("--repeats", repeats, 1, 100, " (rounds)")):
        if not lo <= v <= hi:
            raise ValueError(f"{name} {v:g}: valid {lo:g} .. {hi:g}{unit}")


def run_bench(out_path: Path, *, duration_s: float = 60.0, sim_duration_s: float = 60.0, rt: dict | None = None,
              say=print, repeats: int = 3, specs: list[dict] | None = None, work: Path | None = None) -> dict:
    """Every run of `specs` (plan(); None: all) `repeats` times round-robin; one JSON with every run,
    each configuration's figures (median, range, values) and the targets judged on the medians.
    The options as check_options passed them (the CLI checks them first); work: the runs' folders
    (None: a new temporary folder)."""
    specs = plan() if specs is None else specs
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    # the runs' folders (summaries, logs) go to a temporary folder, not beside the JSON (often in the repo)
    work = Path(work) if work is not None else Path(tempfile.mkdtemp(prefix="intarder_bench_graph_"))
    say(f"[bench graph] runs in {work}", flush=True)
    order = rounds(specs, repeats)
    runs = []
    for i, (rnd, spec) in enumerate(order, 1):
        say(f"[bench graph] run {i}/{len(order)} (round {rnd}/{repeats}): {spec['label']} ...", flush=True)
        r = _one(spec, work / f"r{rnd}_{spec['key']}", duration_s, sim_duration_s, rt)
        r.update(config=spec["key"], label=spec["label"], round=rnd)
        say(f"[bench graph]   run {i}/{len(order)} {spec['key']}: {said(r)}", flush=True)
        runs.append(r)
    result = summarise(runs, specs, repeats)
    result.update(duration_s=duration_s, sim_duration_s=sim_duration_s, machine=_machine(rt))
    write_bench_json(result, out_path)
    return result


def summarise(runs: list[dict], specs: list[dict], repeats: int) -> dict:
    """The JSON of a sitting from its runs: ratios to the floor, figures per configuration, targets."""
    from .runs import BENCH_SCENARIO

    floor_ratios(runs)
    figures = {s["key"]: gather([r for r in runs if r["config"] == s["key"]]) for s in specs}
    return {
        "benchmark": "intarder bench graph",
        "date": time.strftime("%Y-%m-%d"),
        "scenario": BENCH_SCENARIO,
        "repeats": repeats,
        "configurations": {s["key"]: {"label": s["label"], "figures": figures[s["key"]],
                                      "exit_codes": [r["exit_code"] for r in runs if r["config"] == s["key"]]}
                           for s in specs},
        "targets": judge(figures),
        "runs": runs,
        "model_nodes": list(MODEL_NODES),
    }


def _machine(rt: dict | None) -> dict:
    return {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
            "executor": os.environ.get("INTARDER_EXECUTOR", "events"), "rt_requested": rt or {},
            "load_average_at_end": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}
