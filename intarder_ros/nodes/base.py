"""What every node shares: parameters from the model dataclasses, input
checking with counters, /diagnostics, the two time modes, Jazzy-style main.

Time modes
----------
- real time (default): one wall-clock timer paces the 1 kHz loop (a bench
  with a real ECU). The pacing node (vehicle_dynamics; `pacing: timer`)
  steps at `rate_hz` with the newest valid inputs; model time follows the
  wall clock: a late tick catches up the steps it missed (MAX_CATCHUP), a
  longer stall is skipped and reported ("model time skipped [s]"). Every
  step's output is published, catch-up steps included, stamped with its model
  time on the wall clock (anchor + k * period). The other 1 kHz nodes
  (retarder_plant, bremsomatic_controller: `pacing: input`) have no timer:
  each message of their trigger input (/vehicle/joint_states) steps them as
  many periods as its stamp advanced (1 normally), with the newest value of
  their other inputs - the one-message-per-step rule of the sim-time lockstep.
  Real-time topics are reliable and volatile; an input subscription keeps 10
  messages (each is checked and counted, the newest wins: no backlog), a
  trigger subscription and every publisher MAX_CATCHUP + 50 (a catch-up burst
  steps a follower, and reaches a recorder, as often as the pacer stepped).
- sim time (`use_sim_time: true`): a lockstep without a master. Every output
  is stamped with its model time (step k at k * period). A node computes step
  k only when it holds each input at the stamp that step needs (the peers'
  outputs of step k-1 for the 1 kHz loop, the 10 Hz slot for slow inputs), so
  the result does not depend on scheduling: the same scenario twice gives the
  same numbers. The harness publishes /clock at every 10 Hz slot. Topics are
  reliable and transient-local (depth 200), so a node that starts late (or
  restarts) still gets what it missed and resumes at the step its peers wait for.
"""
from __future__ import annotations

import math
import os
import signal
import time
from collections.abc import Callable
from dataclasses import fields

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import JointState

from .. import bounds, topics
from ..models import parameter_set
from ..models.params import ParameterError, as_double, double_value, from_mapping, node_value, vector
from . import realtime
from .realtime import granted as realtime_granted

# sim time: the lockstep's topics keep 0.2 s at 1 kHz for a late (or restarted) node
LOOP_QOS = QoSProfile(depth=200, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
# sim time, a node's input: keep all, so a burst of other traffic cannot evict a peer's message the
# lockstep waits for (reliable: a full reader makes the writers wait instead of losing samples)
LOOP_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAG_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
FAST_NS = 1_000_000  # 1 kHz step [ns]
SLOW_NS = 100_000_000  # 10 Hz slot [ns]


def fast_resume(newest_ns: int) -> int:
    """A 1 kHz consumer that published step j used our output j - 1: resume at j - 1."""
    return newest_ns // FAST_NS - 1


def slot_resume(newest_ns: int) -> int:
    """A 1 kHz consumer at step j used our 10 Hz output of slot (j - 1) // 100."""
    return (newest_ns // FAST_NS - 1) // 100
SPIN_SLICE_S = 0.1  # [s] how often a node's spin loop checks rclpy.ok() and stop_requested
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
# real-time staleness defaults (node parameters stale_after_fast_s / _slow_s): 0.1 s and 0.5 s. 20 ms (the
# first choice) was too tight with one process per node on a loaded 2-core host: a 40 s CAN run spent
# 0.8-1.6 s in the safe state (measured) because producers were descheduled for 20-100 ms at a time
# sim time: a stamp whose only message was rejected is filled with the last good value after this long
# [s wall] without a valid one (a peer that sent garbage must not stall the lockstep; a flood of garbage
# from an intruder must not take the place of the peer's message, which comes within milliseconds)
HOLD_GRACE_S = 2.0
# sim time, a node that may join a running graph (join_running, a restarted node) waits this long [s wall]
# for its consumers' history before it takes step 0: 0.5 s (the first choice) was too short on a loaded
# host, and a restarted cooling_system then started at step 0 and stalled the graph (measured in CI)
CONSUMER_WAIT_S = 3.0
STALE_CHECK_S = 0.02  # real time: how often a loop node judges its inputs' age [s wall]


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
STATS_WINDOW = 30_000  # timing statistics cover the last 30 s at 1 kHz (steady state, not start-up)
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
DIAG_PREFIX = "intarder_ros: "  # a node's /diagnostics status name: prefix + node name
# /diagnostics keys of a loop node's cumulative real-time counters (read back by the test harness)
SKIPPED_KEY = "model time skipped [s]"
CATCHUP_KEY = "catch-up ticks"
STALE_KEY = "stale input time [s]"  # model time a loop node stepped with a stale input (real time)


class InputError(ValueError):
    """An input message was rejected (NaN, out of range, wrong layout)."""


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def set_stamp(msg, t_ns: int) -> None:
    msg.header.stamp.sec = int(t_ns // 1_000_000_000)
    msg.header.stamp.nanosec = int(t_ns % 1_000_000_000)


def joint_values(msg: JointState, names: tuple, field: str, lo: float, hi: float) -> np.ndarray:
    """Values of `field` (velocity/effort/position) for `names`, checked finite and in [lo, hi]."""
    values = getattr(msg, field)
    got = msg.name
    if len(values) != len(got):
        raise InputError(f"{field} has {len(values)} values for {len(got)} names")
    if len(got) >= len(names) and all(got[j] == n for j, n in enumerate(names)):
        idx = range(len(names))  # the usual case: our own layout, no lookup needed
    else:
        index = {n: i for i, n in enumerate(got)}
        missing = [n for n in names if n not in index]
        if missing:
            raise InputError(f"joint(s) {missing} missing (got {list(got)})")
        idx = [index[n] for n in names]
    out = np.empty(len(names))
    for j, i in enumerate(idx):
        v = float(values[i])
        if not (lo <= v <= hi):  # also false for NaN
            raise InputError(f"{names[j]}.{field} = {v!r} outside {lo} .. {hi}")
        out[j] = v
    return out


_BOUNDS_CACHE: dict[tuple, tuple] = {}


def named_vector(msg: JointState, names: tuple) -> np.ndarray:
    """A 10 Hz named-vector message (name[i] -> position[i]) as an array in `names` order, every
    field checked finite and inside its physical range (intarder_ros.bounds)."""
    v = joint_values(msg, names, "position", -math.inf, math.inf)
    lo, hi = _BOUNDS_CACHE.get(names) or _BOUNDS_CACHE.setdefault(names, tuple(map(np.array, bounds.table(names))))
    bad = ~((v >= lo) & (v <= hi))
    if bad.any():
        j = int(np.argmax(bad))
        raise InputError(f"{names[j]}.position = {v[j]!r} outside its physical range {lo[j]:g} .. {hi[j]:g}")
    return v


def make_named_vector(names: tuple, values, t_ns: int) -> JointState:
    msg = JointState()
    set_stamp(msg, t_ns)
    msg.name = list(names)
    msg.position = [float(v) for v in values]
    return msg


class Health:
    """Counts rejected inputs per topic, logs at most once a second, reports on /diagnostics."""

    def __init__(self, node: Node):
        self.node = node
        self.rejected: dict[str, int] = {}
        self.last_reason: dict[str, str] = {}
        self._last_log = 0.0
        self.level = OK
        self.message = "ok"
        self.values: dict[str, str] = {}

    def reject(self, topic: str, reason: str) -> None:
        self.rejected[topic] = self.rejected.get(topic, 0) + 1
        self.last_reason[topic] = reason
        now = time.monotonic()
        if now - self._last_log >= 1.0:
            self._last_log = now
            self.node.get_logger().warning(
                f"rejected input on {topic}: {reason} ({self.rejected[topic]} so far)")

    def status(self) -> DiagnosticStatus:
        st = DiagnosticStatus()
        st.name = DIAG_PREFIX + self.node.get_name()
        st.hardware_id = "intarder_ros"
        level, message = self.level, self.message
        if self.rejected and level == OK:
            level = WARN
            message = "rejected inputs: " + ", ".join(f"{t} x{n}" for t, n in self.rejected.items())
        st.level = level
        st.message = message
        vals = dict(self.values)
        for t, n in self.rejected.items():
            vals[f"rejected {t}"] = str(n)
            vals[f"last rejection {t}"] = self.last_reason[t]
        st.values = [KeyValue(key=k, value=str(v)) for k, v in vals.items()]
        return st


class ModelNode(Node):
    """Base of the model nodes: parameters, health, diagnostics, time mode."""

    #: (section name in parameter_set.SECTIONS, ROS parameter prefix)
    model_sections: tuple = ()
    #: parameters whose change needs a restart (delay buffer sizes)
    restart_only: tuple = ()

    def __init__(self, name: str, **node_kwargs):
        """node_kwargs go to rclpy's Node (cli_args: a composed node's own --ros-args)."""
        super().__init__(name, **node_kwargs)
        self.health = Health(self)
        self.declare_double("rate_hz", 1000.0, 1.0, 2000.0, "Hz", "model step rate in real time", read_only=True)
        self.declare_parameter("scenario", "", ParameterDescriptor(
            description="scenario name or YAML path: initial conditions and vehicle mass", read_only=True))
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self.params = {}
        self.vectors: dict[str, np.ndarray] = {}
        for section, prefix in self.model_sections:
            self._declare_model(section, prefix)
        self.add_pre_set_parameters_callback(self._ints_as_doubles)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAG_QOS)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self._publish_diagnostics, clock=self._wall)
        self.steps = 0
        self._rate_t0 = time.monotonic()
        self._rate_steps = 0
        self._cpu_s = 0.0  # thread CPU time spent in this node's model steps and publishing [s]
        self._cpu_t0 = time.monotonic()

    def declare_double(self, name: str, default: float, lo: float, hi: float, unit: str, description: str,
                       read_only: bool = False) -> float:
        """Declare a node's own double parameter: an integer override (`-p rate_hz:=500`) is accepted,
        a bad one is a one-line error naming the parameter and its range (ParameterError)."""
        given = self.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True)).value
        self.undeclare_parameter(name)
        value = double_value(f"{self.get_name()}.{name}", given, lo, hi, unit)
        return self.declare_parameter(name, value, ParameterDescriptor(
            description=f"[{unit}] {description}", read_only=read_only,
            floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]),
            ignore_override=True).value

    def loop_publisher(self, msg_type, topic: str):
        """A publisher of a loop topic with the time mode's QoS (loop_qos)."""
        return self.create_publisher(msg_type, topic, loop_qos(self.sim_time))

    def loop_subscription(self, msg_type, topic: str, callback, depth: int = INPUT_DEPTH, raw: bool = False):
        """A subscription of a loop topic with the time mode's QoS (loop_qos)."""
        return self.create_subscription(msg_type, topic, callback, loop_qos(self.sim_time, depth), raw=raw)

    # --- parameters -----------------------------------------------------
    def _declare_model(self, section: str, prefix: str) -> None:
        node_file, key, cls = parameter_set.SECTIONS[section]
        defaults = parameter_set.section(section)  # the package's config file: the one home of the values
        for f in fields(cls):
            m = f.metadata
            name = f"{prefix}.{f.name}"
            default = getattr(defaults, f.name)
            default = [float(v) for v in default] if m.get("length") else float(default)
            # rclpy types `:=30000` as INTEGER and refuses it for a DOUBLE: take the override untyped,
            # check it (one line naming the parameter, its range and unit), then declare it typed
            given = self.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True)).value
            self.undeclare_parameter(name)
            value = node_value(cls, f.name, given, f"{self.get_name()}.{prefix}")
            desc = ParameterDescriptor(description=f"[{m['unit']}] {m['source']}",
                                       read_only=f.name in self.restart_only)
            if not m.get("length"):
                desc.floating_point_range = [FloatingPointRange(from_value=float(m["lo"]), to_value=float(m["hi"]),
                                                                step=0.0)]
            self.declare_parameter(name, value, desc, ignore_override=True)
        self._rebuild(section, prefix)

    def _rebuild(self, section: str, prefix: str, override: dict | None = None) -> None:
        _, _, cls = parameter_set.SECTIONS[section]
        values = {f.name: self.get_parameter(f"{prefix}.{f.name}").value for f in fields(cls)}
        if override:
            values.update(override)
        obj = from_mapping(cls, values, f"{self.get_name()}.{prefix}")
        obj = self.adjust_params(section, obj)
        self.params[section] = obj
        self.vectors[section] = vector(obj)

    def adjust_params(self, section: str, obj):
        """Hook for scenario overrides (vehicle mass)."""
        return obj

    def _split(self, params) -> tuple[dict[str, dict], list]:
        """Model-parameter changes by section, and the node's own parameters."""
        changes: dict[str, dict] = {}
        others = []
        for prm in params:
            for section, prefix in self.model_sections:
                if prm.name.startswith(prefix + "."):
                    changes.setdefault(section, {})[prm.name[len(prefix) + 1:]] = prm.value
                    break
            else:
                others.append(prm)
        return changes, others

    def _ints_as_doubles(self, params) -> list:
        """Pre-set: `ros2 param set ... 30000` for a double parameter means 30000.0."""
        out = []
        for prm in params:
            if self.has_parameter(prm.name) and self.describe_parameter(prm.name).type in (
                    ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_DOUBLE_ARRAY):
                v = as_double(prm.value)
                prm = prm if v is prm.value else Parameter(prm.name, value=v)
            out.append(prm)
        return out

    def _validate_parameters(self, params) -> SetParametersResult:
        """On-set: check a change (names, ranges, table order) for every section first, so a rejected
        change applies nothing; the post-set callback applies it."""
        changes, _ = self._split(params)
        try:
            for section, override in changes.items():
                prefix = dict(self.model_sections)[section]
                _, _, cls = parameter_set.SECTIONS[section]
                values = {f.name: self.get_parameter(f"{prefix}.{f.name}").value for f in fields(cls)}
                from_mapping(cls, {**values, **override}, f"{self.get_name()}.{prefix}")
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        """Post-set: the accepted change goes into the model vectors and the node's own settings."""
        changes, others = self._split(params)
        for section, override in changes.items():
            self._rebuild(section, dict(self.model_sections)[section], override)
        if changes:
            self.get_logger().info(f"model parameters changed: {sorted(k for o in changes.values() for k in o)}")
        for prm in others:
            self.on_parameter(prm.name, prm.value)

    def on_parameter(self, name: str, value) -> None:
        """Hook: a node's own (non-model) parameter changed; the descriptor checked its range."""

    # --- scenario --------------------------------------------------------
    def load_scenario(self):
        name = self.get_parameter("scenario").value
        if not name:
            return None
        from ..sim import scenario

        return scenario.load(name)

    # --- diagnostics -----------------------------------------------------
    def count_step(self) -> None:
        self.steps += 1
        self._rate_steps += 1

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        rate = self._rate_steps / max(now - self._rate_t0, 1e-9)
        self._rate_t0, self._rate_steps = now, 0
        self.health.values["steps"] = str(self.steps)
        self.health.values["achieved rate [Hz]"] = f"{rate:.1f}"
        self.health.values["time mode"] = "sim (lockstep)" if self.sim_time else "real time"
        self.health.values["cpu in steps [cores]"] = f"{self._cpu_s / max(now - self._cpu_t0, 1e-9):.4f}"
        self.health.values.update(realtime_granted())
        if hasattr(self, "timing_values"):
            self.health.values.update(self.timing_values())
        if hasattr(self, "update_loop_health"):
            self.update_loop_health()
        self.update_diagnostics()
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [self.health.status()]
        self.diag_pub.publish(arr)

    def update_diagnostics(self) -> None:
        """Hook: add node-specific values to self.health.values."""


def input_window_ns(topic: str) -> int:
    """How far an input may be stamped ahead of the node's own time (sim time) or of the wall clock
    (real time): 20 ms for a 1 kHz topic, 300 ms for a 10 Hz one (topics.TOPICS; an unknown topic
    counts as slow)."""
    t = topics.TOPIC_BY_NAME.get(topic)
    return FAST_WINDOW_NS if (t is not None and t.rate_hz >= topics.FAST) else SLOW_WINDOW_NS


class Inputs:
    """Per-topic buffers of parsed inputs, keyed by stamp (sim time) or newest (real time).

    What no other traffic can do to them (issue: floods, second publishers):
    - a rejected message (NaN, out of range, wrong layout) never takes the place of
      a valid one: in sim time its stamp is held with the last good value only as a
      fallback, used when no valid message for that stamp has come within
      HOLD_GRACE_S (a peer that really sent garbage does not stall the lockstep);
    - sim time: the first valid message for a stamp wins (a second publisher's,
      or a repeat, does not replace it; a different value is counted), and a
      message stamped more than input_window_ns ahead of the node's own time is
      refused (counted);
    - real time: a message stamped more than input_window_ns ahead of the wall
      clock is refused (counted);
    - sim-time subscriptions keep all (reliable, KEEP_ALL): a burst cannot evict
      the peers' messages the lockstep waits for.
    """

    def __init__(self, node: ModelNode):
        self.node = node
        self.latest: dict[str, object] = {}
        self.by_stamp: dict[str, dict[int, object]] = {}
        self.held: dict[str, dict[int, tuple[float, object]]] = {}
        self.newest_stamp: dict[str, int] = {}
        self.latest_stamp: dict[str, int] = {}
        self.arrived: dict[str, float] = {}  # wall time [monotonic s] of each topic's newest accepted message
        self._on_new: list[Callable[[], None]] = []

    def add(self, topic: str, msg_type, parse: Callable, default=None, raw_layout=None) -> None:
        """Subscribe `topic`; parse(msg) -> value or InputError. With raw_layout (a
        cdr.JointStateLayout) the subscription takes CDR bytes and decodes them itself.
        In real time the node's trigger topic (LoopNode.trigger) steps a following node."""
        self.by_stamp[topic] = {}
        self.held[topic] = {}
        trigger = getattr(self.node, "follows", None) == topic
        window = input_window_ns(topic)
        if default is not None:
            self.latest[topic] = default
        node = self.node

        def cb(msg, topic=topic):
            if raw_layout is not None:
                try:
                    msg = raw_layout.decode(msg)
                except ValueError as exc:  # no stamp to hold a value at: drop it, counted
                    node.health.reject(topic, str(exc))
                    return
            t = stamp_ns(msg)
            try:
                value = parse(msg)
            except (InputError, ValueError, IndexError, TypeError) as exc:
                node.health.reject(topic, str(exc))
                if node.sim_time:
                    self._hold(topic, t)
                return  # a rejected message neither refreshes the input nor steps a follower
            if node.sim_time:
                self._accept_sim(topic, t, value, window)
            else:
                if t > node.get_clock().now().nanoseconds + window:
                    node.health.reject(topic, f"stamp {t * 1e-9:.3f} s is more than {window * 1e-6:.0f} ms ahead "
                                              "of the clock (a second publisher or a wrong clock?)")
                    return
                self.latest[topic] = value
                self.latest_stamp[topic] = t
                self.arrived[topic] = time.monotonic()
                if trigger:  # real time: the pacer's message steps this node
                    node.follow(t)

        self.node.loop_subscription(msg_type, topic, cb, depth=TRIGGER_DEPTH if trigger else INPUT_DEPTH,
                                    raw=raw_layout is not None)

    def _hold(self, topic: str, t: int) -> None:
        good = self.latest.get(topic)
        if good is not None and t not in self.by_stamp[topic] and t not in self.held[topic]:
            held = self.held[topic]
            held[t] = (time.monotonic(), good)
            if len(held) > 400:
                for old in sorted(held)[:200]:
                    del held[old]

    def _accept_sim(self, topic: str, t: int, value, window: int) -> None:
        node = self.node
        buf = self.by_stamp[topic]
        if t in buf:  # the first valid message for a stamp wins
            if not _same(buf[t], value):
                node.health.reject(topic, f"a second, different message for stamp {t * 1e-9:.3f} s "
                                          "(a second publisher?): the first is kept")
            return
        if node._resolved and t > node.k * node.period_ns + window:
            node.health.reject(topic, f"stamp {t * 1e-9:.3f} s is more than {window * 1e-6:.0f} ms ahead of this "
                                      f"node's time {node.k * node.period_ns * 1e-9:.3f} s (a second publisher?)")
            return
        self.latest[topic] = value
        self.latest_stamp[topic] = t
        buf[t] = value
        self.held[topic].pop(t, None)
        self.newest_stamp[topic] = max(t, self.newest_stamp.get(topic, -1))
        if len(buf) > 400:
            for old in sorted(buf)[:200]:
                del buf[old]
        for f in self._on_new:
            f()

    def on_new(self, f: Callable[[], None]) -> None:
        self._on_new.append(f)

    def at(self, topic: str, t_ns: int):
        v = self.by_stamp[topic].get(t_ns)
        if v is None:
            h = self.held[topic].get(t_ns)
            if h is not None and time.monotonic() - h[0] >= HOLD_GRACE_S:
                return h[1]
        return v

    def have(self, required: dict[str, int]) -> bool:
        return all(self.at(topic, t) is not None for topic, t in required.items())


def _same(a, b) -> bool:
    try:
        return bool(np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float)))
    except (TypeError, ValueError):
        return a == b


def run(node_factory: Callable[[], Node], args=None) -> int:
    """Jazzy-style main of one node: see run_nodes."""
    return run_nodes([node_factory], args)


def run_nodes(factories: list, args=None, settings: dict | None = None) -> int:
    """Init, build the nodes, spin them on ONE executor, clean shutdown on Ctrl-C/SIGTERM.

    One node per process (`ros2 run intarder_ros retarder_plant`) and the
    composed container (several nodes, one process, one executor) both run
    here. Returns the exit code: 2 for a node that cannot start (bad
    parameter, missing file: a one-line error naming the node), else the
    first non-zero `exit_code` a node set (the harness's verdict), else 0.

    A node ends the run by setting `stop_requested` (the harness at the end).
    `settings`: realtime.apply's keyword arguments (default: from the environment).
    """
    rclpy.init(args=args)
    nodes: list = []
    code = 0
    building = None
    try:
        realtime.apply(**(realtime.settings_from_env() if settings is None else settings))
        # Ctrl-C / SIGTERM end the spin loop through stop_requested: no KeyboardInterrupt lands
        # inside a callback, and the nodes are destroyed while the context is still valid
        slice_done = [Future()]
        stop = [0]

        def on_signal(signum, frame):
            stop[0] = signum
            for n in nodes:
                n.stop_requested = True
            if not slice_done[0].done():
                slice_done[0].set_result(signum)

        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, on_signal)
        for factory in factories:
            building = factory
            nodes.append(factory())
        building = None
        realtime.freeze_heap()
        _spin(nodes, slice_done, stop)
        if stop[0]:  # a node that must not pass for a run it did not finish (the harness) says so
            for n in nodes:
                if hasattr(n, "on_interrupted"):
                    n.on_interrupted(stop[0])
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, FileNotFoundError, ValueError, ParameterException) as exc:
        name = _factory_name(building) if building is not None else ", ".join(n.get_name() for n in nodes)
        print(f"{name}: error: {_one_line(exc)}", flush=True)
        code = 2
    finally:
        for n in nodes:
            code = code or getattr(n, "exit_code", 0) or 0
        for n in reversed(nodes):
            n.destroy_node()
        rclpy.try_shutdown()
    return code


def _spin(nodes: list, slice_done: list, stop: list) -> None:
    """One executor for all the nodes, spun in slices until a signal or a node asks to stop.

    Slices of SPIN_SLICE_S: EventsExecutor.spin() does not return on SIGINT/SIGTERM in this
    rclpy, the loop does (rclpy.ok() turns false). Each slice is one spin_until_future_complete
    with a timeout, which runs every event of the slice in C++; a loop of spin_once went back to
    Python after every event (three a millisecond in a 1 kHz node). A signal completes the
    slice's future, so the loop ends at once."""
    executor = make_executor()
    for n in nodes:
        executor.add_node(n)
    while rclpy.ok() and not stop[0] and not any(getattr(n, "stop_requested", False) for n in nodes):
        # a fresh future per slice: this rclpy never removes the done callback it adds
        slice_done[0] = Future()
        executor.spin_until_future_complete(slice_done[0], timeout_sec=SPIN_SLICE_S)


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _factory_name(factory) -> str:
    f = getattr(factory, "func", factory)  # functools.partial (the container's)
    return getattr(factory, "node_name", None) or getattr(f, "__name__", "node")


def make_executor():
    """The executor every process of the graph spins (EventsExecutor; INTARDER_EXECUTOR=single for the classic one)."""
    if os.environ.get("INTARDER_EXECUTOR") == "single":
        return rclpy.executors.SingleThreadedExecutor()
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    except ImportError:  # older rclpy
        return rclpy.executors.SingleThreadedExecutor()


class Samples:
    """Timing samples [s] as a histogram of 10 us bins from -10 ms to 200 ms (one more bin each side
    for what falls outside; the maximum is kept exactly).

    O(1) per sample and a percentile in microseconds: the once-a-second /diagnostics of a composed
    process must not stall its 1 kHz loop. np.percentile over a 30,000-sample buffer (the first
    version) took about 1 ms a call, four calls a node: a stall of several ms every second, measured
    as 2 % deadline misses of the composed pacer. Two histograms take turns every `window` samples,
    so the figures cover the last one to two windows (30-60 s at 1 kHz).
    """

    LO_S, HI_S, BIN_S = -0.01, 0.2, 1e-5

    def __init__(self, window: int = 30_000):
        self.nbins = int(round((self.HI_S - self.LO_S) / self.BIN_S)) + 2
        self.hist = [np.zeros(self.nbins, dtype=np.int64), np.zeros(self.nbins, dtype=np.int64)]
        self.peak = [-math.inf, -math.inf]
        self.cur = 0
        self.in_cur = 0
        self.window = window
        self.n = 0

    def add(self, v: float) -> None:
        i = int((v - self.LO_S) / self.BIN_S) + 1 if v == v else self.nbins - 1
        i = 0 if i < 0 else (self.nbins - 1 if i >= self.nbins else i)
        c = self.cur
        self.hist[c][i] += 1
        if v > self.peak[c]:
            self.peak[c] = v
        self.n += 1
        self.in_cur += 1
        if self.in_cur >= self.window:  # the other histogram starts afresh
            self.cur = c = 1 - c
            self.hist[c][:] = 0
            self.peak[c] = -math.inf
            self.in_cur = 0

    def _value(self, i: int) -> float:
        return self.LO_S + (i - 0.5) * self.BIN_S

    def summary(self, scale: float = 1e3) -> dict:
        h = self.hist[0] + self.hist[1]
        total = int(h.sum())
        if total == 0:
            return {}
        c = np.cumsum(h)
        p50, p99 = (self._value(int(np.searchsorted(c, q * total))) for q in (0.5, 0.99))
        peak = max(self.peak)
        return {"p50": min(p50, peak) * scale, "p99": min(p99, peak) * scale, "max": peak * scale, "n": total}

    def count_above(self, limit_s: float) -> int:
        """Samples in the window above limit_s (to the bin)."""
        i = int((limit_s - self.LO_S) / self.BIN_S) + 1
        return int(self.hist[0][i:].sum() + self.hist[1][i:].sum())


class LoopNode(ModelNode):
    """A model node that steps in lockstep (sim time) or on a wall timer (real time).

    Subclasses set `period_ns`, register inputs on `self.inputs`, create their
    publishers and implement `required(k)`, `step(k, values)`, `publish(k, t_ns)`.
    """

    period_ns = FAST_NS
    #: real time: the input whose messages step this node (None: a wall timer paces it)
    trigger: str | None = None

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
        self._last_trigger_ns = None
        self._last_trigger_wall = None
        # real-time staleness (_watch_inputs)
        self._last_watch = None
        self._required_topics: set[str] = set()
        self.stale: set[str] = set()  # the inputs stale in the current step (step() applies the safe state)
        self.stale_steps: dict[str, int] = {}
        self.stale_any_steps = 0
        self.inputs = Inputs(self)
        self.k = 0
        self._resolved = False
        # real-time timing statistics over the last 30 s, reported on /diagnostics
        self.periods = Samples(STATS_WINDOW)
        self._last_tick = None
        self._anchor = None  # (wall time, step) the real-time loop counts from
        self.skipped_steps = 0
        self.catchup_ticks = 0
        self._last_slot = -1
        self.ages: dict[str, Samples] = {}

    def timing_values(self) -> dict:
        out = {}
        ps = self.periods.summary()
        if ps:
            out["period p50 [ms]"] = f"{ps['p50']:.3f}"
            out["period p99 [ms]"] = f"{ps['p99']:.3f}"
            out["period max [ms]"] = f"{ps['max']:.3f}"
            out["deadline misses"] = str(self.periods.count_above(2.0 * self.period_ns * 1e-9))
            out["ticks"] = str(ps["n"])
            out[CATCHUP_KEY] = str(self.catchup_ticks)
            out["skipped steps"] = str(self.skipped_steps)
            out[SKIPPED_KEY] = f"{self.skipped_steps * self.period_ns * 1e-9:.3f}"
        for topic, smp in self.ages.items():
            a = smp.summary()
            out[f"input age {topic} p50 [ms]"] = f"{a['p50']:.3f}"
            out[f"input age {topic} p99 [ms]"] = f"{a['p99']:.3f}"
        if not self.sim_time:
            out[STALE_KEY] = f"{self.stale_any_steps * self.period_ns * 1e-9:.3f}"
            for topic, n in self.stale_steps.items():
                out[f"stale {topic} [s]"] = f"{n * self.period_ns * 1e-9:.3f}"
        return out

    def start(self) -> None:
        """Load the model's compiled code, publish the initial outputs (step 0) and start stepping."""
        self.warm_up()
        self.publish(0, 0 if self.sim_time else self.get_clock().now().nanoseconds)
        if self.sim_time:
            self._watch_consumers()
            self.inputs.on_new(self.advance)
            self.create_timer(0.1, self.advance, clock=self._wall)  # re-check after the consumer wait
        elif self.follows is None:
            rate = float(self.get_parameter("rate_hz").value)
            self.create_timer(1.0 / rate, self.tick, clock=self._wall)
        if not self.sim_time:
            self._required_topics = set(self.required(1))
            self.create_timer(STALE_CHECK_S, self._watch_inputs, clock=self._wall)
        self.health.values["pacing"] = "sim-time lockstep" if self.sim_time else (
            f"follows {self.follows}" if self.follows else "wall timer")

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
    def slot(k: int) -> int:
        """Stamp [ns] of the 10 Hz slot that fast step k uses."""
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
        state restarts fresh (see on_resume). Waits up to CONSUMER_WAIT_S for the
        consumers' history (transient local) to arrive.
        """
        if not all(self.inputs.newest_stamp.get(t, -1) >= 0 for t in self.required(1)):
            return False
        if len(self._consumer_newest) < len(self.consumers) and time.monotonic() - self._t_started < CONSUMER_WAIT_S:
            return False
        ks = [f(self._consumer_newest[t]) for t, f in self.consumers if t in self._consumer_newest]
        if not self.get_parameter("join_running").value:
            ks = []
        self.k = max(0, min(ks, default=0))
        # what came before we knew our place: a message stamped beyond the lockstep window of where we
        # start cannot be a peer's (they wait for us); it goes, so the peer's own message is taken later
        for topic, buf in self.inputs.by_stamp.items():
            limit = self.k * self.period_ns + input_window_ns(topic)
            for t in [t for t in buf if t > limit]:
                del buf[t]
                self.health.reject(topic, f"stamp {t * 1e-9:.3f} s is beyond the lockstep window at the start")
        for sub in self._consumer_subs:
            self.destroy_subscription(sub)
        self._consumer_subs = []
        if self.k > 0:
            self.get_logger().warning(f"joined a running graph: resuming at step {self.k}")
        self.on_resume(self.k)
        self._resolved = True
        return True

    def on_resume(self, k: int) -> None:
        """Hook: set the state for starting at step k (0: a fresh start; > 0: joining a running graph)."""

    def advance(self) -> None:
        if not self._resolved and not self._resume_point():
            return
        while True:
            k = self.k + 1
            req = self.required(k)
            if not self.inputs.have(req):
                return
            self.step(k, {topic: self.inputs.at(topic, t) for topic, t in req.items()})
            self.k = k
            self.count_step()
            self.publish(k, k * self.period_ns)

    def _timing(self, now: float) -> None:
        """Real time: the period since the last tick (or trigger) and the age of every input."""
        if self._last_tick is not None:
            dt = now - self._last_tick
            self.periods.add(dt)
        self._last_tick = now
        t_now = self.get_clock().now().nanoseconds
        for topic, t in self.inputs.latest_stamp.items():
            self.ages.setdefault(topic, Samples(STATS_WINDOW)).add((t_now - t) * 1e-9)

    def _inputs_ready(self, k: int) -> dict | None:
        """The newest value of every input step k needs, or None (and a WARN naming the missing ones).
        Also judges staleness (see _judge_stale)."""
        values = {topic: self.inputs.latest.get(topic) for topic in self.required(k)}
        if any(v is None for v in values.values()):
            self.health.level, self.health.message = WARN, "waiting for inputs: " + ", ".join(
                t for t, v in values.items() if v is None)
            return None
        if self.stale:
            now = time.monotonic()
            self.health.level = ERROR
            self.health.message = "stale input: " + ", ".join(
                f"{t} (no message for {(now - self.inputs.arrived.get(t, now)) * 1e3:.0f} ms, "
                f"limit {self._stale_limit(t) * 1e3:.0f} ms)" for t in sorted(self.stale)) + \
                ": safe state" + (f" ({self.safe_state})" if self.safe_state else "")
        elif self.health.message.startswith(("waiting", "stale")):
            self.health.level, self.health.message = OK, "ok"
        return values

    #: what step() does with a stale input (for the /diagnostics message); '' = it holds the last value
    safe_state = ""

    def _watch_inputs(self) -> None:
        """Real time, every STALE_CHECK_S (wall timer): an input whose newest accepted message is older
        than stale_after_fast_s (0.1 s, a 1 kHz input) or stale_after_slow_s (0.5 s, a 10 Hz input) in
        wall time (a follower: than its trigger's newest message) is stale; the steps that follow
        apply the node's safe state until a message comes. A check that itself runs late (this process
        was stalled, or busy with a catch-up burst) judges nothing: the producers had no chance to
        answer either. An input that never sent (a default value) is not judged."""
        now = time.monotonic()
        # late: this check comes more than the shortest stale limit after the last one (a stall of ours)
        late = self._last_watch is not None and now - self._last_watch > min(self.stale_after.values())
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
                      if t in self._required_topics and ref - w > self._stale_limit(t)}

    def _stale_limit(self, topic: str) -> float:
        return self.stale_after[input_window_ns(topic) == FAST_WINDOW_NS]

    def _count_stale(self, n: int) -> None:
        if self.stale:
            self.stale_any_steps += n
            for t in self.stale:
                self.stale_steps[t] = self.stale_steps.get(t, 0) + n

    def _run_steps(self, n: int, values: dict, first_stamp_ns: int) -> None:
        """Steps k+1 .. k+n with the same inputs, each output published (stamps one period apart)."""
        c0 = time.thread_time()
        for i in range(n):
            k = self.k + 1
            self.step(k, values)
            self.k = k
            self.count_step()
            self.publish(k, first_stamp_ns + i * self.period_ns)
        self._cpu_s += time.thread_time() - c0

    def tick(self) -> None:
        """Real time, the pacing node: a wall-timer tick steps as many periods as have passed."""
        now = time.monotonic()
        self._timing(now)
        values = self._inputs_ready(self.k + 1)
        if values is None:
            self._anchor = None
            return
        # model time follows the wall clock: step as often as periods have passed (a late
        # tick catches up, at most MAX_CATCHUP steps; a longer stall is skipped and counted)
        period_s = self.period_ns * 1e-9
        if self._anchor is None:  # (monotonic [s], step, ROS time [ns]) of the anchor
            self._anchor = (now, self.k, self.get_clock().now().nanoseconds)
        # + 0.5: timer jitter around a period boundary must not alternate 0 and 2 steps
        due = self._anchor[1] + int((now - self._anchor[0]) / period_s + 0.5) + 1 - self.k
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

    def follow(self, t_ns: int) -> None:
        """Real time, a following node: the trigger input's message stamped t_ns arrived (already
        parsed into inputs.latest). Step as many periods as its stamp advanced since the last one
        (1 when the pacer publishes every step), and stamp the outputs one period after it."""
        now = time.monotonic()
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
        if self.health.message.startswith(("more than one publisher", "no /")):
            self.health.level, self.health.message = OK, "ok"  # judged afresh below
        if not self.sim_time and self.follows and self._last_trigger_wall is not None:
            silent = time.monotonic() - self._last_trigger_wall
            if silent > 0.5:
                self.health.level = ERROR
                self.health.message = f"no {self.follows} for {silent:.1f} s: the pacing node is silent, not stepping"
        extra = {}
        for topic in self.inputs.by_stamp:
            try:
                pubs = self.get_publishers_info_by_topic(self.resolve_topic_name(topic))
            except Exception:  # a context shutting down
                continue
            if len(pubs) > 1:
                extra[topic] = sorted(f"{p.node_namespace.rstrip('/')}/{p.node_name}" for p in pubs)
        for k in [k for k in self.health.values if k.startswith("publishers ")]:
            del self.health.values[k]
        for topic, names in extra.items():
            self.health.values[f"publishers {topic}"] = ", ".join(names)
        if extra and self.health.level == OK:
            self.health.level = WARN
            self.health.message = "more than one publisher: " + "; ".join(
                f"{t}: {', '.join(n)}" for t, n in extra.items())
