"""bag_recorder: record topics into a rosbag2 bag (MCAP) without ros2 bag.

Subscribes with raw=True (the callback gets CDR bytes, nothing is
deserialized) and hands each message to a writer thread
(`intarder_ros.bags.writer.BackgroundWriter`). Topics whose type is known
(`intarder_ros.topics` plus /diagnostics and /clock) are subscribed at start,
so the recorder is matched as soon as a publisher appears; other topics
once discovery shows their type. On Ctrl-C, SIGTERM (rclpy's handlers shut
the context down) or the end of `duration` the bag is closed: MCAP summary
and metadata.yaml are written and the bag is complete.

Parameters (type, default, unit):
- output (string, "" = bag_<date>_<time> in the current folder): bag folder; must not exist.
- topics (string[], graph topics + /diagnostics + /clock + /can/tx + /can/rx): topics to record; the CAN
  topics are the frames of a CAN gateway composed into this process (process.bag), never subscribed.
- timestamp (string, "receive"): bag time of a message: "receive" = when the
  recorder got it, on the node clock (wall time, or /clock time with
  use_sim_time:=true, as `ros2 bag record --use-sim-time`); "header" = the
  message's header.stamp (receive time for messages without a header or
  with a zero stamp).
- qos_depth (int, 1000, messages): subscription history depth.
- transient_local (bool, false): subscribe the graph loop topics transient local
  (their publishers are; `intarder graph --bag` sets it so step-0 outputs are kept).
- duration (double, 0.0, s wall time): stop after this long; 0 = until stopped.
- compress (bool, true): zstd-compress the MCAP chunks.
- progress (bool, false): publish ~/recorded_until (builtin_interfaces/Time,
  reliable, transient local): the oldest of the newest header stamps
  recorded on the 1 kHz loop topics, every 10 ms of it. In sim time the
  harness waits for it (`intarder graph --sim-time --bag`), so the lockstep
  never runs further ahead of the recorder than the publishers' history
  (200 messages) covers: a recorder that falls behind slows the graph
  instead of losing messages.
- report_matched (bool, false): publish ~/matched (diagnostic_msgs/DiagnosticStatus, reliable,
  transient local): per recorded topic, how many publishers its subscription has matched, on every
  change. In real time the harness waits for it before slot 0 (`intarder graph --realtime --bag`):
  the topics are volatile, and what goes out before the match is not in the bag.
- use_sim_time (bool, false): the standard ROS parameter.

Exit codes: 0 bag closed, 1 a write error (disk full, ...), 2 the bag could
not be created (path exists or is not writable).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

from intarder_ros.bags.can_frames import CAN_TOPICS, FrameSink
from intarder_ros.bags.errors import BagError
from intarder_ros.bags.player import message_class
from intarder_ros.bags.recording import (
    STAMP_SOURCES,
    default_output,
    default_topics,
    known_types,
    qos_from_rclpy,
)
from intarder_ros.bags.writer import (
    BackgroundWriter,
    BagWriter,
    has_header,
    header_stamp_ns,
)

from .. import topics as graph_topics
from ..exit_codes import ExitCode
from ..runtime import period_stats
from ..runtime.process_node import ProcessNode
from ..runtime.runner import spin_plain_node
from ..runtime.unknown_parameters import refuse_unknown_parameters
from ..runtime.wall_timer import wall_timer

TRANSIENT_LOCAL_TOPICS = {t.name for t in graph_topics.TOPICS} - {"/diagnostics", "/clock"}
HOUSEKEEPING_PERIOD_S = 0.5  # wall clock: discovery of new topics, QoS check, errors, duration
# the loop topics whose publishers keep only 0.2 s of history (base.LOOP_QOS depth 200 at 1 kHz)
FAST_TOPICS = frozenset(t.name for t in graph_topics.TOPICS if t.rate_hz >= graph_topics.FAST)
PROGRESS_STEP_NS = 10_000_000  # ~/recorded_until is published when it advanced this far
PROGRESS_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)


class BagRecorder(ProcessNode):
    """The recorder, alone (`run`) or composed into the container beside the nodes it records
    (`intarder_container --nodes bag_recorder ...`, the default of `intarder graph --bag` composed): there
    its subscriptions take what the composed nodes hand over in the process, the bytes as published,
    and the writer thread writes them off the loop thread (doc/bags.md)."""

    def __init__(self, **kwargs):
        super().__init__("bag_recorder", **kwargs)
        output = self._param("output", "", ParameterType.PARAMETER_STRING, "bag folder to create")
        topics = self._param("topics", default_topics() + list(CAN_TOPICS), ParameterType.PARAMETER_STRING_ARRAY,
                             "topics to record")
        self.stamp_source = self._param(
            "timestamp", "receive", ParameterType.PARAMETER_STRING,
            "bag time stamp: 'receive' (node clock when received) or 'header' (header.stamp)",
        )
        self.depth = self._param("qos_depth", 1000, ParameterType.PARAMETER_INTEGER, "subscription depth [messages]")
        self.transient_local = self._param(
            "transient_local", False, ParameterType.PARAMETER_BOOL,
            "subscribe the graph's loop topics transient local (their publishers are; intarder graph sets it)")
        duration = self._param("duration", 0.0, ParameterType.PARAMETER_DOUBLE, "stop after [s] wall time, 0 = never")
        compress = self._param("compress", True, ParameterType.PARAMETER_BOOL, "zstd-compress MCAP chunks")
        progress = self._param("progress", False, ParameterType.PARAMETER_BOOL,
                               "publish ~/recorded_until: how far the 1 kHz loop topics are recorded (header stamps)")
        self._newest: dict[str, int] = {}  # 1 kHz topic -> newest header stamp handed to the writer
        self._progress_ns = -1
        self.pub_progress = self.create_publisher(Time, "~/recorded_until", PROGRESS_QOS) if progress else None
        report = self._param("report_matched", False, ParameterType.PARAMETER_BOOL,
                             "publish ~/matched: the publishers each recorded topic has matched")
        self.pub_matched = self.create_publisher(DiagnosticStatus, "~/matched", PROGRESS_QOS) if report else None
        self._matched: dict[str, int] = {}  # topic -> publishers its subscription has matched (report_matched)
        if self.stamp_source not in STAMP_SOURCES:
            raise BagError(f"parameter timestamp must be one of {STAMP_SOURCES}, got {self.stamp_source!r}")

        if self.process.parameter_checks is None:  # alone: before the bag exists (a misspelt -p: exit 2)
            refuse_unknown_parameters(self)
        else:  # composed: with the other nodes (a process-wide -p may be theirs), once all are built
            self.process.parameter_checks.append(self)
        self.path = Path(output or default_output())
        self.writer = BackgroundWriter(BagWriter(self.path, compress=compress))
        self.frames = self._offer_frames(topics)
        self.done = Future()  # result: exit code
        self._deadline = time.monotonic() + duration if duration > 0 else None
        self._subs: dict[str, tuple[object, str, bool]] = {}  # topic -> (subscription, type, reliable)
        types = known_types()
        self._pending = []
        for topic in dict.fromkeys(topics):
            if topic in CAN_TOPICS:  # no DDS topic: a CAN gateway composed into this process hands them over
                continue
            if topic in types:
                self._subscribe(topic, types[topic])
            else:
                self._pending.append(topic)
        self._report_matched()
        wall_timer(self, HOUSEKEEPING_PERIOD_S, self._housekeeping)  # runs before the first /clock too
        self.get_logger().info(
            f"recording {len(topics)} topics to {self.path} (time stamps: {self.stamp_source}"
            f"{', sim time' if self.get_parameter('use_sim_time').value else ''})"
        )

    def _offer_frames(self, topics) -> FrameSink | None:
        """/can/tx, /can/rx (if among `topics`): the frames of a CAN gateway composed into this process, which
        finds the sink as process.bag (built after the recorder) and hands each frame over from its CAN threads."""
        if not any(t in CAN_TOPICS for t in topics):
            return None
        clock = self.get_clock()
        sim_time = self.get_parameter("use_sim_time").value

        def now() -> int:  # the receive clock of the other topics: the system clock in real time, else /clock
            return clock.now().nanoseconds if sim_time else period_stats.ros_ns(period_stats.mono_ns())

        self.process.bag = FrameSink(self.writer, now, topics)
        return self.process.bag

    def _param(self, name, default, ptype, description):
        return self.declare_parameter(name, default, ParameterDescriptor(type=ptype, description=description)).value

    def _subscribe(self, topic: str, msgtype: str, reliable: bool = True) -> None:
        try:
            cls = message_class(msgtype, topic, self.path)
        except BagError as err:
            self.get_logger().error(f"not recording {topic}: {err}")
            return
        # the graph's loop topics are transient local: with `transient_local` the recorder takes
        # the publishers' history too, so what was sent before the match (the step-0 outputs)
        # is in the bag; a volatile publisher never matches such a subscription, so it is opt-in
        durable = self.transient_local and topic in TRANSIENT_LOCAL_TOPICS
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE,
        )
        events = None
        if self.pub_matched is not None:
            self._matched[topic] = 0
            events = SubscriptionEventCallbacks(matched=lambda info, t=topic: self._report_matched(t, info.current_count))
        sub = self.create_subscription(cls, topic, self._make_callback(topic, msgtype), qos, raw=True,
                                       event_callbacks=events)
        self._subs[topic] = (sub, msgtype, reliable)

    def _report_matched(self, topic: str | None = None, count: int = 0) -> None:
        """~/matched (report_matched): every recorded topic with the publishers it has matched."""
        if self.pub_matched is None:
            return
        if topic is not None:
            self._matched[topic] = count
        totals = {t: n + self._local_publishers(t) for t, n in self._matched.items()}
        if totals == getattr(self, "_reported", None):
            return
        self._reported = totals
        st = DiagnosticStatus(name="bag_recorder: matched publishers", hardware_id="intarder_ros")
        st.values = [KeyValue(key=t, value=str(n)) for t, n in totals.items()]
        self.pub_matched.publish(st)

    def _local_publishers(self, topic: str) -> int:
        """Composed: the publishers in this process that hand `topic` to our subscription (DDS, which
        counts the matches, never matches them: the process ignores its own endpoints)."""
        mgr, sub = self.process.intra, self._subs.get(topic, (None,))[0]
        if mgr is None or sub is None:
            return 0
        return sum(1 for p in mgr.publishers.get(topic, ()) if any(s.dds is sub for s in p.targets))

    def _receive_clock(self):
        """now() -> the bag time [ns] of a message received now, on the node clock: sim time from /clock
        (rclpy's clock), real time the system clock from one monotonic read (26 us less a message than
        rclpy's Clock.now); handed over in the process, a message is received when it is published."""
        if self.get_parameter("use_sim_time").value:
            clock = self.get_clock()
            return lambda: clock.now().nanoseconds
        mgr = self.process.intra
        ros_ns, mono_ns = period_stats.ros_ns, period_stats.mono_ns
        if mgr is None:
            return lambda: ros_ns(mono_ns())
        return lambda: ros_ns(mgr.publish_wall_ns if mgr.draining else mono_ns())

    def _make_callback(self, topic: str, msgtype: str):
        put = self.writer.put
        now = self._receive_clock()
        use_header = self.stamp_source == "header" and has_header(msgtype)
        watch = self.pub_progress is not None and topic in FAST_TOPICS
        # composed: a message object handed over in the process reaches us through rclpy's serialize_message
        # (intra_process), whose stray trailing bytes the writer thread cuts off (writer.clean_cdr); the 1 kHz
        # topics are handed over as their publishers' own CDR bytes
        clean = self.process.intra is not None and topic not in FAST_TOPICS
        first = True

        def on_message(data: bytes) -> None:
            nonlocal first
            if first:  # the publishers are known now: their QoS goes into the bag
                first = False
                self.writer.writer.offered_qos[topic] = self._offered_qos(topic)
            stamp = header_stamp_ns(data) if (use_header or watch) else 0
            put(topic, msgtype, (stamp if use_header else 0) or now(), data, clean)
            if watch:
                self._recorded(topic, stamp)

        return on_message

    def _recorded(self, topic: str, stamp_ns: int) -> None:
        if stamp_ns <= self._newest.get(topic, -1):
            return  # history delivered out of order, or a restarted publisher
        self._newest[topic] = stamp_ns
        until = min(self._newest.values())
        if until >= self._progress_ns + PROGRESS_STEP_NS:
            self._progress_ns = until
            msg = Time()
            msg.sec, msg.nanosec = until // 1_000_000_000, until % 1_000_000_000
            self.pub_progress.publish(msg)

    def _offered_qos(self, topic: str) -> list:
        return [qos_from_rclpy(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)]

    def _housekeeping(self) -> None:
        if self.done.done():
            return
        self._report_matched()  # composed: the local publishers made since
        if self.writer.error is not None:  # reported when the bag is closed
            self.done.set_result(ExitCode.BAG_NOT_CLOSED)
            return
        if self._deadline is not None and time.monotonic() >= self._deadline:
            self.done.set_result(ExitCode.OK)
            return
        if self._pending:
            graph = dict(self.get_topic_names_and_types())
            for topic in [t for t in self._pending if t in graph]:
                self._pending.remove(topic)
                if len(graph[topic]) > 1:
                    self.get_logger().warning(f"{topic} has several types {graph[topic]}: recording {graph[topic][0]}")
                self._subscribe(topic, graph[topic][0])
        for topic, (sub, msgtype, reliable) in list(self._subs.items()):
            # a reliable subscription never matches a best-effort publisher: downgrade
            if reliable and any(
                info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                for info in self.get_publishers_info_by_topic(topic)
            ):
                self.get_logger().warning(f"{topic} has a best-effort publisher: subscribing best-effort")
                self.destroy_subscription(sub)
                self._subscribe(topic, msgtype, reliable=False)

    def destroy_node(self):
        """Composed (runner.run_nodes): the bag is closed here; a bag not closed is the exit code (5)."""
        code = self.close()
        if code:
            self.exit_code = code
        super().destroy_node()

    def close(self) -> int:
        """Close the bag (idempotent); returns the exit code."""
        if getattr(self, "_closed", False):
            return 0
        self._closed = True
        frames = getattr(self, "frames", None)
        if frames is not None:
            frames.close()
        try:
            self.writer.close()
        except BagError as err:
            print(f"bag_recorder: error: {err}", file=sys.stderr)
            return ExitCode.BAG_NOT_CLOSED
        counts = self.writer.writer.counts
        summary = ", ".join(f"{t}: {n}" for t, n in sorted(counts.items())) or "no messages"
        print(
            f"bag_recorder: closed {self.path}: {sum(counts.values())} messages ({summary}); "
            f"at most {self.writer.max_backlog} messages waited for the writer thread"
            + (f"; {frames.late} CAN frames came after the bag was closed" if frames is not None and frames.late else ""),
            file=sys.stderr,
        )
        return 0


def run(args=None, parameter_overrides=None) -> int:
    """Record until Ctrl-C, SIGTERM, the duration parameter or a write error; returns the exit code."""
    return spin_plain_node(lambda: BagRecorder(parameter_overrides=parameter_overrides or []), "bag_recorder",
                           (BagError, ValueError), args)


def main(args=None) -> int:
    return run(args=args)


if __name__ == "__main__":
    sys.exit(main())
