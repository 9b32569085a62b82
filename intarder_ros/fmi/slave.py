"""The FMU's Python side: pythonfmu's Fmi2Slave stepping one plant (plants.py) at its model step.

Bundled into every FMU, where pythonfmu's export library (behind the FMU's loader, loader.c) calls
it; never imported by the package itself. It reads its variables from the FMU's
`resources/variables.json` (written by build.py from the same table as modelDescription.xml): value
reference = position in that list. Every value is a Real, held in one float64 vector.

Refusals are logged with status fmi2Error, and the loader returns fmi2Error for the call that logged
one (pythonfmu's own library could return only fmi2Discard or fmi2Fatal):
- a parameter out of its range (or a table out of order) at fmi2ExitInitializationMode, naming the
  parameter and the valid range; the FMU then refuses to step;
- a parameter set after initialisation, an output set at all;
- an input that is NaN, infinite or out of its range, at fmi2SetReal (the value is not taken) and
  again at fmi2DoStep (nothing is stepped);
- a communication step that is not a whole multiple of the model step;
- a model state that is not finite after a step (the FMU stops: every later step is refused).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

try:  # inside an FMU: the copy of pythonfmu the FMU carries
    from .._pythonfmu.enums import Fmi2Status
    from .._pythonfmu.fmi2slave import Fmi2Slave
except ImportError:  # the package itself (tests of this module)
    from pythonfmu.enums import Fmi2Status
    from pythonfmu.fmi2slave import Fmi2Slave

from ..models.params import ParameterError, from_mapping, vector
from .plants import PLANTS, SECTION_CLASSES

#: relative slack on "a whole multiple of the model step": 0.3 s is 3 x 0.1 s, also as 0.30000000000000004
STEP_SLACK = 1e-9


class IntarderFmu(Fmi2Slave):
    """One instance of one of our FMUs (which plant, its variables: resources/variables.json)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        spec = json.loads(Path(self.resources, "variables.json").read_text(encoding="utf-8"))
        self.model = spec["model"]
        self.plant_class = PLANTS[self.model]
        self.variables = spec["variables"]
        self.v = np.array([float(d.get("start", 0.0)) for d in self.variables])  # outputs: set at initialisation
        self.lo = np.array([float(d.get("min", -math.inf)) for d in self.variables])
        self.hi = np.array([float(d.get("max", math.inf)) for d in self.variables])
        by_name = {d["name"]: i for i, d in enumerate(self.variables)}
        self.input_vr = np.array([by_name[n] for n in self.plant_class.INPUTS], dtype=np.int64)
        self.output_vr = np.array([by_name[n] for n in self.plant_class.OUTPUTS], dtype=np.int64)
        self.causality = [d["causality"] for d in self.variables]
        self.plant = None
        self.stopped = ""  # why the FMU refuses to step ('' while it may)

    # --- the FMI calls pythonfmu's library makes ------------------------------------------
    def exit_initialization_mode(self):
        """Check every parameter, then build the plant and compute the initial outputs."""
        try:
            p = {section: vector(from_mapping(SECTION_CLASSES[section], self._section(section), prefix))
                 for section, prefix in self.plant_class.SECTIONS}
            s = {st.name: self._setting(st) for st in self.plant_class.SETTINGS}
        except ParameterError as exc:
            self.stopped = f"parameters refused at initialisation: {exc}"
            self._error(str(exc))
            return
        self.plant = self.plant_class(p, s)
        self.v[self.output_vr] = self.plant.outputs()

    def do_step(self, current_time: float, step_size: float) -> bool:
        plant = self.plant
        if plant is None:
            return self._error(self.stopped or "fmi2DoStep before fmi2ExitInitializationMode")
        if self.stopped:
            return self._error(self.stopped)
        dt = plant.STEP_S
        n = int(round(step_size / dt))
        if n < 1 or abs(n * dt - step_size) > STEP_SLACK * step_size:
            return self._error(f"communication step {step_size!r} s at t = {current_time:g} s: it must be a whole "
                               f"multiple of the model step {dt:g} s (1, 2, 3, ... x {dt:g} s)")
        u = self.v[self.input_vr]
        bad = self._bad_values(self.input_vr, u)
        if bad:
            return self._error(f"at t = {current_time:g} s, not stepped: {bad}")
        for _ in range(n):
            plant.step(u)
        y = plant.outputs()
        if not np.all(np.isfinite(y)):
            names = [self.variables[vr]["name"] for vr, ok in zip(self.output_vr, np.isfinite(y)) if not ok]
            self.stopped = f"the model state is not finite after t = {current_time + step_size:g} s ({', '.join(names[:5])})"
            return self._error(self.stopped)
        self.v[self.output_vr] = y
        return True

    def get_real(self, vrs):
        return self.v[list(vrs)].tolist()

    def set_real(self, vrs, values):
        for vr, value in zip(vrs, values):
            kind = self.causality[vr]
            name = self.variables[vr]["name"]
            if kind == "output":
                self._error(f"{name} is an output: it cannot be set")
            elif kind == "parameter" and self.plant is not None:
                self._error(f"{name} is a parameter: it can be set only before initialisation")
            elif kind == "input" and (bad := self._bad_values([vr], [value])):
                self._error(f"refused: {bad}")
            else:
                self.v[vr] = float(value)

    # --- helpers ---------------------------------------------------------------------------
    def _section(self, section: str) -> dict:
        """The section's values as from_mapping takes them (a table as a tuple, in index order)."""
        out: dict = {}
        for vr, d in enumerate(self.variables):
            if d.get("section") != section:
                continue
            if "index" in d:
                out.setdefault(d["field"], []).append((d["index"], self.v[vr]))
            else:
                out[d["field"]] = float(self.v[vr])
        return {k: tuple(x for _, x in sorted(v)) if isinstance(v, list) else v for k, v in out.items()}

    def _setting(self, st) -> float:
        vr = next(i for i, d in enumerate(self.variables) if d["name"] == st.name)
        value = float(self.v[vr])
        if not (math.isfinite(value) and st.lo <= value <= st.hi) or (st.name == "lever_mapping" and value not in (0.0, 1.0)):
            valid = "0 or 1" if st.name == "lever_mapping" else f"{st.lo:g} .. {st.hi:g}"
            raise ParameterError(f"{st.name} = {value!r} is out of range: valid {valid} [{st.unit or '-'}]")
        return value

    def _bad_values(self, vrs, values) -> str:
        """'' if every value is finite and in its variable's range, else what is wrong with the first bad one."""
        for vr, value in zip(vrs, values):
            value = float(value)
            if not (math.isfinite(value) and self.lo[vr] <= value <= self.hi[vr]):
                d = self.variables[vr]
                return (f"{d['name']} = {value!r} is out of range: valid {self.lo[vr]:g} .. {self.hi[vr]:g}"
                        f" [{d.get('unit') or '-'}]")
        return ""

    def _error(self, message: str) -> bool:
        self.log(message, Fmi2Status.error)
        return False
