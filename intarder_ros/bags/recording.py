"""What the recorder node records and how, without rclpy (the node is
`intarder_ros.nodes.bag_recorder`)."""
from __future__ import annotations

import datetime
import sys
from collections.abc import Sequence
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from intarder_ros import topics

# Recorded by default besides the graph's topics (if not among them), if anyone publishes them.
EXTRA_TOPICS = {
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}

# Bag time stamp of a message: when the recorder got it (node clock: wall time,
# or /clock with use_sim_time), or the message's header.stamp.
STAMP_SOURCES = ("receive", "header")


def known_types() -> dict[str, str]:
    """topic -> type for the topics the recorder can subscribe to before they appear."""
    return EXTRA_TOPICS | {t.name: t.type for t in topics.TOPICS}


def default_topics() -> list[str]:
    return list(dict.fromkeys([t.name for t in topics.TOPICS] + list(EXTRA_TOPICS)))


def default_output(now: datetime.datetime | None = None) -> str:
    """`bag_YYYYmmdd_HHMMSS` in the current folder (like ros2 bag's rosbag2_<date>)."""
    return f"bag_{(now or datetime.datetime.now()):%Y%m%d_%H%M%S}"


def _time(duration) -> QosTime:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(sec, nsec)


def qos_from_rclpy(profile) -> Qos:
    """An rclpy QoSProfile (e.g. of a discovered publisher) as a rosbags Qos.

    The enum values of rmw and rosbags are the same numbers.
    """
    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_time(profile.deadline),
        lifespan=_time(profile.lifespan),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def recorder_params(output: str | Path, topics: Sequence[str] | None = None, *, sim_time: bool = False,
                    header_stamps: bool = False, params: Sequence[str] = ()) -> list[str]:
    """The recorder node's ROS arguments (`-p name:=value` ...): for its own process (recorder_command)
    or for the recorder composed into the container (`--node-args bag_recorder ...`)."""
    args = ["-p", f"output:={output}"]
    if topics is not None:
        args += ["-p", f"topics:=[{','.join(topics)}]"]
    if sim_time:
        args += ["-p", "use_sim_time:=true"]
    if header_stamps:
        args += ["-p", "timestamp:=header"]
    for param in params:
        args += ["-p", param]
    return args


def recorder_command(
    output: str | Path,
    topics: Sequence[str] | None = None,
    *,
    sim_time: bool = False,
    header_stamps: bool = False,
    params: Sequence[str] = (),
) -> list[str]:
    """argv to run the recorder node as a subprocess of this Python.

    Stop it with SIGTERM (or SIGINT) and wait: exit code 0 = bag complete.
    `params` are more `name:=value` ROS parameters. The child inherits the
    environment (ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE).
    """
    return [sys.executable, "-m", "intarder_ros.nodes.bag_recorder", "--ros-args",
            *recorder_params(output, topics, sim_time=sim_time, header_stamps=header_stamps, params=params)]
