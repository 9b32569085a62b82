"""ProcessNode: a node of a NodeProcess (process.py). Where its publishers and subscriptions go (DDS, or
in-process delivery when the container turned it on: intra_process.py), and its executor callbacks under
the container cycle's lock (cycle.py). The base of every node of the graph (graph_node.GraphNode) and of
the bag recorder, which is composed into the container beside them.
"""
from __future__ import annotations

import contextlib

from rclpy.node import Node
from rclpy.qos import QoSProfile

from . import intra_process
from .process import NodeProcess
from .wall_timer import wall_timer


class ProcessNode(Node):
    """A node of a NodeProcess (process.py): its publishers and subscriptions go where the process says
    (DDS, or in-process delivery when the container turned it on: intra_process.py), and the callbacks
    the executor runs hold the container cycle's lock (cycle.py). The base of every node of the graph
    (GraphNode) and of the bag recorder, which is composed into the container beside them."""

    def __init__(self, name: str, *, process: NodeProcess | None = None, **node_kwargs):
        """process: what the nodes of this process share (runner.run_nodes hands it in; None: a process
        of its own, DDS only). node_kwargs go to rclpy's Node (cli_args: a composed node's own --ros-args)."""
        # before rclpy's Node.__init__, which already creates a publisher (/parameter_events) through ours
        self.process = NodeProcess() if process is None else process
        super().__init__(name, **node_kwargs)

    def guard(self, callback):
        """A callback the executor runs, under the container cycle's lock (cycle.py): never at the same time
        as the cycle thread steps the composed nodes. Without a cycle (a node alone) the callback itself."""
        cycle = self.process.cycle
        return callback if cycle is None else cycle.guard(callback)

    def create_timer(self, timer_period_sec, callback, *args, guarded: bool = True, **kwargs):
        """rclpy's timer; its callback guarded (guard), unless it takes the lock itself (guarded False)."""
        return super().create_timer(timer_period_sec, self.guard(callback) if guarded else callback, *args, **kwargs)

    @property
    def lock(self):
        """The container cycle's lock (a context manager; a node alone: one that does nothing)."""
        return self.process.cycle.lock if self.process.cycle is not None else contextlib.nullcontext()

    def loop_timer(self, period_s: float, callback, name: str) -> None:
        """A real-time 1 kHz task: in a container, on the cycle thread (cycle.py, in the order the
        nodes add theirs); a node alone, on a wall timer of its own."""
        cycle = self.process.cycle
        if cycle is None:
            wall_timer(self, period_s, callback)
        else:
            cycle.every(period_s, callback, f"{self.get_name()}: {name}")

    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        """rclpy's publisher; in a container with in-process delivery, behind intra_process.Publisher."""
        pub = super().create_publisher(msg_type, topic, qos_profile, **kwargs)
        mgr = self.process.intra
        if mgr is None or pub.topic_name in intra_process.DDS_ONLY:
            return pub
        return mgr.publisher(self, pub, msg_type, _as_qos(qos_profile))

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        """rclpy's subscription (it hears publishers outside the process); in a container with
        in-process delivery, also a local subscription of the composed nodes' publishers (and the DDS
        one refuses what comes from outside on a topic a composed node writes: intra_process.outside_gate)."""
        mgr = self.process.intra
        name = self.resolve_topic_name(topic)
        local = mgr is not None and name not in intra_process.DDS_ONLY
        dds_cb = self.guard(mgr.outside_gate(self, name, callback) if local else callback)
        self._guard_events(kwargs.get("event_callbacks"))
        sub = super().create_subscription(msg_type, topic, dds_cb, qos_profile, **kwargs)
        if local:
            mgr.subscribe(self, sub, msg_type, callback, _as_qos(qos_profile), bool(kwargs.get("raw", False)))
        return sub

    def _guard_events(self, events) -> None:
        """A subscription's QoS event callbacks (the recorder's `matched`) run on the executor too: guarded."""
        if events is None or self.process.cycle is None:
            return
        for attr in ("deadline", "incompatible_qos", "liveliness", "message_lost", "matched", "incompatible_type"):
            if (f := getattr(events, attr, None)) is not None:
                setattr(events, attr, self.guard(f))

    def destroy_subscription(self, subscription) -> bool:
        mgr = self.process.intra
        if mgr is not None:
            mgr.unsubscribe(subscription)
        return super().destroy_subscription(subscription)


def _as_qos(qos) -> QoSProfile:
    return qos if isinstance(qos, QoSProfile) else QoSProfile(depth=int(qos))
