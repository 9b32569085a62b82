"""live_view: the graph's topics on a Foxglove WebSocket server, for the bench screen (doc/live.md).

A listener like bag_recorder, in its own process (never in the container):
`ros2 run intarder_ros live_view`, the `live_view` console script, or
`intarder graph ... --live [--live-port N]`. It advertises every graph topic
(intarder_ros.topics) at start, and subscribes a ROS topic only while a
client is subscribed to one of its channels (checked every 0.2 s): with no
client it takes no message at all. Subscriptions are raw (CDR bytes, no
Python message objects), best effort and volatile with a short history: they
match the graph's reliable publishers in either time mode, and a slow live
view loses screen samples, never holds the loop back.

Parameters (type, default, unit):
- host (string, "127.0.0.1"): address to bind; another address serves the
  graph's signals to that network.
- port (int, 8765): TCP port; in use: exit 2, one line naming it.
- decimate_hz (double, 100.0, Hz): rate the 1 kHz topics are served at (the
  first message of each 1/decimate_hz of header stamps); 10 Hz topics as they are.
- topics (string[], the graph topics): what to serve.
- cutback_start_degC, cutback_end_degC (double, the ECU parameter file's, degC):
  the band served on /signals/cutback_band for the temperature plot.

Exit codes: 0 stopped (Ctrl-C, SIGTERM), 2 the server could not start.
"""
from __future__ import annotations

import sys
import time

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from intarder_ros.bags.player import message_class
from intarder_ros.bags.recording import known_types
from intarder_ros.live.channels import is_fast
from intarder_ros.live.server import (
    DEFAULT_DECIMATE_HZ,
    DEFAULT_HOST,
    DEFAULT_PORT,
    LiveError,
    LiveServer,
    ecu_cutback_degC,
)

from .. import topics as graph_topics
from ..runtime.runner import spin_plain_node
from ..runtime.unknown_parameters import refuse_unknown_parameters
from ..runtime.wall_timer import wall_timer

RECONCILE_PERIOD_S = 0.2  # how often client subscriptions are turned into ROS subscriptions
DRAIN_PERIOD_S = 0.01  # the 1 kHz topics are taken in batches this often, not one callback a message
SUB_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.VOLATILE)
# 1 kHz topics: room for 1 s of messages at 1 kHz between two drains (a live view starved for longer
# on a loaded machine drops the oldest: screen samples, not the loop's)
FAST_QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)
READY_LINE = "live view serving"  # the log line the graph supervisor waits for


def default_topics() -> list[str]:
    return [t.name for t in graph_topics.TOPICS]


class LiveView(Node):
    def __init__(self, **kwargs):
        super().__init__("live_view", **kwargs)
        start, end = ecu_cutback_degC()
        host = self._param("host", DEFAULT_HOST, ParameterType.PARAMETER_STRING, "address to bind")
        port = self._param("port", DEFAULT_PORT, ParameterType.PARAMETER_INTEGER, "TCP port")
        hz = self._param("decimate_hz", DEFAULT_DECIMATE_HZ, ParameterType.PARAMETER_DOUBLE,
                         "[Hz] rate the 1 kHz topics are served at")
        names = self._param("topics", default_topics(), ParameterType.PARAMETER_STRING_ARRAY, "topics to serve")
        band = (self._param("cutback_start_degC", start, ParameterType.PARAMETER_DOUBLE, "[degC] cutback start"),
                self._param("cutback_end_degC", end, ParameterType.PARAMETER_DOUBLE, "[degC] cutback end"))
        try:
            refuse_unknown_parameters(self)  # a misspelt -p, which rclpy would drop: one line, exit 2
        except ValueError as exc:
            raise LiveError(str(exc)) from None
        types = known_types()
        unknown = [t for t in names if t not in types]
        if unknown:
            raise LiveError(f"parameter topics: unknown topic(s) {unknown}; valid: {sorted(types)}")
        self.live = LiveServer(host=host, port=int(port), decimate_hz=float(hz), cutback_degC=band).start()
        self.live.add_topics((t, types[t]) for t in names)
        self.subs: dict[str, object] = {}
        self.received = 0
        # the 1 kHz subscriptions live on a node no executor spins: DDS queues their messages and
        # _drain takes them every 10 ms (measured: one executor callback a message cost the process
        # 0.15 core with one client; doc/live.md)
        self.batch = rclpy.create_node("live_view_fast", context=self.context, start_parameter_services=False)
        wall_timer(self, RECONCILE_PERIOD_S, self._reconcile)
        self.drain_timer = wall_timer(self, DRAIN_PERIOD_S, self._drain)
        self.drain_timer.cancel()  # runs only while a 1 kHz topic is subscribed
        self.get_logger().info(f"{READY_LINE} {len(names)} topics on ws://{host}:{self.live.port} "
                               f"(1 kHz topics at {hz:g} Hz)")

    def _param(self, name, default, ptype, description):
        return self.declare_parameter(name, default, ParameterDescriptor(type=ptype, description=description)).value

    def _reconcile(self) -> None:
        """Subscribe what clients want, drop what no client wants any more."""
        wanted = self.live.wanted()
        for topic in [t for t in self.subs if t not in wanted]:
            sub = self.subs.pop(topic)
            (self.batch if is_fast(topic) else self).destroy_subscription(sub)
        for topic in wanted - set(self.subs):
            cls = message_class(self.live.topics[topic].msgtype, topic, "the graph")
            if is_fast(topic):
                self.subs[topic] = self.batch.create_subscription(cls, topic, _never, FAST_QOS, raw=True)
            else:
                self.subs[topic] = self.create_subscription(cls, topic, self._callback(topic), SUB_QOS, raw=True)
        draining = any(is_fast(t) for t in self.subs)
        if draining == self.drain_timer.is_canceled():
            self.drain_timer.reset() if draining else self.drain_timer.cancel()

    def _drain(self) -> None:
        """Take what DDS queued on the 1 kHz subscriptions and feed it (decimated there)."""
        now = time.time_ns()
        for topic, sub in self.subs.items():
            if not is_fast(topic):
                continue
            while True:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
                self.received += 1
                self.live.feed(topic, got[0], now)

    def _callback(self, topic: str):
        feed = self.live.feed
        now = time.time_ns

        def on_message(data: bytes) -> None:
            self.received += 1
            feed(topic, data, now())

        return on_message

    def close(self) -> None:
        self.live.stop()
        self.batch.destroy_node()


def _never(msg) -> None:  # the 1 kHz subscriptions' callback: never spun, _drain takes their messages
    raise AssertionError("live_view_fast is not spun")


def command(port: int = DEFAULT_PORT, params: dict | None = None) -> list[str]:
    """argv of the live_view process (the child inherits ROS_DOMAIN_ID and the loopback discovery)."""
    cmd = [sys.executable, "-m", "intarder_ros.nodes.live_view", "--ros-args", "-p", f"port:={int(port)}"]
    for k, v in (params or {}).items():
        cmd += ["-p", f"{k}:={v}"]
    return cmd


def wait_ready(popen, log_path, timeout_s: float = 30.0) -> None:
    """Until the live view serves; its one-line error (port in use) as a ValueError if it ends."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        text = log_path.read_text(errors="replace") if log_path.exists() else ""
        if READY_LINE in text:
            return
        if popen.poll() is not None:
            errors = [ln for ln in text.splitlines() if "live_view: error: " in ln]
            raise ValueError(errors[-1].split("live_view: error: ", 1)[1] if errors
                             else f"live_view ended with code {popen.returncode}: {text.strip()[-300:]}")
        time.sleep(0.1)
    raise RuntimeError(f"live_view did not serve within {timeout_s:.0f} s (log: {log_path})")


def start_in_graph(g, port: int, say) -> object:
    """Start the live view as a process of graph run `g` (graph.GraphRun) and wait until it serves.
    It is optional: the supervisor stops it with the rest, and its end does not stop the run."""
    proc = g.start("live_view", command(port))
    proc.optional = True
    wait_ready(proc.popen, proc.log)
    say(f"[graph] live view on ws://{DEFAULT_HOST}:{port} (Foxglove: open connection, Foxglove WebSocket; "
        f"layout config/foxglove/intarder_bench.json)")
    return proc


def run(args=None) -> int:
    return spin_plain_node(LiveView, "live_view", (LiveError,), args)


def main(args=None) -> int:
    return run(args=args)


if __name__ == "__main__":
    sys.exit(main())
