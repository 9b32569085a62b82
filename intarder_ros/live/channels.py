"""What the live view serves, without ROS and without the SDK: channels, schemas, signals.

Each graph topic is served twice (doc/live.md):
- as itself: the same topic name, the ROS 2 type as schema name, message
  encoding `cdr` with the `ros2msg` definition (what foxglove_bridge sends;
  the Foxglove app decodes it, its Diagnostics panels read /diagnostics so);
  the CDR bytes pass through untouched;
- for the JointState and Joy topics also as signals: `/signals<topic>`, JSON
  with a JSON schema, one number per field, named with its unit suffix as the
  model outputs are (`retarder_outlet_degC`, `vehicle_velocity_mps`), the
  unit also in the field's description. A plot path then reads like a
  signals.csv header: `/signals/vehicle/state.speed_kmh`. Speeds, shaft
  speeds and powers get their screen unit too (`_kmh`, `_rpm`, `_kW`), the
  harness grade in percent (`grade_pct`), as signals.csv shows them.
Plus `/signals/cutback_band`: the ECU's cutback band (start, end degC), one
message at each /cooling/state stamp, for the temperature plot.

The 1 kHz topics are decimated (Decimator) before either is logged.
"""
from __future__ import annotations

from dataclasses import dataclass

from .. import topics
from ..bags.units import SUFFIX_UNITS, unit_for
from ..bags.writer import has_header, header_stamp_ns, jazzy_typestore
from ..units import KMH_PER_MPS, RPM_PER_RAD_S, grade_rad_to_pct

SIGNALS_PREFIX = "/signals"
CUTBACK_TOPIC = "/signals/cutback_band"
CUTBACK_FIELDS = ("cutback_start_degC", "cutback_end_degC")
STAMP_FIELD = "stamp_s"  # the message's header stamp [s]; also the log time of the message

# the layouts of topics.py: named vectors (name = entry with unit suffix -> position)
NAMED_VECTORS = {
    "/vehicle/state": topics.VEHICLE_STATE,
    "/retarder/state": topics.RETARDER_STATE,
    "/cooling/state": topics.COOLING_STATE,
    "/controller/state": topics.CONTROLLER_STATE,
    "/engine_brake/state": topics.ENGINE_BRAKE_STATE,
    "/engine_brake/request": topics.ENGINE_BRAKE_REQUEST,
}
JOINTS = {
    "/vehicle/joint_states": topics.VEHICLE_JOINTS,
    "/retarder/joint_states": topics.RETARDER_JOINTS,
    "/retarder/command": topics.COMMAND_JOINTS,
}
AXES = {"/harness/inputs": topics.HARNESS_AXES}
JOINT_FIELDS = ("position", "velocity", "effort")

# unit -> name suffix (the first suffix of SUFFIX_UNITS for that unit); "1": a pure number, no suffix
_SUFFIX_OF = {}
for _suffix, _unit in SUFFIX_UNITS:
    _SUFFIX_OF.setdefault(_unit, _suffix)
_SUFFIX_OF["1"] = ""

# screen units added beside the SI value: SI suffix -> (screen suffix, unit, conversion)
SCREEN_UNITS = (("_mps", "_kmh", "km/h", lambda v: v * KMH_PER_MPS),
                ("_rad_s", "_rpm", "rpm", lambda v: v * RPM_PER_RAD_S),
                ("_W", "_kW", "kW", lambda v: v * 1e-3))
GRADE = ("grade_rad", "grade_pct", "%", grade_rad_to_pct)  # the harness grade as signals.csv shows it


def signals_topic(topic: str) -> str:
    return SIGNALS_PREFIX + topic


def has_signals(topic: str) -> bool:
    return topic in NAMED_VECTORS or topic in JOINTS or topic in AXES


def ros2msg_schema(msgtype: str, typestore=None) -> str:
    """The ROS 2 .msg definition with its dependencies, as MCAP and foxglove_bridge carry it."""
    return (typestore or jazzy_typestore()).generate_msgdef(msgtype, ros_version=2)[0]


def _screen(name: str) -> list[tuple[str, str, object]]:
    """(name, unit, conversion) of the screen units a value gets beside its SI one."""
    if name == GRADE[0]:
        return [GRADE[1:]]
    return [(name[: -len(si)] + screen, unit, conv) for si, screen, unit, conv in SCREEN_UNITS if name.endswith(si)]


@dataclass(frozen=True)
class Field:
    name: str  # JSON key, with unit suffix
    unit: str
    description: str


def _joint_field(topic: str, msgtype: str, joint: str, fieldname: str) -> tuple[str, str] | None:
    unit = unit_for(topic, msgtype, f"{joint}.{fieldname}")
    if not unit or unit not in _SUFFIX_OF:
        return None  # an unused array (the valves' position and velocity)
    return f"{joint}_{fieldname}{_SUFFIX_OF[unit]}", unit


def signal_fields(topic: str) -> list[Field]:
    """The JSON fields of `/signals<topic>`, in order (after stamp_s)."""
    msgtype = topics.TOPIC_BY_NAME[topic].type
    base: list[tuple[str, str, str]] = []  # (name, unit, what)
    if topic in NAMED_VECTORS:
        base = [(n, unit_for(topic, msgtype, n), f"{topic} entry {n}") for n in NAMED_VECTORS[topic]]
    elif topic in JOINTS:
        for joint in JOINTS[topic]:
            for f in JOINT_FIELDS:
                nu = _joint_field(topic, msgtype, joint, f)
                if nu:
                    base.append((nu[0], nu[1], f"{topic} joint {joint} {f}"))
    elif topic in AXES:
        base = [(n, unit_for(topic, msgtype, n), f"{topic} axis {n}") for n in AXES[topic]]
    fields = [Field(STAMP_FIELD, "s", "header stamp")]
    for name, unit, what in base:
        fields.append(Field(name, unit, f"{what} [{unit}]"))
        fields += [Field(n, u, f"{what} in {u} [{u}]") for n, u, _ in _screen(name)]
    return fields


def json_schema(title: str, fields: list[Field]) -> dict:
    return {"type": "object", "title": title,
            "properties": {f.name: {"type": "number", "description": f.description, "unit": f.unit}
                           for f in fields}}


def signals_schema(topic: str) -> dict:
    return json_schema(f"intarder_ros/signals{topic}", signal_fields(topic))


def cutback_schema() -> dict:
    return json_schema("intarder_ros/signals/cutback_band", [
        Field(STAMP_FIELD, "s", "stamp of the /cooling/state message"),
        Field(CUTBACK_FIELDS[0], "degC", "ECU cutback start: full torque below [degC]"),
        Field(CUTBACK_FIELDS[1], "degC", "ECU cutback end: no torque above [degC]")])


def _values(topic: str, msg) -> dict[str, float]:
    """name -> SI value of a decoded (rosbags) message, before screen units."""
    if topic in NAMED_VECTORS:
        return dict(zip(msg.name, msg.position.tolist()))
    if topic in JOINTS:
        msgtype = topics.TOPIC_BY_NAME[topic].type
        out = {}
        for i, joint in enumerate(msg.name):
            for f in JOINT_FIELDS:
                values = getattr(msg, f)
                nu = _joint_field(topic, msgtype, joint, f)
                if nu and i < len(values):
                    out[nu[0]] = float(values[i])
        return out
    names = AXES[topic]
    return {names[i]: float(f"{v:.7g}") for i, v in enumerate(msg.axes.tolist()) if i < len(names)}  # float32


def signals(topic: str, msgtype: str, data: bytes, typestore=None) -> dict[str, float]:
    """The `/signals<topic>` message of one CDR message of `topic`."""
    msg = (typestore or jazzy_typestore()).deserialize_cdr(bytes(data), msgtype)
    out = {STAMP_FIELD: msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9}
    for name, value in _values(topic, msg).items():
        value = float(value)
        out[name] = value
        for n, _, conv in _screen(name):
            out[n] = conv(value)
    return out


def log_time_ns(msgtype: str, data: bytes, receive_ns: int) -> int:
    """The message's ROS stamp: header.stamp, the clock of a /clock message, else the receive time."""
    if msgtype == "rosgraph_msgs/msg/Clock" or has_header(msgtype):
        return header_stamp_ns(data)  # Clock's first field is the time itself
    return receive_ns


class Decimator:
    """Keeps the first message of each `period_ns` bucket of stamps (1 kHz -> 100 Hz: one in ten).

    Buckets of the stamp, not a count: a lost or late message never shifts the grid, a
    restarted publisher is followed, and the served rate is the bucket rate."""

    def __init__(self, period_ns: int):
        self.period_ns = int(period_ns)
        self.last_bucket = None

    def keep(self, stamp_ns: int) -> bool:
        if self.period_ns <= 0:
            return True
        bucket = stamp_ns // self.period_ns
        if self.last_bucket is not None and bucket == self.last_bucket:
            return False
        self.last_bucket = bucket
        return True


def is_fast(topic: str) -> bool:
    t = topics.TOPIC_BY_NAME.get(topic)
    return t is not None and t.rate_hz >= topics.FAST
