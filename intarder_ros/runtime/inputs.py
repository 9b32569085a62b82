"""A loop node's inputs: per-topic buffers of checked values, keyed by stamp (sim time) or newest
(real time), and the rules that keep floods, garbage and second publishers from changing a run.

What no other traffic can do to them:
- a rejected message (NaN, out of range, wrong layout) never takes the place of a valid one;
- sim time: the first valid message for a stamp wins (a repeat, or a second publisher's, does not
  replace it; a different one is counted), and a message stamped more than input_window_ns ahead of
  the node's own time is refused (counted) before it is parsed;
- sim time: a stamp whose message was rejected is filled from the topic's own value at the stamp
  before it only on evidence from the messages themselves - a valid message for a later stamp has
  come. Each writer's messages arrive in order on a reliable topic (DDS; in-process delivery keeps
  publish order), so the writer's message for that stamp was the rejected one: the run's values never
  depend on when messages arrive (doc/faults.md, "Sim time and the wall clock"). Substitutions are
  counted on /diagnostics;
- real time: a message stamped more than input_window_ns ahead of the wall clock, or more than
  PAST_WINDOW_NS behind it, is refused (counted) before it is parsed;
- sim-time subscriptions keep all (reliable, KEEP_ALL): a burst cannot evict the peers' messages
  the lockstep waits for; what is kept is bounded (KEEP_STAMPS a topic, the rejected stamps inside
  the lockstep window), so a step allocates nothing that stays.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from . import cost_split, period_stats
from .messages import InputError, stamp_ns
from .period_stats import Samples
from .qos import FAST_WINDOW_NS, INPUT_DEPTH, TRIGGER_DEPTH, input_window_ns

# sim time: accepted stamps kept a topic, the oldest half going when there are more: 0.4 s of a 1 kHz
# topic, 4 s of a 10 Hz one (a step needs its peers' newest; a restart, the last few)
KEEP_STAMPS = {True: 400, False: 40}
KEEP_REJECTED = 1000  # sim time, before a node knows its start step: rejected stamps kept a topic
# real time: an input stamped further behind the wall clock than this is refused: a catch-up burst is at
# most MAX_CATCHUP steps (0.25 s) old, and a sim-time graph that met ours on a ROS domain (stamps of
# seconds since 0) counted 1.8e9 s of "model time skipped" in a follower before (seen in a bench run)
PAST_WINDOW_NS = 1_000_000_000
STATS_WINDOW = 30_000  # timing statistics cover the last 30 s at 1 kHz (steady state, not start-up)
PARSE_ERRORS = (InputError, ValueError, IndexError, TypeError)


class Inputs:
    """Per-topic buffers of parsed inputs, keyed by stamp (sim time) or newest (real time)."""

    def __init__(self, node):
        self.node = node
        self.latest: dict[str, object] = {}
        self.by_stamp: dict[str, dict[int, object]] = {}
        self.raw_seen: dict[str, dict[int, bytes]] = {}  # sim time, CDR topics: the accepted message's bytes
        self.rejected: dict[str, set[int]] = {}  # sim time: stamps whose only messages so far were rejected
        self.substituted: dict[str, int] = {}  # sim time: stamps filled from the stamp before, per topic
        self.defaults: dict[str, object] = {}
        self.newest_stamp: dict[str, int] = {}
        self.latest_stamp: dict[str, int] = {}
        self.arrived: dict[str, int] = {}  # real time: monotonic [ns] of each topic's newest accepted message
        self.published: dict[str, int] = {}  # real time: when that message was published [monotonic ns]
        self.ages: dict[str, Samples] = {}  # real time: age of each input when a step uses it
        self._on_new: list[Callable[[], None]] = []

    def add(self, topic: str, msg_type, parse: Callable, default=None, raw_layout=None) -> None:
        """Subscribe `topic`; parse(msg) -> value or InputError. With raw_layout (a
        cdr.JointStateLayout) the subscription takes CDR bytes and decodes them itself.
        In real time the node's trigger topic (LoopNode.trigger) steps a following node."""
        self.by_stamp[topic] = {}
        self.raw_seen[topic] = {}
        self.rejected[topic] = set()
        self.ages[topic] = Samples(STATS_WINDOW)
        trigger = getattr(self.node, "follows", None) == topic
        window = input_window_ns(topic)
        if default is not None:
            self.latest[topic] = default
            self.defaults[topic] = default
        if self.node.sim_time:
            cb = self._sim_callback(topic, parse, raw_layout, window)
        else:
            cb = self._real_callback(topic, parse, raw_layout, window, trigger)
        self.node.loop_subscription(msg_type, topic, cb, depth=TRIGGER_DEPTH if trigger else INPUT_DEPTH,
                                    raw=raw_layout is not None)

    # --- real time -------------------------------------------------------------
    def _real_callback(self, topic, parse, raw_layout, window, trigger):
        node = self.node
        acc, mgr = node.process.account, node.process.intra

        def cb(msg):
            # one clock read: handed over in-process, a message arrives when it is published
            now = mgr.publish_wall_ns if (mgr is not None and mgr.draining) else period_stats.mono_ns()
            acc.enter(cost_split.INPUTS)
            try:
                raw = msg if raw_layout is not None else None
                t = raw_layout.stamp(raw) if raw is not None else stamp_ns(msg)
                if t is None:  # not our little-endian CDR: decode it whole to learn its stamp
                    msg, raw = raw_layout.decode(raw), None
                    t = stamp_ns(msg)
                clock = period_stats.ros_ns(now)
                if t > clock + window:  # refused before it is parsed
                    node.health.reject(topic, f"stamp {t * 1e-9:.3f} s is more than {window * 1e-6:.0f} ms ahead "
                                              "of the clock (a second publisher or a wrong clock?)")
                    return
                if t < clock - PAST_WINDOW_NS:  # a sim-time graph on this domain, a bag replayed, a wrong clock
                    node.health.reject(topic, f"stamp {t * 1e-9:.3f} s is more than {PAST_WINDOW_NS * 1e-9:.0f} s "
                                              "behind the clock (another graph on this ROS domain, or a wrong clock?)")
                    return
                value = parse(raw_layout.decode(raw) if raw is not None else msg)
            except PARSE_ERRORS as exc:
                node.health.reject(topic, str(exc))
                return  # a rejected message neither refreshes the input nor steps a follower
            finally:
                acc.leave()
            self.latest[topic] = value
            self.latest_stamp[topic] = t
            self.arrived[topic] = now
            self.published[topic] = now
            if trigger:  # real time: the pacer's message steps this node
                node.follow(t, now)

        return cb

    # --- sim time --------------------------------------------------------------
    def _sim_callback(self, topic, parse, raw_layout, window):
        acc = self.node.process.account
        buf, seen, rejected = self.by_stamp[topic], self.raw_seen[topic], self.rejected[topic]
        # the topic's checks and buffers, one tuple (_check_sim)
        spec = (topic, parse, raw_layout, window, buf, seen, rejected, KEEP_STAMPS[window == FAST_WINDOW_NS])

        def cb(msg):
            acc.enter(cost_split.INPUTS)
            try:
                accepted = self._check_sim(msg, spec)
            finally:
                acc.leave()
            if accepted:
                for f in self._on_new:
                    f()

        return cb

    def _check_sim(self, msg, spec: tuple) -> bool:
        """Sim time: check one message of the topic of `spec` (_sim_callback), cheapest test first;
        True if it was accepted."""
        topic, parse, raw_layout, window, buf, seen, rejected, keep = spec
        node = self.node
        raw = msg if raw_layout is not None else None
        try:
            t = raw_layout.stamp(raw) if raw is not None else stamp_ns(msg)
            if t is None:  # not our little-endian CDR: decode it whole to learn its stamp
                msg, raw = raw_layout.decode(raw), None
                t = stamp_ns(msg)
        except PARSE_ERRORS as exc:  # no stamp to hold anything at: dropped, counted
            node.health.reject(topic, str(exc))
            return False
        if t in buf:  # the first valid message for a stamp wins; an identical repeat is no news
            if raw is None:
                self._second(topic, t, msg, parse)
            elif seen.get(t) != raw:  # other bytes: refused unparsed (a flood on held stamps costs little)
                node.health.reject(topic, f"a second, different message for stamp {t * 1e-9:.3f} s "
                                          "(a second publisher?): the first is kept")
            return False
        if node._resolved and t > node.k * node.period_ns + window:  # refused before it is parsed
            node.health.reject(topic, f"stamp {t * 1e-9:.3f} s is more than {window * 1e-6:.0f} ms ahead of "
                                      f"this node's time {node.k * node.period_ns * 1e-9:.3f} s (a second publisher?)")
            return False
        try:
            value = parse(raw_layout.decode(raw) if raw is not None else msg)
        except PARSE_ERRORS as exc:
            node.health.reject(topic, str(exc))
            if node._resolved or len(rejected) < KEEP_REJECTED:
                rejected.add(t)  # inside the lockstep window (checked above): bounded
            return False
        buf[t] = value
        if raw is not None:
            seen[t] = raw
        rejected.discard(t)
        self.latest[topic] = value
        self.latest_stamp[topic] = t
        self.newest_stamp[topic] = max(t, self.newest_stamp.get(topic, -1))
        if len(buf) > keep:
            self._prune(topic, keep // 2)
        return True

    def _second(self, topic, t, msg, parse) -> None:
        """A second message object for a stamp we hold: the first is kept; a different one is counted."""
        try:
            value = parse(msg)
        except PARSE_ERRORS as exc:
            self.node.health.reject(topic, str(exc))
            return
        if not _same(self.by_stamp[topic][t], value):
            self.node.health.reject(topic, f"a second, different message for stamp {t * 1e-9:.3f} s "
                                           "(a second publisher?): the first is kept")

    def _prune(self, topic: str, n: int) -> None:
        buf, seen = self.by_stamp[topic], self.raw_seen[topic]
        for old in sorted(buf)[:n]:
            del buf[old]
            seen.pop(old, None)
        floor = min(buf)
        rej = self.rejected[topic]
        for old in [s for s in rej if s < floor]:
            rej.discard(old)

    def drop_beyond(self, topic: str, limit_ns: int) -> list[int]:
        """Sim time, at the start: forget what is stamped beyond limit_ns (it cannot be a peer's); the
        dropped stamps."""
        buf = self.by_stamp[topic]
        gone = [t for t in buf if t > limit_ns]
        for t in gone:
            del buf[t]
            self.raw_seen[topic].pop(t, None)
        rej = self.rejected[topic]
        for t in [t for t in rej if t > limit_ns]:
            rej.discard(t)
        self.newest_stamp[topic] = max(buf, default=-1)
        return gone

    def on_new(self, f: Callable[[], None]) -> None:
        self._on_new.append(f)

    def at(self, topic: str, t_ns: int):
        """Sim time: the value at stamp t_ns, or None while it has not come (see the module doc)."""
        v = self.by_stamp[topic].get(t_ns)
        if v is None and t_ns in self.rejected[topic] and self.newest_stamp.get(topic, -1) > t_ns:
            v = self._substitute(topic, t_ns)
        return v

    def _substitute(self, topic: str, t_ns: int):
        """The writer moved past a stamp whose message was rejected: its value at the stamp before."""
        buf = self.by_stamp[topic]
        before = max((s for s in buf if s < t_ns), default=None)
        v = buf[before] if before is not None else self.defaults.get(topic)
        if v is None:
            return None  # nothing before it to hold: wait (the stall detector names a lockstep that cannot go on)
        buf[t_ns] = v
        self.rejected[topic].discard(t_ns)
        n = self.substituted[topic] = self.substituted.get(topic, 0) + 1
        self.node.health.values[f"substituted stamps {topic}"] = str(n)
        if n <= 100 or n % 100 == 0:  # each is news (a peer that really sends garbage), but a log has a size
            held = f"stamp {before * 1e-9:.3f} s" if before is not None else "the default"
            self.node.get_logger().warning(
                f"{topic}: the message for stamp {t_ns * 1e-9:.3f} s was rejected and its writer has moved on: "
                f"holding the value of {held} ({n} substituted so far)")
        return v

    def have(self, required: dict[str, int]) -> bool:
        return self.values_at(required) is not None

    def values_at(self, required: dict[str, int]) -> dict | None:
        """Sim time: {topic: value at its stamp} for a step, or None while one is missing."""
        out = {}
        for topic, t in required.items():
            v = self.by_stamp[topic].get(t)
            if v is None and (v := self.at(topic, t)) is None:
                return None
            out[topic] = v
        return out


def _same(a, b) -> bool:
    try:
        return bool(np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float)))
    except (TypeError, ValueError):
        return a == b
