"""The fmu_node's mapping (doc/fmi.md, "The mapping"): a YAML file that says which FMU the node steps,
at which step, which topic fields go to which FMU inputs, which FMU outputs go to which topic fields,
and the FMU parameters it sets.

    fmu: cooling.fmu                  # relative to this file (`intarder graph --fmu NAME=FILE.fmu` overrides it)
    step_s: 0.1                       # the node's step [s]: each step is one fmi2DoStep of this size
    inputs:                           # topic -> how each step reads it
      /retarder/state:
        type: named_vector            # named_vector | joints | joy
        stamp: this_step              # this_step (k x step) | previous_step ((k-1) x step) | slot (the 10 Hz slot)
        fields: {energy_J: retarder.state.energy_J}       # topic field -> FMU input
    outputs:                          # topic -> what each step publishes
      /cooling/state:
        type: named_vector            # named_vector | joints | temperature
        every: 1                      # publish every n-th step (10 Hz from a 1 kHz step: 100)
        fields: {retarder_outlet_degC: cooling.state.retarder_outlet_degC}   # topic field -> FMU output
    parameters: {cooling_system.model.substeps: 20.0}   # FMU parameter -> value, set before initialisation
    scenario: {initial_coolant_degC: initial_coolant_degC}   # FMU parameter -> the run's scenario value

Fields: a named vector's entry name (`energy_J`), a joint's `<joint>.<position|velocity|effort>`, a
Joy axis (a /harness/inputs axis name, or its index), `temperature`. A bad file, key or value, or a
variable the FMU lacks (or has with another causality), is an FmuError naming the file and the key.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from .. import topics
from .errors import FmuError

INPUT_KINDS = ("named_vector", "joints", "joy")
OUTPUT_KINDS = ("named_vector", "joints", "temperature")
STAMPS = ("this_step", "previous_step", "slot")
JOINT_FIELDS = ("position", "velocity", "effort")
#: what a `scenario:` entry may name: the scenario's value (lever_mapping as 0 DAF / 1 thesis)
SCENARIO_VALUES = ("initial_coolant_degC", "initial_speed_mps", "ambient_degC", "mass_kg", "lever_mapping")
TOP_KEYS = {"fmu", "step_s", "inputs", "outputs", "parameters", "scenario"}


@dataclass(frozen=True)
class TopicMap:
    topic: str
    kind: str
    fields: tuple  # ((topic field, FMU variable), ...)
    stamp: str = "this_step"  # inputs
    every: int = 1  # outputs
    frame_id: str = ""  # outputs: header.frame_id

    @property
    def variables(self) -> tuple:
        return tuple(v for _, v in self.fields)


@dataclass(frozen=True)
class Mapping:
    path: Path
    fmu: Path
    step_s: float
    inputs: tuple  # TopicMap, ...
    outputs: tuple
    parameters: dict
    scenario: dict


def _where(path, *keys) -> str:
    return f"{path}: " + ".".join(str(k) for k in keys)


def _topic_maps(path, doc, section: str, kinds: tuple) -> tuple:
    raw = doc.get(section) or {}
    if not isinstance(raw, dict):
        raise FmuError(f"{_where(path, section)}: expected a mapping of topics")
    out = []
    for topic, spec in raw.items():
        if not isinstance(topic, str) or not topic.startswith("/"):
            raise FmuError(f"{_where(path, section, topic)}: a topic name starts with '/'")
        if not isinstance(spec, dict):
            raise FmuError(f"{_where(path, section, topic)}: expected type, fields and (inputs) stamp")
        extra = set(spec) - {"type", "fields", "stamp", "every", "frame_id"}
        if extra:
            raise FmuError(f"{_where(path, section, topic)}: unknown key(s) {sorted(extra)}")
        kind = spec.get("type")
        if kind not in kinds:
            raise FmuError(f"{_where(path, section, topic, 'type')} = {kind!r}: valid {', '.join(kinds)}")
        fields = spec.get("fields")
        if not isinstance(fields, dict) or not fields:
            raise FmuError(f"{_where(path, section, topic, 'fields')}: expected topic field -> FMU variable")
        pairs = tuple((str(k), str(v)) for k, v in fields.items())
        for field, _ in pairs:
            _check_field(path, section, topic, kind, field)
        stamp, every = spec.get("stamp", "this_step"), spec.get("every", 1)
        if section == "inputs" and stamp not in STAMPS:
            raise FmuError(f"{_where(path, section, topic, 'stamp')} = {stamp!r}: valid {', '.join(STAMPS)}")
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise FmuError(f"{_where(path, section, topic, 'every')} = {every!r}: valid a whole number >= 1")
        out.append(TopicMap(topic, kind, pairs, stamp, every, str(spec.get("frame_id", ""))))
    return tuple(out)


def _check_field(path, section, topic, kind, field) -> None:
    where = _where(path, section, topic, "fields", field)
    if kind == "joints":
        joint, _, what = field.rpartition(".")
        if not joint or what not in JOINT_FIELDS:
            raise FmuError(f"{where}: a joint field is <joint>.<{'|'.join(JOINT_FIELDS)}>")
    elif kind == "joy" and not (field in topics.AX or field.isdigit()):
        raise FmuError(f"{where}: a Joy axis is an index or one of {list(topics.HARNESS_AXES)}")
    elif kind == "temperature" and field != "temperature":
        raise FmuError(f"{where}: a Temperature message has one field, temperature")


def _numbers(path, doc, key) -> dict:
    raw = doc.get(key) or {}
    if not isinstance(raw, dict):
        raise FmuError(f"{_where(path, key)}: expected FMU parameter -> value")
    out = {}
    for name, value in raw.items():
        if key == "scenario":
            if value not in SCENARIO_VALUES:
                raise FmuError(f"{_where(path, key, name)} = {value!r}: valid {', '.join(SCENARIO_VALUES)}")
            out[str(name)] = value
        elif isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise FmuError(f"{_where(path, key, name)} = {value!r}: expected a number")
        else:
            out[str(name)] = float(value)
    return out


def load(path, fmu: str | Path | None = None) -> Mapping:
    """Read a mapping file (fmu: the FMU to use instead of the file's own `fmu:`)."""
    from ..yamlfile import read

    path = Path(path)
    doc, _ = read(path, FmuError, "mapping")
    if not isinstance(doc, dict):
        raise FmuError(f"{path}: expected a mapping with fmu, step_s, inputs, outputs")
    extra = set(doc) - TOP_KEYS
    if extra:
        raise FmuError(f"{path}: unknown key(s) {sorted(extra)}; valid: {sorted(TOP_KEYS)}")
    step = doc.get("step_s")
    if isinstance(step, bool) or not isinstance(step, (int, float)) or not (math.isfinite(step) and 1e-4 <= step <= 60.0):
        raise FmuError(f"{path}: step_s = {step!r}: valid 0.0001 .. 60 [s]")
    given = fmu if fmu else doc.get("fmu")
    if not given:
        raise FmuError(f"{path}: fmu: which FMU the node steps (a path, relative to this file)")
    fmu_path = Path(given) if fmu else (path.parent / str(given))
    return Mapping(path, fmu_path.resolve(), float(step), _topic_maps(path, doc, "inputs", INPUT_KINDS),
                   _topic_maps(path, doc, "outputs", OUTPUT_KINDS), _numbers(path, doc, "parameters"),
                   _numbers(path, doc, "scenario"))


def check(m: Mapping, md) -> None:
    """The mapping fits the FMU (fmpy's ModelDescription): every variable it names is there, with the
    causality its place needs (an input, an output, a parameter)."""
    causality = {v.name: v.causality for v in md.modelVariables}
    wanted = [(("inputs", t.topic, "fields", f), v, ("input",)) for t in m.inputs for f, v in t.fields]
    wanted += [(("outputs", t.topic, "fields", f), v, ("output",)) for t in m.outputs for f, v in t.fields]
    wanted += [((key, v), v, ("parameter",)) for key in ("parameters", "scenario") for v in getattr(m, key)]
    for keys, var, allowed in wanted:
        if var not in causality:
            raise FmuError(f"{_where(m.path, *keys)}: the FMU {m.fmu.name} has no variable {var!r}")
        if causality[var] not in allowed:
            raise FmuError(f"{_where(m.path, *keys)}: {var!r} is an {causality[var]} of {m.fmu.name}, not an {allowed[0]}")
    variable = {v.name: v for v in md.modelVariables}
    for name, value in m.parameters.items():  # what the FMU declares it accepts (it checks the rest itself)
        lo, hi = (float(x) if x is not None else None for x in (variable[name].min, variable[name].max))
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise FmuError(f"{_where(m.path, 'parameters', name)} = {value!r} is out of range: valid "
                           f"{lo if lo is not None else '-inf'} .. {hi if hi is not None else 'inf'} [{variable[name].unit or '-'}]")
