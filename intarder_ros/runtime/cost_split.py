"""Where a process's loop thread spends its time, by section: the cost split of `intarder bench graph`
and of /diagnostics ("cost ... [cores]").

Sections (exclusive: time in a nested section counts only there):
- MODEL: the model steps (LoopNode.step);
- INPUTS: decoding, parsing and checking an input message (Inputs callbacks);
- DELIVERY: handing messages between composed nodes (intra_process.Manager.drain, without the callbacks);
- DDS: publishing on DDS for subscribers outside the process (and asking whether there are any).
Everything else the thread does (rclpy's executor, timers, the nodes' own logic, encoding the
outputs) is "the rest": the thread's CPU time (time.thread_time, read once a second) less the
sections. A section is timed with the monotonic clock around it (0.25 us a read here; the thread
CPU clock costs 4 us a read on this host, too much to read at every section): on a loop thread that
is not preempted the two agree, and a preempted section shows up as a deadline miss as well.
One Account per process (process.NodeProcess.account). In a container the loop is the cycle thread
(cycle.py); the executor thread's callbacks hold the cycle's lock, so the two never time a section at
once, and what the executor times (the 10 Hz inputs from outside the process, under 1 % of the split)
counts in the sections too.
"""
from __future__ import annotations

import threading
import time

MODEL, INPUTS, DELIVERY, DDS = range(4)
NAMES = ("model steps", "input parsing and checks", "in-process delivery", "DDS publishing for outside subscribers")
_now = time.monotonic_ns
_ident = threading.get_ident


class Account:
    """The sections of the loop thread. `thread`: its ident once known (runner: the cycle thread); a section
    another thread enters (the executor building /diagnostics, outside the cycle's lock) is not counted."""

    __slots__ = ("ns", "stack", "mark", "thread")

    def __init__(self):
        self.ns = [0] * len(NAMES)
        self.stack: list[int] = []
        self.mark = 0
        self.thread: int | None = None  # None: every thread (a node alone: the executor is the loop)

    def enter(self, section: int) -> None:
        if self.thread is not None and _ident() != self.thread:
            return
        now = _now()
        st = self.stack
        if st:
            self.ns[st[-1]] += now - self.mark
        st.append(section)
        self.mark = now

    def leave(self) -> None:
        if self.thread is not None and _ident() != self.thread:
            return
        now = _now()
        self.ns[self.stack.pop()] += now - self.mark
        self.mark = now

    def reset(self) -> None:
        self.stack.clear()


class Off:
    """No accounting (sim time: its split means nothing there, and the clock reads cost 5 % of a step)."""

    __slots__ = ("ns", "stack", "mark", "thread")

    def __init__(self):
        self.ns, self.stack, self.mark, self.thread = [0] * len(NAMES), [], 0, None

    def enter(self, section: int) -> None:
        pass

    def leave(self) -> None:
        pass

    def reset(self) -> None:
        pass


class Rates:
    """Cores per section (and the rest) of the loop thread between two readings, for /diagnostics.
    The loop thread is the container's cycle thread while it runs (cycle.py), else the thread that
    reads (a node alone: the executor's, which runs its timers). On the cycle thread the time outside
    its tasks is "sleeping and waking" (its CPU time less the time in its tasks); on an executor
    thread that is part of "the rest"."""

    def __init__(self, account: Account | Off, cycle=None):
        self.account = account
        self.cycle = cycle
        self._thread = None  # the thread whose CPU clock was read last (None: the reader's own)
        self.t0, self.cpu0, self.busy0, self.ns0 = time.monotonic(), time.thread_time(), 0, list(account.ns)

    def _loop_clock(self) -> tuple[float, int]:
        """(CPU time [s] of the loop thread, the cycle's time in its tasks [ns]: 0 without a cycle)."""
        c = self.cycle
        if c is not None and c.running:
            if self._thread is not c.thread:  # the cycle started since the last read: begin afresh
                self._thread = c.thread
                self.t0, self.ns0 = time.monotonic(), list(self.account.ns)
                self.cpu0, self.busy0 = time.clock_gettime(time.pthread_getcpuclockid(c.thread.ident)), c.busy_ns
            return time.clock_gettime(time.pthread_getcpuclockid(c.thread.ident)), c.busy_ns
        return time.thread_time(), 0

    def read(self) -> dict:
        """Cores per section since the last read, sleeping and waking, and the rest of the loop thread's CPU."""
        try:
            cpu, busy = self._loop_clock()
        except OSError:  # the cycle thread ended between the check and the read
            return {}
        t, ns = time.monotonic(), list(self.account.ns)
        span = max(t - self.t0, 1e-9)
        parts = [(b - a) * 1e-9 / span for a, b in zip(self.ns0, ns)]
        thread = (cpu - self.cpu0) / span
        in_tasks = (busy - self.busy0) * 1e-9 / span if self._thread is not None else thread
        self.t0, self.cpu0, self.busy0, self.ns0 = t, cpu, busy, ns
        out = {f"cost {name} [cores]": f"{v:.4f}" for name, v in zip(NAMES, parts)}
        out["cost sleeping and waking [cores]"] = f"{max(thread - in_tasks, 0.0):.4f}"
        out["cost the rest [cores]"] = f"{max(min(in_tasks, thread) - sum(parts), 0.0):.4f}"
        out["cpu loop thread [cores]"] = f"{thread:.4f}"
        return out
