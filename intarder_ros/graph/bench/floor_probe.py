"""The platform's 1 kHz floor: a bare 1 kHz wall timer on the graph's executor and spin loop, doing no
work, timed as a loop node times itself (period between ticks, a miss is a period over 2 ms).

`intarder bench graph` runs it first, in a process of its own with the same real-time settings as the
graph, so every figure of the graph can be read against what the host itself gives:

    python -m intarder_ros.graph.bench.floor_probe --ros-args -p duration_s:=60.0 -p output:=floor.json
"""
from __future__ import annotations

import json
import sys
import time

from ...benchjson import write_bench_json
from ...runtime import period_stats
from ...runtime.graph_node import GraphNode
from ...runtime.period_stats import Samples
from ...runtime.runner import run
from ...runtime.wall_timer import wall_timer

MISS_S = 0.002  # a period over 2 ms is a missed deadline (as LoopNode's "deadline misses")


class FloorProbe(GraphNode):
    def __init__(self, **node_kwargs):
        super().__init__("bench_floor", **node_kwargs)
        self.duration = self.declare_double("duration_s", 60.0, 1.0, 3600.0, "s", "how long to tick", True)
        self.declare_parameter("output", "")
        self.periods = Samples(int(self.duration * 1000) + 1000)  # one window: the whole run
        self.last = None
        self.t0 = time.monotonic()
        self.cpu0 = time.process_time()
        wall_timer(self, 0.001, self.tick)

    def tick(self) -> None:
        now = period_stats.mono_ns()
        if self.last is not None:
            self.periods.add((now - self.last) * 1e-9)
        self.last = now
        if time.monotonic() - self.t0 >= self.duration and not self.stop_requested:
            self._write()
            self.stop_requested = True

    def _write(self) -> None:
        s = self.periods.summary()
        ticks = s.get("n", 0)
        misses = self.periods.count_above(MISS_S)
        wall = time.monotonic() - self.t0
        out = {"ticks": ticks, "deadline_misses": misses, "deadline_miss_fraction": misses / ticks if ticks else None,
               "period_p50_ms": s.get("p50"), "period_p99_ms": s.get("p99"), "period_max_ms": s.get("max"),
               "cpu_cores": (time.process_time() - self.cpu0) / wall, "duration_s": wall,
               "rt_granted": dict(self.process.granted)}
        path = self.get_parameter("output").value
        if path:
            write_bench_json(out, path)
        else:
            print(json.dumps(out, indent=2), flush=True)


def main(args=None):
    return run(FloorProbe, args)


if __name__ == "__main__":
    sys.exit(main())
