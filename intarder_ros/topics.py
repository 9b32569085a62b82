"""The node graph's topics: one place for names, types, rates and layouts.

Types come from common_interfaces only (a pip-only install cannot build
custom messages). Units are REP 103 (SI, degC) unless a name says otherwise.

Two conventions:
- the 1 kHz loop topics are sensor_msgs/JointState used as joints: named
  joints with velocity [rad/s or m/s] and effort [Nm, A];
- the 10 Hz `*/state` topics are sensor_msgs/JointState used as a stamped
  named vector: `name[i]` is an output's name *with its unit suffix* (e.g.
  `retarder_outlet_degC`), `position[i]` its value. One message carries a
  model's whole output, stamped, so bags, plots and the lockstep line up.
Every node indexes these layouts through the constants below.
"""
from __future__ import annotations

from dataclasses import dataclass

from .models import cooling, ecu, engine_brake, retarder, vehicle


@dataclass(frozen=True)
class Topic:
    name: str
    type: str  # ROS type string, e.g. "sensor_msgs/msg/JointState"
    rate_hz: float
    publisher: str
    subscribers: tuple
    content: str


# /vehicle/joint_states (1 kHz): joints, in this order
VEHICLE_JOINTS = ("vehicle", "driveshaft", "engine")
# position [distance m, 0, 0]; velocity [speed m/s, driveshaft rad/s, engine rad/s];
# effort [0, drive torque at driveshaft Nm, engine torque Nm]

# /retarder/joint_states (1 kHz)
RETARDER_JOINTS = ("retarder_rotor", "driveshaft")
# velocity [rotor rad/s, driveshaft rad/s]; effort [rotor torque Nm, driveshaft braking torque Nm]

# /retarder/command (1 kHz): the valve actuators
COMMAND_JOINTS = ("proportional_valve", "booster_valve")
# effort [proportional valve current A, booster valve 0/1]

# 10 Hz named vectors (name = output name with unit suffix)
VEHICLE_STATE = vehicle.OUTPUT_NAMES + ("accelerator", "service_brake", "gear_request")
RETARDER_STATE = retarder.OUTPUT_NAMES
COOLING_STATE = cooling.OUTPUT_NAMES
CONTROLLER_STATE = ecu.OUTPUT_NAMES
ENGINE_BRAKE_STATE = engine_brake.OUTPUT_NAMES
ENGINE_BRAKE_REQUEST = ("request",)  # /engine_brake/request: [0..1]

# /harness/inputs (sensor_msgs/Joy, 10 Hz): the scenario's road and driver inputs
HARNESS_AXES = (
    "grade_rad",
    "driver_speed_mps",
    "lever_pct",
    "demand_pct",
    "bremsomatic_set_mps",  # 0: off
    "controller_linear",  # 0: nonlinear EST42 ramp, 1: linear PI
    "service_brake",  # 0/1: the driver may use the service brake
    "ambient_degC",
)
AX = {n: i for i, n in enumerate(HARNESS_AXES)}
# valid range per axis (SI, degC): what the nodes accept on /harness/inputs (runtime/harness_inputs.py) and
# the FMUs on their harness inputs (fmi/variables.py)
HARNESS_RANGES = {
    "grade_rad": (-0.35, 0.35),
    "driver_speed_mps": (0.0, 40.0),
    "lever_pct": (0.0, 100.0),
    "demand_pct": (0.0, 100.0),
    "bremsomatic_set_mps": (0.0, 40.0),
    "controller_linear": (0.0, 1.0),
    "service_brake": (0.0, 1.0),
    "ambient_degC": (-50.0, 60.0),
}

FAST = 1000.0
SLOW = 10.0
TOPICS = [
    Topic("/vehicle/joint_states", "sensor_msgs/msg/JointState", FAST, "vehicle_dynamics",
          ("retarder_plant", "bremsomatic_controller"),
          "vehicle speed and distance, driveshaft and engine speed, drive and engine torque"),
    Topic("/retarder/joint_states", "sensor_msgs/msg/JointState", FAST, "retarder_plant",
          ("vehicle_dynamics",), "rotor and driveshaft speed and braking torque"),
    Topic("/retarder/command", "sensor_msgs/msg/JointState", FAST, "bremsomatic_controller",
          ("retarder_plant",), "proportional valve current Ip [A], booster valve Ib [0/1]"),
    Topic("/vehicle/state", "sensor_msgs/msg/JointState", SLOW, "vehicle_dynamics",
          ("cooling_system", "test_harness", "can_gateway"), "named vector: vehicle.OUTPUT_NAMES + driver accelerator, service brake, gear request"),
    Topic("/retarder/state", "sensor_msgs/msg/JointState", SLOW, "retarder_plant",
          ("cooling_system", "test_harness", "can_gateway"),
          "named vector: retarder.OUTPUT_NAMES (pressures, fill, power, cumulative energy)"),
    Topic("/cooling/state", "sensor_msgs/msg/JointState", SLOW, "cooling_system",
          ("bremsomatic_controller", "test_harness", "can_gateway"),
          "named vector: cooling.OUTPUT_NAMES (temperatures, NTC resistance, heat flows)"),
    Topic("/cooling/retarder_outlet_temperature", "sensor_msgs/msg/Temperature", SLOW, "cooling_system",
          (), "coolant temperature at the retarder outlet [degC]"),
    Topic("/controller/state", "sensor_msgs/msg/JointState", SLOW, "bremsomatic_controller",
          ("test_harness", "can_gateway"), "named vector: ecu.OUTPUT_NAMES (Ip, Ib, torque command/limit, derate, mode)"),
    Topic("/engine_brake/state", "sensor_msgs/msg/JointState", SLOW, "vehicle_dynamics",
          ("can_gateway",), "named vector: engine_brake.OUTPUT_NAMES (torque, power, level, request, heat to "
          "exhaust and coolant, energies)"),
    Topic("/engine_brake/request", "sensor_msgs/msg/JointState", SLOW, "can_gateway", ("vehicle_dynamics",),
          "named vector `request` [0..1]: a TSC1 to the engine retarder (SA 0x0F); 0 without one"),
    Topic("/harness/inputs", "sensor_msgs/msg/Joy", SLOW, "test_harness",
          ("vehicle_dynamics", "bremsomatic_controller", "cooling_system", "can_gateway"),
          "axes = HARNESS_AXES: grade, driver speed, lever, demand, Bremsomatic set speed, ambient"),
    Topic("/clock", "rosgraph_msgs/msg/Clock", SLOW, "test_harness", ("all, with use_sim_time",),
          "sim time (--sim-time only)"),
    Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", 1.0, "every node", (),
          "status, rejected-input counters, achieved rate"),
]
TOPIC_BY_NAME = {t.name: t for t in TOPICS}


def markdown_table() -> str:
    """The README's topic table (a test keeps the README in step with this)."""
    # runtime/qos.loop_qos: sim time keeps history for late and restarted nodes; real time keeps none
    sim, real = "reliable, transient local, depth 200", "reliable, volatile, depth 300 (inputs: 10, newest wins)"
    rows = ["| topic | type | rate | publisher | subscribers | QoS sim time | QoS real time | content (units) |",
            "|---|---|---|---|---|---|---|---|"]
    for t in TOPICS:
        rate = f"{t.rate_hz:g} Hz"
        q = f"{sim} | {real}" if t.name not in ("/diagnostics", "/clock") else "reliable, volatile | reliable, volatile"
        rows.append(f"| `{t.name}` | `{t.type}` | {rate} | {t.publisher} | {', '.join(t.subscribers) or '-'} | {q} "
                    f"| {t.content} |")
    return "\n".join(rows)


def layouts_markdown() -> str:
    """The README's message layouts: joints and named-vector entries in order."""
    lines = [
        "- `/vehicle/joint_states`: joints " + ", ".join(f"`{n}`" for n in VEHICLE_JOINTS)
        + "; position [distance m, 0, 0], velocity [speed m/s, driveshaft rad/s, engine rad/s],"
        " effort [0, drive torque at driveshaft Nm, engine torque Nm]",
        "- `/retarder/joint_states`: joints " + ", ".join(f"`{n}`" for n in RETARDER_JOINTS)
        + "; velocity [rad/s], effort [rotor torque Nm, driveshaft braking torque Nm]",
        "- `/retarder/command`: joints " + ", ".join(f"`{n}`" for n in COMMAND_JOINTS)
        + "; effort [proportional valve current A, booster valve 0/1]",
        "- `/harness/inputs` (Joy axes, in order): " + ", ".join(f"`{n}`" for n in HARNESS_AXES),
    ]
    for topic, names in (("/vehicle/state", VEHICLE_STATE), ("/retarder/state", RETARDER_STATE),
                         ("/cooling/state", COOLING_STATE), ("/controller/state", CONTROLLER_STATE),
                         ("/engine_brake/state", ENGINE_BRAKE_STATE)):
        lines.append(f"- `{topic}` (name = position): " + ", ".join(f"`{n}`" for n in names))
    return "\n".join(lines)
