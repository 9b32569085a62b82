"""modelDescription.xml of our FMUs (FMI 2.0 co-simulation), from the variable table (variables.py).

Byte for byte the same for the same table and GUID: no date, attributes in a fixed order, numbers as
Python's repr. ModelStructure lists every output under Outputs (no direct feedthrough: an output is
what the last step computed, `dependencies=""`) and under InitialUnknowns (calculated at
initialisation from the parameters), which is what fmpy's validation expects of outputs with
initial="calculated" (pythonfmu's own description left InitialUnknowns out).
"""
from __future__ import annotations

from xml.sax.saxutils import quoteattr

from ..units import PA_PER_BAR, RPM_PER_RAD_S, ZERO_C_IN_K

#: SI base-unit exponents (and factor, offset) of the units our variables use; any other is declared by name only
BASE_UNITS = {
    "s": dict(s=1), "m": dict(m=1), "m/s": dict(m=1, s=-1), "m/s^2": dict(m=1, s=-2), "kg": dict(kg=1),
    "K": dict(K=1), "degC": dict(K=1, offset=ZERO_C_IN_K), "A": dict(A=1), "rad": dict(rad=1), "rad/s": dict(rad=1, s=-1),
    "rpm": dict(rad=1, s=-1, factor=1.0 / RPM_PER_RAD_S), "N": dict(kg=1, m=1, s=-2), "Nm": dict(kg=1, m=2, s=-2),
    "W": dict(kg=1, m=2, s=-3), "J": dict(kg=1, m=2, s=-2), "bar": dict(kg=1, m=-1, s=-2, factor=PA_PER_BAR),
    "ohm": dict(kg=1, m=2, s=-3, A=-2), "m^3": dict(m=3), "m^3/s": dict(m=3, s=-1), "m^2": dict(m=2),
    "kg/m^3": dict(kg=1, m=-3), "J/K": dict(kg=1, m=2, s=-2, K=-1), "W/K": dict(kg=1, m=2, s=-3, K=-1),
    "%": dict(factor=0.01),
}
LOG_CATEGORIES = (("logStatusWarning", "Log messages with fmi2Warning status."),
                  ("logStatusError", "Log messages with fmi2Error status: a refused input, parameter or step."),
                  ("logStatusFatal", "Log messages with fmi2Fatal status."),
                  ("logAll", "Log all messages."))


def _num(x: float) -> str:
    return repr(float(x))


def _unit_xml(name: str) -> str:
    base = BASE_UNITS.get(name)
    if base is None:
        return f"    <Unit name={quoteattr(name)}/>"
    attrs = " ".join(f"{k}={quoteattr(str(v) if isinstance(v, int) else _num(v))}" for k, v in base.items())
    return f"    <Unit name={quoteattr(name)}>\n      <BaseUnit {attrs}/>\n    </Unit>"


def _variable_xml(vr: int, d: dict) -> str:
    attrs = [f"name={quoteattr(d['name'])}", f'valueReference="{vr}"', f"description={quoteattr(d['description'])}",
             f'causality="{d["causality"]}"', f'variability="{d["variability"]}"']
    if d["causality"] == "parameter":
        attrs.append('initial="exact"')
    elif d["causality"] == "output":
        attrs.append('initial="calculated"')
    real = [f"unit={quoteattr(d['unit'])}"] if d.get("unit") else []
    real += [f"{k}={quoteattr(_num(d[k]))}" for k in ("min", "max", "start") if k in d]
    return (f"    <ScalarVariable {' '.join(attrs)}>\n      <Real {' '.join(real)}/>\n    </ScalarVariable>")


def model_description(table: list[dict], *, identifier: str, guid: str, description: str, version: str,
                      tool: str, step_s: float) -> str:
    """The XML text (UTF-8) of an FMU whose variables are `table` (value reference = position)."""
    units = sorted({d["unit"] for d in table if d.get("unit")})
    outputs = [i + 1 for i, d in enumerate(table) if d["causality"] == "output"]
    head = (f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(identifier)} guid={quoteattr(guid)} '
            f'description={quoteattr(description)} author="intarder_ros" version={quoteattr(version)} '
            f'generationTool={quoteattr(tool)} variableNamingConvention="flat" numberOfEventIndicators="0">')
    cs = (f'  <CoSimulation modelIdentifier={quoteattr(identifier)} needsExecutionTool="false" '
          'canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" maxOutputDerivativeOrder="0" '
          'canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false" '
          'canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false" '
          'providesDirectionalDerivative="false"/>')
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', head, cs, "  <UnitDefinitions>"]
    lines += [_unit_xml(u) for u in units] + ["  </UnitDefinitions>", "  <LogCategories>"]
    lines += [f"    <Category name={quoteattr(n)} description={quoteattr(t)}/>" for n, t in LOG_CATEGORIES]
    lines += ["  </LogCategories>", f'  <DefaultExperiment startTime="0.0" stepSize={quoteattr(_num(step_s))}/>',
              "  <ModelVariables>"]
    lines += [_variable_xml(vr, d) for vr, d in enumerate(table)]
    lines += ["  </ModelVariables>", "  <ModelStructure>", "    <Outputs>"]
    lines += [f'      <Unknown index="{i}" dependencies=""/>' for i in outputs]
    lines += ["    </Outputs>", "    <InitialUnknowns>"]
    lines += [f'      <Unknown index="{i}"/>' for i in outputs]
    lines += ["    </InitialUnknowns>", "  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)
