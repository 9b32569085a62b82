"""The loop node: a model node that steps in lockstep (sim time) or in real time, paced by a wall
timer (the pacer, vehicle_dynamics) or by its trigger input (the followers), with catch-up,
staleness and the safe state, and its timing statistics. The time modes are described in runtime/__init__.py.
"""
from __future__ import annotations

import math
import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.event_handler import SubscriptionEventCallbacks
from sensor_msgs.msg import JointState

from . import cost_split, period_stats
from .graph_node import ERROR, OK, WARN, Condition, ModelNode
from .inputs import STATS_WINDOW, Inputs
from .messages import stamp_ns
from .period_stats import Samples
from .qos import FAST_NS, FAST_WINDOW_NS, LOOP_QOS, MAX_CATCHUP, SLOW_NS, input_window_ns
from .wall_timer import wall_timer

# /diagnostics keys of a loop node's cumulative real-time counters (read back by the test harness)
SKIPPED_KEY = "model time skipped [s]"
CATCHUP_KEY = "catch-up ticks"
STALE_KEY = "stale input time [s]"  # model time a loop node stepped with a stale input (real time)
LATENCY_KEY = "command to torque"  # real time: from a command's publish to the first torque computed from it
# sim time, a node that may join a running graph (join_running) waits this long [s wall] for its consumers'
# history before it takes step 0: CONSUMER_WAIT_S when nothing says a graph runs, JOIN_WAIT_S when a consumer
# topic has a publisher or the node restarts from a checkpoint. A restarted cooling_system that started at
# step 0 stalled the graph in CI, after 0.5 s and again after 3 s (beside a flood test); liveness only
CONSUMER_WAIT_S = 3.0
JOIN_WAIT_S = 60.0
STALE_CHECK_S = 0.02  # real time: how often a loop node judges its inputs' age [s wall]


def fast_resume(newest_ns: int) -> int:
    """A 1 kHz consumer that published step j used our output j - 1: resume at j - 1."""
    return newest_ns // FAST_NS - 1


def slot_resume(newest_ns: int) -> int:
    """A 1 kHz consumer at step j used our 10 Hz output of slot (j - 1) // 100."""
    return (newest_ns // FAST_NS - 1) // 100


class LoopNode(ModelNode):
    """A model node that steps in lockstep (sim time) or on a wall timer (real time).

    Subclasses set `period_ns`, register inputs on `self.inputs`, create their
    publishers and implement `required(k)`, `step(k, values)`, `publish(k, t_ns)`.
    """

    period_ns = FAST_NS
    #: real time: the input whose messages step this node (None: a wall timer paces it)
    trigger: str | None = None
    #: real time: the input whose publish starts the latency this node reports (LATENCY_KEY): from the
    #: publish of a new message on it to this node's publish of the first output computed from it
    latency_input: str | None = None

    def __init__(self, name: str, **node_kwargs):
        super().__init__(name, **node_kwargs)
        self.declare_parameter("pacing", "auto", ParameterDescriptor(
            description="real time: 'auto' (follow the trigger input if the node has one, else a wall timer), "
                        "'timer' (own wall timer at rate_hz) or 'input' (follow the trigger input)",
            read_only=True))
        self.declare_parameter("join_running", True, ParameterDescriptor(
            description="sim time: start where the running graph's consumers wait (a restarted node); false: "
                        "start at step 0 (intarder graph's fresh start)", read_only=True))
        pacing = str(self.get_parameter("pacing").value)
        if pacing not in ("auto", "timer", "input"):
            raise ValueError(f"pacing = {pacing!r}: valid auto, timer, input")
        if pacing == "input" and self.trigger is None:
            raise ValueError(f"pacing = input: {name} has no trigger input; valid auto, timer")
        # real time: how old an input may grow before it is stale [s]; see _watch_inputs
        self.stale_after = {
            True: self.declare_double("stale_after_fast_s", 0.1, 0.002, 10.0, "s",
                                      "real time: a 1 kHz input older than this is stale (safe state)", True),
            False: self.declare_double("stale_after_slow_s", 0.5, 0.02, 60.0, "s",
                                       "real time: a 10 Hz input older than this is stale (safe state)", True)}
        #: the topic this node follows in real time (None: it paces itself on a wall timer)
        self.follows = None if (self.sim_time or pacing == "timer") else self.trigger
        self._last_trigger_ns = self._last_trigger_wall = None
        self._last_watch = None  # real-time staleness (_watch_inputs)
        self._required_topics: set[str] = set()
        self.stale: set[str] = set()  # the inputs stale in the current step (step() applies the safe state)
        self.stale_steps: dict[str, int] = {}
        self.stale_any_steps = 0
        self.inputs = Inputs(self)
        self.k = 0
        self._resolved = False
        # real-time timing statistics over the last 30 s, reported on /diagnostics
        self.periods = Samples(STATS_WINDOW)
        self.latency = Samples(STATS_WINDOW)
        self._latency_stamp = None
        self._last_tick = None  # monotonic [ns] of the last tick (or trigger)
        self._anchor = None  # (monotonic [ns], step, ROS time [ns]) the real-time loop counts from
        self.skipped_steps = self.catchup_ticks = 0
        self._last_slot = -1
        self._advancing = False

    def timing_values(self) -> dict:
        out = {}
        ps = self.periods.summary()
        if ps:
            out.update({f"period {q} [ms]": f"{ps[q]:.3f}" for q in ("p50", "p99", "max")})
            out["deadline misses"] = str(self.periods.count_above(2.0 * self.period_ns * 1e-9))
            out["ticks"] = str(ps["n"])
            out[CATCHUP_KEY] = str(self.catchup_ticks)
            out["skipped steps"] = str(self.skipped_steps)
            out[SKIPPED_KEY] = f"{self.skipped_steps * self.period_ns * 1e-9:.3f}"
        for topic, smp in self.inputs.ages.items():
            a = smp.summary()
            if a:
                out[f"input age {topic} p50 [ms]"] = f"{a['p50']:.3f}"
                out[f"input age {topic} p99 [ms]"] = f"{a['p99']:.3f}"
        lat = self.latency.summary()
        if lat:
            out.update({f"{LATENCY_KEY} {q} [ms]": f"{lat[q]:.3f}" for q in ("p50", "p99", "max")})
            out[f"{LATENCY_KEY} samples"] = str(lat["n"])
        if not self.sim_time:
            out[STALE_KEY] = f"{self.stale_any_steps * self.period_ns * 1e-9:.3f}"
            for topic, n in dict(self.stale_steps).items():
                out[f"stale {topic} [s]"] = f"{n * self.period_ns * 1e-9:.3f}"
        return out

    def start(self) -> None:
        """Load the model's compiled code, publish the initial outputs (step 0) and start stepping."""
        self.warm_up()
        # on the container's cycle thread: the lockstep, the pacer, and a follower handed its trigger there
        cycle = self.process.cycle is not None and (self.sim_time or not self.follows or self.process.intra is not None)
        self.publish(0, 0 if self.sim_time else period_stats.ros_ns(period_stats.mono_ns()))
        if self.sim_time:
            self._watch_consumers()
            if cycle:  # a container: the cycle thread steps the lockstep
                self.process.cycle.lockstep(self.advance, f"{self.get_name()}: advance")
                self.inputs.on_new(self.process.cycle.poke)
            else:
                self.inputs.on_new(self.advance)
                wall_timer(self, 0.1, self.advance)  # re-check after the consumer wait
        elif self.follows is None:  # the pacer: on the container's cycle thread, or a wall timer alone
            self.loop_timer(1.0 / self.step_rate_hz(), self.tick, "tick")
        if not self.sim_time:
            self._required_topics = set(self.required(1))
            wall_timer(self, STALE_CHECK_S, self._watch_inputs)
        where = " (on the cycle thread)" if cycle else ""
        self.health.values["pacing"] = ("sim-time lockstep" + where if self.sim_time else f"follows {self.follows}"
                                        + where if self.follows else "cycle thread" if cycle else "wall timer")

    def step_rate_hz(self) -> float:  # real time, a timer-paced node: its timer's rate (fmu_node: its step's)
        return float(self.get_parameter("rate_hz").value)

    def slot_due(self, k: int) -> bool:
        """Whether the output of step k starts a new 10 Hz slot (publish the slow topics)."""
        if self.sim_time:
            return k % (SLOW_NS // self.period_ns) == 0
        s = k * self.period_ns // SLOW_NS
        if s != self._last_slot:
            self._last_slot = s
            return True
        return False

    @staticmethod
    def slot(k: int) -> int:  # stamp [ns] of the 10 Hz slot that fast step k uses
        return ((k - 1) // 100) * SLOW_NS

    def warm_up(self) -> None:
        """Hook: call the model's steps once on copies of the state. numba loads (or compiles) a
        function on its first call, 0.1-0.7 s on a 2-core machine: in the first real-time tick that
        stall would be skipped model time at the start of every run."""

    def required(self, k: int) -> dict[str, int]:
        raise NotImplementedError

    def step(self, k: int, values: dict) -> None:
        raise NotImplementedError

    def publish(self, k: int, t_ns: int) -> None:
        raise NotImplementedError

    #: topics of the nodes that consume this node's output, and for each the
    #: step this node must resume at given that topic's newest stamp [ns]
    consumers: tuple = ()

    def _watch_consumers(self) -> None:
        """Sim time: learn where to start from the consumers' newest outputs (a node joining a running
        graph). With `join_running: false` (intarder graph's fresh start) the node starts at step 0 at
        once: no other publisher on a consumer topic (a stray node, stamps from the future) can move it."""
        self._consumer_newest: dict[str, int] = {}
        self._consumer_subs = []
        self._t_started = time.monotonic()
        if not self.get_parameter("join_running").value:
            self._t_started = -math.inf  # no wait for the consumers' history
            return
        for topic, _ in self.consumers:
            def cb(msg, topic=topic):
                self._consumer_newest[topic] = max(stamp_ns(msg), self._consumer_newest.get(topic, -1))
            # no QoS event handlers: these subscriptions are destroyed once the node knows where to start,
            # and an event (an incompatible publisher appearing) taken after that crashed the executor
            self._consumer_subs.append(self.create_subscription(
                JointState, topic, cb, LOOP_QOS, event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False)))

    def _resume_point(self) -> bool:
        """Decide, once all inputs are there, where this node starts stepping.

        The consumers' newest outputs say which step of ours they wait for: on a
        fresh start that is step 1 (k = 0); after a restart mid-run it is the
        step after the last one the previous instance published. The model
        state restarts fresh (see on_resume). Waits for the consumers' history
        (transient local) to arrive: _consumers_pending.
        """
        if not all(self.inputs.newest_stamp.get(t, -1) >= 0 for t in self.required(1)):
            return False
        if self._consumers_pending():
            return False
        ks = [f(self._consumer_newest[t]) for t, f in self.consumers if t in self._consumer_newest]
        if not self.get_parameter("join_running").value:
            ks = []
        self.k = max(0, min(ks, default=0))
        # what came before we knew our place: a message stamped beyond the lockstep window of where we
        # start cannot be a peer's (they wait for us); it goes, so the peer's own message is taken later
        for topic in self.inputs.by_stamp:
            for t in self.inputs.drop_beyond(topic, self.k * self.period_ns + input_window_ns(topic)):
                self.health.reject(topic, f"stamp {t * 1e-9:.3f} s is beyond the lockstep window at the start")
        for sub in self._consumer_subs:
            self.destroy_subscription(sub)
        self._consumer_subs = []
        if self.k > 0:
            self.get_logger().warning(f"joined a running graph: resuming at step {self.k}")
        self.on_resume(self.k)
        self._resolved = True
        self.health.clear(Condition.JOINING)
        return True

    def _consumers_pending(self) -> bool:
        """Whether to wait on for a consumer topic's history (see CONSUMER_WAIT_S, JOIN_WAIT_S)."""
        missing = [t for t, _ in self.consumers if t not in self._consumer_newest]
        waited = time.monotonic() - self._t_started
        if self.rejoining() or any(self.count_publishers(t) for t in missing):
            if missing:  # up to a minute: say so on /diagnostics
                self.health.set(Condition.JOINING, WARN, f"joining a running graph: waiting for {', '.join(missing)}")
            return bool(missing) and waited < JOIN_WAIT_S
        return bool(missing) and waited < CONSUMER_WAIT_S

    def rejoining(self) -> bool:  # hook: True when the node knows it restarts into a running graph
        return False

    def on_resume(self, k: int) -> None:
        """Hook: set the state for starting at step k (0: a fresh start; > 0: joining a running graph)."""

    def advance(self) -> None:
        """Sim time: take every step whose inputs are all there. Not re-entered: an input handed over
        in-process while this node publishes is taken by the loop below, after the publish."""
        if self._advancing or (not self._resolved and not self._resume_point()):
            return
        self._advancing = True
        try:
            while True:
                k = self.k + 1
                values = self.inputs.values_at(self.required(k))
                if values is None:
                    return
                self._step_timed(k, values)
                self.k = k
                self.count_step()
                self.publish(k, k * self.period_ns)
        finally:
            self._advancing = False

    def _step_timed(self, k: int, values: dict) -> None:
        """One model step, its time counted (cost_split.MODEL, and this node's own share)."""
        (acc := self.process.account).enter(cost_split.MODEL)
        t0 = acc.mark
        try:
            self.step(k, values)
        finally:
            acc.leave()
            self._step_ns += acc.mark - t0

    def _timing(self, now: int) -> None:
        """Real time: the period since the last tick (or trigger) and the age of every input [monotonic ns]."""
        if self._last_tick is not None:
            self.periods.add((now - self._last_tick) * 1e-9)
        self._last_tick = now
        t_now = period_stats.ros_ns(now)
        ages = self.inputs.ages
        for topic, t in self.inputs.latest_stamp.items():
            ages[topic].add((t_now - t) * 1e-9)

    def _inputs_ready(self, k: int) -> dict | None:
        """The newest value of every input step k needs, or None (and a WARN naming the missing ones).
        Also judges staleness (see _judge_stale)."""
        values = {topic: self.inputs.latest.get(topic) for topic in self.required(k)}
        if any(v is None for v in values.values()):
            self.health.set(Condition.WAITING_FOR_INPUTS, WARN, "waiting for inputs: " + ", ".join(
                t for t, v in values.items() if v is None))
            return None
        if self.stale:
            now = period_stats.mono_ns()
            self.health.set(Condition.STALE_INPUT, ERROR, "stale input: " + ", ".join(
                f"{t} (no message for {(now - self.inputs.arrived.get(t, now)) * 1e-6:.0f} ms, "
                f"limit {self._stale_limit(t) * 1e3:.0f} ms)" for t in sorted(self.stale)) +
                ": safe state" + (f" ({self.safe_state})" if self.safe_state else ""))
        else:
            self.health.clear(Condition.WAITING_FOR_INPUTS, Condition.STALE_INPUT)
        return values

    safe_state = ""  # what step() does with a stale input (for /diagnostics); '' = it holds the last value

    def _watch_inputs(self) -> None:
        """Real time, every STALE_CHECK_S (wall timer): an input whose newest accepted message is older
        than stale_after_fast_s (0.1 s, a 1 kHz input) or stale_after_slow_s (0.5 s, a 10 Hz input) in
        wall time (a follower: than its trigger's newest message) is stale; the steps that follow
        apply the node's safe state until a message comes. A check that itself runs late (this process
        was stalled, or busy with a catch-up burst) judges nothing: the producers had no chance to
        answer either. An input that never sent (a default value) is not judged."""
        now = period_stats.mono_ns()
        # late: this check comes more than the shortest stale limit after the last one (a stall of ours)
        late = self._last_watch is not None and (now - self._last_watch) * 1e-9 > min(self.stale_after.values())
        self._last_watch = now
        if late:
            return
        # a follower judges its other inputs against its trigger: while the pacer is silent (stalled, or
        # hung) nothing is expected of the producers that follow it too, and the catch-up burst after a
        # pacer's stall must not run in the safe state
        ref = self._last_trigger_wall if self.follows else now
        if ref is None:
            return
        self.stale = {t for t, w in self.inputs.arrived.items()
                      if t in self._required_topics and (ref - w) * 1e-9 > self._stale_limit(t)}

    def _stale_limit(self, topic: str) -> float:
        return self.stale_after[input_window_ns(topic) == FAST_WINDOW_NS]

    def _count_stale(self, n: int) -> None:
        self.stale_any_steps += n if self.stale else 0
        for t in self.stale:
            self.stale_steps[t] = self.stale_steps.get(t, 0) + n

    def _run_steps(self, n: int, values: dict, first_stamp_ns: int) -> None:
        """Steps k+1 .. k+n with the same inputs, each output published (stamps one period apart)."""
        for i in range(n):
            k = self.k + 1
            self._step_timed(k, values)
            self.k = k
            self.count_step()
            self.publish(k, first_stamp_ns + i * self.period_ns)
            if i == 0 and self.latency_input is not None:
                self._latency()

    def _latency(self) -> None:
        """Real time: from the publish of the new latency_input message this step used (from another
        process: its arrival; EventsExecutor gives no message info) to this output's publish."""
        t = self.inputs.latest_stamp.get(self.latency_input)
        if t is None or t == self._latency_stamp:
            return
        self._latency_stamp = t
        self.latency.add((period_stats.mono_ns() - self.inputs.published[self.latency_input]) * 1e-9)

    def tick(self) -> None:
        """Real time, the pacer: a tick steps as many periods as have passed, counted by the deadlines of
        the container's cycle (a late wake-up is no reason to catch up), else by the wall-timer tick's time."""
        now = period_stats.mono_ns()
        self._timing(now)
        if (cycle := self.process.cycle) is not None and cycle.running:
            now = cycle.deadline_ns
        values = self._inputs_ready(self.k + 1)
        if values is None:
            self._anchor = None
            return
        # model time follows the wall clock: step as often as periods have passed (a late
        # tick catches up, at most MAX_CATCHUP steps; a longer stall is skipped and counted)
        if self._anchor is None:  # (monotonic [ns], step, ROS time [ns]) of the anchor
            self._anchor = (now, self.k, period_stats.ros_ns(now))
        # + 0.5: timer jitter around a period boundary must not alternate 0 and 2 steps
        due = self._anchor[1] + int((now - self._anchor[0]) / self.period_ns + 0.5) + 1 - self.k
        if due > MAX_CATCHUP:
            self.skipped_steps += due - MAX_CATCHUP
            self._anchor = (self._anchor[0], self._anchor[1] - (due - MAX_CATCHUP), self._anchor[2])
            due = MAX_CATCHUP
        if due <= 0:
            return
        if due > 1:
            self.catchup_ticks += 1
        # step k's model time on the wall clock: the anchor's time + (k - anchor step - 1) periods
        first = self._anchor[2] + (self.k - self._anchor[1]) * self.period_ns
        self._run_steps(due, values, first)
        self._count_stale(due)

    def follow(self, t_ns: int, now: int) -> None:
        """Real time, a following node: the trigger input's message stamped t_ns arrived at `now`
        [monotonic ns] (already parsed into inputs.latest). Step as many periods as its stamp advanced
        since the last one (1 when the pacer publishes every step), and stamp the outputs one period
        after it."""
        last = self._last_trigger_ns
        if last is None:
            # the pacer's initial output (step 0, at its start): it steps once the run starts, seconds
            # later, so the gap to its next message is the start-up wait, not time to catch up
            self._last_trigger_ns = t_ns
            return
        if self.k == 0:
            n = 1
        else:
            n = int(round((t_ns - last) / self.period_ns))
            if n <= 0:  # older than or equal to what we stepped on: a duplicate, a reordered or a second publisher
                self.health.reject(self.follows, f"stamp {t_ns * 1e-9:.6f} s is not after the last one "
                                                 f"({last * 1e-9:.6f} s): not stepped")
                return
        values = self._inputs_ready(self.k + 1)
        if values is None:
            return
        self._timing(now)
        self._last_trigger_ns = t_ns
        self._last_trigger_wall = now
        if n > MAX_CATCHUP:
            self.skipped_steps += n - MAX_CATCHUP
            n = MAX_CATCHUP
        if n > 1:
            self.catchup_ticks += 1
        self._run_steps(n, values, t_ns + self.period_ns * (2 - n))
        self._count_stale(n)

    def update_loop_health(self) -> None:
        """Once a second (diagnostics): a follower whose trigger fell silent, inputs with more than one publisher."""
        self.health.clear(Condition.MORE_THAN_ONE_PUBLISHER, Condition.PACER_SILENT)  # judged afresh below
        if not self.sim_time and self.follows and self._last_trigger_wall is not None:
            silent = (period_stats.mono_ns() - self._last_trigger_wall) * 1e-9
            if silent > 0.5:
                self.health.set(Condition.PACER_SILENT, ERROR,
                                f"no {self.follows} for {silent:.1f} s: the pacing node is silent, not stepping")
        extra = {}
        for topic in self.inputs.by_stamp:
            try:
                name = self.resolve_topic_name(topic)
                # count first (20 us): the names (0.4 ms a topic here) only when there is more than one;
                # four nodes asking for names every second cost a 1 kHz loop about 0.4 % deadline misses
                if self.count_publishers(name) <= 1:
                    continue
                pubs = self.get_publishers_info_by_topic(name)
            except Exception:  # a context shutting down
                continue
            if len(pubs) > 1:
                extra[topic] = sorted(f"{p.node_namespace.rstrip('/')}/{p.node_name}" for p in pubs)
        for k in [k for k in list(self.health.values) if k.startswith("publishers ")]:
            del self.health.values[k]
        for topic, names in extra.items():
            self.health.values[f"publishers {topic}"] = ", ".join(names)
        if extra and self.health.level == OK:
            self.health.set(Condition.MORE_THAN_ONE_PUBLISHER, WARN, "more than one publisher: " + "; ".join(
                f"{t}: {', '.join(n)}" for t, n in extra.items()))
