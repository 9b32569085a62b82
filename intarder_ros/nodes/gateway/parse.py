"""The can_gateway's input checks: the ROS messages it reads (vehicle, cooling, controller and
retarder states, the retarder command, raw frames), each parsed into the values the J1939 roles take,
with every value checked finite and inside its physical range (InputError names the bad one).
"""
from __future__ import annotations

import math

from sensor_msgs.msg import JointState
from std_msgs.msg import UInt8MultiArray

from ... import topics
from ...runtime.messages import InputError, joint_values, named_vector

V = {n: topics.VEHICLE_STATE.index(n) for n in
     ("speed_mps", "driveshaft_rad_s", "engine_rad_s", "engine_load", "gear", "service_brake")}
C = {n: topics.COOLING_STATE.index(n) for n in ("ntc_ohm", "engine_outlet_degC", "retarder_sensor_degC")}
R_TORQUE = topics.RETARDER_STATE.index("torque_ds_Nm")
E = {n: topics.CONTROLLER_STATE.index(n) for n in ("torque_cmd_Nm", "torque_limit_Nm", "derate", "mode")}
AX = topics.AX

# input ranges accepted from the topics (outside: the message is rejected and counted)
SPEED_MAX = 100.0  # |vehicle speed| [m/s]
W_MAX = 1000.0  # |driveshaft / engine speed| [rad/s]
IP_MAX = 5.0  # proportional valve current [A] (HILIO range)
TORQUE_MAX = 5000.0  # |retarder torque| [Nm] (125 % of the 4,000 Nm reference)
DERATE_CUT = 0.999  # as intarder_ros.sim.summary: derate below this = temperature cutback acting

# ERC1 SPN 900 (torque mode) <-> the controller's mode (0 off, 1 lever/demand, 2 Bremsomatic): our choice,
# J1939-71's codes 0 "no request", 1 "operator selection", 2 "cruise control"
MODE_TO_SPN900 = {0: 0, 1: 1, 2: 2}


def _finite(name: str, v: float, lo: float, hi: float) -> float:
    v = float(v)
    if not math.isfinite(v) or v < lo or v > hi:
        raise InputError(f"{name} = {v!r} outside {lo} .. {hi}")
    return v


def parse_vehicle_state(msg: JointState) -> dict:
    """/vehicle/state -> PlantSide.update() keywords (SI)."""
    v = named_vector(msg, topics.VEHICLE_STATE)
    return dict(
        speed_mps=abs(_finite("speed_mps", v[V["speed_mps"]], -SPEED_MAX, SPEED_MAX)),
        driveshaft_rad_s=abs(_finite("driveshaft_rad_s", v[V["driveshaft_rad_s"]], -W_MAX, W_MAX)),
        engine_rad_s=abs(_finite("engine_rad_s", v[V["engine_rad_s"]], -W_MAX, W_MAX)),
        # EEC1 SPN 513 is % of the reference engine torque; the model's load is a fraction of full-load torque
        engine_torque_pct=min(100.0 * _finite("engine_load", v[V["engine_load"]], 0.0, 1.5), 125.0),
        gear=_finite("gear", v[V["gear"]], -20.0, 30.0),
        brake_pedal=_finite("service_brake", v[V["service_brake"]], 0.0, 1.0),
    )


def parse_vehicle_joints(msg: JointState) -> dict:
    """/vehicle/joint_states (1 kHz) -> the speeds only."""
    s, w, e = joint_values(msg, topics.VEHICLE_JOINTS, "velocity", -W_MAX, W_MAX)
    return dict(speed_mps=abs(_finite("vehicle.velocity", s, -SPEED_MAX, SPEED_MAX)),
                driveshaft_rad_s=abs(float(w)), engine_rad_s=abs(float(e)))


def parse_cooling_state(msg: JointState) -> dict:
    """/cooling/state -> ntc_ohm [Ohm], coolant_degC (engine outlet, ET1), retarder sensor [degC]."""
    v = named_vector(msg, topics.COOLING_STATE)
    return dict(ntc_ohm=_finite("ntc_ohm", v[C["ntc_ohm"]], 1.0, 1e6),
                coolant_degC=_finite("engine_outlet_degC", v[C["engine_outlet_degC"]], -40.0, 210.0),
                sensor_degC=_finite("retarder_sensor_degC", v[C["retarder_sensor_degC"]], -40.0, 250.0))


def parse_engine_brake_state(msg: JointState) -> dict:
    """/engine_brake/state -> PlantSide.update_engine_brake() keywords (positive braking torques, Nm)."""
    v = named_vector(msg, topics.ENGINE_BRAKE_STATE)
    i = topics.ENGINE_BRAKE_STATE.index
    actual = _finite("torque_Nm", v[i("torque_Nm")], 0.0, TORQUE_MAX)
    avail = _finite("available_torque_Nm", v[i("available_torque_Nm")], 0.0, TORQUE_MAX)
    request = _finite("request", v[i("request")], 0.0, 1.0)
    return dict(actual_torque_Nm=actual, intended_torque_Nm=request * avail, max_available_Nm=avail,
                torque_mode=0 if request <= 0.0 else 1)


def parse_command(msg: JointState) -> tuple[float, float]:
    """ecu/retarder/command: (Ip [A], Ib 0/1), as retarder_plant checks it."""
    ip, ib = joint_values(msg, topics.COMMAND_JOINTS, "effort", 0.0, IP_MAX)
    if ib not in (0.0, 1.0):
        raise InputError(f"booster_valve.effort = {ib!r}: valid 0 or 1")
    return float(ip), float(ib)


def parse_controller_state(msg: JointState) -> dict:
    """/controller/state -> EcuSide.update() keywords for ERC1 and RF."""
    v = named_vector(msg, topics.CONTROLLER_STATE)
    mode = int(round(_finite("mode", v[E["mode"]], 0.0, 2.0)))
    derate = _finite("derate", v[E["derate"]], 0.0, 1.0)
    return dict(intended_torque_Nm=_finite("torque_cmd_Nm", v[E["torque_cmd_Nm"]], 0.0, TORQUE_MAX),
                max_available_Nm=_finite("torque_limit_Nm", v[E["torque_limit_Nm"]], 0.0, TORQUE_MAX),
                torque_mode=MODE_TO_SPN900[mode], overheat=derate < DERATE_CUT)


def parse_retarder_torque(msg: JointState) -> float:
    return _finite("torque_ds_Nm", named_vector(msg, topics.RETARDER_STATE)[R_TORQUE], -TORQUE_MAX, TORQUE_MAX)


def parse_raw(msg: UInt8MultiArray) -> tuple[int, bytes]:
    """~/raw_tx: 4 bytes 29-bit CAN ID (big-endian), then 0..8 data bytes."""
    data = bytes(msg.data)
    if not 4 <= len(data) <= 12:
        raise InputError(f"raw frame of {len(data)} bytes: need a 4-byte ID and 0..8 data bytes")
    can_id = int.from_bytes(data[:4], "big")
    if can_id >= 1 << 29:
        raise InputError(f"raw frame ID {can_id:#x} is not a 29-bit ID")
    return can_id, data[4:]


def mode_of(torque_mode, intended_pct) -> float:
    """ERC1 torque mode (SPN 900) -> the controller-state mode (0 off, 1 lever/demand, 2 Bremsomatic)."""
    if torque_mode == 2:
        return 2.0
    if torque_mode == 1 or (intended_pct or 0.0) > 0.0:
        return 1.0
    return 0.0
