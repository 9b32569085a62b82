"""`intarder ecu --can SPEC [SCENARIO]`: the emulated EST42 retarder ECU as a program of its own.

One process (composed, one executor): the `bremsomatic_controller` node and the
`can_gateway` in role `ecu`, on a ROS domain of their own, with no harness. All
they know of the truck comes over the bus, as a real ECU's does:

    bus --CCVS1, ETC1, EEC1 (speeds)------------> gateway --/ecu/vehicle/joint_states (100 Hz)--> controller
    bus --HILIO from the HIL host (NTC)---------> gateway --/ecu/cooling/state (10 Hz)-----------> controller
    bus --HILIO lever, CCVS1 SPN 86 set speed---> gateway --/ecu/harness/inputs (10 Hz)----------> controller
    controller --/ecu/retarder/command (Ip, Ib), /controller/state--> gateway --HILIO (box), ERC1, RF--> bus

Terminal 15: this process is the ECU's power supply (can.ignition.EcuPower). It reads the ignition line
the HIL host sends in its HILIO and runs the two nodes in a child process while the line is on (or not
switched, or no host heard yet); when it goes off the child is killed (the power is cut: nothing more
from the ECU or its I/O box on the bus), when it goes on a new child starts: a cold start, model state
from zero, address claims again. The plant switches the line off and on at the start of every run
(`ignition_off_s` in can_gateway.yaml), so each run starts with a fresh ECU.

The plant runs as `intarder graph SCENARIO --can SPEC --without bremsomatic_controller`
(gateway role `plant`); a real ECU replaces this program one for one. SCENARIO
(optional) gives the controller what a scenario sets in it (the lever mapping,
the initial coolant temperature); the lever and the set speed follow the
plant's scenario over the bus.

Exit codes (exit_codes.ExitCode): 0 stopped (Ctrl-C, SIGTERM), 2 bad input (the spec, the
scenario, a bus that cannot be opened: one line), 6 the bus was lost (named; CAN_LINK, as in
`intarder graph --can`); an ECU child that ends by itself ends the program with its code.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from ..exit_codes import ExitCode
from .plan import CONTROLLER_CAN_REMAP
from .processes import free_domain, ros_args

NODES = ("can_gateway", "bremsomatic_controller")
#: the controller reads everything from the gateway's ecu/ topics, the harness's too
ECU_REMAP = {**CONTROLLER_CAN_REMAP, "/harness/inputs": "/ecu/harness/inputs"}


def check_config(config: str | None) -> None:
    """The ECU role's config, checked against the DBC before anything starts (ConfigError: a ValueError)."""
    import yaml

    from ..can.config import load_role_config
    from ..can.dbc import load as load_codec

    try:
        load_role_config("ecu", config).validate(load_codec())
    except OSError as exc:
        raise ValueError(f"--config {config}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"--config {config}: not YAML: {exc}") from None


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
        check_config(config)
        probe_bus(spec)
    except (ValueError, scenario_mod.ScenarioError, FileNotFoundError) as exc:
        say(f"intarder ecu: error: {' '.join(str(exc).split())}")
        return ExitCode.BAD_INPUT
    os.environ["ROS_DOMAIN_ID"] = str(domain)  # before rclpy starts: this program's graph is its own
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    say(f"intarder ecu: EST42 emulator on CAN {spec}" + (f", scenario {scenario}" if scenario else "")
        + f"; ROS_DOMAIN_ID={domain}; Ctrl-C stops")
    return power_supply(spec, container_argv(spec, scenario_file, config), config, say)


class EcuProcess:
    """One power-on of the ECU: its nodes in a child process (the container), in this process group (a
    Ctrl-C reaches it too). kill(): the power is cut (SIGKILL); poll(): None while it runs, else its code."""

    def __init__(self, argv: list[str]):
        self.proc = subprocess.Popen([sys.executable, "-m", "intarder_ros.runtime.container", *argv[1:]])

    def poll(self) -> int | None:
        return self.proc.poll()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()

    def stop(self, sig: int, timeout_s: float = 15.0) -> int:
        """End it as a stop of the program (SIGINT / SIGTERM, then SIGKILL after timeout_s); its exit code."""
        try:  # a Ctrl-C reached it too (one process group): give it the time to end by itself first
            return self.proc.wait(3.0)
        except subprocess.TimeoutExpired:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        return self.proc.wait()


#: interfaces on which the supply's own bus beside the nodes' sees every frame (can_gateway's shared-channel ones)
LINE_INTERFACES = ("remote", "socketcan")


class _NoLine:
    """The supply's bus where it cannot have one: nothing is ever heard, so the ECU stays powered."""

    def recv(self, timeout=None):
        time.sleep(timeout or 0.0)
        return None

    def shutdown(self) -> None:
        pass


def _host_address(config: str | None) -> int:
    """The HIL host's source address: the sender of the HILIO the ECU role reads (config `rx`)."""
    from ..can.config import load_role_config
    from ..can.dbc import load as load_codec

    entry = next(e for e in load_role_config("ecu", config).rx if e.message == "HILIO")
    return entry.address if entry.address is not None else load_codec().node_address(entry.sender)


def power_supply(spec: str, argv: list[str], config: str | None, say) -> int:
    """Run the ECU's nodes as terminal 15 says (the module docstring) until stopped; the exit code."""
    from ..can.bus import is_bus_lost, open_bus, parse_can_spec
    from ..can.dbc import load as load_codec
    from ..can.ignition import EcuPower

    stopped: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stopped.append(signum))
    interface = parse_can_spec(spec)[0]
    if interface in LINE_INTERFACES:
        try:
            bus = open_bus(spec)
        except Exception as exc:  # as probe_bus: one line
            say(f"intarder ecu: error: cannot open CAN bus {spec!r}: {' '.join(str(exc).split()) or type(exc).__name__}")
            return ExitCode.BAD_INPUT
    else:  # one handle per channel (PCAN, Kvaser, Vector, ...): the nodes' bus would be refused
        say(f"intarder ecu: note: terminal 15 is not followed on {interface} (a second handle on the channel is "
            "not assured): the ECU stays powered")
        bus = _NoLine()
    power = EcuPower(bus, load_codec(), _host_address(config), lambda: EcuProcess(argv))
    try:
        return _supply(power, spec, stopped, say, is_bus_lost)
    finally:
        if power.ecu is not None:
            power.ecu.stop(stopped[0] if stopped else signal.SIGTERM)
        bus.shutdown()


def _supply(power, spec: str, stopped: list, say, is_bus_lost) -> int:
    was = None
    while not stopped:
        try:
            power.step(0.05)
        except Exception as exc:  # the bus is gone (a remote server stopped, the adapter unplugged)
            if not is_bus_lost(exc):
                raise
            return _bus_lost(power, spec, exc, say)
        if power.powered != was:
            if was is not None:
                say("intarder ecu: ignition (terminal 15) " + (
                    "on: the ECU starts afresh" if power.powered else "off: the ECU is powered down"
                    + (" (the HIL host fell silent)" if power.host_silent else "")))
            was = power.powered
        code = power.exit_code()
        if code is not None:  # the ECU ended by itself (its bus lost: 6, named in its log)
            power.ecu = None
            return code
    return ExitCode.OK


def _bus_lost(power, spec: str, exc: BaseException, say) -> int:
    """The supply's bus is lost: a running ECU names it and ends with 6 itself; an ECU that is off cannot."""
    if power.ecu is not None:
        end = time.monotonic() + 10.0
        while power.ecu.poll() is None and time.monotonic() < end:
            time.sleep(0.1)
        if power.ecu.poll() is not None:
            code, power.ecu = power.ecu.poll(), None
            return code
    say(f"intarder ecu: CAN bus {spec} lost: {' '.join(str(exc).split())}; the ECU stops")
    return ExitCode.CAN_LINK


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
