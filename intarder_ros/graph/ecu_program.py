"""`intarder ecu --can SPEC [SCENARIO]`: the emulated EST42 retarder ECU as a program of its own.

One process (composed, one executor): the `bremsomatic_controller` node and the
`can_gateway` in role `ecu`, on a ROS domain of their own, with no harness. All
they know of the truck comes over the bus, as a real ECU's does:

    bus --CCVS1, ETC1, EEC1 (speeds)------------> gateway --/ecu/vehicle/joint_states (100 Hz)--> controller
    bus --HILIO from the HIL host (NTC)---------> gateway --/ecu/cooling/state (10 Hz)-----------> controller
    bus --HILIO lever, CCVS1 SPN 86 set speed---> gateway --/ecu/harness/inputs (10 Hz)----------> controller
    controller --/ecu/retarder/command (Ip, Ib), /controller/state--> gateway --HILIO (box), ERC1, RF--> bus

The plant runs as `intarder graph SCENARIO --can SPEC --without bremsomatic_controller`
(gateway role `plant`); a real ECU replaces this program one for one. SCENARIO
(optional) gives the controller what a scenario sets in it (the lever mapping,
the initial coolant temperature); the lever and the set speed follow the
plant's scenario over the bus.

Exit codes (exit_codes.ExitCode): 0 stopped (Ctrl-C, SIGTERM), 2 bad input (the spec, the
scenario, a bus that cannot be opened: one line), 6 the bus was lost (named; CAN_LINK, as in
`intarder graph --can`).
"""
from __future__ import annotations

import os
import sys

from ..exit_codes import ExitCode
from .plan import CONTROLLER_CAN_REMAP
from .processes import free_domain, ros_args

NODES = ("can_gateway", "bremsomatic_controller")
#: the controller reads everything from the gateway's ecu/ topics, the harness's too
ECU_REMAP = {**CONTROLLER_CAN_REMAP, "/harness/inputs": "/ecu/harness/inputs"}


def container_argv(spec: str, scenario_file: str, config: str | None) -> list[str]:
    """argv of intarder_ros.runtime.container for the ECU's two nodes."""
    import shlex

    from ..can.bus import check_spec

    interface, channel = check_spec(spec)
    gw = {"use_sim_time": False, "interface": interface, "role": "ecu", "exit_on_bus_lost": True}
    if channel:
        gw["channel"] = channel
    if config:
        gw["config"] = config
    ctrl = ros_args("bremsomatic_controller", {"use_sim_time": False, "scenario": scenario_file})
    ctrl += [a for src, dst in ECU_REMAP.items() for a in ("-r", f"{src}:={dst}")]
    args = {"can_gateway": ros_args("can_gateway", gw), "bremsomatic_controller": ctrl}
    argv = ["intarder_ecu", "--nodes", *NODES]
    for name in NODES:
        argv += ["--node-args", name, shlex.join(args[name])]
    return argv


def run_ecu(spec: str, scenario: str | None = None, domain_id: int | None = None, config: str | None = None,
            say=None) -> int:
    """Check the inputs, then run the ECU's nodes in this process until stopped; the exit code."""
    say = say or (lambda text: print(text, file=sys.stderr, flush=True))
    from ..can.bus import check_spec, probe_bus
    from ..sim import scenario as scenario_mod

    try:
        check_spec(spec)
        scenario_file = str(scenario_mod.scenario_path(scenario)) if scenario else ""
        if scenario:
            scenario_mod.load(scenario)
        if domain_id is not None and not 0 <= domain_id <= 232:
            raise ValueError(f"--domain-id {domain_id}: valid 0 .. 232")
        domain = domain_id if domain_id is not None else free_domain()
        probe_bus(spec)
    except (ValueError, scenario_mod.ScenarioError, FileNotFoundError) as exc:
        say(f"intarder ecu: error: {' '.join(str(exc).split())}")
        return ExitCode.BAD_INPUT
    os.environ["ROS_DOMAIN_ID"] = str(domain)  # before rclpy starts: this program's graph is its own
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    say(f"intarder ecu: EST42 emulator on CAN {spec}" + (f", scenario {scenario}" if scenario else "")
        + f"; ROS_DOMAIN_ID={domain}; Ctrl-C stops")
    from ..runtime.container import main as container_main

    return container_main(container_argv(spec, scenario_file, config))


def cmd_ecu(args) -> int:
    return run_ecu(args.can, args.scenario, args.domain_id, args.config)


def register(sub) -> None:
    p = sub.add_parser("ecu", help="the emulated EST42 retarder ECU as its own program on a CAN bus "
                       "(against `intarder graph SCENARIO --can SPEC --without bremsomatic_controller`)")
    p.add_argument("scenario", nargs="?", help="scenario name or YAML path: the controller's lever mapping and "
                   "initial coolant temperature (the lever and set speed come over the bus)")
    p.add_argument("--can", required=True, metavar="SPEC",
                   help="the bus shared with the plant: remote:ws://127.0.0.1:PORT/ (intarder can serve), "
                   "socketcan:can0, pcan:PCAN_USBBUS1, ... (not virtual: in-process only)")
    p.add_argument("--domain-id", type=int, metavar="N",
                   help="ROS_DOMAIN_ID of the ECU's own nodes (default: one no other process on this host uses)")
    p.add_argument("--config", metavar="YAML", help="role/TX config (default: the package's config/can_gateway.yaml)")
    p.set_defaults(func=cmd_ecu)
