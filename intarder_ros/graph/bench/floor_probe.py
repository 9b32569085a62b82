"""The platform's 1 kHz floor, two ways, each doing no work and timed as a loop node times itself
(period between ticks, a miss is a period over 2 ms):

- `loop:=timer` (the default): a bare 1 kHz rclpy wall timer on the graph's executor and spin loop
  (what a node alone paces itself with);
- `loop:=thread`: a bare Python thread sleeping to absolute 1 ms deadlines with the container
  cycle's sleeper (runtime/cycle.py `absolute_sleeper`: clock_nanosleep, TIMER_ABSTIME) and its GIL
  switch interval, beside the same idle executor on the main thread (what the container's cycle is,
  without its tasks). A wake-up a whole period late joins the grid at the next deadline, as the cycle does.

`intarder bench graph` runs both in every round, each in a process of its own with the sitting's
real-time settings, so every figure of the graph can be read against what the host itself gives:

    python -m intarder_ros.graph.bench.floor_probe --ros-args -p duration_s:=60.0 -p output:=floor.json \
        [-p loop:=thread]
"""
from __future__ import annotations

import json
import sys
import threading
import time

from ...benchjson import write_bench_json
from ...runtime import period_stats
from ...runtime.cycle import SWITCH_INTERVAL_S, absolute_sleeper
from ...runtime.graph_node import GraphNode
from ...runtime.period_stats import Samples
from ...runtime.runner import run
from ...runtime.wall_timer import wall_timer

MISS_S = 0.002  # a period over 2 ms is a missed deadline (as LoopNode's "deadline misses")
PERIOD_NS = 1_000_000  # 1 kHz
LOOPS = ("timer", "thread")


class FloorProbe(GraphNode):
    def __init__(self, **node_kwargs):
        super().__init__("bench_floor", **node_kwargs)
        self.duration = self.declare_double("duration_s", 60.0, 1.0, 3600.0, "s", "how long to tick", True)
        self.declare_parameter("output", "")
        self.loop = self.declare_parameter("loop", "timer").value
        if self.loop not in LOOPS:
            raise ValueError(f"bench_floor.loop = {self.loop!r}: valid {' or '.join(LOOPS)}")
        self.periods = Samples(int(self.duration * 1000) + 1000)  # one window: the whole run
        self.last = None
        self.done = False
        self.t0 = time.monotonic()
        self.cpu0 = time.process_time()
        if self.loop == "timer":
            wall_timer(self, 0.001, self.tick)
        else:
            sys.setswitchinterval(SWITCH_INTERVAL_S)
            self.thread = threading.Thread(target=self._thread_loop, name="bench-floor-loop", daemon=True)
            self.thread.start()

    def _thread_loop(self) -> None:
        sleep_until = absolute_sleeper()
        self.thread_cpu0 = time.thread_time()
        due = time.monotonic_ns() + PERIOD_NS
        while not self.done:
            sleep_until(due)
            self.tick()
            due += PERIOD_NS
            now = time.monotonic_ns()
            if due <= now:  # a period late or more: the next deadline after now (cycle.py)
                due += ((now - due) // PERIOD_NS + 1) * PERIOD_NS

    def tick(self) -> None:
        now = period_stats.mono_ns()
        if self.last is not None:
            self.periods.add((now - self.last) * 1e-9)
        self.last = now
        if time.monotonic() - self.t0 >= self.duration and not self.done:
            self.done = True
            self._write()
            self.stop_requested = True

    def _write(self) -> None:
        s = self.periods.summary()
        ticks = s.get("n", 0)
        misses = self.periods.count_above(MISS_S)
        wall = time.monotonic() - self.t0
        out = {"loop": self.loop, "ticks": ticks, "deadline_misses": misses,
               "deadline_miss_fraction": misses / ticks if ticks else None,
               "period_p50_ms": s.get("p50"), "period_p99_ms": s.get("p99"), "period_max_ms": s.get("max"),
               "cpu_cores": (time.process_time() - self.cpu0) / wall, "duration_s": wall,
               "rt_granted": dict(self.process.granted)}
        if self.loop == "thread":  # _write runs on the loop thread: its own CPU clock
            out["loop_thread_cpu_cores"] = (time.thread_time() - self.thread_cpu0) / wall
        path = self.get_parameter("output").value
        if path:
            write_bench_json(out, path)
        else:
            print(json.dumps(out, indent=2), flush=True)


def main(args=None):
    return run(FloorProbe, args)


if __name__ == "__main__":
    sys.exit(main())
