"""The can_gateway's ECU side (role `ecu`, and `both`): the emulated controller's topics go on the
bus, and what the bus says about the vehicle is published as the controller's ecu/ inputs.
"""
from __future__ import annotations

from sensor_msgs.msg import JointState, Joy

from ... import topics
from ...runtime import cdr, harness_inputs
from ...runtime.messages import make_named_vector, set_stamp
from ...runtime.qos import loop_qos
from ...runtime.wall_timer import wall_timer
from . import ecu_silence
from .callbacks import SilenceWarnings, guarded, subscribe
from .parse import AX, C, parse_command, parse_controller_state, parse_retarder_torque


class EcuTopics:
    """The ECU role's (a can.roles.EcuSide) subscriptions, publishers and timers on `node` (the
    gateway): controller topics -> bus, bus -> ecu/ topics.

    rate_hz: the rate of ecu/vehicle/joint_states. counts_steps: its publishing counts the node's steps
    (when there is no plant side, whose command does). harness_from_bus: an ECU program without a
    harness: publish ecu/harness/inputs, the driver's settings as the bus carries them."""

    def __init__(self, node, role, warnings: SilenceWarnings, *, rate_hz: float, counts_steps: bool,
                 harness_from_bus: bool):
        self.node = node
        self.role = role
        self.warnings = warnings
        self.counts_steps = counts_steps
        self._fresh = None  # last all_fresh (for warn_on_timeout)
        self._ecu_cmd = None  # last (Ip, Ib) stored in the I/O box frame
        subscribe(node, JointState, "ecu/retarder/command", parse_command, self._on_ecu_command,
                  raw_layout=cdr.layout("/retarder/command"))
        subscribe(node, JointState, "controller/state", parse_controller_state, lambda kw: role.update(**kw))
        subscribe(node, JointState, "retarder/state", parse_retarder_torque,
                  lambda m: role.update(actual_torque_Nm=m))
        self.pub_vjs = node.create_publisher(JointState, "ecu/vehicle/joint_states", loop_qos(False))
        self.pub_cool = node.create_publisher(JointState, "ecu/cooling/state", loop_qos(False))
        self.vjs = JointState()
        self.vjs.name = list(topics.VEHICLE_JOINTS)
        node.loop_timer(1.0 / rate_hz, guarded(node, self._publish_vehicle), "/ecu/vehicle/joint_states")
        wall_timer(node, 0.1, guarded(node, self._publish_cooling))
        self.pub_harness = None
        if harness_from_bus:  # an ECU program without a harness: the driver's settings come over the bus
            self.pub_harness = node.create_publisher(Joy, "ecu/harness/inputs", loop_qos(False))
            wall_timer(node, 0.1, guarded(node, self._publish_harness))

    def _publish_harness(self) -> None:
        """ecu/harness/inputs (10 Hz): the lever and the Bremsomatic set speed from the bus; nothing
        while HILIO (host) or CCVS1 is stale (the controller then goes to its safe state)."""
        h = ecu_silence.harness_from_bus(self.role.inputs())
        if h is None:
            return
        self.role.update(driver_demand_pct=h[AX["lever_pct"]])
        self.pub_harness.publish(harness_inputs.build(dict(zip(topics.HARNESS_AXES, h)),
                                                      self.node.get_clock().now().nanoseconds))

    def _on_ecu_command(self, v: tuple[float, float]) -> None:
        # 1 kHz from the controller; the I/O box frame only needs a changed value
        if v != self._ecu_cmd:
            self._ecu_cmd = v
            self.role.update(ip_A=v[0], ib=v[1])

    def _publish_vehicle(self) -> None:
        i = self.role.inputs()
        if self.counts_steps:
            self.node.count_step()
        if i.all_fresh != self._fresh:
            if self._fresh is not None:
                self.warnings.report(i.all_fresh, "ecu: vehicle frames back",
                                     f"ecu: vehicle frames silent: {', '.join(i.stale)}")
            self._fresh = i.all_fresh
        if i.speed_mps is None or i.driveshaft_rad_s is None:
            return  # stale: the controller holds its last input; /diagnostics says why
        msg = self.vjs
        set_stamp(msg, self.node.ros_now_ns())
        msg.velocity = [float(i.speed_mps), float(i.driveshaft_rad_s), float(i.engine_rad_s or 0.0)]
        self.pub_vjs.publish(msg)

    def _publish_cooling(self) -> None:
        i = self.role.inputs()
        if i.ntc_ohm is None:
            return
        # the bus carries the NTC resistance (HILIO) and the engine coolant (ET1); the other entries are 0
        values = [0.0] * len(topics.COOLING_STATE)
        values[C["ntc_ohm"]] = float(i.ntc_ohm)
        if i.coolant_degC is not None:
            values[C["engine_outlet_degC"]] = float(i.coolant_degC)
        self.pub_cool.publish(make_named_vector(topics.COOLING_STATE, values, self.node.ros_now_ns()))
