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
One Account per process (process.NodeProcess.account): the loop is one executor thread.
"""
from __future__ import annotations

import time

MODEL, INPUTS, DELIVERY, DDS = range(4)
NAMES = ("model steps", "input parsing and checks", "in-process delivery", "DDS publishing for outside subscribers")
_now = time.monotonic_ns


class Account:
    __slots__ = ("ns", "stack", "mark")

    def __init__(self):
        self.ns = [0] * len(NAMES)
        self.stack: list[int] = []
        self.mark = 0

    def enter(self, section: int) -> None:
        now = _now()
        st = self.stack
        if st:
            self.ns[st[-1]] += now - self.mark
        st.append(section)
        self.mark = now

    def leave(self) -> None:
        now = _now()
        self.ns[self.stack.pop()] += now - self.mark
        self.mark = now

    def reset(self) -> None:
        self.stack.clear()


class Off:
    """No accounting (sim time: its split means nothing there, and the clock reads cost 5 % of a step)."""

    __slots__ = ("ns", "stack", "mark")

    def __init__(self):
        self.ns, self.stack, self.mark = [0] * len(NAMES), [], 0

    def enter(self, section: int) -> None:
        pass

    def leave(self) -> None:
        pass

    def reset(self) -> None:
        pass


class Rates:
    """Cores per section (and the rest) between two readings, for /diagnostics."""

    def __init__(self, account: Account | Off):
        self.account = account
        self.t0 = time.monotonic()
        self.cpu0 = time.thread_time()
        self.ns0 = list(account.ns)

    def read(self) -> dict:
        """Cores per section since the last read, and the rest of the loop thread's CPU."""
        t, cpu, ns = time.monotonic(), time.thread_time(), list(self.account.ns)
        span = max(t - self.t0, 1e-9)
        parts = [(b - a) * 1e-9 / span for a, b in zip(self.ns0, ns)]
        thread = (cpu - self.cpu0) / span
        self.t0, self.cpu0, self.ns0 = t, cpu, ns
        out = {f"cost {name} [cores]": f"{v:.4f}" for name, v in zip(NAMES, parts)}
        out["cost the rest [cores]"] = f"{max(thread - sum(parts), 0.0):.4f}"
        out["cpu loop thread [cores]"] = f"{thread:.4f}"
        return out
