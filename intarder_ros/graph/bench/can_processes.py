"""`intarder bench can --processes`: the plant and the ECU in separate processes on one bus,
seen from outside.

Starts `intarder can serve` (python-can-remote, 127.0.0.1, a free port), a
listener process (intarder_ros.can.listener: python-can + cantools + our
DBC, not the roles' code), `intarder ecu SCENARIO` on a ROS domain of its own
and the plant graph `intarder graph SCENARIO --can remote:... --without
bremsomatic_controller` on another, in real time, with a bag recorder of
the plant's /retarder/command, /retarder/joint_states and /controller/state.
Figures:

- `link`: the bus server alone, two raw clients in two processes: frame latency
  at our J1939 plan (both roles' periodic frames, each stamped with its send
  time) and the throughput of a burst;
- `bus`: the listener's verdict from its log (written with python-can's writer,
  read back by can.LogReader): per CAN ID cycle p50/p99/max against the planned
  period and the DBC's GenMsgCycleTime, frames outside the TX plan;
- `latency_ms`: from each HILIO frame of the I/O box that changes the valve
  current Ip (the listener's bus timestamp) to the plant's record in its bag
  (recorder receive times, the same wall clock): the plant gateway's
  /retarder/command carrying the new Ip, then the first retarder step after it
  (/retarder/joint_states: the torque of the step that used it);
- the first cutback against the in-process engine's and against the same run
  with `--can virtual` (one process), and the model time the plant skipped.
Targets are judged in `targets` (provisional figures on a shared machine).
"""
from __future__ import annotations

import json
import os
import platform
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import numpy as np

from ...benchjson import write_bench_json
from ...can import listener
from ...procfs import cpu_s

BAG_TOPICS = ("/retarder/command", "/retarder/joint_states", "/controller/state")
MATCH_WINDOW_S = 1.0  # an Ip step not in the plant's command within this long counts as not found
TARGETS = {"cutback_vs_engine_s": 1.5, "cutback_virtual_vs_processes_s": 0.5, "cycle_p99_over": 0.20,
           "cycle_max_over": 1.00, "frames_outside_plan": 0, "valve_to_torque_p99_ms": 15.0,
           "model_time_skipped_s": 0.0}


def _start(cmd: list[str], log: Path, env: dict | None = None) -> subprocess.Popen:
    fh = open(log, "w")
    p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env={**os.environ, **(env or {})},
                         start_new_session=True)
    fh.close()
    return p


def _wait_for(log: Path, text: str, proc: subprocess.Popen, timeout_s: float = 60.0) -> str:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        body = log.read_text(errors="replace") if log.exists() else ""
        for line in body.splitlines():
            if text in line:
                return line
        if proc.poll() is not None:
            raise RuntimeError(f"{proc.args[:4]} ended with {proc.returncode}: {body[-2000:]}")
        time.sleep(0.1)
    raise RuntimeError(f"no {text!r} in {log} within {timeout_s:.0f} s")


def _stop(proc: subprocess.Popen, sig=signal.SIGINT, timeout_s: float = 20.0) -> int:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
            return proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            return proc.wait()
        except ProcessLookupError:
            pass
    return proc.wait()


def serve_process(workdir: Path) -> tuple[subprocess.Popen, str]:
    """`intarder can serve --port 0` as a subprocess; (process, its ws:// URL)."""
    log = workdir / "serve.log"
    p = _start([sys.executable, "-m", "intarder_ros.can.serve", "--port", "0"], log)
    line = _wait_for(log, " at ws://", p, 30.0)
    return p, line.split(" at ", 1)[1].split()[0]


# --- the bus server alone: latency at our plan, burst throughput ---------------------------
def _link_receiver(url: str, n_max: int, duration_s: float, q) -> None:
    bus = can.Bus(interface="remote", channel=url)
    lat, end = [], time.monotonic() + duration_s
    try:
        while time.monotonic() < end and len(lat) < n_max:
            m = bus.recv(0.2)
            if m is not None and len(m.data) == 8:
                lat.append((time.time(), struct.unpack("<d", bytes(m.data))[0]))
    finally:
        q.put(lat)
        bus.shutdown()


def _link_sender(url: str, periods: list[float], duration_s: float, burst: int) -> None:
    from ...can.bus import open_remote

    bus = open_remote(url)
    end = time.monotonic() + duration_s

    def loop(i, period):
        due = time.perf_counter()
        while time.monotonic() < end:
            bus.send(can.Message(arbitration_id=0x18FF0000 | i, data=struct.pack("<d", time.time())))
            due += period
            time.sleep(max(due - time.perf_counter(), 0.0))

    threads = [threading.Thread(target=loop, args=(i, p)) for i, p in enumerate(periods)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    time.sleep(0.5)
    for _ in range(burst):
        bus.send(can.Message(arbitration_id=0x18FF00FF, data=struct.pack("<d", time.time())))
    time.sleep(1.0)
    bus.shutdown()


def link_figures(url: str, duration_s: float = 10.0, burst: int = 5000) -> dict:
    """Two clients in two processes: one sends our plan's periodic frames (stamped), then a burst."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    periods = [p["planned_ms"] / 1000.0 for p in listener.tx_plan()["periodic"].values()]
    n_plan = int(sum(duration_s / p for p in periods))
    q = ctx.Queue()
    rx = ctx.Process(target=_link_receiver, args=(url, n_plan + burst, duration_s + 20.0, q))
    rx.start()
    time.sleep(1.0)
    tx = ctx.Process(target=_link_sender, args=(url, periods, duration_s, burst))
    tx.start()
    lat = q.get(timeout=duration_s + 60.0)
    tx.join()
    rx.join()
    t = np.array(lat).reshape(-1, 2)
    plan_lat, burst_t = (t[:n_plan, 0] - t[:n_plan, 1]) * 1e3, t[n_plan:]
    span = burst_t[-1, 0] - burst_t[0, 1] if len(burst_t) > 1 else None
    return {"frames_per_s_at_plan": round(n_plan / duration_s, 1), "received": len(lat), "sent": n_plan + burst,
            "latency_at_plan_ms": listener._stats(plan_lat),
            "burst": {"frames": burst, "received": len(burst_t),
                      "frames_per_s": round(len(burst_t) / span) if span else None,
                      "note": "sent as fast as one client can: latency is queueing, the rate is the figure"}}


# --- the plant's record: bus frame -> plant command -> retarder step -------------------------
def valve_to_torque(bag_path: Path, steps: list) -> dict:
    """Latency [ms] from each Ip step on the bus (the listener's bus timestamp) to the plant's own
    wall-clock records in its bag (header stamps; the recorder's receive times lag when it falls
    behind): the gateway's /retarder/command carrying the new Ip (stamped when published), then the
    first retarder step stamped after it (/retarder/joint_states: the step that used it)."""
    from ...bags.reader import open_bag

    def stamp(msg) -> float:
        return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    cmd_t, cmd_ip, js_t = [], [], []
    with open_bag(bag_path) as bag:
        for m in bag.messages(["/retarder/command", "/retarder/joint_states"]):
            msg = bag.decode(m)
            if m.topic == "/retarder/command":
                cmd_t.append(stamp(msg))
                cmd_ip.append(float(msg.effort[0]))
            else:
                js_t.append(stamp(msg))
    order = np.argsort(cmd_t)
    cmd_t, cmd_ip, js_t = np.array(cmd_t)[order], np.array(cmd_ip)[order], np.sort(js_t)
    to_cmd, to_torque, missed, out_of_sync = [], [], 0, 0
    for t_bus, ip, prev in steps:
        i = int(np.searchsorted(cmd_t, t_bus))
        if i == 0 or i >= cmd_t.size or abs(cmd_ip[i - 1] - prev) >= 6e-4:
            out_of_sync += 1  # the plant was not following the ECU then (its silence, the run's start or end)
            continue
        end = int(np.searchsorted(cmd_t, t_bus + MATCH_WINDOW_S))
        j = next((j for j in range(i, end) if abs(cmd_ip[j] - ip) < 6e-4), None)
        k = int(np.searchsorted(js_t, cmd_t[j], side="right")) if j is not None else js_t.size
        if j is None or k >= js_t.size:
            missed += 1
            continue
        to_cmd.append((cmd_t[j] - t_bus) * 1e3)
        to_torque.append((js_t[k] - t_bus) * 1e3)
    return {"ip_steps_on_bus": len(steps), "matched": len(to_torque), "not_following": out_of_sync,
            "not_within_1s": missed, "bus_to_plant_command": listener._stats(to_cmd),
            "bus_to_torque_step": listener._stats(to_torque)}


def _skipped(summary: dict) -> dict:
    rt = summary.get("real_time") or {}
    return {n: v.get("model_time_skipped_s", 0.0) for n, v in rt.items()}


def engine_cutback(scenario: str, duration_s: float) -> float | None:
    import dataclasses

    from ...sim import engine
    from ...sim import scenario as scenario_mod

    sc = dataclasses.replace(scenario_mod.load(scenario), duration_s=duration_s)
    return engine.run(sc).summary.get("cutback_first_s")


def two_processes(work: Path, scenario: str, duration_s: float, url: str, domains: tuple[int, int],
                  say) -> dict:
    """Listener, ECU program and plant graph on the bus at `url`; the plant's summary, the listener's
    verdict and the latency, the CPU of the ECU program."""
    from ...bags.recording import recorder_command
    from ..plan import GraphOptions
    from ..supervisor import run_graph

    spec = f"remote:{url}"
    lst = _start([sys.executable, "-m", "intarder_ros.can.listener", "--can", spec, "--log", str(work / "bus.blf")],
                 work / "listener.log")
    _wait_for(work / "listener.log", "listener: recording", lst)
    ecu = _start([sys.executable, "-m", "intarder_ros.cli", "ecu", scenario, "--can", spec,
                  "--domain-id", str(domains[0])], work / "ecu.log")
    _wait_for(work / "ecu.log", "role ecu", ecu)
    say(f"[bench can] ECU program up (ROS_DOMAIN_ID={domains[0]}); plant graph for {duration_s:.0f} s")
    plant = work / "plant"
    # the plant's records for the latency, in a recorder of their own (a full --bag costs the plant CPU)
    rec = ("bag_recorder", recorder_command(work / "bag", topics=BAG_TOPICS))
    ecu_cpu0, t0 = cpu_s(ecu.pid), time.monotonic()
    try:
        code = run_graph(scenario, plant, GraphOptions(sim_time=False, without=("bremsomatic_controller",), can=spec,
            extra_nodes=[rec], duration_s=duration_s, domain_id=domains[1], compose=True, quiet=True))
        ecu_cpu = (cpu_s(ecu.pid) - ecu_cpu0) / (time.monotonic() - t0)
    finally:
        _stop(lst)
        ecu_rc = _stop(ecu)
    summary = json.loads((plant / "summary.json").read_text())
    first_state = _first_message_s(work / "bag", "/controller/state")
    bus = listener.analyse(work / "bus.blf", since=first_state)
    bus["log"] = "bus.blf"  # in the work folder
    lat = valve_to_torque(work / "bag", bus.pop("hilio_ip_steps"))
    return {"exit_code": code, "ecu_exit_code": ecu_rc, "cutback_s": summary.get("cutback_first_s"),
            "model_time_skipped_s": _skipped(summary), "can": summary.get("can"),
            "ecu_program_cpu_cores": round(ecu_cpu, 3), "bus": bus, "latency_ms": lat}


def _first_message_s(bag_path: Path, topic: str) -> float | None:
    from ...bags.reader import open_bag

    with open_bag(bag_path) as bag:
        for m in bag.messages([topic]):
            return m.timestamp_ns * 1e-9
    return None


def virtual_run(work: Path, scenario: str, duration_s: float, domain: int) -> dict:
    from ..plan import GraphOptions
    from ..supervisor import run_graph

    out = work / "virtual"
    code = run_graph(scenario, out, GraphOptions(sim_time=False, can="virtual", duration_s=duration_s,
        domain_id=domain, compose=True, quiet=True))
    s = json.loads((out / "summary.json").read_text())
    return {"exit_code": code, "cutback_s": s.get("cutback_first_s"), "model_time_skipped_s": _skipped(s)}


def judge(r: dict) -> list[dict]:
    """Each target of the issue with its measured value (None: not measured)."""
    p, v, e = r["processes"], r.get("virtual") or {}, r.get("engine_cutback_s")

    def diff(a, b):
        return None if a is None or b is None else round(a - b, 3)

    per = p["bus"]["per_id"].values()
    worst_p99 = max((x["p99_over_planned"] for x in per if x["p99_over_planned"] is not None), default=None)
    worst_max = max((x["max_over_planned"] for x in per if x["max_over_planned"] is not None), default=None)
    skipped = sum(p["model_time_skipped_s"].values())
    rows = [("first cutback, processes minus engine [s]", diff(p["cutback_s"], e), "abs <=", TARGETS["cutback_vs_engine_s"]),
            ("model time skipped by the plant [s]", skipped, "<=", TARGETS["model_time_skipped_s"]),
            ("worst cycle p99 over the planned period", worst_p99, "<=", TARGETS["cycle_p99_over"]),
            ("worst cycle max over the planned period", worst_max, "<=", TARGETS["cycle_max_over"]),
            ("frames outside the TX plan", p["bus"]["frames_outside_plan"], "<=", TARGETS["frames_outside_plan"]),
            ("valve command on the bus to plant torque p99 [ms]", p["latency_ms"]["bus_to_torque_step"].get("p99"),
             "<=", TARGETS["valve_to_torque_p99_ms"]),
            ("first cutback, virtual minus processes [s]", diff(v.get("cutback_s"), p["cutback_s"]), "abs <=",
             TARGETS["cutback_virtual_vs_processes_s"])]
    out = []
    for name, value, op, target in rows:
        met = None if value is None else (abs(value) <= target if op == "abs <=" else value <= target)
        out.append({"figure": name, "value": value, "target": f"{op} {target}", "met": met})
    return out


def run(out_path: str | Path, scenario: str = "mountain_sine", duration_s: float = 60.0, virtual: bool = True,
        say=None) -> dict:
    """The whole benchmark; writes the JSON to out_path and returns it."""
    from importlib.metadata import version

    from ..processes import free_domain

    say = say or (lambda *a: print(*a, file=sys.stderr, flush=True))
    work = Path(tempfile.mkdtemp(prefix="intarder_bench_can_processes_"))
    r = {"benchmark": "can --processes", "date": time.strftime("%Y-%m-%d"), "scenario": scenario, "duration_s": duration_s,
         "python": platform.python_version(), "python_can": can.__version__,
         "python_can_remote": version("python-can-remote"),
         "machine": {"cpus": os.cpu_count(), "loadavg_1min_at_start": round(os.getloadavg()[0], 2)}}
    say(f"[bench can] logs and the runs' folders in {work}; in-process engine")
    r["engine_cutback_s"] = engine_cutback(scenario, duration_s)
    server, url = serve_process(work)
    try:
        say(f"[bench can] bus server at {url}: link figures")
        r["link"] = link_figures(url)
        srv0, t0 = cpu_s(server.pid), time.monotonic()
        d1 = free_domain()  # each run's domains chosen just before it starts: another session may take a free one
        d2 = next(d for d in (free_domain() for _ in range(50)) if d != d1)
        r["processes"] = two_processes(work, scenario, duration_s, url, (d1, d2), say)
        r["server_cpu_cores"] = round((cpu_s(server.pid) - srv0) / (time.monotonic() - t0), 3)
    finally:
        _stop(server, signal.SIGTERM)
    if virtual:
        say("[bench can] the same run on --can virtual (one process)")
        r["virtual"] = virtual_run(work, scenario, duration_s, free_domain())
    r["machine"]["loadavg_1min_at_end"] = round(os.getloadavg()[0], 2)
    r["targets"] = judge(r)
    write_bench_json(r, out_path)
    return r
