"""The nodes' wall timers fire once a period, also when the node joins the executor late (timers.py).

A node builds its timers in its constructor and joins the executor after the rest of its start-up. On
a shared clock, rclpy's EventsExecutor then fired an overdue 1 s timer several times at once and
left it silent for seconds: the harness named a healthy CAN gateway as hung.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

from helpers.rosutil import domain

from intarder_ros.graph.processes import ros_env

LATE_JOIN = textwrap.dedent('''
    import json, sys, time
    import rclpy
    from rclpy.task import Future
    from intarder_ros.runtime.runner import make_executor
    from intarder_ros.runtime.wall_timer import wall_timer
    rclpy.init()
    node = rclpy.create_node("late_join")
    t0 = time.monotonic()
    calls = []
    wall_timer(node, 1.0, lambda: calls.append(time.monotonic() - t0))
    for _ in range(6):  # the CAN gateway had five wall timers on one clock; six make the burst near-certain
        wall_timer(node, 0.1, lambda: None)
    time.sleep(2.5)  # start-up work after the timers were made: the 1 s timer is overdue
    spin_t = time.monotonic() - t0
    ex = make_executor()
    ex.add_node(node)
    done = Future()
    wall_timer(node, 5.0, lambda: done.set_result(True))
    ex.spin_until_future_complete(done, timeout_sec=15.0)
    print(json.dumps({"spin_s": spin_t, "calls": calls, "executor": type(ex).__name__}))
''')


def test_an_overdue_timer_fires_once_and_then_every_period():
    out = subprocess.run([sys.executable, "-c", LATE_JOIN], env=ros_env(domain()), capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout.strip().splitlines()[-1])
    calls = r["calls"]
    print(r)
    assert len(calls) >= 4, r  # 5 s of spinning
    assert sum(1 for c in calls if c < calls[0] + 0.3) == 1, r  # no burst of calls at once ...
    gaps = [b - a for a, b in zip(calls, calls[1:])]
    assert max(gaps) < 2.0, r  # ... and no silence after it (the burst's moved-on next calls: 3-6.5 s)


def test_the_nodes_make_their_timers_through_wall_timer():
    """A create_timer on a clock shared by several timers brings the burst and the silence back."""
    nodes = Path(__file__).resolve().parents[2] / "intarder_ros" / "nodes"
    offenders = [f"{p.name}:{i}" for p in sorted(nodes.glob("*.py")) if p.name != "timers.py"
                 for i, line in enumerate(p.read_text().splitlines(), 1) if re.search(r"\bcreate_timer\(", line)]
    assert offenders == []
