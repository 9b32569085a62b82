"""The processes of a graph run: their environment (loopback DDS, a free ROS domain), their command
lines (a node alone, the container), and starting and stopping them (GraphRun: every process in its
own session, SIGTERM to each if the supervisor dies, SIGINT then SIGTERM then SIGKILL to stop).
graph.py decides what to start and supervises the run.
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
    (name -> that node's own ROS arguments), in that order; in_process False: `--dds-only`."""
    cmd = [sys.executable, "-m", "intarder_ros.runtime.container", "--nodes", *node_args]
    if not in_process:
        cmd.append("--dds-only")
    for name, args in node_args.items():
        if args:
            cmd += ["--node-args", name, shlex.join(args)]
    s = settings or {}
    if s.get("rt_priority"):
        cmd += ["--rt-priority", str(int(s["rt_priority"]))]
    if s.get("cpus"):
        cmd += ["--cpus", str(s["cpus"])]
    if s.get("lock_memory"):
        cmd += ["--lock-memory"]
    return cmd


class Interrupted(Exception):
    """SIGTERM or SIGHUP reached the supervisor."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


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
