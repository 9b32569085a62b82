"""A toy loop node and the hands that drive it without a graph (test_loop_node.py, test_inputs.py).

The toy is a LoopNode (runtime/loop_node.py) with the real machinery and a trivial model: step k
uses input `a` on FAST (a 1 kHz topic: 20 ms window, raw CDR optional) at stamp (k - 1) ms and input
`b` on SLOW (a topic topics.py does not know counts as 10 Hz: 300 ms window) at step k's 10 Hz slot,
and outputs the pair (a, b): which value of which stamp a step took is the output itself. A stale FAST
counts as a = 0 (the toy's safe state).

Nothing spins: a test hands messages to the node's subscription callbacks (`feed`), fires its wall
timers by hand (`fire`: the pacer's tick, the staleness check, /diagnostics) and sets the time on a
fake monotonic clock (conftest.py's `clock`, behind period_stats.mono_ns and ros_ns).
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState

from intarder_ros import topics
from intarder_ros.runtime import cdr
from intarder_ros.runtime.loop_node import STALE_CHECK_S, LoopNode
from intarder_ros.runtime.messages import joint_values, make_named_vector, set_stamp
from intarder_ros.runtime.qos import FAST_NS

FAST = "/retarder/command"  # a 1 kHz topic (20 ms window) with a raw CDR layout: effort of COMMAND_JOINTS
SLOW = "/toy/slow"  # unknown to topics.py: a 10 Hz input (300 ms window)
A_MAX = 5.0  # FAST: a valid `a` lies in 0 .. A_MAX
B_MAX = 100.0  # SLOW: a valid `b` lies in -B_MAX .. B_MAX
TICK_S = 0.001  # the pacer's wall timer at rate_hz 1000
DIAG_S = 1.0  # ModelNode's /diagnostics timer


def parse_a(msg) -> float:
    return joint_values(msg, topics.COMMAND_JOINTS[:1], "effort", 0.0, A_MAX)[0]


def parse_b(msg) -> float:
    return joint_values(msg, ("b",), "position", -B_MAX, B_MAX)[0]


class Toy(LoopNode):
    """A pacer (no trigger: in real time a wall timer steps it). `out`: (k, stamp [ns], a, b) of every
    output it published, step 0 (start) included."""

    def __init__(self, name: str, raw: bool = False, **node_kwargs):
        super().__init__(name, **node_kwargs)
        self.out: list[tuple] = []
        self.y = (0.0, 0.0)
        self.inputs.add(FAST, JointState, parse_a, raw_layout=cdr.layout(FAST) if raw else None)
        self.inputs.add(SLOW, JointState, parse_b, default=0.0)  # a default: never judged stale in real time
        self.start()

    def required(self, k):
        return {FAST: (k - 1) * FAST_NS, SLOW: self.slot(k)}

    def step(self, k, values):
        self.y = (0.0 if FAST in self.stale else values[FAST], values[SLOW])

    def publish(self, k, t_ns):
        self.out.append((k, t_ns, *self.y))


class ToyFollower(Toy):
    """In real time stepped by its FAST messages (pacing: auto follows the trigger)."""

    trigger = FAST


def fast_msg(t_ns: int, a: float, raw: bool = False):
    """A FAST message stamped t_ns carrying a: CDR bytes (raw) or a JointState."""
    if raw:
        return cdr.layout(FAST).encode(t_ns, effort=(a, 0.0))
    msg = JointState()
    set_stamp(msg, t_ns)
    msg.name = list(topics.COMMAND_JOINTS)
    msg.effort = [float(a), 0.0]
    return msg


def slow_msg(t_ns: int, b: float) -> JointState:
    return make_named_vector(("b",), [b], t_ns)


def feed(node, topic: str, msg) -> None:
    """Hand msg to the node's subscription of topic, as the executor would on its arrival."""
    subs = [s for s in node.subscriptions if s.topic_name == topic]
    assert len(subs) == 1, f"{node.get_name()} has {len(subs)} subscriptions of {topic}"
    subs[0].callback(msg)


def fire(node, period_s: float) -> None:
    """Call the callback of the node's wall timer(s) of that period, as the executor would when due."""
    timers = [t for t in node.timers if t.timer_period_ns == round(period_s * 1e9)]
    assert timers, f"{node.get_name()} has no timer of {period_s} s"
    for t in timers:
        t.callback()


def watch(node) -> None:
    """The real-time staleness check (a wall timer every STALE_CHECK_S)."""
    fire(node, STALE_CHECK_S)


class _Capture:
    def __init__(self):
        self.sent = []

    def publish(self, msg):
        self.sent.append(msg)


def diagnostics(node) -> tuple[int, dict]:
    """(level, {key: value}) of the status the node publishes on /diagnostics when its 1 s timer fires."""
    node.diag_pub = cap = _Capture()
    fire(node, DIAG_S)
    (st,) = cap.sent[-1].status
    assert isinstance(st, DiagnosticStatus)
    return st.level, {kv.key: kv.value for kv in st.values}
