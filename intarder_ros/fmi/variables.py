"""The variables of each FMU we build: one table that modelDescription.xml (description.py) and the
FMU's resources/variables.json (read by slave.py) are both written from.

- parameters: every model parameter of the plant's sections, named `<node>.<section>.<field>` as the
  ROS parameter `<section>.<field>` of that node (a table: one per element, `...coolant_share[0]`),
  start = the package's config/<node>.param.yaml value, min and max = its valid range, unit and
  source from the parameter table (`intarder params`); then the plant's own settings (plants.Setting);
  all `fixed`: set before initialisation, checked at fmi2ExitInitializationMode;
- inputs: named as on the topics (plants.py), `continuous` (a step holds them; `discrete` would make
  fmpy's simulate_fmu, which walks its input events from the first at every step, quadratic), min and
  max = what the node that reads that topic accepts (INPUT_RANGES, the harness axes' ranges of
  topics.HARNESS_RANGES);
- outputs: named as on the topics, `calculated` at initialisation (the model's initial outputs).
Units come from the topics' conventions (bags/units.py: unit suffixes, joint fields).
"""
from __future__ import annotations

import dataclasses

from .. import topics
from ..bags.units import unit_for
from ..models import parameter_set
from ..models.cooling import ntc_resistance
from .plants import AIR, INITIAL_COOLANT, INITIAL_SPEED, LEVER_MAPPING, PLANTS

#: FMI name -> (min, max) of each input that is not a harness axis: what the node reading that topic accepts
INPUT_RANGES = {
    "vehicle.joint_states.driveshaft.velocity": (-1000.0, 1000.0),  # retarder_plant.W_MAX [rad/s]
    "vehicle.joint_states.vehicle.velocity": (-100.0, 1000.0),  # bremsomatic_controller.parse_vehicle [m/s]
    "retarder.command.proportional_valve.effort": (0.0, 5.0),  # retarder_plant.IP_MAX [A]
    "retarder.command.booster_valve.effort": (0.0, 1.0),  # off/on
    "retarder.joint_states.driveshaft.effort": (-20000.0, 20000.0),  # vehicle_dynamics.TORQUE_MAX [Nm]
    "cooling.state.ntc_ohm": (1.0, 1e7),  # bremsomatic_controller.parse_ntc [ohm]
    "retarder.state.energy_J": (0.0, 1e11),  # cooling_system.parse_energy: >= 0; bounds.py _J
    "engine_brake.state.energy_to_coolant_J": (0.0, 1e11),  # as the retarder's energy
    "vehicle.state.engine_rad_s": (0.0, 500.0),  # cooling_system.parse_vehicle
    "vehicle.state.engine_power_W": (-2e6, 2e6),
    "vehicle.state.engine_load": (0.0, 1.5),
    "vehicle.state.speed_mps": (-50.0, 50.0),
    "engine_brake.request.request": (0.0, 1.25),  # vehicle_dynamics.parse_engine_brake_request [-]
}
#: inputs whose start is not 0: the harness's default ambient (the NTC reading's: _ntc_start)
INPUT_STARTS = {"harness.inputs.ambient_degC": 20.0}
#: the plant settings' defaults: a node's defaults without a scenario (cooling 80 degC, standstill, the DAF lever)
SETTING_DEFAULTS = {INITIAL_COOLANT.name: 80.0, INITIAL_SPEED.name: 0.0, LEVER_MAPPING.name: 0.0}

MODEL_DESCRIPTIONS = {
    "retarder": "ZF-Intarder hydrodynamic retarder (the retarder_plant node): valves, booster, fill, torque at 1 kHz",
    "cooling": "Engine cooling circuit with the retarder heat exchanger (the cooling_system node) at 10 Hz",
    "vehicle": "Truck longitudinal dynamics with driver, gearbox and engine brake (the vehicle_dynamics node) at 1 kHz",
    "est42": "EST42 retarder ECU with Bremsomatic speed control (the bremsomatic_controller node) at 1 kHz",
    "truck": "The truck around the retarder ECU: retarder, cooling and vehicle with driver, on the ECU's valve "
             "command, at 1 kHz (cooling at 10 Hz inside)",
}


def model_identifier(model: str) -> str:
    return f"intarder_{model}"


def _unit(unit: str) -> str:
    """An FMI unit name ('' for a dimensionless number)."""
    return "" if unit in ("-", "1", "") else unit


def topic_of(name: str) -> tuple[str, str]:
    """An FMI name's topic and field: 'vehicle.joint_states.driveshaft.velocity' -> ('/vehicle/joint_states',
    'driveshaft.velocity')."""
    a, b, field = name.split(".", 2)
    return f"/{a}/{b}", field


def topic_unit(name: str) -> str:
    topic, field = topic_of(name)
    return _unit(unit_for(topic, topics.TOPIC_BY_NAME[topic].type, field))


def _topic_description(name: str, kind: str) -> str:
    topic, field = topic_of(name)
    t = topics.TOPIC_BY_NAME[topic]
    return f"{kind}: {field} of {topic} ({t.publisher} -> {', '.join(t.subscribers) or '-'}: {t.content})"


def _parameters(plant, params) -> list[dict]:
    out = []
    for section, prefix in plant.SECTIONS:
        obj = getattr(params, section)
        for f in dataclasses.fields(obj):
            m = f.metadata
            base = dict(causality="parameter", variability="fixed", min=float(m["lo"]), max=float(m["hi"]),
                        unit=_unit(m["unit"]), description=m["source"], section=section, field=f.name)
            value = getattr(obj, f.name)
            if m.get("length"):
                out += [{**base, "name": f"{prefix}.{f.name}[{i}]", "start": float(v), "index": i}
                        for i, v in enumerate(value)]
            else:
                out.append({**base, "name": f"{prefix}.{f.name}", "start": float(value)})
    defaults = {**SETTING_DEFAULTS, AIR.name: float(params.air_pressure_bar)}
    for st in plant.SETTINGS:
        out.append(dict(name=st.name, causality="parameter", variability="fixed", start=float(defaults[st.name]),
                        min=float(st.lo), max=float(st.hi), unit=_unit(st.unit), description=st.description))
    return out


def _ntc_start(params) -> float:
    """The NTC reading [ohm] of a sensor at the default initial coolant temperature, with the ECU's NTC curve."""
    return float(ntc_resistance(params.ecu.ntc_r25_ohm, params.ecu.ntc_beta_K, SETTING_DEFAULTS[INITIAL_COOLANT.name]))


def _input(name: str, params) -> dict:
    topic, field = topic_of(name)
    lo, hi = topics.HARNESS_RANGES[field] if topic == "/harness/inputs" else INPUT_RANGES[name]
    start = _ntc_start(params) if name == "cooling.state.ntc_ohm" else INPUT_STARTS.get(name, 0.0)
    return dict(name=name, causality="input", variability="continuous", start=float(start),
                min=float(lo), max=float(hi), unit=topic_unit(name), description=_topic_description(name, "input"))


def _output(name: str) -> dict:
    return dict(name=name, causality="output", variability="continuous", unit=topic_unit(name),
                description=_topic_description(name, "output"))


def table(model: str, params=None) -> list[dict]:
    """The FMU's variables in value-reference order: parameters, inputs, outputs (params: a
    parameter_set.ModelSet; None: the package's config files)."""
    plant = PLANTS[model]
    ps = params if params is not None else parameter_set.load()
    return _parameters(plant, ps) + [_input(n, ps) for n in plant.INPUTS] + [_output(n) for n in plant.OUTPUTS]
