"""`intarder graph`: start the nodes and supervise them.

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

import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..exit_codes import ExitCode, for_signal, signal_of
from ..runtime import realtime_settings
from ..sim.output import RUN_OUTPUTS, set_aside_previous
from .processes import (
    GraphRun,
    Interrupted,
    Proc,
    _raise_interrupted,
    container_command,
    node_command,
    ros_args,
    ros_env,
    tail,
)

MODEL_NODES = ("retarder_plant", "vehicle_dynamics", "bremsomatic_controller", "cooling_system")
ALL_NODES = MODEL_NODES + ("can_gateway", "test_harness")


# bremsomatic_controller behind the CAN bus (`--can`, both roles): its command
# goes to the gateway's ECU side and its inputs come from it
CONTROLLER_CAN_REMAP = {
    "/retarder/command": "/ecu/retarder/command",
    "/vehicle/joint_states": "/ecu/vehicle/joint_states",
    "/cooling/state": "/ecu/cooling/state",
}


def can_gateway_plan(can: str | None, can_log: str | None, without=(), params: dict | None = None) -> dict | None:
    """The can_gateway process of a `--can SPEC` run (None without --can).

    With bremsomatic_controller in the graph the gateway holds both bus roles
    in its one process (python-can's virtual bus is in-process only) and the
    controller is remapped onto its ecu/ topics, so every value crosses the
    bus; without it the gateway is the plant side of a real ECU and publishes
    /controller/state from the ECU's ERC1 for the harness.
    """
    if can is None:
        if can_log:
            raise ValueError("--can-log needs --can")
        return None
    from ..can.bus import parse_can_spec

    interface, channel = parse_can_spec(can)
    role = "plant" if "bremsomatic_controller" in without else "both"
    if role == "plant" and interface == "virtual":
        raise ValueError("--can virtual needs bremsomatic_controller (the virtual ECU): python-can's virtual bus "
                         "is in-process only; a real ECU needs a real interface, e.g. --can socketcan:can0")
    log = str(Path(can_log).expanduser().resolve()) if can_log else ""
    gw = {"use_sim_time": False, "interface": interface, "role": role}
    if channel:
        gw["channel"] = channel
    if log:
        gw["can_log"] = log
    remap = [a for src, dst in CONTROLLER_CAN_REMAP.items() for a in ("-r", f"{src}:={dst}")]
    return {
        "role": role,
        "log": log,
        "args": ros_args("can_gateway", {**gw, **(params or {})}),
        "command": node_command("can_gateway", {**gw, **(params or {})}),
        "remap": {"bremsomatic_controller": remap} if role == "both" else {},
        "expected_extra": ["bremsomatic_controller"] if role == "plant" else [],
    }


@dataclass
class GraphOptions:
    """How a scenario runs on the node graph (run_graph): the CLI, the benchmarks and the tests build one."""
    sim_time: bool = True  # the lockstep on /clock (False: real time on the wall clock)
    compose: bool = False  # the model nodes (and the CAN gateway) in one container process, else one each
    duration_s: float | None = None  # [s] of model time; None: the scenario's own
    without: tuple = ()  # nodes left out (a real ECU replaces bremsomatic_controller)
    extra_nodes: tuple = ()  # (name, command) of other processes started first
    node_params: dict | None = None  # node name -> {parameter: value}, over its parameter file
    budget_s: float | None = None  # [s wall] before the run counts as stalled (4); None: 120 s + the run
    quiet: bool = False  # no progress lines on stderr
    domain_id: int | None = None  # ROS_DOMAIN_ID; None: the environment's, else a free one
    on_started: Callable | None = None  # called with the GraphRun once every process is started
    can: str | None = None  # CAN bus spec (can/bus.py): the gateway runs, in real time
    can_log: str | None = None  # file the gateway logs its frames to (.blf, .asc, ...)
    bag: str | None = None  # a new bag folder: the recorder runs first and stops last
    rt: dict | None = None  # real-time process settings (realtime_settings.apply: rt_priority, cpus, lock_memory)
    in_process: bool = True  # composed: in-process delivery (False: every message through DDS, --dds-only)
    live_port: int | None = None  # also serve the graph on a Foxglove WebSocket there (live_view.py)
    plots: bool = True  # the harness writes overview.png and retarder.png (False: summary and signals only)


@dataclass
class Plan:
    """What a run will start, checked before anything starts (plan_run)."""
    sc: object  # sim.scenario.Scenario
    scenario_file: str
    out_dir: Path
    sim_time: bool
    models: list
    gateway: dict | None
    compose: bool
    rt: dict | None
    bag: str | None
    duration_s: float | None
    budget_s: float
    node_params: dict
    in_process: bool = True  # composed: in-process delivery (False: --dds-only, every message through DDS)
    plots: bool = True  # the harness writes the run's plots


def plan_run(scenario_name: str, out_dir: Path, o: GraphOptions) -> Plan:
    """Check every input (scenario, folders, nodes, CAN spec) and decide the processes: a ValueError
    (or ScenarioError) names the bad one before anything runs or moves."""
    from ..sim import scenario as scenario_mod

    sim_time, without, duration_s, budget_s = o.sim_time, tuple(o.without), o.duration_s, o.budget_s

    sc = scenario_mod.load(scenario_name)
    out_dir = Path(out_dir).resolve()
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {out_dir}: is a file; give a folder")
    if duration_s is not None and not (math.isfinite(duration_s) and 0.0 < duration_s <= 1e6):
        raise ValueError(f"--duration {duration_s}: valid 0 .. 1e6 [s] (more than 0)")
    unknown = set(without) - set(ALL_NODES)
    if unknown:
        raise ValueError(f"--without: unknown node(s) {sorted(unknown)}; valid: {list(MODEL_NODES)}")
    if "test_harness" in without:
        raise ValueError("--without test_harness: the harness is the run; it cannot be left out")
    gateway = can_gateway_plan(o.can, o.can_log, without, (o.node_params or {}).get("can_gateway"))
    if gateway is not None:
        sim_time = False  # the bus has its own timing: CAN runs are real time
    duration = duration_s or sc.duration_s
    if budget_s is None:
        budget_s = 120.0 + duration * (1.5 if sim_time else 1.0)
    return Plan(sc, str(scenario_mod.scenario_path(scenario_name)), out_dir, sim_time,
                [n for n in MODEL_NODES if n not in without], gateway, o.compose, o.rt, o.bag, duration_s, budget_s,
                o.node_params or {}, o.in_process, o.plots)


def start_processes(plan: Plan, g: GraphRun, extra_nodes) -> Proc:
    """Start the extra nodes, the model nodes (composed or one per node), then the harness; returns it."""
    for name, cmd in extra_nodes:
        g.start(name, cmd)
    common = {"use_sim_time": plan.sim_time, "scenario": plan.scenario_file}
    ckpt = plan.out_dir / "checkpoints" / "cooling_system.ckpt"
    ckpt.parent.mkdir(exist_ok=True)
    ckpt.unlink(missing_ok=True)  # a checkpoint is for restarts within this run only
    # a fresh graph: every model node starts at step 0 (nothing to join; a stray publisher on a consumer
    # topic must not move a node's start)
    per_node = {n: {"join_running": False} for n in plan.models}
    per_node["cooling_system"] = {**per_node.get("cooling_system", {}), "checkpoint_file": str(ckpt)}
    gw = plan.gateway
    loop_args = {n: ros_args(n, {**common, **per_node.get(n, {}), **plan.node_params.get(n, {})})
                 + (gw["remap"].get(n, []) if gw is not None else []) for n in plan.models}
    if plan.compose:
        hosted = {"can_gateway": gw["args"], **loop_args} if gw is not None else dict(loop_args)
        if hosted:
            g.start("container", container_command(hosted, plan.rt, plan.in_process), nodes=tuple(hosted))
    else:
        if gw is not None:
            g.start("can_gateway", gw["command"])
        rt_env = realtime_settings.env_for(**(plan.rt or {}))
        for n in plan.models:
            g.start(n, [sys.executable, "-m", f"intarder_ros.nodes.{n}", "--ros-args", *loop_args[n]], env=rt_env)
    expected = (list(plan.models) + (gw["expected_extra"] if gw else [])) or ["vehicle_dynamics"]
    return g.start("test_harness", node_command("test_harness", {
        **common, "output_dir": str(plan.out_dir), "expected_nodes": expected,
        "duration_s": float(plan.duration_s or 0.0),
        # with a bag the harness waits for the recorder: in sim time it paces the slots by the recorder's
        # progress, in real time slot 0 waits until it has matched every publisher (test_harness)
        "wait_for_recorder": bool(plan.bag), "plots": plan.plots,
        **plan.node_params.get("test_harness", {})}))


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


def collect(g: GraphRun, recorder: Proc | None, bag: str | None, code: int, say) -> int:
    """Stop everything: the nodes first (the harness writes its summary), then the recorder, which closes
    the bag (5 if it could not); nothing is left running."""
    if recorder is not None and recorder.popen.poll() is None:
        g.stop_all(grace_s=5.0, keep=(recorder,))
        rc = _stop_recorder(recorder)
        if rc != 0:
            say(f"[graph] the bag recorder ended with code {rc}:\n{tail(recorder.log)}")
            code = code or ExitCode.BAG_NOT_CLOSED
        else:
            say(f"[graph] bag written to {bag}")
    g.stop_all()
    return code


def run_graph(scenario_name: str, out_dir: Path, options: GraphOptions | None = None) -> int:
    """Run a scenario on the node graph as `options` say (GraphOptions; None: its defaults); returns
    the exit code (see module doc): plan, start, supervise, collect."""
    o = GraphOptions() if options is None else options
    plan = plan_run(scenario_name, out_dir, o)
    bag, quiet, compose, can = o.bag, o.quiet, o.compose, o.can
    plan.out_dir.mkdir(parents=True, exist_ok=True)
    # a rerun into the same folder: what this run will write is moved aside first, so a failed run
    # never leaves the previous run's summary and plots looking like its own
    set_aside_previous(plan.out_dir, RUN_OUTPUTS + ("logs", "checkpoints")
                       + (("bag",) if bag and Path(bag).resolve().parent == plan.out_dir else ()))
    g = GraphRun(out_dir=plan.out_dir, env=ros_env(o.domain_id))
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    code = ExitCode.OK
    handlers = {}
    if threading.current_thread() is threading.main_thread():  # signal handlers live in the main thread
        handlers = {sig: signal.signal(sig, _raise_interrupted) for sig in (signal.SIGTERM, signal.SIGHUP)}
    recorder = None
    try:
        if bag:
            recorder = _start_recorder(g, Path(bag), plan.sim_time, say)
        if o.live_port is not None:
            from ..nodes.live_view import start_in_graph

            start_in_graph(g, o.live_port, say)
        harness = start_processes(plan, g, o.extra_nodes)
        if o.on_started is not None:
            o.on_started(g)
        say(f"[graph] {plan.sc.name}: {len(g.procs)} processes ({'composed' if compose else 'one per node'}), "
            f"{'sim time (lockstep)' if plan.sim_time else 'real time'}, "
            f"ROS_DOMAIN_ID={g.env['ROS_DOMAIN_ID']}, logs in {plan.out_dir / 'logs'}")
        if plan.gateway is not None:
            say(f"[graph] CAN {can}: can_gateway role {plan.gateway['role']}"
                + (f", frames to {plan.gateway['log']}" if plan.gateway["log"] else ""))
        code = supervise(plan, g, harness, say, quiet)
    except KeyboardInterrupt:
        say("[graph] interrupted; stopping the graph")
        code = ExitCode.INTERRUPTED
    except Interrupted as exc:
        say(f"[graph] {exc}; stopping the graph")
        code = for_signal(exc.signum)
    finally:
        for sig, old in handlers.items():  # a second signal while stopping: default action, as before
            signal.signal(sig, old)
        code = collect(g, recorder, bag, code, say)
    return code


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


def _start_recorder(g: GraphRun, bag: Path, sim_time: bool, say) -> Proc:
    """Start the bag recorder first and wait until it subscribes (its subscriptions are
    volatile: what is published before it is up would be missing from the bag)."""
    from ..bags.recording import recorder_command

    bag = bag.resolve()
    if bag.exists():
        raise ValueError(f"--bag {bag}: already exists; give a new path")
    # in sim time the harness paces the lockstep by the recorder's progress: nothing is lost
    # the loop topics are transient local in sim time only (base.loop_qos): a transient-local
    # subscription would not match real time's volatile publishers
    params = (f"transient_local:={'true' if sim_time else 'false'}",) + (("progress:=true",) if sim_time else
                                                                         ("report_matched:=true",))
    rec = g.start("bag_recorder", recorder_command(bag, sim_time=sim_time, header_stamps=sim_time, params=params))
    end = time.monotonic() + 30.0
    while time.monotonic() < end:
        if rec.popen.poll() is not None:
            raise RuntimeError(f"bag recorder failed (exit {rec.popen.returncode}):\n{tail(rec.log)}")
        if "recording" in tail(rec.log, 30):
            return rec
        time.sleep(0.1)
    raise RuntimeError(f"bag recorder did not start within 30 s:\n{tail(rec.log)}")


def _stop_recorder(rec: Proc, timeout_s: float = 60.0) -> int:
    try:
        os.killpg(rec.popen.pid, signal.SIGINT)
    except ProcessLookupError:
        pass
    try:
        return rec.popen.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(rec.popen.pid, signal.SIGKILL)
        return -signal.SIGKILL
