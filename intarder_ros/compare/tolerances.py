"""The tolerances file of `intarder compare` (config/compare/default.yaml; format in doc/compare.md).

Three sections, each a mapping of name -> its tolerance:

- `signals`: `NAME: {unit: U, abs: A, rel: R, dt_s: T}`, a signal of signals.csv (sim.engine.LOG_COLUMNS)
  in its unit. The band around the reference value r is max(abs, rel * |r|) (the larger of the two,
  as Simulink Test's baseline criteria take it); a run that is right but up to dt_s early or late
  passes (the band is widened over +-dt_s of the reference: the tube). abs, rel, dt_s >= 0, default 0.
- `figures`: `KEY: {abs: A, rel: R}`, a number of summary.json; within max(abs, rel * |reference|).
- `events`: `KEY: {dt_s: T}`, an event time: summary.json's `cutback_first_s`, or one found in the
  signals (`gear_shifts`: every change of `gear`; `braking_starts`: every time `mode` leaves 0); the
  run's events within +-dt_s of the reference's, as many of them.

Every problem is one CompareError line naming the file, its line, the key and the rule.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..paths import config_file
from ..sim.engine import LOG_COLUMNS
from ..sim.scenario import EXPECT_KEYS
from ..yamlfile import locate, read
from ..yamlfile import short as _short
from .errors import CompareError

SIGNAL_UNITS = {name: unit for name, unit in LOG_COLUMNS if name != "t"}
EVENT_KEYS = ("cutback_first_s", "gear_shifts", "braking_starts")
# the numbers of summary.json a tolerance may name: those an expect check may name, and the stored heat
FIGURE_KEYS = frozenset(EXPECT_KEYS - {"scenario", "sim_time_s", *EVENT_KEYS}) | {"energy_stored_hx_J"}
DEFAULT = "default"  # config/compare/default.yaml
SECTIONS = {"signals", "figures", "events"}


@dataclass(frozen=True)
class SignalTolerance:
    name: str
    unit: str
    abs: float = 0.0  # [unit]
    rel: float = 0.0  # [-] of |reference|
    dt_s: float = 0.0  # [s] time shift allowed either way


@dataclass(frozen=True)
class FigureTolerance:
    name: str
    abs: float = 0.0
    rel: float = 0.0


@dataclass(frozen=True)
class EventTolerance:
    name: str
    dt_s: float = 0.0


@dataclass(frozen=True)
class Tolerances:
    path: Path
    signals: dict  # name -> SignalTolerance, in the file's order
    figures: dict  # key -> FigureTolerance
    events: dict  # key -> EventTolerance

    def only(self, names) -> Tolerances:
        """The same tolerances for the named signals only (`--signals`); each must be in the file."""
        missing = [n for n in names if n not in self.signals]
        if missing:
            raise CompareError(f"--signals {' '.join(missing)}: not in the tolerances file {self.path} "
                               f"(a signal needs a tolerance to be compared); it has: {', '.join(self.signals)}")
        return Tolerances(self.path, {n: self.signals[n] for n in dict.fromkeys(names)}, self.figures, self.events)


def tolerances_path(name_or_path: str | Path | None) -> Path:
    """A tolerances file by path or by name from config/compare/ (None: the shipped default)."""
    try:
        return config_file(name_or_path or DEFAULT, "compare", "tolerances file")
    except FileNotFoundError as exc:
        raise CompareError(str(exc)) from None


def load(name_or_path: str | Path | None = None) -> Tolerances:
    """Read and check a tolerances file; CompareError naming the file, line, key and rule."""
    path = tolerances_path(name_or_path)
    doc, text = read(path, CompareError, "tolerances")
    try:
        return parse(doc, path)
    except CompareError as exc:
        raise CompareError(locate(path, text, str(exc))) from None


def _mapping(value, key: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise CompareError(f"{key}: expected a mapping of name -> tolerance, got {_short(value)}")
    return value


def _entry(value, key: str, allowed: dict) -> dict:
    """The numbers of one tolerance entry: each known, finite and >= 0."""
    if not isinstance(value, dict):
        raise CompareError(f"{key}: expected a mapping with keys {sorted(allowed)}, got {_short(value)}")
    unknown = sorted(set(value) - set(allowed), key=str)
    if unknown:
        raise CompareError(f"{key}: unknown key(s) {unknown}; valid keys: {sorted(allowed)}")
    out = {}
    for k, unit in allowed.items():
        if k == "unit" or k not in value:
            continue
        v = value[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise CompareError(f"{key}.{k}: expected a finite number [{unit}], got {_short(v)}")
        if v < 0:
            raise CompareError(f"{key}.{k} = {v!r}: a band or time shift must be >= 0 [{unit}]")
        out[k] = float(v)
    return out


def _signal(name, value, key: str) -> SignalTolerance:
    if name not in SIGNAL_UNITS:
        raise CompareError(f"{key}: unknown signal; the signals of signals.csv are: {', '.join(SIGNAL_UNITS)}")
    unit = SIGNAL_UNITS[name]
    nums = _entry(value, key, {"unit": "", "abs": unit, "rel": "-", "dt_s": "s"})
    if "unit" not in value:
        raise CompareError(f"{key}: missing key 'unit' (the signal is in {unit})")
    if value["unit"] != unit:
        raise CompareError(f"{key}.unit = {_short(value['unit'])}: the signal {name} is in {unit}")
    return SignalTolerance(name, unit, **nums)


def parse(doc, path: Path) -> Tolerances:
    if not isinstance(doc, dict):
        raise CompareError(f"tolerances: expected a mapping with sections {sorted(SECTIONS)}, got {_short(doc)}")
    unknown = sorted(set(doc) - SECTIONS, key=str)
    if unknown:
        raise CompareError(f"tolerances: unknown section(s) {unknown}; valid: {sorted(SECTIONS)}")
    signals = {n: _signal(n, v, f"signals.{n}") for n, v in _mapping(doc.get("signals"), "signals").items()}
    if not signals:
        raise CompareError("signals: the file names no signal: give at least one `NAME: {unit: U, abs: A}`")
    figures = {}
    for k, v in _mapping(doc.get("figures"), "figures").items():
        if k not in FIGURE_KEYS:
            raise CompareError(f"figures.{k}: unknown summary figure; valid: {', '.join(sorted(FIGURE_KEYS))}")
        figures[k] = FigureTolerance(k, **_entry(v, f"figures.{k}", {"abs": "unit of the figure", "rel": "-"}))
    events = {}
    for k, v in _mapping(doc.get("events"), "events").items():
        if k not in EVENT_KEYS:
            raise CompareError(f"events.{k}: unknown event; valid: {', '.join(EVENT_KEYS)}")
        events[k] = EventTolerance(k, **_entry(v, f"events.{k}", {"dt_s": "s"}))
    return Tolerances(Path(path), signals, figures, events)
