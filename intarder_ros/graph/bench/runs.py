"""The runs `intarder bench graph` is made of, each measured alone: a floor (floor_probe.py: a bare
1 kHz rclpy timer or a bare thread sleeping to absolute deadlines), a real-time graph run (CPU from
/proc, the nodes' own timing from /diagnostics, optionally with a CPU hog, a bag or the CAN gateway,
whose frames' cycles come from its --can-log file: can_cycles) and a sim-time run (its real-time
factor over the whole run and in the steady state: steady_speed). plan.py plans them, figures.py
gathers the rounds and judges the figures; live.py adds the live view to a real-time run.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

from ...procfs import cpu_s
from ...runtime import realtime_settings
from ...runtime.loop_node import CATCHUP_KEY, LATENCY_KEY, SKIPPED_KEY
from ..plan import GraphOptions
from ..processes import free_domain, ros_env
from ..supervisor import run_graph

BENCH_SCENARIO = "bench_descent_60s"  # its expect checks hold over the benched span: a bad run exits 1
FAST_NODES = ("retarder_plant", "vehicle_dynamics", "bremsomatic_controller")
COST_KEYS = ("model steps", "input parsing and checks", "in-process delivery",
             "DDS publishing for outside subscribers", "sleeping and waking", "the rest")
CAN_CYCLE_MESSAGES = ("ETC1", "EEC1")  # the plant's frames the gateway target names (issue 31)
CAN_SKIP_S = 2.0  # [s] of frames after the first left out of the cycles: address claims, start-up
STEADY_SPAN = (0.2, 0.9)  # a run's steady state: from 20 % to 90 % of its model time (sim time), of its CPU samples' span
_PROGRESS = re.compile(r"progress: t = ([0-9.]+) / ([0-9.]+) s \(([0-9]+) %, ([0-9.]+)x real time\)")


def _cpu_s(pid: int) -> float | None:
    try:
        return cpu_s(pid)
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
        self.first: dict[str, dict] = {}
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
            self.first.setdefault(name, self.latest[name])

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
    except (KeyError, ValueError, TypeError):
        return None


def hog_cpu(rt: dict | None) -> int | None:
    """Where the hog runs: a CPU the loop does not use when --cpus is given (a bench PC's isolated
    core), else the last one (the loop may run anywhere)."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    if rt and rt.get("cpus"):
        free = [c for c in cpus if c not in realtime_settings.parse_cpus(rt["cpus"])]
        return free[-1] if free else None
    return cpus[-1]


class _Hog:
    """A busy process pinned to one core, for the 'loaded bench' figures."""

    def __init__(self, cpu: int | None):
        code = ("import os\n" + (f"os.sched_setaffinity(0, {{{cpu}}})\n" if cpu is not None else "")
                + "while True:\n    pass\n")
        self.cpu = cpu
        self.p = subprocess.Popen([sys.executable, "-c", code])

    def stop(self):
        self.p.kill()
        self.p.wait(timeout=5)


class _CpuSampler:
    """Each process's CPU time from /proc, sampled every 0.5 s in a thread: cores used over the run
    (from the processes' start to their end) and in its steady state (steady_rate)."""

    def __init__(self):
        self.procs: dict[str, int] = {}
        self.hosted: dict[str, tuple] = {}
        self.samples: dict[str, list[tuple[float, float]]] = {}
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
                    self.samples.setdefault(name, []).append((time.monotonic(), c))
            time.sleep(0.5)

    def stop(self) -> dict:
        self.on = False
        self.thread.join(timeout=2.0)
        out = {}
        for name in self.procs:
            s = self.samples.get(name, [])
            out[name] = {"cpu_cores": steady_rate(s, (0.0, 1.0)), "cpu_cores_steady": steady_rate(s),
                         "nodes": list(self.hosted.get(name) or (name,))}
        return out


def steady_rate(samples: list[tuple[float, float]], span: tuple[float, float] = STEADY_SPAN) -> float | None:
    """d value / d t between the first sample at or after span[0] of the samples' time span and the last
    at or before span[1] (samples: (t, value), in time order); None without two such samples."""
    if len(samples) < 2:
        return None
    t0, t1 = samples[0][0], samples[-1][0]
    lo, hi = t0 + span[0] * (t1 - t0), t0 + span[1] * (t1 - t0)
    inside = [x for x in samples if lo - 1e-9 <= x[0] <= hi + 1e-9]
    if len(inside) < 2 or inside[-1][0] <= inside[0][0]:
        return None
    return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])


def _node_figures(diag: dict, first: dict, processes: dict) -> dict:
    """Per node, from its newest /diagnostics: timing, misses, skipped time, latency, costs, what it was granted."""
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
            "in_process_delivery": d.get("in-process delivery"),
            "achieved_rate_hz": _f(d, "achieved rate [Hz]"),
            "period_p50_ms": _f(d, "period p50 [ms]"),
            "period_p99_ms": _f(d, "period p99 [ms]"),
            "period_max_ms": _f(d, "period max [ms]"),
            "deadline_misses": misses,
            "deadline_miss_fraction": (misses / ticks) if (misses is not None and ticks) else None,
            "model_time_skipped_s": _f(d, SKIPPED_KEY),
            "catchup_ticks": _f(d, CATCHUP_KEY),
            "latency_p50_ms": _f(d, f"{LATENCY_KEY} p50 [ms]"),
            "latency_p99_ms": _f(d, f"{LATENCY_KEY} p99 [ms]"),
            "latency_max_ms": _f(d, f"{LATENCY_KEY} max [ms]"),
            "costs_cores": {k: _f(d, f"cost {k} [cores]") for k in COST_KEYS},
            "loop_thread_cores": _f(d, "cpu loop thread [cores]"),
            "allocated_blocks": {"first": _f(first.get(name, {}), "allocated blocks"), "last": _f(d, "allocated blocks")},
            "rt_granted": {k: v for k, v in d.items() if k.startswith("rt ")},
            "steps": _f(d, "steps"),
            "fmu_dostep_ms": {k: _f(d, f"fmu doStep {k} [ms]") for k in ("p50", "p99", "max")} if "fmu" in d else None,
        }
    return nodes


def _worst(nodes: dict, key: str):
    vals = [nodes[n][key] for n in FAST_NODES if n in nodes and nodes[n][key] is not None]
    return max(vals) if vals else None


def floor_run(duration_s: float, out_dir: Path, rt: dict | None = None, loop: str = "timer") -> dict:
    """A bare 1 kHz floor (floor_probe.py; loop: "timer", the rclpy timer, or "thread", a thread sleeping
    to absolute deadlines) in a process of its own, with the graph's real-time settings."""
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / "floor.json"
    env = {**ros_env(), **realtime_settings.env_for(**(rt or {}))}
    cmd = [sys.executable, "-m", "intarder_ros.graph.bench.floor_probe", "--ros-args", "-p", f"duration_s:={float(duration_s)}",
           "-p", f"output:={out}", "-p", f"loop:={loop}"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=duration_s + 120)
    if r.returncode != 0 or not out.exists():
        return {"time": "floor", "loop": loop, "exit_code": r.returncode, "error": (r.stdout + r.stderr)[-2000:]}
    return {"time": "floor", "exit_code": 0, **json.loads(out.read_text())}


def realtime_run(duration_s: float, out_dir: Path, compose: bool, hog: bool = False, rt: dict | None = None,
                 scenario: str = BENCH_SCENARIO, bag: bool = False, in_process: bool = True, *,
                 fmu: dict | None = None, can: str | None = None) -> dict:
    """One real-time graph run; can: a CAN bus spec (the gateway in the graph, its frames logged to
    out_dir/can.log and their cycles in `can_cycles`)."""
    # one domain for the graph and this process's listener (rclpy.init reads it): without ROS_DOMAIN_ID
    # the graph went to 42 and the listener to 0, and every timing figure came out None
    dom = int(os.environ.setdefault("ROS_DOMAIN_ID", str(free_domain())))
    listener = _DiagListener()
    cpu = _CpuSampler()
    load = _Hog(hog_cpu(rt)) if hog else None
    can_log = out_dir / "can.log" if can else None
    try:
        code = run_graph(scenario, out_dir, GraphOptions(sim_time=False, duration_s=duration_s,
            on_started=cpu.started, quiet=True, domain_id=dom, compose=compose, plots=False,
            rt=rt, bag=str(out_dir / "bag") if bag else None, in_process=in_process, fmu=fmu,
            can=can, can_log=str(can_log) if can_log else None))
    finally:
        if load is not None:
            load.stop()
        processes = cpu.stop()
        diag, first = dict(listener.latest), dict(listener.first)
        listener.close()
    nodes = _node_figures(diag, first, processes)
    r = {"mode": "composed" if compose else "separate", "time": "real",
         "in_process_delivery": in_process if compose else None, "bag": bag,
         "cpu_hog": {"cpu": load.cpu} if load is not None else None, "rt_requested": rt or {},
         "can": can, "exit_code": code, "duration_s": duration_s, "processes": processes, "nodes": nodes,
         **_run_figures(nodes, processes, out_dir, compose, in_process)}
    if can_log is not None:
        r["can_cycles"] = can_cycles(can_log) if can_log.exists() else None
    return r


def _run_figures(nodes: dict, processes: dict, out_dir: Path, compose: bool, in_process: bool) -> dict:
    """A real-time run's figures: CPU, the worst 1 kHz node's timing, skipped time, latency, the cost split."""
    veh = nodes.get("vehicle_dynamics", {})
    ret = nodes.get("retarder_plant", {})
    return {
        "total_cpu_cores": sum(p["cpu_cores"] or 0.0 for p in processes.values()),
        "container_cpu_cores": processes.get("container", {}).get("cpu_cores"),
        "total_cpu_cores_steady": sum(p["cpu_cores_steady"] or 0.0 for p in processes.values()),
        "container_cpu_cores_steady": processes.get("container", {}).get("cpu_cores_steady"),
        "worst_fast_period_p50_ms": _worst(nodes, "period_p50_ms"),
        "worst_fast_period_p99_ms": _worst(nodes, "period_p99_ms"),
        "worst_fast_period_max_ms": _worst(nodes, "period_max_ms"),
        "worst_fast_miss_fraction": _worst(nodes, "deadline_miss_fraction"),
        "model_time_skipped_s": {n: k["model_time_skipped_s"]  # the model nodes' (not the gateway's rate)
                                 for n, k in (_summary(out_dir).get("real_time") or {}).items()
                                 if "model_time_skipped_s" in k},
        "latency": {"command_to_torque_p50_ms": ret.get("latency_p50_ms"),
                    "command_to_torque_p99_ms": ret.get("latency_p99_ms"),
                    "command_to_torque_max_ms": ret.get("latency_max_ms"),
                    "basis": "in-process: publish to publish" if (compose and in_process) else
                             "another process: the command's arrival to the torque's publish (no DDS source "
                             "timestamp: this rclpy's EventsExecutor hands no message info to a callback)"},
        "cost_split_cores": veh.get("costs_cores") if compose else None,
        "loop_thread_cores": veh.get("loop_thread_cores") if compose else None,
        "allocated_blocks": veh.get("allocated_blocks"),
    }


def can_cycles(log: Path, messages=CAN_CYCLE_MESSAGES, skip_s: float = CAN_SKIP_S) -> dict:
    """The cycle [ms] p50/p99/max of each frame in `messages` (the plant sends them) from a --can-log file (read by
    can.listener.analyse with python-can's LogReader; the first skip_s [s] of frames left out), with
    the DBC's cycle (GenMsgCycleTime) and p99 / DBC cycle - 1. The one place of the bench's CAN
    cycle figures (until `intarder can stats` gives them)."""
    from ...can import listener

    out = {}
    for key, v in listener.analyse(log, skip_s=skip_s)["per_id"].items():
        name, cyc, dbc = key.split("@", 1)[0], v["cycle_ms"], v["dbc_cycle_ms"]
        if name in messages:
            out[name] = {"frames": v["frames"], "dbc_cycle_ms": dbc, "cycle_p50_ms": cyc.get("p50"),
                         "cycle_p99_ms": cyc.get("p99"), "cycle_max_ms": cyc.get("max"),
                         "p99_over_dbc": round(cyc["p99"] / dbc - 1.0, 4) if cyc and dbc else None}
    return out


def _summary(out_dir: Path) -> dict:
    f = Path(out_dir) / "summary.json"
    return json.loads(f.read_text()) if f.exists() else {}


def steady_speed(harness_log: Path, span: tuple[float, float] = STEADY_SPAN) -> float | None:
    """Model s per wall s between two points of a run after start-up: the harness's progress lines
    (every 5 % of the model time: `t = T / D s (P %, Fx real time)`, F = T / the wall time since its
    first slot) give each point's wall time T / F; from the first line at or after span[0] of the run
    to the last at or before span[1]. None without two such lines."""
    try:
        text = Path(harness_log).read_text(errors="replace")
    except OSError:
        return None
    points = [(float(t) / float(d), float(t), float(t) / float(f))
              for t, d, _p, f in _PROGRESS.findall(text) if float(f) > 0 and float(d) > 0]
    inside = [p for p in points if span[0] - 1e-9 <= p[0] <= span[1] + 1e-9]
    if len(inside) < 2 or inside[-1][2] <= inside[0][2]:
        return None
    (_, t1, w1), (_, t2, w2) = inside[0], inside[-1]
    return (t2 - t1) / (w2 - w1)


def simtime_run(duration_s: float, out_dir: Path, compose: bool, scenario: str = BENCH_SCENARIO) -> dict:
    """One sim-time run: its speed over the whole run (model s / wall s since the harness's first slot,
    as summary.json says; also with the processes' start and stop: graph_wall_s) and in the steady state."""
    t0 = time.monotonic()
    code = run_graph(scenario, out_dir, GraphOptions(sim_time=True, duration_s=duration_s, quiet=True,
        compose=compose, plots=False))
    graph_wall = time.monotonic() - t0
    s = _summary(out_dir)
    sim = s.get("sim_time_s")
    return {"mode": "composed" if compose else "separate", "time": "sim", "exit_code": code,
            "sim_time_s": sim, "wall_time_s": s.get("wall_time_s"), "realtime_factor": s.get("realtime_factor"),
            "steady_realtime_factor": steady_speed(Path(out_dir) / "logs" / "test_harness.log"),
            "steady_span": list(STEADY_SPAN), "graph_wall_s": graph_wall,
            "realtime_factor_with_process_start": sim / graph_wall if sim and graph_wall > 0 else None}
