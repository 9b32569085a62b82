"""`intarder bench graph`: the node graph's timing and CPU, written as JSON.

Side by side in one run, on the same scenario and span (default 60 s of
bench_descent_60s, whose checks hold over those 60 s): real time with the
nodes one per process and composed in one process, the same two with a CPU
hog (a busy process pinned to the last core), then both in sim time. During
each real-time run this process listens to /diagnostics (1 Hz, negligible
cost) and reads each process's CPU time from /proc (a container's is that of
all its nodes; each node also reports the CPU of its own model steps). The
nodes measure themselves: period p50/p99/max (of the pacer's timer, of a
follower's trigger) and deadline misses (period > 2 ms) over the last 30 s,
model time skipped, and the age of each input when used. The controller-
command-to-torque-seen-by-the-vehicle latency is the age of /retarder/command
at the retarder plus the age of /retarder/joint_states at the vehicle (p50 and
p99 added: an upper bound for p99). The sim-time runs give the lockstep's
realtime factor.
"""
from __future__ import annotations

import json
import os
import platform
import tempfile
import threading
import time
from pathlib import Path

from .base import CATCHUP_KEY, SKIPPED_KEY
from .graph import MODEL_NODES, run_graph

CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK_TCK
    except (OSError, IndexError, ValueError):
        return None


class _DiagListener:
    """Keeps the newest /diagnostics status per node (own rclpy context, own thread)."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("bench_diag_listener", context=self.ctx)
        self.latest: dict[str, dict] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._cb, 50)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _cb(self, msg):
        for st in msg.status:
            name = st.name.split(": ", 1)[-1]
            self.latest[name] = {kv.key: kv.value for kv in st.values}

    def _spin(self):
        while not self.stop and self.ctx.ok():
            self.executor.spin_once(timeout_sec=0.1)

    def close(self):
        self.stop = True
        self.thread.join(timeout=2.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()


def _f(d: dict, key: str):
    try:
        return float(d[key])
    except (KeyError, ValueError):
        return None


BENCH_SCENARIO = "bench_descent_60s"  # its expect checks hold over the benched span: a bad run exits 1
FAST_NODES = ("retarder_plant", "vehicle_dynamics", "bremsomatic_controller")


class _Hog:
    """A busy process pinned to one core (the last), for the 'loaded bench' figures."""

    def __init__(self):
        import subprocess
        import sys

        cpu = max(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
        code = ("import os\n"
                + (f"os.sched_setaffinity(0, {{{cpu}}})\n" if cpu is not None else "")
                + "while True:\n    pass\n")
        self.cpu = cpu
        self.p = subprocess.Popen([sys.executable, "-c", code])

    def stop(self):
        self.p.kill()
        self.p.wait(timeout=5)


class _CpuSampler:
    """Each process's CPU time from /proc, sampled every 0.5 s in a thread: cores used over the run."""

    def __init__(self):
        self.procs: dict[str, int] = {}
        self.hosted: dict[str, tuple] = {}
        self.first: dict[str, tuple[float, float]] = {}
        self.last: dict[str, tuple[float, float]] = {}
        self.on = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def started(self, g) -> None:  # run_graph's on_started
        for p in g.procs:
            self.procs[p.name] = p.popen.pid
            self.hosted[p.name] = p.nodes

    def _run(self) -> None:
        while self.on:
            for name, pid in list(self.procs.items()):
                c = _cpu_s(pid)
                if c is not None:
                    now = time.monotonic()
                    self.first.setdefault(name, (now, c))
                    self.last[name] = (now, c)
            time.sleep(0.5)

    def stop(self) -> dict:
        self.on = False
        self.thread.join(timeout=2.0)
        out = {}
        for name in self.procs:
            a, b = self.first.get(name), self.last.get(name)
            cpu = (b[1] - a[1]) / (b[0] - a[0]) if a and b and b[0] > a[0] else None
            out[name] = {"cpu_cores": cpu, "nodes": list(self.hosted.get(name) or (name,))}
        return out


def _node_figures(diag: dict, processes: dict) -> dict:
    """Per node, from its newest /diagnostics: timing, misses, skipped and stale time, what it was granted."""
    nodes = {}
    for name, d in diag.items():
        ticks = _f(d, "ticks")
        misses = _f(d, "deadline misses")
        proc = next((p for p, v in processes.items() if name in v["nodes"]), None)
        nodes[name] = {
            "process": proc,
            "process_cpu_cores": processes[proc]["cpu_cores"] if proc else None,
            "cpu_in_steps_cores": _f(d, "cpu in steps [cores]"),
            "pacing": d.get("pacing"),
            "achieved_rate_hz": _f(d, "achieved rate [Hz]"),
            "period_p50_ms": _f(d, "period p50 [ms]"),
            "period_p99_ms": _f(d, "period p99 [ms]"),
            "period_max_ms": _f(d, "period max [ms]"),
            "deadline_misses": misses,
            "deadline_miss_fraction": (misses / ticks) if (misses is not None and ticks) else None,
            "model_time_skipped_s": _f(d, SKIPPED_KEY),
            "catchup_ticks": _f(d, CATCHUP_KEY),
            "rt_granted": {k: v for k, v in d.items() if k.startswith("rt ")},
        }
    return nodes


def _latency(diag: dict) -> dict:
    r, v = diag.get("retarder_plant", {}), diag.get("vehicle_dynamics", {})
    lat = {}
    for q in ("p50", "p99"):
        a = _f(r, f"input age /retarder/command {q} [ms]")
        b = _f(v, f"input age /retarder/joint_states {q} [ms]")
        lat[f"command_to_torque_{q}_ms"] = (a + b) if a is not None and b is not None else None
    return lat


def realtime_run(duration_s: float, out_dir: Path, compose: bool, hog: bool = False, rt: dict | None = None,
                 scenario: str = BENCH_SCENARIO) -> dict:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    listener = _DiagListener()
    cpu = _CpuSampler()
    load = _Hog() if hog else None
    try:
        code = run_graph(scenario, out_dir, sim_time=False, duration_s=duration_s, on_started=cpu.started,
                         quiet=True, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "42")), compose=compose, rt=rt)
    finally:
        if load is not None:
            load.stop()
        processes = cpu.stop()
        diag = dict(listener.latest)
        listener.close()
    nodes = _node_figures(diag, processes)
    fast = [nodes[n] for n in FAST_NODES if n in nodes]

    def worst(key):
        return max((n[key] or 0.0) for n in fast) if fast else None

    return {
        "mode": "composed" if compose else "separate",
        "time": "real",
        "cpu_hog": {"cpu": load.cpu} if load is not None else None,
        "exit_code": code,
        "duration_s": duration_s,
        "processes": processes,
        "nodes": nodes,
        "total_cpu_cores": sum(p["cpu_cores"] or 0.0 for p in processes.values()),
        "worst_fast_period_p50_ms": worst("period_p50_ms"),
        "worst_fast_period_p99_ms": worst("period_p99_ms"),
        "worst_fast_period_max_ms": worst("period_max_ms"),
        "worst_fast_miss_fraction": worst("deadline_miss_fraction"),
        "model_time_skipped_s": {n: k["model_time_skipped_s"]
                                 for n, k in (_summary(out_dir).get("real_time") or {}).items()},
        "latency": _latency(diag),
    }


def _summary(out_dir: Path) -> dict:
    f = Path(out_dir) / "summary.json"
    return json.loads(f.read_text()) if f.exists() else {}


def simtime_run(duration_s: float, out_dir: Path, compose: bool, scenario: str = BENCH_SCENARIO) -> dict:
    code = run_graph(scenario, out_dir, sim_time=True, duration_s=duration_s, quiet=True, compose=compose)
    s = _summary(out_dir)
    return {"mode": "composed" if compose else "separate", "time": "sim", "exit_code": code,
            "sim_time_s": s.get("sim_time_s"), "wall_time_s": s.get("wall_time_s"),
            "realtime_factor": s.get("realtime_factor")}


def run_bench(out_path: Path, duration_s: float = 60.0, sim_duration_s: float = 60.0, rt: dict | None = None,
              say=print, modes: tuple = ("separate", "composed"), hog: bool = True) -> dict:
    """Separate and composed real time on the same scenario and span, then both with a CPU hog,
    then both in sim time; one JSON with the per-mode figures."""
    # the runs' folders (summaries, logs) go to a temporary folder, not beside the JSON (often in the repo)
    work = Path(tempfile.mkdtemp(prefix="intarder_bench_graph_"))
    say(f"[bench graph] runs in {work}", flush=True)
    runs = []
    plan = [("real", m, False) for m in modes] + ([("real", m, True) for m in modes] if hog else []) \
        + [("sim", m, False) for m in modes]
    for i, (kind, mode, with_hog) in enumerate(plan, 1):
        label = f"{mode} {kind} time" + (" + CPU hog" if with_hog else "")
        say(f"[bench graph] {i}/{len(plan)}: {label} ...", flush=True)
        folder = f"{kind}_{mode}" + ("_hog" if with_hog else "")
        if kind == "real":
            r = realtime_run(duration_s, work / folder, mode == "composed", hog=with_hog, rt=rt)
            say(f"[bench graph]   cpu {r['total_cpu_cores']:.2f} cores, p99 {r['worst_fast_period_p99_ms']} ms, "
                f"misses {r['worst_fast_miss_fraction']}, latency p99 {r['latency']['command_to_torque_p99_ms']} ms, "
                f"exit {r['exit_code']}", flush=True)
        else:
            r = simtime_run(sim_duration_s, work / folder, mode == "composed")
            say(f"[bench graph]   {r['realtime_factor']}x real time, exit {r['exit_code']}", flush=True)
        r["label"] = label
        runs.append(r)
    result = {
        "benchmark": "intarder bench graph",
        "date": time.strftime("%Y-%m-%d"),
        "scenario": BENCH_SCENARIO,
        "runs": runs,
        "targets": {"composed": {"total_cpu_cores_max": 0.8, "deadline_miss_fraction_max": 0.001,
                                 "period_p99_ms_max": 1.5, "latency_p99_ms_max": 3.0, "model_time_skipped_s": 0.0,
                                 "with_cpu_hog_deadline_miss_fraction_max": 0.01,
                                 "simtime_realtime_factor_min": 3.0}},
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
                    "executor": os.environ.get("INTARDER_EXECUTOR", "events"), "rt_requested": rt or {}},
        "model_nodes": list(MODEL_NODES),
    }
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    Path(out_path).write_text(json.dumps(result, indent=2) + "\n")
    return result
