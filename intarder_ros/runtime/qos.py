"""The loop's time base and QoS: step lengths, history depths, how far ahead an input may be stamped.

The depths follow the catch-up (a follower's trigger holds a whole catch-up burst), so they live together.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import topics

FAST_NS = 1_000_000  # 1 kHz step [ns]
SLOW_NS = 100_000_000  # 10 Hz slot [ns]
# sim time: the lockstep's topics keep 0.2 s at 1 kHz for a late (or restarted) node
LOOP_QOS = QoSProfile(depth=200, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
# sim time, a node's input: keep all, so a burst of other traffic cannot evict a peer's message the
# lockstep waits for (reliable: a full reader makes the writers wait instead of losing samples)
LOOP_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAG_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
# real time: steps one late tick may catch up (0.25 s at 1 kHz). A loaded 2-core machine stalls a
# 1 kHz node for 50-100 ms now and then; with 50 (the first choice) such stalls were skipped and the
# retarder lost 0.4 s of model time (heat) in a 40 s run through CAN. Catching up holds the inputs
# over the stall, as the node saw them; a longer stall (a debugger, a suspend) is skipped and counted.
MAX_CATCHUP = 250
TRIGGER_DEPTH = MAX_CATCHUP + 50  # real time: a follower's trigger subscription holds a whole catch-up burst
# real time: an ordinary input keeps 10 messages (10 ms at 1 kHz): each is checked (a rejected one is
# counted, never silently overwritten) and the newest wins; no backlog of stale values to work through
INPUT_DEPTH = 10
FAST_WINDOW_NS = 20_000_000  # a 1 kHz input may be stamped at most 20 ms ahead (input_window_ns)
SLOW_WINDOW_NS = 300_000_000  # a 10 Hz input at most 300 ms ahead


def loop_qos(sim_time: bool, depth: int | None = None) -> QoSProfile:
    """QoS of the graph's loop topics (README topic table, doc/realtime.md).

    Sim time: publishers LOOP_QOS (reliable, transient local, depth 200), a
    node's subscriptions (depth given) LOOP_SUB_QOS (the same, keep all). Real time:
    reliable, volatile, KEEP_LAST `depth`. Publishers (depth None) keep
    TRIGGER_DEPTH: Fast DDS publishes asynchronously, so a writer that kept 1
    would send only the last step of a catch-up burst to another process (an
    outside subscriber lost 2-3 % of the milliseconds of a loaded
    run that way, measured); the nodes' own inputs keep INPUT_DEPTH and take the newest value,
    so no node works through a backlog. Both modes are compatible with a
    subscriber with default QoS (reliable, volatile, depth 10), e.g.
    `ros2 topic echo` or `ros2 bag record`.
    """
    if sim_time:
        return LOOP_QOS if depth is None else LOOP_SUB_QOS
    if depth is None:
        depth = TRIGGER_DEPTH
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def input_window_ns(topic: str) -> int:
    """How far an input may be stamped ahead of the node's own time (sim time) or of the wall clock
    (real time): 20 ms for a 1 kHz topic, 300 ms for a 10 Hz one (topics.TOPICS; an unknown topic
    counts as slow)."""
    t = topics.TOPIC_BY_NAME.get(topic)
    return FAST_WINDOW_NS if (t is not None and t.rate_hz >= topics.FAST) else SLOW_WINDOW_NS
