"""intarder_container: several of the graph's nodes composed in one process, on one executor.

    ros2 run intarder_ros intarder_container --nodes retarder_plant vehicle_dynamics \\
        bremsomatic_controller cooling_system --ros-args -p scenario:=mountain_sine

Each node stays a node of its own: its name, parameters (declared and
validated by itself), logger, /diagnostics status and topics are those it has
when started alone (`ros2 run intarder_ros retarder_plant`), and the nodes
talk only over their ROS topics, so `ros2 topic echo`, a bag recorder or a
real ECU's gateway sees the same graph. What changes is the cost: one process,
one executor thread (and in real time one cycle thread that steps the 1 kHz nodes:
cycle.py) and one DDS participant instead of one each, and a message
between two composed nodes is handed over in the process without DDS
(intra_process.py: in-process delivery, the container's choice; it goes out on DDS as
well when something outside the process subscribes).

Arguments:
- `--nodes NAME ...`: which nodes (any of NODES), built in that order; `KIND:NAME` builds a node of
  KIND named NAME (`fmu_node:cooling_system`: an FMU in place of cooling_system, its ROS name remapped);
- `--node-args NAME 'ARGS'` (repeatable): ROS arguments for that node only,
  e.g. `--node-args retarder_plant '--params-file f.yaml -p rate_hz:=1000.0 -r a:=b'`;
  they take precedence over the process-wide `--ros-args` (which every node sees);
- `--dds-only`: no in-process delivery (every message through DDS, as before it existed);
- `--rt-priority N`, `--cpus LIST`, `--lock-memory`: the real-time process
  settings of intarder_ros.runtime.realtime_settings (granted or refused quietly, reported
  on /diagnostics).
Exit code: that of runner.run_nodes (0, the harness's 1, 2 for a node that
cannot start, naming it).
"""
from __future__ import annotations

import argparse
import functools
import importlib
import shlex
import sys

from ..exit_codes import ExitCode
from . import intra_process
from .cycle import Cycle
from .process import NodeProcess
from .runner import run_nodes

#: node name -> class in intarder_ros.nodes.<name>
NODES = {
    "retarder_plant": "RetarderPlant",
    "vehicle_dynamics": "VehicleDynamics",
    "bremsomatic_controller": "BremsomaticController",
    "cooling_system": "CoolingSystem",
    "can_gateway": "CanGateway",
    "test_harness": "TestHarness",
    "fmu_node": "FmuNode",
    "bag_recorder": "BagRecorder",
}


def node_class(name: str):
    return getattr(importlib.import_module(f"intarder_ros.nodes.{name}"), NODES[name])


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="intarder_container",
                                description="Run several intarder_ros nodes in one process on one executor.")
    p.add_argument("--nodes", nargs="+", required=True, metavar="NODE", help=f"nodes to compose: {', '.join(NODES)}")
    p.add_argument("--node-args", nargs=2, action="append", default=[], metavar=("NODE", "ARGS"),
                   help="ROS arguments for one node only (quoted), e.g. '--params-file f.yaml -p k:=v'")
    p.add_argument("--dds-only", action="store_true",
                   help="no in-process delivery: the composed nodes' messages go through DDS")
    p.add_argument("--rt-priority", type=int, metavar="N", help="SCHED_FIFO priority 1..99 (if permitted)")
    p.add_argument("--cpus", metavar="LIST", help="CPU affinity, e.g. 1 or 0,1")
    p.add_argument("--lock-memory", action="store_true", help="mlockall (if permitted)")
    return p


def _entry(entry: str) -> tuple[str, str]:
    """(kind, name) of a --nodes entry: NAME, or KIND:NAME for a node of KIND named NAME."""
    kind, _, name = entry.partition(":")
    return (kind, name or kind)


def factories(nodes: list[str], node_args: list) -> list:
    """One factory per node: its class with its own --ros-args (rclpy's Node cli_args)."""
    entries = [_entry(n) for n in nodes]
    unknown = [n for n, (kind, name) in zip(nodes, entries) if kind not in NODES or not name.isidentifier()]
    if unknown:
        raise ValueError(f"--nodes: unknown node(s) {unknown}; valid: {list(NODES)}, or KIND:NAME")
    names = [name for _, name in entries]
    if len(set(names)) != len(names):
        raise ValueError(f"--nodes: a node named twice in {nodes}")
    own: dict[str, list[str]] = {}
    for name, args in node_args:
        if name not in names:
            raise ValueError(f"--node-args {name}: not one of --nodes {names}")
        own.setdefault(name, []).extend(shlex.split(args))
    out = []
    for kind, name in entries:
        args = (["-r", f"__node:={name}"] if name != kind else []) + own.get(name, [])
        kwargs = {"cli_args": ["--ros-args", *args]} if args else {}
        f = functools.partial(node_class(kind), **kwargs)
        f.node_name = name  # what runner.run_nodes names in a start-up error
        out.append(f)
    return out


def main(args=None) -> int:
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if args is None else args)
    opts = parser().parse_args(remove_ros_args(argv)[1:])
    try:
        fs = factories(opts.nodes, opts.node_args)
    except ValueError as exc:
        print(f"intarder_container: error: {exc}", file=sys.stderr, flush=True)
        return ExitCode.BAD_INPUT
    # the real-time settings: from these flags only (realtime_settings.py), never the environment
    settings = {"rt_priority": opts.rt_priority, "cpus": opts.cpus, "lock_memory": opts.lock_memory}
    # the real-time 1 kHz nodes step on the cycle's thread (cycle.py), not on an executor timer
    if opts.dds_only:
        process = NodeProcess(intra_status=intra_process.turned_off("--dds-only"), cycle=Cycle())
    else:  # before rclpy.init: the participant is made to ignore its own endpoints
        manager, status = intra_process.enable()
        process = NodeProcess(intra=manager, intra_status=status, cycle=Cycle())
    return run_nodes(fs, args=argv, settings=settings, process=process)


if __name__ == "__main__":
    sys.exit(main())
