"""The graph's node base classes.

- GraphNode(process_node.ProcessNode: its transport and the cycle's lock): what every node of the graph shares, with or without a model: health (a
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

from ..models import parameter_set
from ..models.params import ParameterError, as_double, double_value, from_mapping, node_value, vector
from . import intra_process, period_stats
from .cost_split import Rates
from .process import NodeProcess
from .process_node import ProcessNode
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
            message = "rejected inputs: " + ", ".join(f"{t} x{n}" for t, n in dict(self.rejected).items())
        st.level = level
        st.message = message
        vals = dict(self.values)  # copies (atomic): the loop thread may add a key meanwhile
        reasons = dict(self.last_reason)
        for t, n in dict(self.rejected).items():
            vals[f"rejected {t}"] = str(n)
            vals[f"last rejection {t}"] = reasons.get(t, "")
        st.values = [KeyValue(key=k, value=str(v)) for k, v in vals.items()]
        return st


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
        wall_timer(self, 1.0, self._publish_diagnostics, guarded=False)  # built outside the cycle's lock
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
        """Once a second, on the executor, not holding the container cycle's lock (a status took 0.8-1.2 ms
        to build and publish; under the lock that was a late millisecond of the loop every second a node):
        what it reads of the loop's state are numbers and atomic copies; the local delivery takes the lock."""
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
        if isinstance(self.diag_pub, intra_process.Publisher):
            self.diag_pub.publish_unlocked(arr, self.lock)
        else:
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
