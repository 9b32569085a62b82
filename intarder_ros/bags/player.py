"""`intarder bag play`: republish a bag's raw CDR messages with rclpy.

The timing lives in `timeline` (no ROS); this module only makes the node,
one publisher per topic (the type must be installed: rclpy needs its Python
class even for raw publishing) and the /clock publisher.
"""
from __future__ import annotations

import importlib
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.interfaces import QosDurability, QosReliability

from intarder_ros.bags import timeline
from intarder_ros.bags.can_frames import CAN_FRAME_TYPE
from intarder_ros.bags.errors import BagError
from intarder_ros.bags.reader import open_bag

CLOCK_TOPIC = "/clock"
PUBLISHER_DEPTH = 1000  # deep history: a reliable subscriber that lags gets resends, not gaps
ACK_TIMEOUT_S = 5.0  # after the last message: reliable readers get it before the publisher goes


@dataclass
class PlayResult:
    published: int = 0
    loops: int = 0
    worst_late_s: float = 0.0
    topics: list[str] = field(default_factory=list)
    unacked_topics: list[str] = field(default_factory=list)  # reliable topics not acknowledged in time


def message_class(msgtype: str, topic: str, bag_file: Path):
    """The installed rclpy message class for 'pkg/msg/Name'; BagError if not installed."""
    try:
        package, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        raise BagError(
            f"unknown message type {msgtype} (topic {topic} in {bag_file}): its Python package is not "
            f"installed, so it cannot be published; leave the topic out with --topics"
        ) from None


def _without_unplayable_frames(conns: list, bag_file: Path) -> list:
    """The connections without /can/tx, /can/rx (can_msgs/msg/Frame, doc/bags.md "CAN frames") when can_msgs
    is not installed for rclpy (it is not on PyPI): left out with a line on stderr, not an error, so a
    `--can` run's bag plays as it is; naming them with --topics still asks for them (and says why not)."""
    frames = sorted({c.topic for c in conns if c.msgtype == CAN_FRAME_TYPE})
    if not frames:
        return conns
    try:
        message_class(CAN_FRAME_TYPE, frames[0], bag_file)
        return conns
    except BagError:
        print(f"bag play: not playing {', '.join(frames)} ({CAN_FRAME_TYPE}: can_msgs is not installed)",
              file=sys.stderr)
        return [c for c in conns if c.msgtype != CAN_FRAME_TYPE]


def publisher_qos(offered):
    """QoS for republishing: best effort or transient local only if the recording says so."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    best_effort = any(q.reliability == QosReliability.BEST_EFFORT for q in offered)
    latched = bool(offered) and all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=PUBLISHER_DEPTH,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def play(
    bag_path: str | Path,
    *,
    rate: float = 1.0,
    topics: Sequence[str] | None = None,
    loop: bool = False,
    clock_hz: float = 0.0,
    delay_s: float = 0.5,
    wait_for_subscribers_s: float = 0.0,
    node_name: str = "bag_player",
) -> PlayResult:
    """Play a bag; rclpy must be initialised. clock_hz > 0 publishes /clock (bag time)."""
    import rclpy
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock

    if rate <= 0:
        raise BagError(f"--rate must be > 0, got {rate}")
    bag = open_bag(bag_path)
    try:
        conns = [c for c in bag.connections if topics is None or c.topic in topics]
        if topics is not None and (missing := sorted(set(topics) - {c.topic for c in conns})):
            raise BagError(f"topic(s) {', '.join(missing)} not in bag {bag.file}")
        if clock_hz > 0:  # our /clock replaces a recorded one
            conns = [c for c in conns if c.topic != CLOCK_TOPIC]
        if topics is None:  # every topic: the CAN frames only where can_msgs is installed
            conns = _without_unplayable_frames(conns, bag.file)
        selected = sorted({c.topic for c in conns})
        classes = {c.topic: message_class(c.msgtype, c.topic, bag.file) for c in conns}
        node = rclpy.create_node(node_name)
        try:
            pubs = {}
            for topic in selected:
                offered = [q for c in conns if c.topic == topic for q in c.ext.offered_qos_profiles]
                pubs[topic] = node.create_publisher(classes[topic], topic, publisher_qos(offered))
            clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, QoSProfile(depth=10)) if clock_hz > 0 else None
            _wait_for_discovery(list(pubs.values()), delay_s, wait_for_subscribers_s)

            clock_msg = Clock()

            def publish(msg) -> None:
                pubs[msg.topic].publish(msg.data)

            def publish_clock(t_ns: int) -> None:
                clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
                clock_pub.publish(clock_msg)

            result = PlayResult(topics=selected)

            def open_messages():
                result.loops += 1
                return ((m.timestamp_ns, m) for m in bag.messages(selected))

            events = timeline.looped(
                open_messages,
                start_ns=bag.start_ns,
                end_ns=bag.end_ns,
                rate=rate,
                clock_period_ns=round(1e9 / clock_hz) if clock_hz > 0 else 0,
                loop=loop,
            )
            result.published, result.worst_late_s = timeline.replay(
                events, publish, publish_clock, ok=lambda: rclpy.ok(context=node.context)
            )
            result.unacked_topics = _wait_for_acks(pubs, ACK_TIMEOUT_S)
            return result
        finally:
            node.destroy_node()
    finally:
        bag.close()


def _wait_for_acks(pubs, timeout_s: float) -> list[str]:
    """Wait until reliable readers acknowledged everything (destroying a publisher drops what
    is still in flight); returns the topics that were not acknowledged within timeout_s."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout_s
    unacked = []
    for topic, pub in pubs.items():
        left = max(0.0, deadline - time.monotonic())
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            unacked.append(topic)
    return unacked


def _wait_for_discovery(pubs, delay_s: float, wait_for_subscribers_s: float) -> None:
    """Give subscribers time to match before the first message goes out."""
    deadline = time.monotonic() + wait_for_subscribers_s
    while wait_for_subscribers_s > 0 and time.monotonic() < deadline:
        if all(p.get_subscription_count() > 0 for p in pubs):
            break
        time.sleep(0.02)
    time.sleep(delay_s)
