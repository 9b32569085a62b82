"""fmu_node: any FMI 2.0 co-simulation FMU stepped in the graph (fmpy as the importer), through a
mapping (intarder_ros/fmi/mapping.py, doc/fmi.md) of topic fields to FMU inputs and FMU outputs to topic
fields; its step is the mapping's `step_s`.

    ros2 run intarder_ros fmu_node --ros-args -r __node:=cooling_system \\
        -p mapping:=config/fmu/cooling_system.yaml -p fmu:=cooling.fmu -p use_sim_time:=true

- Sim time: part of the lockstep, as any loop node: step k is taken once every mapped input holds its
  stamp (`stamp:` of each input topic: this step, the step before, or the 10 Hz slot), outputs stamped
  k x step; the FMU's initial outputs are step 0. In real time: a wall timer at 1 / step_s, the newest
  inputs; the doStep cost is on /diagnostics (`fmu doStep p50/p99/max [ms]`, and `cpu in steps`).
- Named after the node it replaces (`-r __node:=NAME`; `intarder graph --fmu NAME=...` does it), with
  that node's topics: the harness and the other nodes see no difference.
- Inputs are checked before the FMU sees them (finite, inside the FMU's min and max, a named vector's
  physical range): a bad message is rejected and counted, as the other nodes do.
- The mapping or the FMU wrong (no such variable, not FMI 2.0 co-simulation, a parameter refused at
  initialisation): a one-line error, exit 2. The FMU returning fmi2Discard, fmi2Error or fmi2Fatal
  during the run: the node logs it (naming itself, the FMU and its message), stops the process and
  exits 3; `intarder graph` then reports the node as died (exit 3, summary `complete: false`).
Parameters: `mapping` (string, the YAML file), `fmu` (string, '' = the mapping's), and the loop node's.
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from sensor_msgs.msg import JointState, Joy, Temperature

from .. import topics
from ..exit_codes import ExitCode
from ..fmi import mapping as mapping_mod
from ..fmi.errors import FmuError
from ..fmi.importer import Fmu, FmuCallError
from ..runtime import cdr
from ..runtime.graph_node import ERROR, Condition
from ..runtime.inputs import STATS_WINDOW
from ..runtime.loop_node import LoopNode
from ..runtime.messages import InputError, joint_values, make_named_vector, named_vector, set_stamp
from ..runtime.period_stats import Samples
from ..runtime.qos import SLOW_NS
from ..runtime.runner import run

MSG_TYPES = {"named_vector": JointState, "joints": JointState, "joy": Joy, "temperature": Temperature}
RAW_TOPICS = ("/vehicle/joint_states", "/retarder/joint_states", "/retarder/command")  # cdr.layout's topics


def _ranges(fmu: Fmu, names) -> tuple[np.ndarray, np.ndarray]:
    """The FMU's min and max of each variable (unbounded where it declares none)."""
    def bound(name, key, default):
        v = getattr(fmu.variable[name], key)
        return float(v) if v is not None else default
    return (np.array([bound(n, "min", -math.inf) for n in names]), np.array([bound(n, "max", math.inf) for n in names]))


def make_parser(t: mapping_mod.TopicMap, fmu: Fmu):
    """parse(msg) -> the mapped fields' values (array), or InputError: finite and inside the FMU's range."""
    fields, variables = tuple(f for f, _ in t.fields), t.variables
    lo, hi = _ranges(fmu, variables)

    def checked(values) -> np.ndarray:
        v = np.asarray(values, dtype=float)
        bad = ~((v >= lo) & (v <= hi))  # also true for NaN
        if bad.any():
            j = int(np.argmax(bad))
            raise InputError(f"{fields[j]} = {v[j]!r} outside {lo[j]:g} .. {hi[j]:g} (the FMU's range of {variables[j]})")
        return v

    if t.kind == "named_vector":
        return lambda msg: checked(named_vector(msg, fields))
    if t.kind == "joints":
        joints = [f.rpartition(".") for f in fields]
        return lambda msg: checked([joint_values(msg, (j,), what, -math.inf, math.inf)[0] for j, _, what in joints])
    axes = [topics.AX[f] if f in topics.AX else int(f) for f in fields]

    def joy(msg):
        if len(msg.axes) <= max(axes):
            raise InputError(f"axes has {len(msg.axes)} values; the mapping reads axis {max(axes)}")
        return checked([msg.axes[i] for i in axes])
    return joy


class FmuNode(LoopNode):
    """A loop node whose model is an FMU (see the module doc)."""

    def __init__(self, **node_kwargs):
        super().__init__("fmu_node", **node_kwargs)
        self.declare_parameter("mapping", "", ParameterDescriptor(
            description="the YAML mapping of topic fields to the FMU's inputs and outputs (doc/fmi.md)", read_only=True))
        self.declare_parameter("fmu", "", ParameterDescriptor(
            description="the FMU file ('' = the mapping's `fmu:`)", read_only=True))
        path = self.get_parameter("mapping").value
        if not path:
            raise FmuError(f"{self.get_name()}: parameter mapping: give the YAML mapping file (doc/fmi.md)")
        self.map = mapping_mod.load(path, self.get_parameter("fmu").value or None)
        self.fmu = Fmu(self.map.fmu, instance_name=self.get_name())
        self.failed = ""
        try:
            mapping_mod.check(self.map, self.fmu.md)
            self.fmu.initialize({**self.map.parameters, **self._scenario_values()})
        except FmuCallError as exc:  # a parameter refused at initialisation: bad input before the run
            self.fmu.close()
            raise FmuError(str(exc)) from None
        self.period_ns = int(round(self.map.step_s * 1e9))
        self.h = self.period_ns * 1e-9
        self._setup_io()
        self.dostep = Samples(STATS_WINDOW)
        self.start()

    def _scenario_values(self) -> dict:
        sc = self.load_scenario()
        if sc is None:
            return {}
        out = {}
        for var, key in self.map.scenario.items():
            value = (1.0 if sc.lever_mapping == "thesis" else 0.0) if key == "lever_mapping" else getattr(sc, key)
            if value is not None:
                out[var] = float(value)
        return out

    def _setup_io(self) -> None:
        names_in = [v for t in self.map.inputs for v in t.variables]
        self.in_refs = self.fmu.refs(names_in)
        self.u = np.zeros(len(names_in))
        self.in_slices, i = [], 0
        for t in self.map.inputs:
            n = len(t.fields)
            self.in_slices.append((t.topic, slice(i, i + n)))
            self.inputs.add(t.topic, MSG_TYPES[t.kind], make_parser(t, self.fmu),
                            raw_layout=cdr.layout(t.topic) if t.kind == "joints" and t.topic in RAW_TOPICS else None)
            i += n
        names_out = [v for t in self.map.outputs for v in t.variables]
        self.out_refs = self.fmu.refs(names_out)
        self.y = self.fmu.get_real(self.out_refs)  # the initial outputs (step 0)
        self.out_slices, i = [], 0
        for t in self.map.outputs:
            n = len(t.fields)
            self.out_slices.append((t, slice(i, i + n), self.loop_publisher(MSG_TYPES[t.kind], t.topic)))
            i += n

    def warm_up(self):
        """Real time: a first doStep may load or compile the FMU's code (ours: numba, about a second); a
        throwaway instance takes it, so the run's first tick does not skip model time."""
        if self.sim_time:
            return
        spare = Fmu(self.map.fmu, instance_name=self.get_name() + "_warm_up")
        try:
            spare.initialize({**self.map.parameters, **self._scenario_values()})
            spare.step(0.0, self.h)
        except FmuCallError as exc:
            self.get_logger().warning(f"warm-up step of {self.map.fmu.name}: {exc}")
        finally:
            spare.close()

    def step_rate_hz(self) -> float:
        return 1e9 / self.period_ns

    def required(self, k):
        p = self.period_ns
        at = {"this_step": k * p, "previous_step": (k - 1) * p, "slot": ((k - 1) * p // SLOW_NS) * SLOW_NS}
        return {t.topic: at[t.stamp] for t in self.map.inputs}

    def step(self, k, v):
        if self.failed:
            return
        for topic, sl in self.in_slices:
            self.u[sl] = v[topic]
        try:
            self.fmu.set_real(self.in_refs, self.u)
            t0 = time.perf_counter_ns()
            self.fmu.step((k - 1) * self.h, self.h)
            self.dostep.add((time.perf_counter_ns() - t0) * 1e-9)
            self.fmu.get_real(self.out_refs, self.y)
        except FmuCallError as exc:
            self._failed(exc)

    def _failed(self, exc: FmuCallError) -> None:
        """The FMU failed during the run: name this node and the FMU's message, stop the process, exit 3."""
        self.failed = str(exc)
        self.get_logger().error(f"{self.get_name()}: the FMU failed: {exc}; stopping (exit {int(ExitCode.NODE_DIED)})")
        self.health.set(Condition.NODE, ERROR, f"the FMU failed: {exc}")
        self.exit_code = ExitCode.NODE_DIED
        self.stop_requested = True

    def publish(self, k, t_ns):
        if self.failed:
            return
        for t, sl, pub in self.out_slices:
            if k % t.every == 0:
                pub.publish(self._message(t, self.y[sl], t_ns))

    @staticmethod
    def _message(t: mapping_mod.TopicMap, values, t_ns: int):
        if t.kind == "named_vector":
            return make_named_vector(tuple(f for f, _ in t.fields), values, t_ns)
        if t.kind == "temperature":
            msg = Temperature()
            set_stamp(msg, t_ns)
            msg.header.frame_id = t.frame_id
            msg.temperature = float(values[0])
            return msg
        msg = JointState()  # joints: each joint once, in the mapping's order; a field it does not map is 0
        set_stamp(msg, t_ns)
        msg.header.frame_id = t.frame_id
        joints = list(dict.fromkeys(f.rpartition(".")[0] for f, _ in t.fields))
        data = {what: [0.0] * len(joints) for what in ("position", "velocity", "effort")}
        for (f, _), v in zip(t.fields, values):
            joint, _, what = f.rpartition(".")
            data[what][joints.index(joint)] = float(v)
        msg.name = joints
        for what, vals in data.items():
            setattr(msg, what, vals if any(f.endswith("." + what) for f, _ in t.fields) else [])
        return msg

    def update_diagnostics(self):
        self.health.values["fmu"] = f"{self.map.fmu.name} ({self.fmu.md.modelName}, GUID {self.fmu.md.guid})"
        s = self.dostep.summary()
        if s:
            for key in ("p50", "p99", "max"):
                self.health.values[f"fmu doStep {key} [ms]"] = f"{s[key]:.3f}"

    def destroy_node(self):
        self.fmu.close()
        return super().destroy_node()


def main(args=None):
    return run(FmuNode, args)


if __name__ == "__main__":
    sys.exit(main())
