"""What `intarder validate` compares per model: the topics and columns of its inputs and outputs
(see :mod:`intarder_ros.bags.validate` for the lockstep order they reproduce)."""
from __future__ import annotations

from dataclasses import dataclass

from intarder_ros import topics

MODELS = ("retarder", "cooling", "vehicle")
SIM_TIME_MAX_S = 1e8  # header stamps below this (about 3 years) are model time from 0
FAST_NS = 1_000_000
SLOW_NS = 100_000_000
JS = "sensor_msgs/msg/JointState"

RJ, RC, RS = "/retarder/joint_states", "/retarder/command", "/retarder/state"
VJ, VS, CS, HI = "/vehicle/joint_states", "/vehicle/state", "/cooling/state", "/harness/inputs"
# topics whose publisher's initial output is all zeros (retarder_plant, bremsomatic_controller)
ZERO_BEFORE_FIRST = frozenset({RJ, RC, RS})


class ValidationError(ValueError):
    """The validation cannot run: str(err) names what is missing and the valid choices."""


@dataclass(frozen=True)
class Source:
    topic: str
    column: str


@dataclass(frozen=True)
class ModelSpec:
    inputs: dict  # replay input name -> Source
    outputs: dict  # model output name -> Source (compared where recorded)
    primary: str  # the output the validation is about (first plot, required topic)
    dt_ns: int


def _named(topic: str, names) -> dict:
    return {n: Source(topic, n) for n in names}


SPECS = {
    "retarder": ModelSpec(
        inputs={"ip_A": Source(RC, "proportional_valve.effort"), "ib": Source(RC, "booster_valve.effort"),
                "w_ds_rad_s": Source(VJ, "driveshaft.velocity")},
        outputs={"torque_ds_Nm": Source(RJ, "driveshaft.effort"),
                 "torque_rotor_Nm": Source(RJ, "retarder_rotor.effort"),
                 "rotor_speed_rad_s": Source(RJ, "retarder_rotor.velocity"),
                 **{n: Source(RS, n) for n in topics.RETARDER_STATE
                    if n not in ("torque_ds_Nm", "torque_rotor_Nm", "rotor_speed_rad_s")}},
        primary="torque_ds_Nm", dt_ns=FAST_NS),
    "vehicle": ModelSpec(
        inputs={"accel": Source(VS, "accelerator"), "brake": Source(VS, "service_brake"),
                "gear": Source(VS, "gear_request"), "grade_rad": Source(HI, "grade_rad"),
                "retarder_torque_ds_Nm": Source(RJ, "driveshaft.effort")},
        outputs={"speed_mps": Source(VJ, "vehicle.velocity"), "distance_m": Source(VJ, "vehicle.position"),
                 "driveshaft_rad_s": Source(VJ, "driveshaft.velocity"), "engine_rad_s": Source(VJ, "engine.velocity"),
                 "drive_torque_ds_Nm": Source(VJ, "driveshaft.effort"), "engine_torque_Nm": Source(VJ, "engine.effort"),
                 **{n: Source(VS, n) for n in ("engine_power_W", "engine_load", "gear", "accel_mps2",
                                               "retarder_force_N")}},
        primary="speed_mps", dt_ns=FAST_NS),
    "cooling": ModelSpec(
        inputs={"energy_J": Source(RS, "energy_J"), "engine_speed_rad_s": Source(VS, "engine_rad_s"),
                "engine_power_W": Source(VS, "engine_power_W"), "engine_load": Source(VS, "engine_load"),
                "vehicle_speed_mps": Source(VS, "speed_mps"), "ambient_degC": Source(HI, "ambient_degC")},
        outputs=_named(CS, topics.COOLING_STATE),
        primary="retarder_outlet_degC", dt_ns=SLOW_NS),
}
# plotted first, in this order (the rest follow in output order)
PLOT_FIRST = {
    "retarder": ("torque_ds_Nm", "fill", "steering_pressure_bar", "outlet_pressure_bar", "power_W", "energy_J"),
    "vehicle": ("speed_mps", "distance_m", "engine_rad_s", "gear", "engine_power_W", "accel_mps2"),
    "cooling": ("retarder_outlet_degC", "retarder_inlet_degC", "engine_outlet_degC", "radiator_degC",
                "retarder_sensor_degC", "thermostat_opening", "fan_speed_rad_s", "heat_to_air_W"),
}
AIR_PRESSURE = ("air_pressure_bar", 0.0, 20.0)  # the retarder_plant node parameter, also settable


