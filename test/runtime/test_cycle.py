"""The container's cycle (runtime/cycle.py): tasks in their order on a thread of their own, deadlines on
a grid, a late wake-up serving the deadline it missed, the executor's callbacks never inside a cycle,
and a task that raises ending the process as a timer callback that raises did.

These judge what the cycle does, not how punctual it is (that is `intarder bench graph`'s): a loaded
host only makes the runs longer."""
from __future__ import annotations

import subprocess
import sys
import textwrap
import threading
import time

from intarder_ros.runtime.cycle import Cycle

PERIOD_S = 0.001


def _run_for(cycle: Cycle, seconds: float) -> None:
    assert cycle.start()
    time.sleep(seconds)
    cycle.stop()
    assert not cycle.running


def test_tasks_run_in_their_order_each_on_its_own_deadline_grid():
    cycle, calls = Cycle(), []
    cycle.every(PERIOD_S, lambda: calls.append(("a", cycle.deadline_ns)), "a")
    cycle.every(PERIOD_S, lambda: calls.append(("b", cycle.deadline_ns)), "b")
    cycle.every(0.01, lambda: calls.append(("slow", cycle.deadline_ns)), "slow")
    _run_for(cycle, 0.3)
    fast = [c for c in calls if c[0] != "slow"]
    assert len(fast) > 20 and cycle.thread.name == "intarder-cycle"
    for (n1, d1), (n2, d2) in zip(fast[::2], fast[1::2]):  # a then b, at the same deadline
        assert (n1, n2) == ("a", "b") and d1 == d2
    a = [d for n, d in fast if n == "a"]
    steps = [(y - x) / 1e6 for x, y in zip(a, a[1:])]
    assert all(s >= 1.0 and float(s).is_integer() for s in steps), steps  # on the grid, never twice
    slow = [d for n, d in calls if n == "slow"]
    assert len(slow) >= 3 and all(((y - x) / 1e7).is_integer() for x, y in zip(slow, slow[1:]))


def test_a_late_wake_up_serves_the_deadline_it_missed_and_rejoins_the_grid():
    """A task that overran by 3.5 periods: the next call serves the newest deadline that has passed (on
    the grid, so a pacer counting deadlines steps the periods that passed), and the one after is one
    period later: the grid never moves."""
    cycle, seen = Cycle(), []

    def task():
        seen.append(cycle.deadline_ns)
        if len(seen) == 10:
            time.sleep(0.0035)

    cycle.every(PERIOD_S, task, "overrun")
    _run_for(cycle, 0.2)
    assert cycle.late_wakeups >= 1
    steps = [(y - x) // 1_000_000 for x, y in zip(seen, seen[1:])]
    assert all((y - x) % 1_000_000 == 0 for x, y in zip(seen, seen[1:]))
    assert steps[9] >= 3, steps[:12]  # the overrun: three periods and more passed before the next call
    assert sum(steps) == (seen[-1] - seen[0]) // 1_000_000


def test_a_guarded_callback_never_runs_inside_a_cycle():
    """What the executor runs on a composed node (GraphNode.guard) holds the cycle's lock: it never sees
    a task half done, however the two threads are scheduled."""
    cycle, state, overlaps, guarded_calls = Cycle(), {"in_task": False}, [], [0]

    def task():
        state["in_task"] = True
        time.sleep(0.0002)  # the GIL goes to the other thread here
        state["in_task"] = False

    def callback():
        guarded_calls[0] += 1
        if state["in_task"]:
            overlaps.append(time.monotonic())

    cycle.every(PERIOD_S, task, "task")
    guarded = cycle.guard(callback)
    stop = threading.Event()

    def executor():
        while not stop.is_set():
            guarded()
            time.sleep(0.00005)

    t = threading.Thread(target=executor)
    assert cycle.start()
    t.start()
    time.sleep(0.3)
    stop.set()
    t.join()
    cycle.stop()
    assert guarded_calls[0] > 100 and overlaps == []
    # the same callback unguarded does see the task half done (the test can fail)
    state["in_task"] = True
    callback()
    assert overlaps


TOY_NODE = textwrap.dedent('''
    import sys
    from intarder_ros.runtime.cycle import Cycle
    from intarder_ros.runtime.graph_node import GraphNode
    from intarder_ros.runtime.process import NodeProcess
    from intarder_ros.runtime.runner import run_nodes

    class Toy(GraphNode):
        def __init__(self, **kw):
            super().__init__("toy_raiser", **kw)
            self.n = 0
            self.loop_timer(0.001, self.tick, "tick")

        def tick(self):
            self.n += 1
            if self.n == 50:
                raise RuntimeError("boom in step 50")

    sys.exit(run_nodes([Toy], args=sys.argv, process=NodeProcess(cycle=Cycle())))
''')


def test_a_task_that_raises_ends_the_process_naming_it(tmp_path):
    """The exception of a cycle task reaches the main thread: the process ends (exit 1, the traceback,
    the task named), as when a timer callback on the executor raised."""
    from helpers.rosutil import domain

    from intarder_ros.graph.processes import ros_env

    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-c", TOY_NODE], env=ros_env(domain()), capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 1, (p.returncode, p.stdout, p.stderr)
    assert "cycle task toy_raiser: tick raised" in p.stderr
    assert "RuntimeError: boom in step 50" in p.stderr
    assert time.monotonic() - t0 < 50


def test_the_lockstep_passes_while_inputs_come_and_wakes_on_a_poke_from_outside():
    """Sim time: the cycle calls each node's advance in a pass, and passes again while an accepted input
    poked it (here two nodes hand a token back and forth, 200 times); with nothing to do it waits, and a
    poke from another thread (the executor taking the harness's slot) starts it again."""
    cycle = Cycle()
    tokens, steps = {"a": 1, "b": 0}, {"a": 0, "b": 0}
    limit = [200]

    def advance(me, peer):
        def f():
            while tokens[me] and steps[me] < limit[0]:
                tokens[me] -= 1
                steps[me] += 1
                tokens[peer] += 1
                cycle.poke()  # the peer's input accepted
        return f

    cycle.lockstep(advance("a", "b"), "a")
    cycle.lockstep(advance("b", "a"), "b")
    assert cycle.start()
    end = time.monotonic() + 10
    while steps != {"a": 200, "b": 200} and time.monotonic() < end:
        time.sleep(0.01)
    assert steps == {"a": 200, "b": 200}
    passes = cycle.wakeups
    time.sleep(0.25)  # idle: at most a pass per LOCKSTEP_IDLE_S
    assert cycle.wakeups - passes <= 3
    with cycle.lock:  # the executor: a guarded callback takes an input from outside
        limit[0] = 210
        cycle.poke()
    end = time.monotonic() + 5
    while steps != {"a": 210, "b": 210} and time.monotonic() < end:
        time.sleep(0.01)
    cycle.stop()
    assert steps == {"a": 210, "b": 210}


def test_real_time_tasks_and_sim_time_nodes_do_not_mix():
    cycle = Cycle()
    cycle.every(PERIOD_S, lambda: None, "pacer")
    cycle.lockstep(lambda: None, "lockstep")
    try:
        cycle.start()
    except ValueError as exc:
        assert "either in real time or in sim time" in str(exc)
    else:
        raise AssertionError("mixed cycle started")
