"""What both sides of the can_gateway (plant_topics.py, ecu_topics.py) and the node itself do with their
callbacks: keep them quiet while the context shuts down, check each message before it reaches a role,
and log a silence once (and its end) for both sides together.
"""
from __future__ import annotations

import time

from ...runtime.messages import InputError
from ...runtime.qos import INPUT_DEPTH, loop_qos


def guarded(node, callback):
    """A callback that stays quiet while the context shuts down: on Ctrl-C rclpy's handler shuts the
    context down and Python raises KeyboardInterrupt wherever the main thread is, often in a callback
    (the executor would log it as FATAL); a publish racing the shutdown fails. The spin loop in
    runner.run_nodes ends either way, since rclpy.ok() is false."""
    def cb(*args):
        if not node.context.ok():
            return
        try:
            callback(*args)
        except (Exception, KeyboardInterrupt):
            if node.context.ok():
                raise  # a real error (or an interrupt without rclpy's handler): the executor reports it
    return cb


def subscribe(node, msg_type, name: str, parse, apply, raw_layout=None) -> None:
    """Subscribe `node` to `name`; parse each message, count a rejected one (the node's Health.reject),
    else apply it. With raw_layout (a cdr.JointStateLayout) the subscription takes CDR bytes (the 1 kHz
    topics)."""
    topic = node.resolve_topic_name(name)

    def cb(msg):
        try:
            value = parse(msg if raw_layout is None else raw_layout.decode(msg))
        except (InputError, ValueError, IndexError, TypeError) as exc:
            node.health.reject(topic, str(exc))
            return
        apply(value)

    node.create_subscription(msg_type, name, guarded(node, cb), loop_qos(False, INPUT_DEPTH),
                             raw=raw_layout is not None)


class SilenceWarnings:
    """The log lines of a silence on the bus and of the recovery after it, shared by both sides of
    the gateway: at most one warning a second between them, and only while the node's
    warn_on_timeout parameter (changeable at run time) is on."""

    def __init__(self, node):
        self.node = node
        self.warned_at = 0.0  # wall time [monotonic s] of the newest warning
        self.warned: set[str] = set()  # the silences warned of and not yet recovered (by good_text)

    def report(self, good: bool, good_text: str, bad_text: str) -> None:
        """Log a silence (warning, at most once a second) and the recovery after it (info)."""
        if not self.node.get_parameter("warn_on_timeout").value:
            return
        key = good_text
        if good:
            if key in self.warned:
                self.warned.discard(key)
                self.node.get_logger().info(good_text)
        elif time.monotonic() - self.warned_at >= 1.0:
            self.warned_at = time.monotonic()
            self.warned.add(key)
            self.node.get_logger().warning(bad_text)
