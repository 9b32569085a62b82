"""The comparison of a run with a reference: its pairing rules, then every signal in its tube, the
summary figures and the event times (tube.py, figures.py).

Pairing rules (CompareError, exit 2, unless `allow_different` for the first two, which then warn and
compare the span both runs cover; the summary figures of runs of different lengths are not compared,
each is the figure of its whole run):
- both runs name a scenario and the names differ;
- the runs' lengths differ by more than one grid step;
- a signal of the tolerances file is in the reference and not in the run (a missing signal);
- a signal's unit differs between the two runs, or from its tolerance's.
A signal of the tolerances file that the reference does not carry is skipped, and listed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .errors import CompareError
from .figures import GRID_FIGURES, SIGNAL_EVENTS, compare_events, compare_figures
from .reference import provenance_warnings
from .runs import Run
from .tube import Grid, Resampler, common_grid, judge_signal, step_s


@dataclass
class Comparison:
    reference: Run
    run: Run
    tolerances: object  # tolerances.Tolerances
    grid: Grid
    signals: list  # per-signal entries (tube.judge_signal), in the tolerances file's order
    figures: list
    events: list
    skipped: list = field(default_factory=list)  # signals the reference does not carry
    warnings: list = field(default_factory=list)

    @property
    def failed_signals(self) -> list[str]:
        return [s["signal"] for s in self.signals if not s["passed"]]

    @property
    def passed(self) -> bool:
        return all(e["passed"] for part in (self.signals, self.figures, self.events) for e in part)


def needed_signals(tolerances) -> set[str]:
    """What a comparison under `tolerances` reads of a run: its signals, those of the signal events and
    of the figures taken on the grid."""
    return set(tolerances.signals) | set(SIGNAL_EVENTS.values()) | {GRID_FIGURES[k][0] for k in tolerances.figures
                                                                     if k in GRID_FIGURES}


def _same_length(ref: Run, run: Run) -> bool:
    t_ref, t_run = ref.signals["t"], run.signals["t"]
    return abs(float(t_ref[-1]) - float(t_run[-1])) <= max(step_s(t_ref), step_s(t_run)) + 1e-6


def _pairing(ref: Run, run: Run, allow_different: bool) -> list[str]:
    warnings = []
    if ref.scenario and run.scenario and ref.scenario != run.scenario:
        msg = (f"the runs are of different scenarios: {ref.scenario!r} (reference {ref.label}) and "
               f"{run.scenario!r} (run {run.label})")
        if not allow_different:
            raise CompareError(f"{msg}; give --allow-different to compare them anyway")
        warnings.append(msg)
    span_ref, span_run = float(ref.signals["t"][-1]), float(run.signals["t"][-1])
    if not _same_length(ref, run):
        msg = (f"the runs differ in length: {span_ref:g} s (reference {ref.label}) and {span_run:g} s "
               f"(run {run.label})")
        if not allow_different:
            raise CompareError(f"{msg}; give --allow-different to compare the {min(span_ref, span_run):g} s "
                               f"both cover")
        warnings.append(msg + f": compared over the {min(span_ref, span_run):g} s both cover, without the "
                               f"summary figures (each is its whole run's)")
    if ref.provenance and run.provenance:
        warnings += provenance_warnings(ref.provenance, run.provenance)
    return warnings


def _check_signals(ref: Run, run: Run, tolerances) -> tuple[list, list]:
    """(signals to compare, signals skipped); CompareError for a unit mismatch or a missing signal."""
    names, skipped = [], []
    for name, tol in tolerances.signals.items():
        for side in (ref, run):
            unit = side.units.get(name)
            if side.has(name) and unit != tol.unit:
                raise CompareError(f"{side.file}: signal {name} is in {unit or 'no unit'}; the tolerances file "
                                   f"{tolerances.path} gives it in {tol.unit} (signals are matched by name and unit)")
        if not ref.has(name):
            skipped.append(name)
        elif not run.has(name):
            raise CompareError(f"{run.file}: signal {name} [{tol.unit}] is missing; the reference {ref.file} has "
                               f"it and the tolerances file {tolerances.path} asks for it")
        else:
            names.append(name)
    if not names:
        raise CompareError(f"{ref.file}: none of the signals of the tolerances file {tolerances.path} is in it")
    return names, skipped


def compare_runs(ref: Run, run: Run, tolerances, *, allow_different: bool = False) -> Comparison:
    """Compare `run` with the reference `ref` under `tolerances` (tolerances.Tolerances)."""
    warnings = _pairing(ref, run, allow_different)
    names, skipped = _check_signals(ref, run, tolerances)
    grid = common_grid(ref.signals["t"], run.signals["t"])
    try:
        on_ref = Resampler(ref.signals["t"], grid.t)
    except CompareError as exc:
        raise CompareError(f"{ref.file}: {exc}") from None
    try:
        on_run = Resampler(run.signals["t"], grid.t)
    except CompareError as exc:
        raise CompareError(f"{run.file}: {exc}") from None

    def on_grid(name: str):
        return on_ref(ref.signals[name]), on_run(run.signals[name])

    signals = [judge_signal(grid.t, *on_grid(n), tolerances.signals[n], grid.dt_s) for n in names]
    figures = compare_figures(ref, run, tolerances, on_grid) if _same_length(ref, run) else []
    return Comparison(ref, run, tolerances, grid, signals, figures, compare_events(ref, run, tolerances, grid),
                      skipped, warnings)
