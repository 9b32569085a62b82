"""What the live view costs: a composed real-time graph with and without it (figures as JSON).

Three runs of the same scenario and span, each with `bench.realtime_run`:
without a live view; with the live_view process and one client subscribed
to what the shipped layout shows (config/foxglove/intarder_bench.json, plus
/diagnostics); with the live_view process and no client. The live view is
started before the graph on the graph's ROS_DOMAIN_ID, as `intarder graph
--live` starts it; its CPU is read from /proc (psutil) over the graph run.

Targets (issue 19): live view <= 0.1 core with one client at the default
decimation, < 0.02 core with none; the loop's deadline misses with the live
view within 1.2x of the run without it.

`python -m intarder_ros.graph.bench.live --out FILE.json [--duration S]`;
`intarder bench graph` runs `_with_live` in its rounds (plan.py), against its
own composed run.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import tempfile
import threading
import time
from pathlib import Path

from ...benchjson import write_bench_json
from ...live import layout
from ...nodes import live_view
from ..processes import ros_env
from .runs import BENCH_SCENARIO, realtime_run

TARGETS = {"live_view_cpu_cores_one_client_max": 0.1, "live_view_cpu_cores_no_client_max": 0.02,
           "miss_ratio_with_live_max": 1.2}


class _Client:
    """One Foxglove WebSocket client in a thread: subscribes to `topics`, counts what arrives."""

    def __init__(self, url: str, topics: list[str]):
        self.url, self.topics = url, topics
        self.messages = 0
        self.bytes = 0
        self.subscribed: list[str] = []
        self.stop_event = threading.Event()
        self.thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self.thread.start()

    async def _run(self) -> None:
        import websockets

        async with websockets.connect(self.url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
            channels = {}
            while not set(self.topics) <= set(channels):
                msg = json.loads(await asyncio.wait_for(ws.recv(), timeout=10.0))
                channels.update({c["topic"]: c["id"] for c in msg.get("channels", [])})
            self.subscribed = list(self.topics)
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": channels[t]} for i, t in enumerate(self.topics)]}))
            while not self.stop_event.is_set():
                try:
                    data = await asyncio.wait_for(ws.recv(), timeout=0.5)
                except asyncio.TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                self.messages += isinstance(data, bytes)
                self.bytes += len(data)

    def stop(self) -> dict:
        self.stop_event.set()
        self.thread.join(timeout=5.0)
        return {"channels": self.subscribed, "messages": self.messages, "bytes": self.bytes}


def layout_topics() -> list[str]:
    """The channels the shipped layout subscribes to: its plot paths' topics and /diagnostics."""
    doc = layout.load()
    plotted = [topic for _, _, paths in layout.plot_panels(doc) for topic, _, _ in paths]
    return list(dict.fromkeys(plotted + ["/diagnostics"]))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _with_live(duration_s: float, out_dir: Path, client: bool, rt, scenario: str) -> dict:
    import psutil

    port = _free_port()
    domain = int(os.environ.get("ROS_DOMAIN_ID", "42"))  # the domain realtime_run gives the graph
    out_dir.mkdir(parents=True, exist_ok=True)
    log = out_dir / "live_view.log"
    with open(log, "w") as fh:
        proc = subprocess.Popen(live_view.command(port), stdout=fh, stderr=subprocess.STDOUT,
                                env=ros_env(domain), start_new_session=True)
    try:
        live_view.wait_ready(proc, log)
        viewer = _Client(f"ws://127.0.0.1:{port}", layout_topics()) if client else None
        time.sleep(1.0)  # the client's subscriptions become ROS subscriptions (0.2 s reconcile)
        ps = psutil.Process(proc.pid)
        c0, t0 = ps.cpu_times(), time.monotonic()
        run = realtime_run(duration_s, out_dir / "graph", compose=True, rt=rt, scenario=scenario)
        c1, t1 = ps.cpu_times(), time.monotonic()
        cpu = (c1.user + c1.system - c0.user - c0.system) / (t1 - t0)
        got = viewer.stop() if viewer is not None else None
    finally:
        proc.send_signal(2)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
    return {**_figures(run), "live_view_cpu_cores": cpu, "live_view_exit_code": proc.returncode, "client": got}


def _figures(run: dict) -> dict:
    misses = {n: v["deadline_misses"] for n, v in run["nodes"].items() if v.get("deadline_misses") is not None}
    return {"exit_code": run["exit_code"], "worst_fast_miss_fraction": run["worst_fast_miss_fraction"],
            "worst_fast_period_p99_ms": run["worst_fast_period_p99_ms"], "deadline_misses": misses,
            "graph_cpu_cores": run["total_cpu_cores"], "model_time_skipped_s": run["model_time_skipped_s"]}


def live_cost(duration_s: float = 60.0, rt: dict | None = None, say=print, scenario: str = BENCH_SCENARIO,
              work: Path | None = None) -> dict:
    """The three runs (without, with one client, with no client); the figures and the targets."""
    work = Path(work or tempfile.mkdtemp(prefix="intarder_bench_live_"))
    say(f"[bench live] 1/3: composed real time, no live view ({duration_s:g} s) ...")
    base = _figures(realtime_run(duration_s, work / "without", compose=True, rt=rt, scenario=scenario))
    say(f"[bench live]   misses {base['worst_fast_miss_fraction']}")
    runs = {"without_live_view": base}
    for i, (key, client) in enumerate((("live_view_one_client", True), ("live_view_no_client", False)), 2):
        say(f"[bench live] {i}/3: with the live view, {'one client' if client else 'no client'} ...")
        r = runs[key] = _with_live(duration_s, work / key, client, rt, scenario)
        say(f"[bench live]   live view {r['live_view_cpu_cores']:.3f} cores, misses {r['worst_fast_miss_fraction']}")
    b = base["worst_fast_miss_fraction"]
    for key in ("live_view_one_client", "live_view_no_client"):
        m = runs[key]["worst_fast_miss_fraction"]
        runs[key]["miss_ratio"] = (m / b) if (b and m is not None) else None
    return {"benchmark": "live view cost (composed real time)", "date": time.strftime("%Y-%m-%d"),
            "scenario": scenario, "duration_s": duration_s, "decimate_hz": 100.0, "runs": runs,
            "targets": TARGETS, "provisional": "measured on a shared 2-core machine; rerun on a quiet one"}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m intarder_ros.graph.bench.live", description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True, metavar="FILE.json")
    p.add_argument("--duration", type=float, default=60.0, help="each run's real-time span [s]")
    args = p.parse_args(argv)
    result = live_cost(args.duration)
    write_bench_json(result, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
