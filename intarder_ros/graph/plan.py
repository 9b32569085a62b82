"""What a graph run will start, decided before anything starts: the options (GraphOptions), the
nodes, the CAN gateway's process (can_gateway_plan) and the Plan (plan_run checks every input, so a
bad one is a one-line error before any process runs or any file moves).

The run itself reads top-down: plan here, start (processes.py), supervise and collect
(supervisor.py, run_graph).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .processes import node_command, ros_args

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
    from ..can.bus import check_spec

    interface, channel = check_spec(can, in_process=True)  # the check `intarder ecu` makes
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


def probe_can(can: str) -> None:
    """Open and close the `--can` bus once, as `intarder ecu` does (can.bus.probe_bus): an unreachable
    remote or a missing interface is a one-line ValueError before any process starts. Not "virtual"
    (in-process: the gateway makes it)."""
    from ..can.bus import parse_can_spec, probe_bus

    if parse_can_spec(can)[0] != "virtual":
        probe_bus(can)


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
    bag_process: bool = False  # composed: the recorder in a process of its own (default: in the container)
    rt: dict | None = None  # real-time process settings (realtime_settings.apply: rt_priority, cpus, lock_memory)
    in_process: bool = True  # composed: in-process delivery (False: every message through DDS, --dds-only)
    live_port: int | None = None  # also serve the graph on a Foxglove WebSocket there (live_view.py)
    plots: bool = True  # the harness writes overview.png and retarder.png (False: summary and signals only)
    fmu: dict | None = None  # node name -> an FMU (the shipped mapping of that node) or a mapping file (fmu_plan)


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
    fmu: dict | None = None  # node name -> (mapping file, FMU file): an fmu_node in its place, or beside the graph
    bag_composed: bool = False  # the recorder is composed into the container (it records what is handed over)


def fmu_plan(fmu: dict | None, without=()) -> dict:
    """The fmu_nodes of a run (`--fmu NAME=FILE`): name -> (mapping file, FMU file), each checked (the FMU
    is FMI 2.0 co-simulation, the mapping names only variables it has: FmuError). FILE.fmu: the shipped
    mapping for NAME (config/fmu/NAME.yaml) with that FMU; FILE.yaml: a mapping naming its own FMU. NAME
    one of MODEL_NODES replaces that node (same name, topics, rates); any other name adds a node."""
    from ..fmi import info, mapping
    from ..fmi.errors import FmuError
    from ..paths import config_dir

    out = {}
    for name, given in (fmu or {}).items():
        if not str(name).isidentifier() or name in ("can_gateway", "test_harness"):
            raise FmuError(f"--fmu {name}={given}: NAME is a model node to replace ({', '.join(MODEL_NODES)}) or a new "
                           "node's name")
        if name in without:
            raise FmuError(f"--fmu {name}={given}: {name} is also left out (--without)")
        path = Path(given).expanduser()
        if path.suffix == ".fmu":
            shipped = config_dir() / "fmu" / f"{name}.yaml"
            if not shipped.is_file():
                have = sorted(p.stem for p in (config_dir() / "fmu").glob("*.yaml"))
                raise FmuError(f"--fmu {name}={given}: no shipped mapping for {name} (config/fmu/ has {', '.join(have)}); "
                               f"give {name}=MAPPING.yaml")
            m = mapping.load(shipped, path.resolve())
        else:
            m = mapping.load(path.resolve())
        mapping.check(m, info.read(m.fmu))
        out[name] = (str(m.path), str(m.fmu))
    return out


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
        probe_can(o.can)
        sim_time = False  # the bus has its own timing: CAN runs are real time
    duration = duration_s or sc.duration_s
    if budget_s is None:
        budget_s = 120.0 + duration * (1.5 if sim_time else 1.0)
    fmu = fmu_plan(o.fmu, without)
    bag = Path(o.bag).expanduser().resolve() if o.bag else None
    if bag is not None and bag.exists() and bag.parent != out_dir:  # a bag in --out is set aside (new_run)
        raise ValueError(f"--bag {bag}: already exists; give a new path")
    if o.bag_process and not o.bag:
        raise ValueError("--bag-process needs --bag")
    return Plan(sc, str(scenario_mod.scenario_path(scenario_name)), out_dir, sim_time,
                [n for n in MODEL_NODES if n not in without], gateway, o.compose, o.rt, o.bag, duration_s, budget_s,
                o.node_params or {}, o.in_process, o.plots, fmu, bag_composed=bool(o.bag) and o.compose and not o.bag_process)
