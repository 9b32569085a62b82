"""The processes of a graph run: their environment (loopback DDS, a free ROS domain), their command
lines (a node alone, the container), starting and stopping them (GraphRun: every process in its
own session, SIGTERM to each if the supervisor dies, SIGINT then SIGTERM then SIGKILL to stop), and
starting a run's processes in their order (start_run: the recorder, the live view, the nodes, the
harness). plan.py decides what to start; supervisor.py supervises the run and stops it.
"""
from __future__ import annotations

import os
import random
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..paths import config_dir
from ..procfs import stopped
from ..runtime import realtime_settings


def domains_in_use() -> set[int]:
    """The ROS_DOMAIN_IDs of the processes on this host that we may read (Linux /proc): another graph,
    a ros2 CLI, a bench. A process whose environment we may not read is not seen."""
    used = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            env = (d / "environ").read_bytes()
        except OSError:
            continue
        for item in env.split(b"\0"):
            if item.startswith(b"ROS_DOMAIN_ID="):
                try:
                    used.add(int(item[len(b"ROS_DOMAIN_ID="):]))
                except ValueError:
                    pass
    return used


def free_domain(lo: int = 10, hi: int = 99) -> int:
    """A ROS_DOMAIN_ID in lo..hi that no other process on the host uses, or ValueError saying so."""
    free = sorted(set(range(lo, hi + 1)) - domains_in_use())
    if not free:
        raise ValueError(f"every ROS_DOMAIN_ID in {lo}..{hi} is in use on this host: set ROS_DOMAIN_ID yourself")
    return random.choice(free)


def ros_env(domain_id: int | None = None) -> dict:
    """Environment for ROS processes: loopback-only discovery, a per-run domain (one that no other
    process on the host uses, when ROS_DOMAIN_ID is not set)."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    elif "ROS_DOMAIN_ID" not in env:
        env["ROS_DOMAIN_ID"] = str(free_domain())
    env.setdefault("MPLBACKEND", "Agg")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def ros_args(name: str, params: dict, params_file: bool = True) -> list[str]:
    """A node's ROS arguments (after --ros-args): its package parameter file, then `params`."""
    args = []
    f = config_dir() / f"{name}.param.yaml"
    if params_file and f.exists():
        args += ["--params-file", str(f)]
    for k, v in params.items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, (list, tuple)):
            v = "[" + ",".join(str(x) for x in v) + "]"
        args += ["-p", f"{k}:={v}"]
    return args


def node_command(name: str, params: dict, params_file: bool = True) -> list[str]:
    return [sys.executable, "-m", f"intarder_ros.nodes.{name}", "--ros-args", *ros_args(name, params, params_file)]


def container_command(node_args: dict[str, list[str]], settings: dict | None = None,
                      in_process: bool = True) -> list[str]:
    """The container process (intarder_ros.runtime.container) hosting the nodes of `node_args`
    (name, or KIND:NAME, -> that node's own ROS arguments), in that order; in_process False: `--dds-only`."""
    cmd = [sys.executable, "-m", "intarder_ros.runtime.container", "--nodes", *node_args]
    if not in_process:
        cmd.append("--dds-only")
    for entry, args in node_args.items():  # an entry KIND:NAME takes its arguments by NAME
        if args:
            cmd += ["--node-args", entry.rpartition(":")[2], shlex.join(args)]
    s = settings or {}
    if s.get("rt_priority"):
        cmd += ["--rt-priority", str(int(s["rt_priority"]))]
    if s.get("cpus"):
        cmd += ["--cpus", str(s["cpus"])]
    if s.get("lock_memory"):
        cmd += ["--lock-memory"]
    return cmd


def _die_with_parent() -> None:
    """In the child before exec (Linux): SIGTERM when the supervisor dies, however it dies."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the signal handlers still stop the graph
        pass


# The processes of a run that step no model: they import the models only for their layouts and
# parameters, so njit is a pass-through there (models/jit.py, INTARDER_NO_NUMBA) and each start is
# spared numba's import (0.6 CPU-s here; a one-process-per-node run starts 5-8 processes on 2 cores).
# Not the harness: up 0.6 s sooner, it delayed the first slot of a one-process-per-node sim-time run
# by 1.5-2 s (0.1 s runs, two sets of 6: the first slot at 4.9-5.7 s against 3.0-3.9 s, and 5.1-5.4 s
# against 3.9-4.4 s; why is not known).
STEP_NO_MODEL = frozenset({"bag_recorder", "can_gateway", "live_view"})
NO_MODEL_ENV = {"INTARDER_NO_NUMBA": "1"}


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen
    log: Path
    nodes: tuple = ()  # the nodes a container process hosts (empty: the process is the node `name`)
    optional: bool = False  # a viewer (live_view): its end does not stop the run

    def describe(self) -> str:
        return f"composed process {self.name} ({', '.join(self.nodes)})" if self.nodes else f"node {self.name}"


@dataclass
class GraphRun:
    out_dir: Path
    procs: list = field(default_factory=list)
    env: dict = field(default_factory=dict)
    recorder: Proc | None = None  # the bag recorder once it records (start_recorder): it is stopped last
    recorder_host: Proc | None = None  # the container the recorder is composed into (its exit code says the bag)

    def start(self, name: str, cmd: list[str], nodes: tuple = (), env: dict | None = None) -> Proc:
        log = self.out_dir / "logs" / f"{name}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        fh = open(log, "w")
        own = NO_MODEL_ENV if name in STEP_NO_MODEL else {}
        p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env={**self.env, **own, **(env or {})},
                             start_new_session=True,
                             preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
        fh.close()
        proc = Proc(name, p, log, tuple(nodes))
        self.procs.append(proc)
        return proc

    def stop_all(self, grace_s: float = 5.0, keep=()) -> None:
        """SIGINT, then SIGTERM, then SIGKILL: nothing survives (but `keep`). A node stopped by SIGSTOP
        (a hung node in the fault tests, a debugger's stop) acts on no signal until it is continued: it
        gets SIGCONT after the signal, so it ends as cleanly as the others, not after the grace times."""
        for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            alive = [p for p in self.procs if p.popen.poll() is None and p not in keep]
            if not alive:
                return
            for p in alive:
                try:
                    os.killpg(p.popen.pid, sig)
                    if sig != signal.SIGKILL and stopped(p.popen.pid):
                        os.killpg(p.popen.pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
            end = time.monotonic() + wait
            while time.monotonic() < end and any(p.popen.poll() is None for p in alive):
                time.sleep(0.05)


def tail(path: Path, n: int = 15) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if "RTPS_TRANSPORT_SHM" not in ln]
    except OSError:
        return ""
    return "\n".join(lines[-n:])


def new_run(plan, domain_id: int | None = None) -> GraphRun:
    """The run's folder and environment (plan: plan.Plan). A rerun into the same folder: what this run
    will write is moved aside first, so a failed run never leaves the previous run's summary and plots
    looking like its own."""
    from ..sim.output import RUN_OUTPUTS, set_aside_previous  # numpy: not for every `intarder` command's start

    plan.out_dir.mkdir(parents=True, exist_ok=True)
    bag = plan.bag
    set_aside_previous(plan.out_dir, RUN_OUTPUTS + ("logs", "checkpoints")
                       + (("bag",) if bag and Path(bag).resolve().parent == plan.out_dir else ()))
    return GraphRun(out_dir=plan.out_dir, env=ros_env(domain_id))


def start_run(plan, g: GraphRun, o, say) -> Proc:
    """Start the run's processes in order (plan: plan.Plan, o: its plan.GraphOptions): the bag recorder
    first (it must record from the start), the live view, the nodes and last the harness; says what
    runs. Returns the harness, whose verdict the supervisor waits for."""
    if plan.bag and not plan.bag_composed:
        g.recorder = start_recorder(g, Path(plan.bag), plan.sim_time, say)
    if o.live_port is not None:
        from ..nodes.live_view import start_in_graph

        start_in_graph(g, o.live_port, say)
    harness = start_processes(plan, g, o.extra_nodes)
    if o.on_started is not None:
        o.on_started(g)
    say(f"[graph] {plan.sc.name}: {len(g.procs)} processes ({'composed' if plan.compose else 'one per node'}), "
        f"{'sim time (lockstep)' if plan.sim_time else 'real time'}, "
        f"ROS_DOMAIN_ID={g.env['ROS_DOMAIN_ID']}, logs in {plan.out_dir / 'logs'}")
    if plan.gateway is not None:
        say(f"[graph] CAN {o.can}: can_gateway role {plan.gateway['role']}"
            + (f", frames to {plan.gateway['log']}" if plan.gateway["log"] else ""))
        if note := can_bag_note(plan):
            say(note)
    return harness


def can_bag_note(plan) -> str | None:
    """The console's note when a CAN run's bag cannot hold the frames (/can/tx, /can/rx): they reach the bag
    only from a recorder composed beside the gateway (the default), never through DDS."""
    if plan.gateway is None or not plan.bag or plan.bag_composed:
        return None
    why = "--separate" if not plan.compose else "--bag-process"
    return (f"[graph] note: the CAN frames are not in the bag ({why}: the recorder runs in a process of its own); "
            f"/can/tx and /can/rx need it composed beside the gateway (the default)")


def start_processes(plan, g: GraphRun, extra_nodes) -> Proc:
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
    fmu = plan.fmu or {}
    for n, (mapping, path) in fmu.items():  # an fmu_node in the node's place (or beside the graph)
        loop_args[n] = ros_args("fmu_node", {**common, "join_running": False, "mapping": mapping, "fmu": path,
                                             **plan.node_params.get(n, {})}, params_file=False) \
            + (gw["remap"].get(n, []) if gw is not None else [])
    if plan.compose:
        hosted = {(f"fmu_node:{n}" if n in fmu else n): a for n, a in loop_args.items()}
        hosted = {"can_gateway": gw["args"], **hosted} if gw is not None else hosted
        if plan.bag_composed:  # built first: subscribed before any node publishes
            from ..bags.recording import recorder_params

            hosted = {"bag_recorder": recorder_params(Path(plan.bag).resolve(), sim_time=plan.sim_time,
                                                      header_stamps=plan.sim_time, params=recorder_extra(plan.sim_time)),
                      **hosted}
        if hosted:
            g.start("container", container_command(hosted, plan.rt, plan.in_process),
                    nodes=tuple(e.rpartition(":")[2] for e in hosted))
            if plan.bag_composed:
                g.recorder_host = g.procs[-1]
    else:
        if gw is not None:
            g.start("can_gateway", gw["command"])
        rt_env = realtime_settings.env_for(**(plan.rt or {}))
        for n, a in loop_args.items():
            module, own = ("fmu_node", ["-r", f"__node:={n}"]) if n in fmu else (n, [])
            g.start(n, [sys.executable, "-m", f"intarder_ros.nodes.{module}", "--ros-args", *a, *own], env=rt_env)
    expected = (list(plan.models) + (gw["expected_extra"] if gw else [])) or ["vehicle_dynamics"]
    return g.start("test_harness", node_command("test_harness", {
        **common, "output_dir": str(plan.out_dir), "expected_nodes": expected,
        "duration_s": float(plan.duration_s or 0.0),
        # with a bag the harness waits for the recorder: in sim time it paces the slots by the recorder's
        # progress, in real time slot 0 waits until it has matched every publisher (test_harness)
        "wait_for_recorder": bool(plan.bag), "plots": plan.plots,
        **plan.node_params.get("test_harness", {})}))


def recorder_extra(sim_time: bool) -> tuple[str, ...]:
    """The recorder's parameters in a graph run (its own process or composed): in sim time the harness
    paces the lockstep by the recorder's progress, so nothing is lost; in real time slot 0 waits until
    it has matched every publisher. The loop topics are transient local in sim time only (qos.loop_qos):
    a transient-local subscription would not match real time's volatile publishers."""
    return (f"transient_local:={'true' if sim_time else 'false'}",) + (
        ("progress:=true",) if sim_time else ("report_matched:=true",))


def start_recorder(g: GraphRun, bag: Path, sim_time: bool, say) -> Proc:
    """Start the bag recorder first and wait until it subscribes (its subscriptions are
    volatile: what is published before it is up would be missing from the bag)."""
    from ..bags.recording import recorder_command

    rec = g.start("bag_recorder", recorder_command(bag.resolve(), sim_time=sim_time, header_stamps=sim_time,
                                                   params=recorder_extra(sim_time)))
    end = time.monotonic() + 30.0
    while time.monotonic() < end:
        if rec.popen.poll() is not None:
            raise RuntimeError(f"bag recorder failed (exit {rec.popen.returncode}):\n{tail(rec.log)}")
        if "recording" in tail(rec.log, 30):
            return rec
        time.sleep(0.1)
    raise RuntimeError(f"bag recorder did not start within 30 s:\n{tail(rec.log)}")


def stop_recorder(rec: Proc, timeout_s: float = 60.0) -> int:
    try:
        os.killpg(rec.popen.pid, signal.SIGINT)
    except ProcessLookupError:
        pass
    try:
        return rec.popen.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(rec.popen.pid, signal.SIGKILL)
        return -signal.SIGKILL
