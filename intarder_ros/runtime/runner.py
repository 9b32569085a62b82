"""Running nodes: init, build, spin on one executor until a signal or a node asks to stop, clean
shutdown. One node per process (`ros2 run intarder_ros retarder_plant`) and the composed container
(several nodes, one process, one executor) both run here.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future

from ..exit_codes import ExitCode
from ..models.params import ParameterError
from . import realtime_settings
from .cycle import THREAD_NAME
from .process import NodeProcess
from .unknown_parameters import refuse_unknown_in_process

# the spin loop's one call waits at most this long [s] before it looks again (never in practice: a signal
# or stop_requested completes its future). EventsExecutor.spin_until_future_complete without a timeout
# does not return when the future completes in this rclpy (measured), with one it does at once
SPIN_TIMEOUT_S = 3600.0


def run(node_factory: Callable[..., Node], args=None) -> int:
    """Jazzy-style main of one node started alone (`ros2 run`, `intarder graph --separate`): its
    real-time settings come from the environment (realtime_settings.settings_from_env); see run_nodes."""
    return run_nodes([node_factory], args, settings=realtime_settings.settings_from_env())


def run_nodes(factories: list, args=None, settings: dict | None = None, process: NodeProcess | None = None) -> int:
    """Init, build the nodes, spin them on ONE executor, clean shutdown on Ctrl-C/SIGTERM.

    Returns the exit code: 2 for a node that cannot start (bad parameter, missing file: a one-line
    error naming the node), else the first non-zero `exit_code` a node set (the harness's verdict),
    else 0. A node ends the run by setting `stop_requested` (the harness at the end).
    `factories` are called with `process=`: the one NodeProcess of this process (`process`, made by
    the caller when it chose in-process delivery, the container; else a new one, DDS only).
    `settings`: realtime_settings.apply's keyword arguments (None: none). They are applied before
    rclpy.init, so the threads DDS starts inherit them, and again to every thread once the nodes are
    built (what each kind of thread was granted is on /diagnostics).
    """
    nodes: list = []
    code = 0
    building: list = [None]  # the factory being called (a start-up error names its node)
    stop = Future()
    signals = [0]
    process = NodeProcess() if process is None else process
    settings = settings or {}
    try:
        process.granted.update(realtime_settings.apply(**settings))
        rclpy.init(args=args)
        _stop_on_signals(nodes, stop, signals, process)
        process.parameter_checks = []  # names no node of the process declares: refused once all are built
        for factory in factories:
            building[0] = factory
            nodes.append(factory(process=process))
        building[0] = None
        checks, process.parameter_checks = process.parameter_checks, None
        refuse_unknown_in_process(checks)
        process.granted.update(realtime_settings.apply(**settings))  # the threads made since (DDS's, the executor's)
        if process.intra is not None:
            process.intra.start()
        process.granted.update(realtime_settings.freeze_heap())
        if not any(getattr(n, "stop_requested", False) for n in nodes):
            _start_cycle(process, settings)
            _spin(nodes, stop)
            _end_cycle(process)
        if signals[0]:  # a node that must not pass for a run it did not finish (the harness) says so
            for n in nodes:
                if hasattr(n, "on_interrupted"):
                    n.on_interrupted(signals[0])
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, FileNotFoundError, ValueError, ParameterException) as exc:
        name = _factory_name(building[0]) if building[0] is not None else ", ".join(n.get_name() for n in nodes)
        print(f"{name or 'node'}: error: {_one_line(exc)}", flush=True)
        code = ExitCode.BAD_INPUT
    finally:
        if process.cycle is not None:
            process.cycle.stop()  # before the nodes go
        process.request_stop = None
        for n in reversed(nodes):  # the first built goes last (a composed recorder closes its bag then)
            n.destroy_node()
        for n in nodes:
            code = code or getattr(n, "exit_code", 0) or 0
        rclpy.try_shutdown()
        if process.intra is not None:
            process.intra.forget_profile()
    return code


def _start_cycle(process: NodeProcess, settings: dict) -> None:
    """The container's cycle thread (cycle.py), when a node gave it a task (real time) or its advance (sim
    time). It inherits the real-time settings of the thread that starts it (this one, given them by apply)."""
    cycle = process.cycle
    if cycle is None or not cycle.start(on_error=process.request_stop):
        return
    process.account.thread = cycle.thread.ident  # the cost split is the cycle thread's
    if settings.get("rt_priority") or settings.get("cpus"):
        process.granted["rt threads"] = realtime_settings.threads_report()
    process.granted["loop"] = f"cycle thread {THREAD_NAME}: " + ", ".join(t.name for t in cycle.tasks or cycle.steppers)


def _end_cycle(process: NodeProcess) -> None:
    """After the spin: stop the cycle; a task that raised is raised here, as from a timer callback."""
    cycle = process.cycle
    if cycle is None:
        return
    cycle.stop()
    if cycle.error is not None:
        print(f"cycle task {cycle.failed_task or '?'} raised:", file=sys.stderr, flush=True)
        raise cycle.error


def _stop_on_signals(nodes: list, stop: Future, signals: list, process: NodeProcess) -> None:
    """Ctrl-C / SIGTERM and a node's stop_requested complete `stop`, which ends the spin: no
    KeyboardInterrupt lands inside a callback, and the nodes are destroyed while the context is valid."""

    def request_stop():
        if not stop.done():
            stop.set_result(True)

    def on_signal(signum, frame):
        signals[0] = signum
        for n in nodes:
            n.stop_requested = True
        request_stop()

    process.request_stop = request_stop
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)


class _SignalWaker:
    """Wakes the executor when a signal arrives: Python runs a signal handler only when the main
    thread runs Python code, and an idle EventsExecutor waits in C++. The C-level handler writes the
    signal number to a pipe (signal.set_wakeup_fd); this thread reads it and wakes the executor, whose
    return to Python runs the handler (measured: the loop ends within 1 ms of SIGINT on an idle node)."""

    def __init__(self, executor):
        self.executor = executor
        self.r, self.w = os.pipe()
        os.set_blocking(self.w, False)
        self.closing = False
        self.old_fd = signal.set_wakeup_fd(self.w)
        self.thread = threading.Thread(target=self._run, name="intarder-signal-waker", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while True:
            try:
                os.read(self.r, 1)
            except OSError:
                return
            if self.closing:
                return
            self.executor.wake()

    def close(self) -> None:
        self.closing = True
        signal.set_wakeup_fd(self.old_fd)
        try:
            os.write(self.w, b"\0")
        except OSError:
            pass
        self.thread.join(timeout=1.0)
        os.close(self.r)
        os.close(self.w)


def _spin(nodes: list, stop: Future) -> None:
    """One executor for all the nodes, spun in one call until a signal or a node asks to stop (both
    complete `stop`): no periodic restarts of the spin (0.1 s slices, the first version, cost about
    0.035 % deadline misses of their own, measured)."""
    executor = make_executor()
    for n in nodes:
        executor.add_node(n)
    waker = _SignalWaker(executor)
    try:
        while rclpy.ok() and not stop.done():
            executor.spin_until_future_complete(stop, timeout_sec=SPIN_TIMEOUT_S)
    finally:
        waker.close()


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _factory_name(factory) -> str:
    f = getattr(factory, "func", factory)  # functools.partial (the container's)
    return getattr(factory, "node_name", None) or getattr(f, "__name__", "node")


def make_executor():
    """The executor every process of the graph spins (EventsExecutor; INTARDER_EXECUTOR=single for the classic one)."""
    if os.environ.get("INTARDER_EXECUTOR") == "single":
        return rclpy.executors.SingleThreadedExecutor()
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    except ImportError:  # older rclpy
        return rclpy.executors.SingleThreadedExecutor()


def spin_plain_node(factory: Callable[[], Node], name: str, errors: tuple[type[Exception], ...], args=None) -> int:
    """Jazzy-style main of a node outside the 1 kHz graph (the bag recorder, the live view: listeners in
    a process of their own): init, build, spin until Ctrl-C/SIGTERM (rclpy's handlers shut the context
    down) or until the node's `done` future completes, if it has one; then node.close() and a clean
    shutdown.

    Spins in 0.5 s slices: EventsExecutor.spin() without a timeout hangs in rclpy 7.1 from PyPI. A node
    without `done` gets a fresh future each slice (a future keeps the callbacks each slice adds to it).
    Returns 2 (as run_nodes: a node that cannot start) for one of `errors`, printed after the node's
    `name`, else the larger of the `done` result and close()'s (None counts as 0).
    """
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        done = getattr(node, "done", None)  # the bag recorder's: its result is the exit code
        while rclpy.ok(context=node.context) and not (done is not None and done.done()):
            executor.spin_until_future_complete(Future() if done is None else done, timeout_sec=0.5)
        code = done.result() if done is not None and done.done() else 0
    except errors as err:
        print(f"{name}: error: {err}", file=sys.stderr, flush=True)
        code = ExitCode.BAD_INPUT
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            code = max(code, node.close() or 0)
            node.destroy_node()
        rclpy.try_shutdown()
    return code
