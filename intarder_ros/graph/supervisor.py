"""`intarder graph`: start the nodes and supervise them (run_graph: plan, start, supervise, collect).

Two ways to start the same graph (same node names, parameters, topics):
- composed (`intarder graph --compose`, the command's default): the model
  nodes (and the CAN gateway) in one container process on one executor,
  `python -m intarder_ros.runtime.container --nodes ... --node-args NODE '...'`
  (what `ros2 run intarder_ros intarder_container` does); the harness (and the
  bag recorder) stay processes of their own;
- one process per node (`--separate`): what `ros2 run intarder_ros <node>`
  does per node, `python -m intarder_ros.nodes.<name> --ros-args ...` with its
  parameter file.
Either way the supervisor
- keeps DDS on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and gives
  the run its own ROS_DOMAIN_ID unless one is set;
- waits for the test harness to finish and returns its exit code (0 pass,
  1 an expect check failed);
- if any other node (or the container) dies first, names it (a container by
  the nodes it hosts), shuts the others down cleanly
  (SIGINT, then SIGTERM, then SIGKILL) and returns 3; a stall (no exit within
  the time budget) returns 4; nothing is left running;
- with a bag, starts the recorder first, waits until it subscribes, and
  stops it last so the bag is closed and complete (5 if it is not);
- on Ctrl-C (130), SIGTERM (143) or SIGHUP (129) stops the graph the same way;
  if the supervisor itself is killed (SIGKILL), Linux sends every node
  SIGTERM (parent-death signal), so no node outlives it.
"""
from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path

from ..exit_codes import ExitCode, for_signal, signal_of
from ..runtime import realtime_settings
from .plan import GraphOptions, Plan, plan_run
from .processes import GraphRun, Proc, new_run, start_run, stop_recorder, tail


def run_graph(scenario_name: str, out_dir: Path, options: GraphOptions | None = None) -> int:
    """Run a scenario on the node graph as `options` say (GraphOptions; None: its defaults); returns
    the exit code (see module doc): plan, start, supervise, collect."""
    o = GraphOptions() if options is None else options
    plan = plan_run(scenario_name, out_dir, o)
    g = new_run(plan, o.domain_id)
    say = (lambda *a: None) if o.quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    for line in realtime_settings.preflight(**(plan.rt or {})):  # what the OS will refuse: said before the run
        say(f"[graph] {line}")
    code = ExitCode.OK
    handlers = _stop_signals_raise_interrupted()
    try:
        harness = start_run(plan, g, o, say)
        code = supervise(plan, g, harness, say, o.quiet)
    except KeyboardInterrupt:
        say("[graph] interrupted; stopping the graph")
        code = ExitCode.INTERRUPTED
    except Interrupted as exc:
        say(f"[graph] {exc}; stopping the graph")
        code = for_signal(exc.signum)
    finally:
        for sig, old in handlers.items():  # a second signal while stopping: default action, as before
            signal.signal(sig, old)
        code = collect(g, plan.bag, code, say)
    return code


class Interrupted(Exception):
    """SIGTERM or SIGHUP reached the supervisor."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def _stop_signals_raise_interrupted() -> dict:
    """SIGTERM and SIGHUP raise Interrupted, so the graph is stopped as on Ctrl-C; the old handlers
    (signal handlers live in the main thread: none elsewhere)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, _raise_interrupted) for sig in (signal.SIGTERM, signal.SIGHUP)}


def supervise(plan: Plan, g: GraphRun, harness: Proc, say, quiet: bool) -> int:
    """Wait for the harness's verdict; a node that dies (3) or no result within the budget (4) ends it."""
    t0 = time.monotonic()
    last_report = t0
    while True:
        rc = harness.popen.poll()
        if rc is not None:
            return _harness_code(rc, say, harness)
        dead = [p for p in g.procs if p is not harness and not p.optional and p.popen.poll() is not None]
        if dead:
            for p in dead:
                say(f"[graph] {p.describe()} died (exit code {p.popen.returncode}); stopping the graph.\n"
                    f"--- last lines of {p.log} ---\n{tail(p.log)}")
            return ExitCode.NODE_DIED
        if time.monotonic() - t0 > plan.budget_s:
            say(f"[graph] no result after {plan.budget_s:.0f} s: stalled; stopping the graph.\n{tail(harness.log)}")
            return ExitCode.STALLED
        if time.monotonic() - last_report > 10.0 and not quiet:
            last_report = time.monotonic()
            prog = [ln for ln in tail(harness.log, 5).splitlines() if "progress:" in ln]
            say(f"[graph] {time.monotonic() - t0:.0f} s: " + (prog[-1].split("progress: ", 1)[1] if prog else "starting"))
        time.sleep(0.05)


def _harness_code(rc: int, say, harness: Proc) -> int:
    """The run's exit code from the harness's: 0 pass, 1 an expect check failed, 2 bad input,
    4 stalled or a node hung (the harness names it); anything else (the harness was stopped
    by a signal or died) is an incomplete run: 3, never 0."""
    if rc in (ExitCode.OK, ExitCode.CHECK_FAILED):
        return ExitCode(rc)
    if rc in (ExitCode.BAD_INPUT, ExitCode.STALLED, ExitCode.CAN_LINK):  # the harness named what happened
        say(f"[graph] test_harness ended with code {rc}:\n{tail(harness.log)}")
        return rc
    how = f"stopped by {signal.Signals(-rc).name}" if rc < 0 else (
        f"stopped by {signal.Signals(signal_of(rc)).name}" if signal_of(rc) else f"ended with code {rc}")
    say(f"[graph] test_harness {how} before the run completed (summary.json, if any, says complete: false):\n"
        f"{tail(harness.log)}")
    return ExitCode.NODE_DIED


def collect(g: GraphRun, bag: str | None, code: int, say) -> int:
    """Stop everything: the nodes first (the harness writes its summary), then the recorder, which closes
    the bag (5 if it could not); nothing is left running."""
    recorder = g.recorder
    if recorder is not None and recorder.popen.poll() is None:
        g.stop_all(grace_s=5.0, keep=(recorder,))
        rc = stop_recorder(recorder)
        if rc != 0:
            say(f"[graph] the bag recorder ended with code {rc}:\n{tail(recorder.log)}")
            code = code or ExitCode.BAG_NOT_CLOSED
        else:
            say(f"[graph] bag written to {bag}")
    g.stop_all()
    host = g.recorder_host  # the recorder composed into the container: its exit code says the bag
    if host is not None:
        rc = host.popen.poll()
        if rc == ExitCode.BAG_NOT_CLOSED:
            say(f"[graph] the bag was not closed ({host.describe()} ended with code {rc}):\n{tail(host.log)}")
            code = code or ExitCode.BAG_NOT_CLOSED
        elif rc is not None:
            say(f"[graph] bag written to {bag}")
    return code
