"""can_gateway: the truck's J1939 bus around the retarder ECU (intarder_ros.can) as a ROS node.

Roles (parameter `role`):
- plant: a real (or separate virtual) retarder ECU is on the bus. The node
  sends the vehicle frames from /vehicle/state and /cooling/state
  (PlantSide.update) and publishes the ECU's command as /retarder/command at
  `rate_hz` (1 kHz, wall timer) from PlantSide.command() - or, with
  `vehicle_joint_states` (speeds from the 1 kHz vehicle topic), on each vehicle
  step, with no timer of its own (one pacing clock); ECU silence longer
  than `ecu_timeout_s` gives a zero command and an ERROR on /diagnostics,
  until frames return. It also publishes /controller/state from ERC1, so the
  test harness records the ECU's view when bremsomatic_controller is left out.
- ecu: a virtual ECU on the bus. The emulated controller's outputs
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
import time
from pathlib import Path

import can
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from sensor_msgs.msg import JointState, Joy
from std_msgs.msg import UInt8MultiArray

from .. import topics
from ..can.bus import DEFAULT_BITRATE, DEFAULT_VIRTUAL_CHANNEL, open_bus
from ..can.config import ConfigError, load_role_config
from ..can.log import CanLogRecorder, CanLogWriter
from ..can.roles import make_role
from ..can.status import Level
from ..exit_codes import ExitCode
from ..runtime import cdr, harness_inputs
from ..runtime.graph_node import WARN, ModelNode
from ..runtime.messages import InputError, make_named_vector
from ..runtime.qos import INPUT_DEPTH, loop_qos
from ..runtime.runner import run
from ..runtime.wall_timer import wall_timer
from .gateway import ecu_silence
from .gateway.ecu_topics import EcuSide
from .gateway.parse import (
    mode_of,
    parse_cooling_state,
    parse_engine_brake_state,
    parse_raw,
    parse_vehicle_joints,
    parse_vehicle_state,
)

ROLES = ("plant", "ecu", "both")
# interfaces on which a second bus object on the same channel sees every frame (the log recorder's own bus)
SHARED_CHANNEL_INTERFACES = ("virtual", "socketcan", "remote")

class CanGateway(EcuSide, ModelNode):
    """See the module docstring."""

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
        self.interface = str(p["interface"]).strip().lower()
        self.role_name = str(p["role"]).strip().lower()
        self.health.values["interface"] = self.interface or "(none)"
        if not self.interface:
            self.health.level, self.health.message = WARN, "no bus configured"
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
        self._valid = None  # plant: last command validity (for warn_on_timeout)
        self._fresh = None  # ecu: last all_fresh
        self._warned_at = 0.0
        self._warned: set = set()
        self.cooling = None  # newest parsed /cooling/state
        self._ecu_cmd = None  # ecu: last (Ip, Ib) stored in the I/O box frame
        self.silence = ecu_silence.SilenceLog()  # plant: when the ECU's command was missing
        self.spec = f"{self.interface}:{channel}" if channel else self.interface
        self._lost_said = False
        self.plant = self.roles.get("plant")
        self.ecu = self.roles.get("ecu")
        if self.plant is not None:
            self._setup_plant(bool(p["vehicle_joint_states"]),
                              bool(p["publish_controller_state"]) and self.role_name == "plant")
        if self.ecu is not None:
            self._setup_ecu(float(p["ecu_rate_hz"]))
        if self.roles:
            self.sub(Joy, "harness/inputs", harness_inputs.parse, self._on_harness)
        if p["allow_raw"]:
            self.create_subscription(UInt8MultiArray, "~/raw_tx", self._guard(self._on_raw), 10)
        self.get_logger().info(
            f"CAN {self.interface}:{channel or '-'} role {self.role_name}: " + ", ".join(
                f"{n} claims {', '.join(f'{a:#04x}' for a in r.addresses.values())}" for n, r in self.roles.items()))

    # --- bus and roles -------------------------------------------------------------
    def _open(self, channel: str, bitrate: int, config: str | None, timeout_s: float, allow_raw: bool,
              can_log: str) -> None:
        spec = f"{self.interface}:{channel}" if channel else self.interface
        names = ("ecu", "plant") if self.role_name == "both" else (self.role_name,)
        try:
            cfgs = {n: load_role_config(n, config, timeout_s=timeout_s, raw_passthrough=allow_raw) for n in names}
        except (OSError, ConfigError) as exc:
            raise ValueError(f"CAN config {config or '(package default)'}: {exc}") from None
        listeners = []
        try:
            if can_log:
                path = Path(can_log).expanduser().resolve()
                path.parent.mkdir(parents=True, exist_ok=True)
                if self.interface in SHARED_CHANNEL_INTERFACES:  # like candump: a bus of its own sees all frames
                    self.recorder = CanLogRecorder(path, interface=self.interface, channel=channel or None)
                else:  # one handle per channel (PCAN, ...): log what the role's bus receives
                    self.log_writer = CanLogWriter(path)
                    listeners.append(self.log_writer)
                self.health.values["can_log"] = str(path)
            for n in names:
                bus = open_bus(spec, bitrate=bitrate)
                self.buses.append(bus)
                self.roles[n] = make_role(n, bus, cfgs[n], listeners=listeners if n == names[-1] else ())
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

    def _close(self) -> None:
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

    def destroy_node(self):
        self._close()
        return super().destroy_node()

    # --- plant role: vehicle topics -> bus, ECU command -> /retarder/command ----------
    def _setup_plant(self, fast_speeds: bool, controller_state: bool) -> None:
        self.sub(JointState, "vehicle/state", parse_vehicle_state, self._vehicle_state(fast_speeds))
        if fast_speeds:
            # one pacing clock: each vehicle step (1 kHz) publishes the ECU's newest command, no timer of our own
            self.sub(JointState, "vehicle/joint_states", parse_vehicle_joints, self._on_vehicle_joints,
                     raw_layout=cdr.layout("/vehicle/joint_states"))
        self.sub(JointState, "cooling/state", parse_cooling_state, self._on_cooling)
        self.pub_cmd = self.create_publisher(JointState, "retarder/command", loop_qos(False))
        self.cmd = cdr.layout("/retarder/command")  # 1 kHz: written as CDR bytes, no message object
        if not fast_speeds:
            rate = float(self.get_parameter("rate_hz").value)
            wall_timer(self, 1.0 / rate, self._guard(self._publish_command))
        self._setup_engine_retarder()
        self.pub_ctrl = None
        if controller_state:
            self.pub_ctrl = self.create_publisher(JointState, "controller/state", loop_qos(False))
            wall_timer(self, 0.1, self._guard(self._publish_controller_state))

    def _setup_engine_retarder(self) -> None:
        """The engine brake as the engine retarder (SA 0x0F): its state -> its ERC1 (when the
        config sends it), a TSC1 addressed to it -> /engine_brake/request (10 Hz, fraction; 0 when
        no fresh TSC1 asks)."""
        self.sub(JointState, "engine_brake/state", parse_engine_brake_state,
                 lambda kw: self.plant.update_engine_brake(**kw))
        self.pub_eb_request = self.create_publisher(JointState, "engine_brake/request", loop_qos(False))
        wall_timer(self, 0.1, self._guard(self._publish_engine_brake_request))

    def _publish_engine_brake_request(self) -> None:
        pct = self.plant.engine_brake_request()  # None without a fresh TSC1 to 0x0F: no request
        value = 0.0 if pct is None else min(pct, 100.0) / 100.0
        self.pub_eb_request.publish(make_named_vector(topics.ENGINE_BRAKE_REQUEST, [value],
                                                      self.ros_now_ns()))

    def _vehicle_state(self, fast_speeds: bool):
        speeds = ("speed_mps", "driveshaft_rad_s", "engine_rad_s")

        def cb(kw):
            if fast_speeds:
                kw = {k: v for k, v in kw.items() if k not in speeds}
            self.plant.update(**kw)
        return cb

    def _on_vehicle_joints(self, kw: dict) -> None:
        self.plant.update(**kw)
        self._publish_command()

    def _on_cooling(self, kw: dict) -> None:
        self.cooling = kw
        if self.plant is not None:
            self.plant.update(ntc_ohm=kw["ntc_ohm"], coolant_degC=kw["coolant_degC"])

    def _publish_command(self) -> None:
        c = self.plant.command()
        self.pub_cmd.publish(self.cmd.encode(self.ros_now_ns(), effort=(c.ip_A, c.ib)))
        self.count_step()
        if c.valid != self._valid or not c.valid:
            self.silence.update(c.valid, self.get_clock().now().nanoseconds * 1e-9)
        if c.valid != self._valid:
            if self._valid is not None:
                self._report_transition(
                    c.valid, "plant: ECU frames back, retarder command follows the ECU again",
                    f"plant: ECU silent (ERC1 age {_age(c.ecu_age_s)}, I/O box age {_age(c.io_age_s)}) "
                    "or valve current not available: retarder command forced to zero")
            self._valid = c.valid

    def reference_torque_Nm(self) -> float:
        ref = self.plant.command().reference_torque_Nm if self.plant is not None else None
        if ref is None and self.ecu is not None:
            ref = self.ecu.reference_torque_Nm
        return float(ref) if ref else self.ref_torque_default

    def _publish_controller_state(self) -> None:
        if self.cooling is None or not self.silence.heard:
            return  # coolant_ecu_degC comes from /cooling/state; the harness's run starts once the ECU is heard
        c = self.plant.command()
        ref = float(c.reference_torque_Nm or self.ref_torque_default)
        intended = (c.intended_braking_pct or 0.0) if c.valid else 0.0
        avail = c.max_available_pct
        y = {
            "ip_A": c.ip_A, "ib": float(c.ib),
            "torque_cmd_Nm": intended * ref / 100.0,
            "torque_limit_Nm": (avail or 0.0) * ref / 100.0,
            # SPN 1717 / 100 %: the ECU's available torque; includes its power limit (a proxy of the derate)
            "derate": min(max(avail / 100.0, 0.0), 1.0) if avail is not None else 1.0,
            "coolant_ecu_degC": self.cooling["sensor_degC"],  # what the I/O box presents at the sensor pin
            "mode": mode_of(c.torque_mode, intended) if c.valid else 0.0,
        }
        self.pub_ctrl.publish(make_named_vector(topics.CONTROLLER_STATE, [y[n] for n in topics.CONTROLLER_STATE],
                                                self.ros_now_ns()))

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

    # --- helpers ---------------------------------------------------------------------
    def _guard(self, callback):
        """A callback that stays quiet while the context shuts down: on Ctrl-C rclpy's handler shuts the
        context down and Python raises KeyboardInterrupt wherever the main thread is, often in a callback
        (the executor would log it as FATAL); a publish racing the shutdown fails. The spin loop in
        base.run() ends either way, since rclpy.ok() is false."""
        def cb(*args):
            if not self.context.ok():
                return
            try:
                callback(*args)
            except (Exception, KeyboardInterrupt):
                if self.context.ok():
                    raise  # a real error (or an interrupt without rclpy's handler): the executor reports it
        return cb

    def sub(self, msg_type, name: str, parse, apply, raw_layout=None) -> None:
        """Subscribe `name`; parse each message, count a rejected one (Health.reject), else apply it.
        With raw_layout (a cdr.JointStateLayout) the subscription takes CDR bytes (the 1 kHz topics)."""
        topic = self.resolve_topic_name(name)

        def cb(msg):
            try:
                value = parse(msg if raw_layout is None else raw_layout.decode(msg))
            except (InputError, ValueError, IndexError, TypeError) as exc:
                self.health.reject(topic, str(exc))
                return
            apply(value)

        self.create_subscription(msg_type, name, self._guard(cb), loop_qos(False, INPUT_DEPTH),
                                 raw=raw_layout is not None)

    def _report_transition(self, good: bool, good_text: str, bad_text: str) -> None:
        """Log a silence (warning, at most once a second) and the recovery after it (info)."""
        if not self.get_parameter("warn_on_timeout").value:
            return
        key = good_text
        if good:
            if key in self._warned:
                self._warned.discard(key)
                self.get_logger().info(good_text)
        elif time.monotonic() - self._warned_at >= 1.0:
            self._warned_at = time.monotonic()
            self._warned.add(key)
            self.get_logger().warning(bad_text)

    def _publish_diagnostics(self) -> None:
        # the base's 1 Hz timer, guarded like ours: a tick racing Ctrl-C / SIGTERM must not end in a traceback
        self._guard(super()._publish_diagnostics)()

    def update_diagnostics(self) -> None:
        if not self.roles:
            return
        level = Level.OK
        messages = []
        for k in [k for k in self.health.values if k.startswith(("plant.", "ecu."))]:
            del self.health.values[k]
        for name, r in self.roles.items():
            st = r.status()
            level = max(level, st.level)
            messages.append(f"{name}: {st.message}")
            for k, v in st.values.items():
                self.health.values[f"{name}.{k}"] = v
        self._check_bus_lost()
        if self.plant is not None:
            self.health.values.update(self.silence.values(self.get_clock().now().nanoseconds * 1e-9))
            c = self.plant.command()
            self.health.values["command Ip [A]"] = f"{c.ip_A:.3f}"
            self.health.values["command Ib"] = str(c.ib)
            self.health.values["command valid"] = str(c.valid)
            self.health.values["reference torque [Nm]"] = f"{self.reference_torque_Nm():.0f}"
        if self.recorder is not None or self.log_writer is not None:
            self.health.values["can_log frames"] = str((self.recorder or self.log_writer).frames)
        if self.sim_time and level == Level.OK:
            level = Level.WARN
            messages.append("use_sim_time ignored: CAN runs in real time")
        self.health.level = bytes([int(level)])
        self.health.message = "; ".join(messages) if level != Level.OK else "ok"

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


def _age(a) -> str:
    return "never" if a is None else f"{a:.2f} s"


def main(args=None):
    # base.run ends the loop on Ctrl-C/SIGTERM through stop_requested; the node then stops its
    # roles and closes the CAN log while the context is still valid
    return run(CanGateway, args)


if __name__ == "__main__":
    sys.exit(main())
