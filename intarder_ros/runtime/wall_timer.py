"""Wall-clock timers of the graph's nodes: each on a steady clock of its own.

Why one clock a timer: rclpy's EventsExecutor (the executor every process spins, runner.make_executor)
keeps the timers of one clock together and re-checks all of them whenever one of them is added or
reset. A timer already due at that moment is queued once per check, and each extra call moves its
next call a whole period on (rcl_timer_call). A node builds its timers in its constructor and is added
to the executor later, after the rest of start-up: a 1 s diagnostics timer due by then, with six more
timers on the same clock, fired 3 to 7 times at once and then stayed silent for up to 6.5 s (measured
with rclpy 7.1.6). The test harness took such a silence for a hung node (clean-clone CI: "node(s)
hung: can_gateway" 3.7 s into a run; the gateway had five timers on one clock). With a clock of its
own, a timer is only re-checked when it is added or reset itself.
"""
from __future__ import annotations

from rclpy.clock import Clock, ClockType


def wall_timer(node, period_s: float, callback, guarded: bool = True):
    """node.create_timer on the monotonic clock (never sim time), alone on that clock (module doc).
    guarded False: a ProcessNode's timer whose callback takes the container cycle's lock itself, for the
    part that needs it (the /diagnostics, built outside it)."""
    kw = {} if guarded else {"guarded": False}
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME), **kw)
