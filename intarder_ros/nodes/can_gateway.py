"""can_gateway: the truck's J1939 bus around the retarder ECU (intarder_ros.can) as a ROS node.

Roles (parameter `role`):
- plant: a real (or separate virtual) retarder ECU is on the bus. The node
  (gateway/plant_topics.py) sends the vehicle frames from /vehicle/state and
  /cooling/state (PlantSide.update) and publishes the ECU's command as /retarder/command at
  `rate_hz` (1 kHz, wall timer) from PlantSide.command() - or, with
  `vehicle_joint_states` (speeds from the 1 kHz vehicle topic), on each vehicle
  step, with no timer of its own (one pacing clock); ECU silence longer
  than `ecu_timeout_s` gives a zero command and an ERROR on /diagnostics,
  until frames return. It also publishes /controller/state from ERC1, so the
  test harness records the ECU's view when bremsomatic_controller is left out.
- ecu: a virtual ECU on the bus (gateway/ecu_topics.py). The emulated controller's outputs
  (ecu/retarder/command, /controller/state, /harness/inputs lever, and the
  retarder's actual torque from /retarder/state) go on the bus through
  EcuSide.update; what the bus says about the vehicle is published as
  ecu/vehicle/joint_states and ecu/cooling/state, the inputs of a controller
  remapped onto them.
- both: the two roles in one process on two buses of the same channel (what
  python-can's in-process `virtual` interface needs; `intarder graph --can
  virtual` runs this), giving the whole path controller -> CAN -> plant.

CAN runs in real time only: the bus has its own timing (use_sim_time is
ignored, with a WARN). With no `interface` the node starts, reports "no bus
configured" (WARN) on /diagnostics and does nothing else.

Topic names are relative (default namespace: /retarder/command, ...), so
`--ros-args -r __ns:=/bench2` moves a second gateway's topics out of the way.
/diagnostics carries one status: the worst of the roles' status() levels and
the node's own input checks, with every role counter as `plant.<key>` /
`ecu.<key>`. Parameters and topics: doc/can.md, "The can_gateway node".
"""
from __future__ import annotations

import sys
from pathlib import Path

import can
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from sensor_msgs.msg import Joy
from std_msgs.msg import UInt8MultiArray

from ..can.bus import DEFAULT_BITRATE, DEFAULT_VIRTUAL_CHANNEL, open_bus
from ..can.config import ConfigError, load_role_config
from ..can.log import CanLogRecorder, CanLogWriter
from ..can.roles import make_role
from ..can.status import Level
from ..exit_codes import ExitCode
from ..runtime import harness_inputs
from ..runtime.graph_node import WARN, Condition, GraphNode
from ..runtime.messages import InputError
from ..runtime.runner import run
from .gateway import ecu_silence
from .gateway.bag_frames import BagFrames
from .gateway.callbacks import SilenceWarnings, guarded, subscribe
from .gateway.ecu_topics import EcuTopics
from .gateway.parse import AX, parse_raw
from .gateway.plant_topics import PlantTopics

ROLES = ("plant", "ecu", "both")
# interfaces on which a second bus object on the same channel sees every frame (the log recorder's own bus)
SHARED_CHANNEL_INTERFACES = ("virtual", "socketcan", "remote")


class CanGateway(GraphNode):
    """See the module docstring. The bus and its roles (`roles`, `plant`, `ecu`: can.roles) are the node's;
    each role's topics are its side's (`plant_topics`, `ecu_topics`: gateway/), None without that role."""

    def __init__(self, **node_kwargs):
        super().__init__("can_gateway", **node_kwargs)
        self._declare_own_parameters()
        self._setup()

    def _declare_own_parameters(self) -> None:
        ro = dict(read_only=True)
        self.declare_parameter("interface", "", ParameterDescriptor(
            description="python-can interface (virtual, socketcan, pcan, kvaser, vector, ...); '' = no bus", **ro))
        self.declare_parameter("channel", "", ParameterDescriptor(
            description=f"python-can channel (can0, PCAN_USBBUS1, 0); '' = {DEFAULT_VIRTUAL_CHANNEL!r} on virtual",
            dynamic_typing=True, **ro))
        self.declare_parameter("bitrate", DEFAULT_BITRATE, ParameterDescriptor(
            description="[bit/s] bus bitrate (not used by socketcan: set it with ip link)",
            integer_range=[IntegerRange(from_value=10_000, to_value=1_000_000, step=0)], **ro))
        self.declare_parameter("role", "plant", ParameterDescriptor(
            description="plant (real ECU attached) | ecu (virtual ECU) | both (one process, e.g. --can virtual)", **ro))
        self.declare_parameter("config", "", ParameterDescriptor(
            description="role/TX YAML; '' = the package's config/can_gateway.yaml", **ro))
        self.declare_parameter("ecu_timeout_s", 0.3, ParameterDescriptor(
            description="[s] silence of a watched message (ECU frames on the plant side) before the command is zeroed",
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=10.0, step=0.0)], **ro))
        self.declare_parameter("can_log", "", ParameterDescriptor(
            description="file for every frame (.log candump, .asc, .blf by suffix); '' = none", **ro))
        self.declare_parameter("warn_on_timeout", True, ParameterDescriptor(
            description="log a warning when watched frames go silent (/diagnostics reports it either way)"))
        self.declare_parameter("allow_raw", False, ParameterDescriptor(
            description="offer ~/raw_tx (std_msgs/UInt8MultiArray: 4-byte ID + data) for raw frames", **ro))
        self.declare_parameter("reference_torque_Nm", 4000.0, ParameterDescriptor(
            description="[Nm] 100 % of ERC1 until the ECU's RC (SPN 556) answers",
            floating_point_range=[FloatingPointRange(from_value=100.0, to_value=10000.0, step=0.0)], **ro))
        self.declare_parameter("publish_controller_state", True, ParameterDescriptor(
            description="plant role: publish /controller/state from ERC1 (off in role both)", **ro))
        self.declare_parameter("vehicle_joint_states", False, ParameterDescriptor(
            description="plant role: take the speeds from /vehicle/joint_states (1 kHz) instead of /vehicle/state",
            **ro))
        self.declare_parameter("exit_on_bus_lost", False, ParameterDescriptor(
            description=f"end the node (exit {ExitCode.CAN_LINK:d}) when the bus is lost for good (intarder ecu); "
                        "else stay in the safe state and report it on /diagnostics", read_only=True))
        self.declare_parameter("ecu_rate_hz", 100.0, ParameterDescriptor(
            description="[Hz] ecu role: rate of ecu/vehicle/joint_states (ETC1 comes every 10 ms)",
            floating_point_range=[FloatingPointRange(from_value=1.0, to_value=1000.0, step=0.0)], **ro))

    def _setup(self) -> None:
        """Open the bus with the declared parameters and set up the configured role(s)."""
        p = {n: self.get_parameter(n).value for n in (
            "interface", "channel", "bitrate", "role", "config", "ecu_timeout_s", "can_log", "allow_raw",
            "reference_torque_Nm", "publish_controller_state", "vehicle_joint_states", "ecu_rate_hz")}
        self.roles: dict = {}
        self.buses: list = []
        self.recorder = None
        self.log_writer = None
        self.bag_frames: BagFrames | None = None
        self.plant_topics: PlantTopics | None = None
        self.ecu_topics: EcuTopics | None = None
        self.interface = str(p["interface"]).strip().lower()
        self.role_name = str(p["role"]).strip().lower()
        self.health.values["interface"] = self.interface or "(none)"
        if not self.interface:
            self.health.set(Condition.NODE, WARN, "no bus configured")
            self.get_logger().warning("no CAN interface configured (parameter 'interface'): doing nothing")
            return
        if self.role_name not in ROLES:
            raise ValueError(f"parameter role = {p['role']!r}: use one of {ROLES}")
        if self.interface == "udp_multicast":
            raise ValueError("interface udp_multicast leaves the machine: use virtual (one process) or socketcan")
        channel = str(p["channel"]) if p["channel"] not in ("", None) else (
            DEFAULT_VIRTUAL_CHANNEL if self.interface == "virtual" else "")
        self.channel = channel
        self.ref_torque_default = float(p["reference_torque_Nm"])
        self.health.values.update(channel=channel or "(default)", role=self.role_name)
        if self.sim_time:
            self.get_logger().warning("use_sim_time is ignored: the CAN bus has its own timing (real time only)")
            self.health.values["time mode"] = "real time (use_sim_time ignored)"
        self._open(channel, int(p["bitrate"]), p["config"] or None, float(p["ecu_timeout_s"]), bool(p["allow_raw"]),
                   str(p["can_log"]))
        self.spec = f"{self.interface}:{channel}" if channel else self.interface
        self._lost_said = False
        self.plant = self.roles.get("plant")
        self.ecu = self.roles.get("ecu")
        warnings = SilenceWarnings(self)  # one warning a second between the two sides
        if self.plant is not None:
            self.plant_topics = PlantTopics(
                self, self.plant, warnings, fast_speeds=bool(p["vehicle_joint_states"]),
                controller_state=bool(p["publish_controller_state"]) and self.role_name == "plant",
                rate_hz=float(self.get_parameter("rate_hz").value), ref_torque_Nm=self.ref_torque_default)
        # what the node's steps (count_step: the plant's command, else the ECU side's vehicle topic) aim at
        target_hz = self.get_parameter("rate_hz").value if self.plant is not None else p["ecu_rate_hz"]
        self.health.values["target rate [Hz]"] = f"{float(target_hz):g}"
        if self.ecu is not None:
            self.ecu_topics = EcuTopics(self, self.ecu, warnings, rate_hz=float(p["ecu_rate_hz"]),
                                        counts_steps=self.plant is None, harness_from_bus=self.role_name == "ecu")
        if self.roles:
            subscribe(self, Joy, "harness/inputs", harness_inputs.parse, self._on_harness)
        if p["allow_raw"]:
            self.create_subscription(UInt8MultiArray, "~/raw_tx", guarded(self, self._on_raw), 10)
        self.get_logger().info(
            f"CAN {self.interface}:{channel or '-'} role {self.role_name}: " + ", ".join(
                f"{n} claims {', '.join(f'{a:#04x}' for a in r.addresses.values())}" for n, r in self.roles.items()))
        if self.bag_frames is not None:
            self.health.values["bag frames"] = f"{self.bag_frames.path}: {', '.join(sorted(self.bag_frames.sink.topics))}"
            self.get_logger().info(f"CAN frames to the bag {self.bag_frames.path} on "
                                   f"{', '.join(sorted(self.bag_frames.sink.topics))}")

    # --- bus and roles -------------------------------------------------------------
    def _open(self, channel: str, bitrate: int, config: str | None, timeout_s: float, allow_raw: bool,
              can_log: str) -> None:
        spec = f"{self.interface}:{channel}" if channel else self.interface
        names = ("ecu", "plant") if self.role_name == "both" else (self.role_name,)
        try:
            cfgs = {n: load_role_config(n, config, timeout_s=timeout_s, raw_passthrough=allow_raw) for n in names}
        except (OSError, ConfigError) as exc:
            raise ValueError(f"CAN config {config or '(package default)'}: {exc}") from None
        if "ecu" in cfgs and "plant" in cfgs:  # role both: the ECU is this graph's own, started with it: no switching
            cfgs["plant"].ignition_off_s = 0.0
        listeners = []
        self.bag_frames = BagFrames.of(self.process)  # a recorder composed into this process: every frame to its bag
        try:
            if can_log:
                path = Path(can_log).expanduser().resolve()
                path.parent.mkdir(parents=True, exist_ok=True)
                if self.interface in SHARED_CHANNEL_INTERFACES:  # like candump: a bus of its own sees all frames
                    self.recorder = CanLogRecorder(path, interface=self.interface, channel=channel or None)
                else:  # one handle per channel (PCAN, ...): log what the role's bus receives
                    self.log_writer = CanLogWriter(path, channel=spec)
                    listeners.append(self.log_writer)
                self.health.values["can_log"] = str(path)
            for n in names:
                bus = open_bus(spec, bitrate=bitrate)
                self.buses.append(bus)
                self.roles[n] = make_role(n, bus, cfgs[n], **self._role_hooks(n, listeners if n == names[-1] else []))
        except ConfigError as exc:
            self._close()
            raise ValueError(f"CAN role config: {exc}") from None
        except (can.CanError, OSError, ImportError, ValueError, TypeError) as exc:
            self._close()
            raise ValueError(f"cannot open CAN bus {spec!r}: {exc}") from None
        for r in self.roles.values():  # ecu first in role both: it answers the plant's RC request
            r.start()
        if "plant" in self.roles:
            self.roles["plant"].request_retarder_config()

    def _role_hooks(self, name: str, listeners: list) -> dict:
        """make_role's listeners (`listeners`, and the bag's receive listener) and on_sent (the bag's) for role
        `name`; without a composed recorder only `listeners`."""
        frames = self.bag_frames
        if frames is None:
            return {"listeners": listeners}
        return {"listeners": [*listeners, frames.listener(name)], "on_sent": frames.on_sent(name)}

    def _close(self) -> None:
        self._log_counts()
        for r in self.roles.values():
            try:
                r.stop()
            except Exception as exc:  # shutting down: report, go on
                self.get_logger().warning(f"stopping CAN role {r.ROLE}: {exc}")
        for b in self.buses:
            try:
                b.shutdown()
            except Exception:
                pass
        self.buses = []
        if self.recorder is not None:
            self.recorder.stop()
            self.recorder = None
        if self.log_writer is not None:
            self.log_writer.stop()
            self.log_writer = None

    def _log_counts(self) -> None:
        """One line at the end with every role's receive counts as JSON (`CAN counts: {...}`): what an ECU
        program, which has no summary, leaves for its log (the benchmark reads it)."""
        import json

        from ..can.rx import role_counts

        if not self.roles or getattr(self, "_counts_logged", False):
            return
        self._counts_logged = True
        try:
            counts = {name: role_counts(r.status().values) for name, r in self.roles.items()}
            self.get_logger().info(f"{ecu_silence.COUNTS_LOG_PREFIX}{json.dumps(counts, separators=(',', ':'))}")
        except Exception as exc:  # shutting down: the line is a report, not a reason to fail
            print(f"can_gateway: no CAN counts at the end: {exc}", file=sys.stderr)

    def destroy_node(self):
        self._close()
        return super().destroy_node()

    def reference_torque_Nm(self) -> float:
        ref = self.plant.command().reference_torque_Nm if self.plant is not None else None
        if ref is None and self.ecu is not None:
            ref = self.ecu.reference_torque_Nm
        return float(ref) if ref else self.ref_torque_default

    def _on_harness(self, h) -> None:
        """The driver's settings: to the bus as a HIL host would set them (plant), into ERC1's driver
        demand (ecu)."""
        if self.plant is not None:
            self.plant.update(lever_pct=h[AX["lever_pct"]], set_speed_mps=h[AX["bremsomatic_set_mps"]])
        if self.ecu is not None:
            self.ecu.update(driver_demand_pct=max(h[AX["lever_pct"]], h[AX["demand_pct"]]))

    # --- raw frames (allow_raw only) ------------------------------------------------
    def _on_raw(self, msg: UInt8MultiArray) -> None:
        topic = self.resolve_topic_name("~/raw_tx")
        try:
            can_id, data = parse_raw(msg)
        except InputError as exc:
            self.health.reject(topic, str(exc))
            return
        role = self.plant or self.ecu
        if not role.send_raw(can_id, data):
            self.health.reject(topic, f"frame {can_id:#x} not sent (see the role's tx_refused / tx_errors)")

    def _publish_diagnostics(self) -> None:
        # the base's 1 Hz timer, guarded like ours: a tick racing Ctrl-C / SIGTERM must not end in a traceback
        guarded(self, super()._publish_diagnostics)()

    def update_diagnostics(self) -> None:
        if not self.roles:
            return
        level = Level.OK
        messages = []
        for k in [k for k in list(self.health.values) if k.startswith(("plant.", "ecu."))]:
            del self.health.values[k]
        for name, r in self.roles.items():
            st = r.status()
            level = max(level, st.level)
            messages.append(f"{name}: {st.message}")
            for k, v in st.values.items():
                self.health.values[f"{name}.{k}"] = v
        self._check_bus_lost()
        if self.plant is not None:
            now_s = self.get_clock().now().nanoseconds * 1e-9
            self.health.values.update(self.plant_topics.silence.values(now_s))
            self.health.values.update(ecu_silence.ignition_values(self.plant.ignition_record(), now_s))
            c = self.plant.command()
            self.health.values["command Ip [A]"] = f"{c.ip_A:.3f}"
            self.health.values["command Ib"] = str(c.ib)
            self.health.values["command valid"] = str(c.valid)
            self.health.values["reference torque [Nm]"] = f"{self.reference_torque_Nm():.0f}"
        if self.recorder is not None or self.log_writer is not None:
            self.health.values["can_log frames"] = str((self.recorder or self.log_writer).frames)
        if self.bag_frames is not None and (self.bag_frames.errors or self.bag_frames.skipped):
            self.health.values["bag frames lost"] = f"errors={self.bag_frames.errors} fd={self.bag_frames.skipped}"
        if self.sim_time and level == Level.OK:
            level = Level.WARN
            messages.append("use_sim_time ignored: CAN runs in real time")
        self.health.set(Condition.OK if level == Level.OK else Condition.NODE, bytes([int(level)]),
                        "; ".join(messages) if level != Level.OK else "ok")

    def _check_bus_lost(self) -> None:
        """A bus gone for good (a remote server stopped, the adapter unplugged): one line naming it; the
        plant's command is already zero (the role's command() is invalid); the ECU program ends."""
        lost = next((r.bus_lost for r in self.roles.values() if r.bus_lost), None)
        if lost is None or self._lost_said:
            return
        self._lost_said = True
        self.health.values[ecu_silence.BUS_LOST_KEY] = f"{self.spec}: {lost}"
        what = "retarder command forced to zero" if self.plant is not None else "the ECU stops"
        self.get_logger().error(f"CAN bus {self.spec} lost: {lost}; {what}")
        if self.get_parameter("exit_on_bus_lost").value:
            self.exit_code = ExitCode.CAN_LINK
            self.stop_requested = True


def main(args=None):
    # base.run ends the loop on Ctrl-C/SIGTERM through stop_requested; the node then stops its
    # roles and closes the CAN log while the context is still valid
    return run(CanGateway, args)


if __name__ == "__main__":
    sys.exit(main())
