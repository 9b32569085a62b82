"""The can_gateway's plant side (role `plant`, and `both`): the vehicle's topics go on the bus, and
the ECU's command on the bus comes back as /retarder/command (and /controller/state from ERC1); the
engine brake as the engine retarder both ways.
"""
from __future__ import annotations

from sensor_msgs.msg import JointState

from ... import topics
from ...runtime import cdr
from ...runtime.messages import make_named_vector
from ...runtime.qos import loop_qos
from ...runtime.wall_timer import wall_timer
from . import ecu_silence
from .callbacks import SilenceWarnings, guarded, subscribe
from .parse import (
    mode_of,
    parse_cooling_state,
    parse_engine_brake_state,
    parse_vehicle_joints,
    parse_vehicle_state,
)


class PlantTopics:
    """The plant role's (a can.roles.PlantSide) subscriptions, publishers and timers on `node` (the
    gateway), and what they keep: the newest /cooling/state, the ECU's silences (`silence`).

    fast_speeds: the speeds come from /vehicle/joint_states (1 kHz), and each of its messages publishes
    the command (no timer of our own: one pacing clock); else a wall timer at rate_hz publishes it.
    controller_state: publish /controller/state from ERC1. ref_torque_Nm: 100 % of ERC1 until the ECU's
    RC (SPN 556) answers."""

    def __init__(self, node, role, warnings: SilenceWarnings, *, fast_speeds: bool, controller_state: bool,
                 rate_hz: float, ref_torque_Nm: float):
        self.node = node
        self.role = role
        self.warnings = warnings
        self.ref_torque_default = ref_torque_Nm
        self.cooling = None  # newest parsed /cooling/state
        self._valid = None  # last command validity (for warn_on_timeout)
        self._logged = None  # last command validity given to the silence log
        self.silence = ecu_silence.SilenceLog()  # when the ECU's command was missing
        subscribe(node, JointState, "vehicle/state", parse_vehicle_state, self._vehicle_state(fast_speeds))
        if fast_speeds:
            # one pacing clock: each vehicle step (1 kHz) publishes the ECU's newest command, no timer of our own
            subscribe(node, JointState, "vehicle/joint_states", parse_vehicle_joints, self._on_vehicle_joints,
                      raw_layout=cdr.layout("/vehicle/joint_states"))
        subscribe(node, JointState, "cooling/state", parse_cooling_state, self._on_cooling)
        self.pub_cmd = node.create_publisher(JointState, "retarder/command", loop_qos(False))
        self.cmd = cdr.layout("/retarder/command")  # 1 kHz: written as CDR bytes, no message object
        if not fast_speeds:
            node.loop_timer(1.0 / rate_hz, guarded(node, self._publish_command), "/retarder/command")
        self._setup_engine_retarder()
        self.pub_ctrl = None
        if controller_state:
            self.pub_ctrl = node.create_publisher(JointState, "controller/state", loop_qos(False))
            wall_timer(node, 0.1, guarded(node, self._publish_controller_state))

    def _setup_engine_retarder(self) -> None:
        """The engine brake as the engine retarder (SA 0x0F): its state -> its ERC1 (when the
        config sends it), a TSC1 addressed to it -> /engine_brake/request (10 Hz, fraction; 0 when
        no fresh TSC1 asks)."""
        subscribe(self.node, JointState, "engine_brake/state", parse_engine_brake_state,
                  lambda kw: self.role.update_engine_brake(**kw))
        self.pub_eb_request = self.node.create_publisher(JointState, "engine_brake/request", loop_qos(False))
        wall_timer(self.node, 0.1, guarded(self.node, self._publish_engine_brake_request))

    def _publish_engine_brake_request(self) -> None:
        pct = self.role.engine_brake_request()  # None without a fresh TSC1 to 0x0F: no request
        value = 0.0 if pct is None else min(pct, 100.0) / 100.0
        self.pub_eb_request.publish(make_named_vector(topics.ENGINE_BRAKE_REQUEST, [value],
                                                      self.node.ros_now_ns()))

    def _vehicle_state(self, fast_speeds: bool):
        speeds = ("speed_mps", "driveshaft_rad_s", "engine_rad_s")

        def cb(kw):
            if fast_speeds:
                kw = {k: v for k, v in kw.items() if k not in speeds}
            self.role.update(**kw)
        return cb

    def _on_vehicle_joints(self, kw: dict) -> None:
        self.role.update(**kw)
        self._publish_command()

    def _on_cooling(self, kw: dict) -> None:
        self.cooling = kw
        self.role.update(ntc_ohm=kw["ntc_ohm"], coolant_degC=kw["coolant_degC"])

    def _publish_command(self) -> None:
        c = self.role.command()
        self.pub_cmd.publish(self.cmd.encode(self.node.ros_now_ns(), effort=(c.ip_A, c.ib)))
        self.node.count_step()
        # judged from the ECU's power-on only: nothing of it counts while its ignition (terminal 15) is still off
        if (c.valid != self._logged or not c.valid) and self.role.ignition.ready:
            self.silence.update(c.valid, self.node.get_clock().now().nanoseconds * 1e-9, c.reason)
            self._logged = c.valid
        if c.valid != self._valid:
            if self._valid is not None:
                why = (f"ECU silent (ERC1 age {_age(c.ecu_age_s)}, I/O box age {_age(c.io_age_s)})"
                       if c.reason != ecu_silence.NOT_AVAILABLE else
                       "the I/O box reports the valve current not available")
                self.warnings.report(c.valid, "plant: ECU frames back, retarder command follows the ECU again",
                                     f"plant: {why}: retarder command forced to zero ({c.reason})")
            self._valid = c.valid

    def _publish_controller_state(self) -> None:
        if self.cooling is None or not self.silence.heard:
            return  # coolant_ecu_degC comes from /cooling/state; the harness's run starts once the ECU is heard
        c = self.role.command()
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
                                                self.node.ros_now_ns()))


def _age(a) -> str:
    return "never" if a is None else f"{a:.2f} s"
