"""In-process delivery between the nodes of one container: what rclcpp's intra-process manager does for
composed C++ nodes, for our rclpy nodes.

The container (runtime/container.py) turns it on before rclpy.init (`enable`) and hands the manager
to its nodes (process.NodeProcess); a node started alone
(`ros2 run intarder_ros retarder_plant`) never sees it and talks DDS as before. The node classes keep
their publish/subscribe code: ModelNode.create_publisher / create_subscription hand what they create
to the manager, which decides the transport:

- a message published by a composed node is handed to the subscriptions of the other composed nodes
  on that topic directly, as the object the publisher passed (raw CDR bytes for the 1 kHz topics, the
  message object for the others), converted once where a subscription wants the other form. The
  receiving node's input checks run on it as on a DDS message;
- it goes out on DDS as well whenever anything outside the container subscribes (the publisher's
  matched-subscription count, read every FLUSH_PERIOD_S: 2 us a read, too dear at every publish): the
  bag recorder, the harness, `ros2 topic echo`, a gateway in another process. A transient-local
  publisher (sim time) keeps its last `depth` messages and sends those that nobody outside has had
  yet as soon as someone outside is seen to match, so a late subscriber gets the history a DDS writer
  of that depth would have given it. A real-time (volatile) subscriber gets what is published from
  at most FLUSH_PERIOD_S after it matched. Seen from outside, the graph is unchanged;
- the container's own DDS participant ignores its own endpoints (Fast DDS participant property
  `fastdds.ignore_local_endpoints`), so a composed node never gets a composed node's message twice:
  its DDS subscription hears only publishers outside the process;
- so on a topic that a composed node writes, whatever a composed node hears on DDS comes from a second
  writer: it is refused before it is parsed, counted on /diagnostics (`outside_gate`). A second
  publisher's valid messages cannot race the graph's own for a stamp (rclpy hands a callback no
  publisher GID to tell writers apart by; here the transport does). A topic written outside the
  process (a node left out of the container, a gateway in another process) is taken from DDS as before.

Delivery order (deterministic): one first-in-first-out queue per process. A publish appends one
delivery per local subscription of the topic, in the order the subscriptions were created (the
container builds its nodes in `--nodes` order); the queue is drained by the first publish that finds it
idle, and a publish made by a callback during the drain is appended behind what is already queued.
So a callback never runs inside another callback of the same drain, and the order of the
deliveries is the order of the publishes. A late local subscription of a transient-local topic gets
that topic's kept history first, in publish order, at the next drain.

Compatibility as DDS would judge it: a subscription gets a publisher's messages only when the
types are the same and the QoS is compatible (no reliable subscription of a best-effort publisher,
no transient-local subscription of a volatile one). Messages are shared, not copied: a subscriber
must not change a message it is handed (ours only read), and every publish passes a fresh one.

Needs Fast DDS (rmw_fastrtps_cpp, Jazzy's default) and no profiles file of the user's own
(FASTRTPS_DEFAULT_PROFILES_FILE): otherwise `enable` says why and the container stays on DDS.
"""
from __future__ import annotations

import os
import tempfile
import time
from collections import deque

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from . import cost_split
from .wall_timer import wall_timer

# topics left to DDS alone: rclpy's own
DDS_ONLY = frozenset({"/parameter_events", "/rosout"})
# topics with many writers by design: what comes on DDS from outside the process is as welcome as what a
# composed node hands over (a composed bag recorder hears the composed nodes' /diagnostics and the harness's)
MANY_WRITERS = frozenset({"/diagnostics"})
# a drain hands the executor back after this long [ns wall] (the rest waits for the resume timer): a
# sim-time graph composed whole (the harness too) is one endless cascade of deliveries, and the
# executor must still run the nodes' timers, signals and what comes from outside the process
DRAIN_BUDGET_NS = 20_000_000
FLUSH_PERIOD_S = 0.05  # [s wall] how often the outside subscribers are counted (and kept history sent)
PROFILE_ENV = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
FASTDDS_RMW = ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
IGNORE_LOCAL_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="intarder_container" is_default_profile="true">
      <rtps>
        <propertiesPolicy>
          <properties>
            <property><name>fastdds.ignore_local_endpoints</name><value>true</value></property>
          </properties>
        </propertiesPolicy>
      </rtps>
    </participant>
  </profiles>
</dds>
"""

#: what a process without in-process delivery shows on /diagnostics ("in-process delivery")
ALONE = "off (a node alone: DDS)"
ON = "on (composed nodes hand messages over directly; DDS for subscribers outside the process)"


def why_not(env=None) -> str | None:
    """Why in-process delivery cannot be used in this process, or None."""
    env = os.environ if env is None else env
    rmw = env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if rmw not in FASTDDS_RMW:
        return f"RMW_IMPLEMENTATION={rmw}: in-process delivery needs Fast DDS ({', '.join(FASTDDS_RMW)})"
    for name in PROFILE_ENV:
        if env.get(name):
            return f"{name} is set (a Fast DDS profile of your own): in-process delivery would replace it"
    return None


def enable() -> tuple[Manager | None, str]:
    """Before rclpy.init: make this process's participant ignore its own endpoints and make the
    manager. Returns (manager or None, what was decided, for /diagnostics); the caller hands both to
    its nodes (process.NodeProcess)."""
    reason = why_not()
    if reason is not None:
        return None, turned_off(reason)
    fd, path = tempfile.mkstemp(prefix="intarder_intra_", suffix=".xml")
    with os.fdopen(fd, "w") as f:
        f.write(IGNORE_LOCAL_XML)
    for name in PROFILE_ENV:
        os.environ[name] = path
    return Manager(profile_file=path), ON


def turned_off(reason: str) -> str:
    """What /diagnostics says when the process does not use it (the container's --dds-only, or why_not)."""
    return f"off ({reason})"


def _compatible(pub_qos: QoSProfile, sub_qos: QoSProfile) -> bool:
    if pub_qos.reliability == ReliabilityPolicy.BEST_EFFORT and sub_qos.reliability == ReliabilityPolicy.RELIABLE:
        return False
    return not (pub_qos.durability == DurabilityPolicy.VOLATILE
                and sub_qos.durability == DurabilityPolicy.TRANSIENT_LOCAL)


class LocalSubscription:
    __slots__ = ("topic", "msg_type", "callback", "raw", "qos", "node_name", "dds")

    def __init__(self, dds, msg_type, callback, raw, qos, node_name):
        self.topic, self.msg_type, self.callback, self.raw, self.qos = dds.topic_name, msg_type, callback, raw, qos
        self.node_name, self.dds = node_name, dds


class Publisher:
    """What a composed node's create_publisher returns: rclpy's Publisher (kept as `dds`) behind a
    publish that hands the message to the local subscriptions first."""

    def __init__(self, mgr: Manager, dds, msg_type, qos: QoSProfile):
        self.mgr, self.dds, self.msg_type, self.qos = mgr, dds, msg_type, qos
        self.topic_name = dds.topic_name
        self.keeps = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        self.history: deque = deque(maxlen=max(int(qos.depth or 1), 1)) if self.keeps else deque(maxlen=0)
        self.unsent = 0  # how many of the newest kept messages nobody outside has had yet
        self.dds_published = 0
        self.local_delivered = 0
        self.outside = dds.get_subscription_count()  # matched subscribers outside the process (ours are ignored)
        self.targets: list[LocalSubscription] = []  # the local subscriptions that match it (Manager.match)

    def publish(self, msg) -> None:
        mgr = self.mgr
        acc = mgr.account
        if self.outside:  # somebody outside the process
            acc.enter(cost_split.DDS)
            if self.unsent:
                self._flush()
            self.dds.publish(msg)
            self.dds_published += 1
            acc.leave()
        elif self.keeps:
            self.unsent = min(self.unsent + 1, self.history.maxlen)
        if self.keeps:
            self.history.append(msg)
        if self.targets:
            mgr.deliver(self, msg)

    def publish_unlocked(self, msg, lock) -> None:
        """publish() from a thread that does not hold the container cycle's lock (the /diagnostics): the DDS
        write (the dear part: rclpy turns the message into C) outside it, the local delivery under it."""
        if self.outside and not self.unsent:
            self.dds.publish(msg)
            self.dds_published += 1
            if self.targets or self.keeps:
                with lock:
                    if self.keeps:
                        self.history.append(msg)
                    if self.targets:
                        self.mgr.deliver(self, msg)
            return
        with lock:
            self.publish(msg)

    def _flush(self) -> None:
        """Send the kept messages nobody outside has had (publish order), as a DDS writer's history would."""
        n, self.unsent = self.unsent, 0
        for m in list(self.history)[len(self.history) - n:]:
            self.dds.publish(m)
            self.dds_published += 1

    def refresh(self) -> None:
        """Every FLUSH_PERIOD_S: who outside is matched now; a newcomer gets the kept history."""
        self.outside = self.dds.get_subscription_count()
        if self.unsent and self.outside:
            self._flush()

    def get_subscription_count(self) -> int:
        return self.dds.get_subscription_count() + len(self.mgr.subscribers.get(self.topic_name, ()))

    def __getattr__(self, name):  # anything else rclpy's Publisher offers
        return getattr(self.dds, name)


class Manager:
    """The container's in-process delivery: local subscriptions by topic, one FIFO delivery queue."""

    def __init__(self, profile_file: str | None = None):
        self.profile_file = profile_file
        #: the process's cost account (process.NodeProcess sets it; its own until then)
        self.account: cost_split.Account | cost_split.Off = cost_split.Account()
        self.subscribers: dict[str, list[LocalSubscription]] = {}
        self.publishers: dict[str, list[Publisher]] = {}
        self.queue: deque = deque()
        self.draining = False
        self.publish_wall_ns = 0  # monotonic time [ns] at which the message being delivered was published
        self.skipped: dict[str, str] = {}  # topic -> why a local pair does not match (said once)
        self._timer = None
        self._resume = None
        self.started = False  # deliveries wait in the queue until every node is built (start)

    # --- set-up -------------------------------------------------------------
    def publisher(self, node, dds, msg_type, qos: QoSProfile) -> Publisher:
        pub = Publisher(self, dds, msg_type, qos)
        self.publishers.setdefault(pub.topic_name, []).append(pub)
        self._match(pub.topic_name)
        if self._timer is None:  # one wall timer per process sends kept history to late outside subscribers
            self._timer = wall_timer(node, FLUSH_PERIOD_S, self.flush_matched)
            self._resume = wall_timer(node, 0.0005, self._resume_drain)
            self._resume.cancel()
        return pub

    def outside_gate(self, node, topic: str, callback):
        """The callback for a composed node's DDS subscription of `topic`: what comes from outside the
        process on a topic a composed node writes is a second writer's, refused before it is parsed."""
        pubs = self.publishers
        if topic in MANY_WRITERS:
            return callback

        def from_dds(msg):
            if pubs.get(topic):
                health = getattr(node, "health", None)
                if health is not None:
                    health.reject(topic, "published outside the process on a topic a composed node writes "
                                         "(a second publisher?): refused")
                return
            callback(msg)

        return from_dds

    def subscribe(self, node, dds_sub, msg_type, callback, qos: QoSProfile, raw: bool) -> None:
        s = LocalSubscription(dds_sub, msg_type, callback, raw, qos, node.get_name())
        self.subscribers.setdefault(s.topic, []).append(s)
        self._match(s.topic)
        for pub in self.publishers.get(s.topic, ()):  # history of a transient-local topic, as DDS gives it
            if s in pub.targets and pub.keeps and qos.durability == DurabilityPolicy.TRANSIENT_LOCAL:
                for m in pub.history:
                    self.queue.append((s, pub, m, 0))

    def _match(self, topic: str) -> None:
        """Which local subscriptions each publisher of `topic` reaches, as DDS would match them."""
        subs = self.subscribers.get(topic, [])
        for pub in self.publishers.get(topic, ()):
            pub.targets = []
            for s in subs:
                if s.msg_type is pub.msg_type and _compatible(pub.qos, s.qos):
                    pub.targets.append(s)
                elif topic not in self.skipped:
                    why = "types differ" if s.msg_type is not pub.msg_type else "QoS incompatible"
                    self.skipped[topic] = f"{s.node_name}'s subscription does not match a local publisher ({why})"

    def unsubscribe(self, dds_sub) -> None:
        for topic, subs in self.subscribers.items():
            subs[:] = [s for s in subs if s.dds is not dds_sub]
            self._match(topic)
        keep = [item for item in self.queue if item[0].dds is not dds_sub]
        self.queue.clear()  # in place: a drain under way holds this deque
        self.queue.extend(keep)

    def forget_profile(self) -> None:
        if self.profile_file:
            try:
                os.unlink(self.profile_file)
            except OSError:
                pass
            self.profile_file = None

    # --- delivery -------------------------------------------------------------
    def deliver(self, pub: Publisher, msg) -> None:
        """Queue msg for every local subscription it reaches; drain unless a drain is under way."""
        t = time.monotonic_ns()
        q = self.queue
        for s in pub.targets:
            q.append((s, pub, msg, t))
        if self.started and not self.draining:
            self.drain()

    def start(self) -> None:
        """Every node is built (run_nodes): deliver what they published while being built, as DDS
        would once the executor spins, and from now on at each publish."""
        self.started = True
        if self.queue and not self.draining:
            self.drain()

    def drain(self) -> None:
        acc = self.account
        q = self.queue
        self.draining = True
        depth = len(acc.stack)
        until = time.monotonic_ns() + DRAIN_BUDGET_NS
        n = 0
        try:
            while q:
                n += 1
                if not n & 63 and time.monotonic_ns() > until and self._resume is not None:
                    self._resume.reset()  # the executor's turn; the resume timer drains the rest
                    return
                acc.enter(cost_split.DELIVERY)
                s, pub, msg, t = q.popleft()
                if s.raw != (type(msg) is bytes):
                    msg = serialize_message(msg) if s.raw else deserialize_message(msg, s.msg_type)
                self.publish_wall_ns = t
                pub.local_delivered += 1
                acc.leave()  # the callback's time is its own (inputs, model steps, the rest)
                s.callback(msg)
        finally:
            self.draining = False
            self.publish_wall_ns = 0
            del acc.stack[depth:]  # a callback that raised leaves its sections open

    def _resume_drain(self) -> None:
        self._resume.cancel()
        if self.queue and not self.draining:
            self.drain()

    def flush_matched(self) -> None:
        """Wall timer: kept history to outside subscribers that matched while nothing was published,
        and late local subscriptions' history."""
        for pubs in self.publishers.values():
            for p in pubs:
                p.refresh()
        if self.started and self.queue and not self.draining:
            self.drain()

    def figures(self) -> dict:
        """For /diagnostics: messages handed over in the process and sent out on DDS."""
        local = sum(p.local_delivered for ps in self.publishers.values() for p in ps)
        dds = sum(p.dds_published for ps in self.publishers.values() for p in ps)
        out = {"in-process deliveries": str(local), "published on DDS for outside subscribers": str(dds)}
        for topic, why in self.skipped.items():
            out[f"in-process {topic}"] = why
        return out
