"""The container's real-time cycle: one thread steps the composed 1 kHz nodes every millisecond,
sleeping to absolute deadlines, with no executor timer or callback on that path (doc/realtime.md).

What runs where, in a container in real time:
- the cycle thread ("intarder-cycle"): every period it calls its tasks in the order they were added
  (the pacer's tick: vehicle_dynamics steps, and its publish hands /vehicle/joint_states over in the
  process to the followers, which step and publish in turn: the data-flow order of the graph; the
  CAN gateway's 1 kHz ROS side), then sleeps to the next deadline (clock_nanosleep, TIMER_ABSTIME on
  CLOCK_MONOTONIC: a late wake-up never moves the grid). A wake-up later than a whole period
  joins the grid at the next deadline after now; the pacer's own catch-up (loop_node.tick) steps
  the periods that passed;
- the executor thread (the process's main thread, runner._spin): parameters, /diagnostics, the
  10 Hz topics, the staleness checks and everything that comes from outside the process.

Both threads change the nodes' state, so each holds `lock` while it does: the cycle for a whole
cycle, the executor for each callback of a composed node (GraphNode guards its subscriptions,
timers and parameter callbacks: `guard`). So nothing a node does ever runs in two threads at once,
and a node's code needs no locking of its own. What the executor does under the lock is short (a
10 Hz step, a /diagnostics message): the cycle waits for it at most that long.

In sim time the same thread runs the lockstep (`lockstep`): it calls each node's advance in the order
they were added, and again while any accepted input poked it (`poke`: an input handed over in the
process, or one the executor took from outside, the harness's slot), so the nodes step as fast as
their inputs allow; with nothing to do it waits for a poke (or 0.1 s, for the nodes' own waits).

A task that raises stops the cycle: the exception is kept (`error`), the process is asked to stop,
and runner.run_nodes raises it again in the main thread, as if a timer callback had raised it.
"""
from __future__ import annotations

import ctypes
import errno
import sys
import threading
import time
from collections.abc import Callable

CLOCK_MONOTONIC, TIMER_ABSTIME = 1, 1  # <time.h> on Linux
PR_SET_NAME = 15  # <sys/prctl.h>
THREAD_NAME = "intarder-cycle"
# how long [s] a thread holding the GIL may keep it before a waiting thread asks for it (Python's
# default is 5 ms, five periods): the cycle thread waking at its deadline waits at most this long
SWITCH_INTERVAL_S = 0.0002
LOCKSTEP_IDLE_S = 0.1  # sim time: a pass at least this often [s wall] (a node waiting for its consumers)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def absolute_sleeper() -> Callable[[int], None]:
    """sleep_until(t_ns): sleep until CLOCK_MONOTONIC (time.monotonic_ns) reads t_ns, through
    clock_nanosleep(TIMER_ABSTIME) (ctypes releases the GIL for the call); elsewhere time.sleep."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        nanosleep = libc.clock_nanosleep
    except (OSError, AttributeError):
        return _relative_sleep
    nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
    nanosleep.restype = ctypes.c_int
    ts = _Timespec()
    ref = ctypes.byref(ts)

    def sleep_until(t_ns: int) -> None:
        ts.tv_sec, ts.tv_nsec = divmod(t_ns, 1_000_000_000)
        while nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ref, None) == errno.EINTR:
            pass

    return sleep_until


def _relative_sleep(t_ns: int) -> None:
    d = t_ns - time.monotonic_ns()
    if d > 0:
        time.sleep(d * 1e-9)


class _Task:
    __slots__ = ("period_ns", "callback", "name", "due")

    def __init__(self, period_ns: int, callback: Callable[[], None], name: str):
        self.period_ns, self.callback, self.name, self.due = period_ns, callback, name, 0


class Cycle:
    """Periodic tasks on one thread of their own, under one lock shared with the executor."""

    def __init__(self):
        self.lock = threading.RLock()
        self.tasks: list[_Task] = []
        self.error: BaseException | None = None
        self.failed_task = ""  # the name of the task that raised
        self.wakeups = 0
        self.busy_ns = 0  # monotonic time [ns] from each wake-up to the end of its tasks (the lock's wait included)
        self.deadline_ns = 0  # monotonic [ns]: the deadline the task being called serves (_call)
        self.late_wakeups = 0  # woke more than one period after the deadline
        self.thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._on_error: Callable[[], None] | None = None
        self.steppers: list[_Task] = []  # sim time: the nodes' advance, in the order added (lockstep)
        self._pending = False  # sim time: an input came since the pass began (poke)
        self._in_pass = False
        self._woken = threading.Event()

    def every(self, period_s: float, callback: Callable[[], None], name: str) -> None:
        """Call `callback` every period_s [s] on the cycle thread, after the tasks added before it."""
        if self.thread is not None:
            raise RuntimeError("Cycle.every after the cycle started")
        self.tasks.append(_Task(max(int(round(period_s * 1e9)), 1), callback, name))

    def lockstep(self, advance: Callable[[], None], name: str) -> None:
        """Sim time: call `advance` (a node's: take every step whose inputs are there) in each pass."""
        if self.thread is not None:
            raise RuntimeError("Cycle.lockstep after the cycle started")
        self.steppers.append(_Task(0, advance, name))

    def poke(self) -> None:
        """Sim time: an input was accepted; another pass follows. On the cycle thread (a delivery in a pass)
        a flag; from the executor (which holds the lock, so no pass runs) the thread is woken too."""
        self._pending = True
        if not self._in_pass:
            self._woken.set()

    def guard(self, callback: Callable) -> Callable:
        """`callback` run under the cycle's lock (what the executor thread calls on a composed node)."""
        lock = self.lock

        def guarded(*args, **kwargs):
            with lock:
                return callback(*args, **kwargs)

        return guarded

    @property
    def running(self) -> bool:
        return self.thread is not None and self.thread.is_alive()

    def start(self, on_error: Callable[[], None] | None = None) -> bool:
        """Start the thread if there is a task or a lockstep node (True); on_error: called (on the cycle
        thread) when a task raised. Real-time tasks and sim-time nodes do not mix in one process."""
        if not (self.tasks or self.steppers) or self.thread is not None:
            return False
        if self.tasks and self.steppers:
            raise ValueError("one process steps its nodes either in real time or in sim time: "
                             f"{[t.name for t in self.tasks]} real time, {[t.name for t in self.steppers]} sim time")
        self._on_error = on_error
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self.thread = threading.Thread(target=self._run if self.tasks else self._run_lockstep, name=THREAD_NAME,
                                       daemon=True)
        self.thread.start()
        return True

    def stop(self, timeout_s: float = 2.0) -> None:
        """End the thread after the cycle under way (within a period)."""
        self._stop.set()
        self._woken.set()
        if self.thread is not None and self.thread is not threading.current_thread():
            self.thread.join(timeout=timeout_s)

    def _run(self) -> None:
        _name_thread(THREAD_NAME)
        sleep_until = absolute_sleeper()
        now = time.monotonic_ns()
        for task in self.tasks:
            task.due = now + task.period_ns
        stop, tasks, lock = self._stop, self.tasks, self.lock
        try:
            while not stop.is_set():
                sleep_until(min(t.due for t in tasks))
                if stop.is_set():
                    return
                now = time.monotonic_ns()
                self.wakeups += 1
                with lock:
                    for task in tasks:
                        if task.due <= now:
                            self._call(task, now)
                self.busy_ns += time.monotonic_ns() - now
        except BaseException as exc:  # noqa: BLE001 - kept, and raised again in the main thread
            self.error = exc
            if self._on_error is not None:
                self._on_error()

    def _run_lockstep(self) -> None:
        _name_thread(THREAD_NAME)
        stop, lock, woken = self._stop, self.lock, self._woken
        try:
            while not stop.is_set():
                if not self._pending:
                    woken.wait(LOCKSTEP_IDLE_S)
                woken.clear()
                with lock:
                    self._in_pass, self._pending = True, True
                    t0 = time.monotonic_ns()
                    while self._pending and not stop.is_set():
                        self._pending = False
                        self.wakeups += 1
                        for node in self.steppers:
                            self.failed_task = node.name
                            node.callback()
                    self.failed_task, self._in_pass = "", False
                    self.busy_ns += time.monotonic_ns() - t0
        except BaseException as exc:  # noqa: BLE001 - kept, and raised again in the main thread
            self.error = exc
            if self._on_error is not None:
                self._on_error()

    def _call(self, task: _Task, now: int) -> None:
        self.failed_task = task.name
        # the newest of the task's deadlines that has passed: the time it serves (a late wake-up serves
        # the deadline it missed, and the pacer counts its steps by deadlines, not by wake-ups)
        self.deadline_ns = task.due + (now - task.due) // task.period_ns * task.period_ns
        task.callback()
        task.due += task.period_ns
        if task.due <= now:  # woke a period late or more: join the grid at the next deadline after now
            self.late_wakeups += 1
            task.due += ((now - task.due) // task.period_ns + 1) * task.period_ns
        self.failed_task = ""


def _name_thread(name: str) -> None:
    """The thread's name as the OS shows it (/proc, top -H, py-spy, realtime_settings.threads_report)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_NAME, name.encode()[:15], 0, 0, 0)
    except (OSError, AttributeError):
        pass
