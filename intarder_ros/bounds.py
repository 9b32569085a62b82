"""Physical ranges of the graph's named-vector fields, by the unit suffix of their names.

A value outside its range cannot come from the models (whatever the scenario)
and would drive a consumer's state out of its physical range, so a node
rejects (and counts) a message that carries one, and the test harness flags
a recorded state outside it (summary `out_of_range`). The ranges are wide:
they catch corruption and absurd values (1e12 J of retarder energy, a
13-million-degree coolant), not a model that is merely off. Each range says
why it is what it is.
"""
from __future__ import annotations

import math

#: unit suffix -> (low, high, why)
SUFFIX_BOUNDS: dict[str, tuple[float, float, str]] = {
    "_degC": (-60.0, 250.0, "coolant and oil of a truck: -60 degC cold start to well past boiling under pressure"),
    "_bar": (-1.0, 100.0, "vacuum to ten times the 8-12 bar air and retarder circuit pressures"),
    "_W": (-3e6, 3e6, "five times the largest power in the truck (the ~600 kW retarder)"),
    "_J": (-1e11, 1e11, "500 kW for 55 hours; per-step increments are checked tighter where a node needs them"),
    "_Nm": (-1e5, 1e5, "25 times the retarder's ~4 kNm at the driveshaft"),
    "_N": (-2e6, 2e6, "a 60 t truck at 3 g"),
    "_rad_s": (-1500.0, 1500.0, "14,000 rpm: beyond any rotor, driveshaft, engine or fan speed"),
    "_mps": (-150.0, 150.0, "540 km/h: a runaway truck stays inside, so its overspeed is reported, not rejected"),
    "_mps2": (-50.0, 50.0, "5 g"),
    "_m": (-1e8, 1e8, "100,000 km of travel"),
    "_m3": (0.0, 1.0, "a cubic metre: far beyond the retarder's circuit volume"),
    "_m3_s": (-1.0, 1.0, "a cubic metre per second: far beyond any coolant or oil flow"),
    "_A": (0.0, 10.0, "twice the 5 A the proportional valve accepts"),
    "_ohm": (0.0, 1e8, "an NTC sensor from short to open circuit"),
}
#: fields without a unit suffix (fractions, flags, gear numbers, modes)
NAME_BOUNDS: dict[str, tuple[float, float, str]] = {
    "gear": (-2.0, 30.0, "a gear number"),
    "gear_request": (-2.0, 30.0, "a gear number"),
    "mode": (0.0, 10.0, "a controller mode number"),
    "ib": (0.0, 1.0, "booster valve off/on"),
}
FRACTION = (-0.01, 1.5, "a fraction (fill, load, opening, pedal, derate): 0..1, with room for overshoot")
UNKNOWN = (-1e9, 1e9, "no unit suffix known: only absurd values are refused")


def bounds(name: str) -> tuple[float, float]:
    """(low, high) of a named-vector field."""
    if name in NAME_BOUNDS:
        return NAME_BOUNDS[name][:2]
    for suffix in sorted(SUFFIX_BOUNDS, key=len, reverse=True):  # _m3_s before _m3 and _m
        if name.endswith(suffix):
            return SUFFIX_BOUNDS[suffix][:2]
    if "_" not in name or name in ("fill", "engaged", "derate", "thermostat_opening", "accelerator",
                                   "service_brake", "engine_load", "controller_linear", "clutch_closed"):
        return FRACTION[:2]
    return UNKNOWN[:2]


def table(names: tuple) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The low and high bounds of each of `names`, in order (for a fast per-message check)."""
    lo, hi = zip(*(bounds(n) for n in names)) if names else ((), ())
    return tuple(lo), tuple(hi)


def out_of_range(names: tuple, values) -> list[str]:
    """The fields of one state vector outside their range (NaN counts as outside), as 'name = value'."""
    out = []
    for n, v in zip(names, values):
        lo, hi = bounds(n)
        v = float(v)
        if math.isnan(v) or not lo <= v <= hi:
            out.append(f"{n} = {v:g} (valid {lo:g} .. {hi:g})")
    return out
