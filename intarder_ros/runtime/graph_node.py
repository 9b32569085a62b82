"""The graph's node base classes.

- ProcessNode: a node of a NodeProcess (process.py): where its publishers and subscriptions go (DDS,
  or in-process delivery when the container turned it on: intra_process.py), and its executor
  callbacks under the container cycle's lock (cycle.py); the bag recorder is one too;
- GraphNode(ProcessNode): what every node of the graph shares, with or without a model: health (a
  Condition the logic reads, a message for people) and its rejected-input counters, /diagnostics
  once a second, the time mode, its own double parameters; an override of a parameter it does not
  declare refused at its start (unknown_parameters.py);
- ModelNode(GraphNode): a node with a model: the model's parameters declared from the model
  dataclasses (validated on set, applied after).
"""
from __future__ import annotations

import sys
import time
from dataclasses import fields
from enum import Enum

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile

from ..models import parameter_set
from ..models.params import ParameterError, as_double, double_value, from_mapping, node_value, vector
from . import intra_process, period_stats
from .cost_split import Rates
from .process import NodeProcess
from .qos import DIAG_QOS, INPUT_DEPTH, loop_qos
from .unknown_parameters import ParametersChecked
from .wall_timer import wall_timer

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
DIAG_PREFIX = "intarder_ros: "  # a node's /diagnostics status name: prefix + node name
#: what the container decided about in-process delivery (intra_process.enable), shown on /diagnostics
INTRA_KEY = "in-process delivery"


class Condition(Enum):
    """What a node's health is, for the logic that reads it (the loop clears what it set, and only
    that); Health.message is for people and may be reworded freely."""

    OK = "ok"
    WAITING_FOR_INPUTS = "waiting for inputs"  # real time: an input the step needs never came
    STALE_INPUT = "stale input"  # real time: an input older than its limit; the safe state
    JOINING = "joining a running graph"  # sim time: waiting for the consumers' history
    PACER_SILENT = "pacing node silent"  # real time, a follower: its trigger input stopped
    MORE_THAN_ONE_PUBLISHER = "more than one publisher"  # an input topic has a second writer
    WAITING_FOR_NODES = "waiting for nodes"  # the harness: a state topic, the recorder or a lockstep peer
    HUNG_SUSPECT = "hung?"  # the harness, real time: a node silent for 2 s (hung past hung_timeout_s)
    STALLED = "stalled"  # the harness: the lockstep or a node stopped; the run ends
    NODE = "the node's own"  # set by the node itself (an overspeed, a checkpoint not written, the bus, ...)


class Health:
    """Counts rejected inputs per topic, logs at most once a second, reports on /diagnostics.
    `condition` is the state the logic reads; `level` and `message` are what /diagnostics shows."""

    def __init__(self, node: Node):
        self.node = node
        self.rejected: dict[str, int] = {}
        self.last_reason: dict[str, str] = {}
        self._last_log = 0.0
        self._level = OK
        self.condition = Condition.OK
        self._message = "ok"
        self.values: dict[str, str] = {}

    def set(self, condition: Condition, level: bytes, message: str) -> None:
        """The one way to change the health: the state for the logic, the level and text for people."""
        self.condition, self._level, self._message = condition, level, message

    def clear(self, *conditions: Condition) -> None:
        """Back to ok if the health is one of `conditions` (what the caller set and now finds gone)."""
        if self.condition in conditions:
            self.set(Condition.OK, OK, "ok")

    @property
    def level(self) -> bytes:
        return self._level

    @property
    def message(self) -> str:
        return self._message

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

    def create_timer(self, timer_period_sec, callback, *args, **kwargs):
        """rclpy's timer; its callback guarded (guard)."""
        return super().create_timer(timer_period_sec, self.guard(callback), *args, **kwargs)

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


class GraphNode(ProcessNode, metaclass=ParametersChecked):
    """Base of every node of the graph (with or without a model): health, /diagnostics once a second,
    the time mode, its own double parameters; its transport is ProcessNode's."""

    def __init__(self, name: str, *, process: NodeProcess | None = None, **node_kwargs):
        super().__init__(name, process=process, **node_kwargs)
        self.health = Health(self)
        self.declare_double("rate_hz", 1000.0, 1.0, 2000.0, "Hz", "model step rate in real time", read_only=True)
        self.declare_parameter("scenario", "", ParameterDescriptor(
            description="scenario name or YAML path: initial conditions and vehicle mass", read_only=True))
        self.check_scenario()
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        if self.sim_time:
            self.process.accounting_off()  # the cost split is a real-time figure
        self.declare_model_parameters()
        self.add_pre_set_parameters_callback(self._ints_as_doubles)
        self.add_on_set_parameters_callback(self.guard(self._validate_parameters))
        self.add_post_set_parameters_callback(self.guard(self._apply_parameters))
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAG_QOS)
        wall_timer(self, 1.0, self._publish_diagnostics)
        self.steps = 0
        self._rate_t0 = time.monotonic()
        self._rate_steps = 0
        self._step_ns = 0  # time in this node's model steps [ns] (cost_split.MODEL, this node's share)
        self._cpu_t0 = time.monotonic()
        self._costs = Rates(self.process.account, self.process.cycle)
        self.health.values[INTRA_KEY] = self.process.intra_status

    def declare_model_parameters(self) -> None:
        """Hook (ModelNode): declare the model's parameters, before the parameter callbacks are added."""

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

    @property
    def stop_requested(self) -> bool:
        """A node ends the run by setting this (the harness at the end; a signal sets it on every node)."""
        return getattr(self, "_stop_requested", False)

    @stop_requested.setter
    def stop_requested(self, value: bool) -> None:
        self._stop_requested = bool(value)
        if value and self.process.request_stop is not None:
            self.process.request_stop()  # runner.run_nodes: completes the spin loop's stop future

    def ros_now_ns(self) -> int:
        """The node's ROS time [ns]: sim time from /clock; real time the system clock, from one
        monotonic read (period_stats.py: 0.25 us, where rclpy's Clock.now() costs 26 us)."""
        if self.sim_time:
            return self.get_clock().now().nanoseconds
        return period_stats.ros_ns(period_stats.mono_ns())

    def loop_publisher(self, msg_type, topic: str):
        """A publisher of a loop topic with the time mode's QoS (loop_qos)."""
        return self.create_publisher(msg_type, topic, loop_qos(self.sim_time))

    def loop_subscription(self, msg_type, topic: str, callback, depth: int = INPUT_DEPTH, raw: bool = False):
        """A subscription of a loop topic with the time mode's QoS (loop_qos)."""
        return self.create_subscription(msg_type, topic, callback, loop_qos(self.sim_time, depth), raw=raw)

    # --- parameters -----------------------------------------------------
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
        """On-set: check a change first (check_parameters), so a rejected change applies nothing; the
        post-set callback applies it."""
        try:
            self.check_parameters(params)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def check_parameters(self, params) -> None:
        """Hook: raise ParameterError for a change that must be refused (the descriptors check ranges)."""

    def _apply_parameters(self, params) -> None:
        """Post-set: the node's own settings (on_parameter)."""
        for prm in params:
            self.on_parameter(prm.name, prm.value)

    def on_parameter(self, name: str, value) -> None:
        """Hook: a node's own (non-model) parameter changed; the descriptor checked its range."""

    # --- scenario --------------------------------------------------------
    def check_scenario(self) -> None:
        """Every node checks its `scenario` parameter the same way, at its start, whether it reads the
        scenario or not: a bad name or file is a ScenarioError / FileNotFoundError (exit 2, one line)."""
        self.load_scenario()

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
        self.health.values["cpu in steps [cores]"] = f"{self._step_ns * 1e-9 / max(now - self._cpu_t0, 1e-9):.4f}"
        self.health.values.update(self.process.granted)
        if self.process.accounting:
            self.health.values.update(self._costs.read())
        self.health.values["allocated blocks"] = str(sys.getallocatedblocks())
        mgr = self.process.intra
        if mgr is not None:
            self.health.values.update(mgr.figures())
        period_stats.refresh_offset()
        if hasattr(self, "timing_values"):
            self.health.values.update(self.timing_values())
        self._say_waiting_for_first_inputs()
        if hasattr(self, "update_loop_health"):
            self.update_loop_health()
        self.update_diagnostics()
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [self.health.status()]
        self.diag_pub.publish(arr)

    def update_diagnostics(self) -> None:
        """Hook: add node-specific values to self.health.values."""

    def _say_waiting_for_first_inputs(self) -> None:
        """A loop node (runtime/loop_node.py: `inputs`, `required`) that has not stepped yet: WARN, waiting,
        naming the inputs it needs and has had no message on (a node started alone said OK, 0 steps, rate
        0.0). Real time: an input with a default does not hold the step. Cleared at the first step."""
        inputs = getattr(self, "inputs", None)
        if inputs is None or not hasattr(self, "required"):
            return
        if self.steps:
            if getattr(self, "_said_waiting", False):
                self._said_waiting = False
                self.health.clear(Condition.WAITING_FOR_INPUTS)
            return
        if self.health.condition not in (Condition.OK, Condition.WAITING_FOR_INPUTS):
            return
        heard = set(inputs.latest_stamp) | set(inputs.newest_stamp)
        never = [t for t in self.required(self.k + 1)
                 if t not in heard and (self.sim_time or t not in inputs.defaults)]
        if never:
            self._said_waiting = True
            self.health.set(Condition.WAITING_FOR_INPUTS, WARN,
                            f"waiting for inputs: {', '.join(never)} (no message yet, 0 steps)")


class ModelNode(GraphNode):
    """Base of the nodes with a model: its parameters declared from the model dataclasses (validated
    on set, applied after: `params` by section, `vectors` as the kernels take them)."""

    #: (section name in parameter_set.SECTIONS, ROS parameter prefix)
    model_sections: tuple = ()
    #: parameters whose change needs a restart (delay buffer sizes)
    restart_only: tuple = ()

    def declare_model_parameters(self) -> None:
        self.params = {}
        self.vectors: dict[str, np.ndarray] = {}
        for section, prefix in self.model_sections:
            self._declare_model(section, prefix)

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

    def check_parameters(self, params) -> None:
        """A model change is checked for every section first (names, ranges, table order)."""
        changes, _ = self._split(params)
        for section, override in changes.items():
            prefix = dict(self.model_sections)[section]
            _, _, cls = parameter_set.SECTIONS[section]
            values = {f.name: self.get_parameter(f"{prefix}.{f.name}").value for f in fields(cls)}
            from_mapping(cls, {**values, **override}, f"{self.get_name()}.{prefix}")

    def _apply_parameters(self, params) -> None:
        """Post-set: the accepted change goes into the model vectors, then the node's own settings."""
        changes, others = self._split(params)
        for section, override in changes.items():
            self._rebuild(section, dict(self.model_sections)[section], override)
        if changes:
            self.get_logger().info(f"model parameters changed: {sorted(k for o in changes.values() for k in o)}")
        super()._apply_parameters(others)


def _as_qos(qos) -> QoSProfile:
    return qos if isinstance(qos, QoSProfile) else QoSProfile(depth=int(qos))
