"""Running a comparison and writing its outputs: for `intarder compare` and for a scenario that names a
`reference:` (judge_reference, called at the end of `intarder sim` and of a graph run).

The outputs in one folder: compare.json, compare.md, and `<signal>.png` for each signal outside its
tube. The plots an earlier comparison wrote there (named in its compare.json) are removed first, so
the folder never shows a failure that is no longer one.
"""
from __future__ import annotations

import json
from pathlib import Path

from ..exit_codes import ExitCode
from .comparison import Comparison, compare_runs, needed_signals
from .errors import CompareError
from .reference import provenance
from .report import summary_entry, verdict_line, write
from .runs import load_run, memory_run
from .tolerances import load


def _clear(out: Path) -> None:
    old = out / "compare.json"
    try:
        names = json.loads(old.read_text(encoding="utf-8")).get("plots", []) if old.is_file() else []
    except (OSError, ValueError, AttributeError):
        names = []
    for name in names:
        if isinstance(name, str) and name.endswith(".png") and "/" not in name:
            (out / name).unlink(missing_ok=True)


def write_all(c: Comparison, out: str | Path, *, plots: bool = True) -> list[Path]:
    """compare.json, compare.md and the plots of the failing signals in `out`; returns the files."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CompareError(f"--out {out}: is a file; give a folder for the comparison's outputs")
    out.mkdir(parents=True, exist_ok=True)
    _clear(out)
    files = []
    if plots and not c.passed:
        from .plots import plot_failures

        files = plot_failures(c, out)
    return write(c, out, files) + files


def judge_reference(sc, summary: dict, sig: dict, units: dict, out_dir, *, params=None):
    """The run that just ended (its summary and signals in memory) against the scenario's `reference:`.

    Returns (entry, code): entry for summary.json's `reference` (None when the scenario names no
    reference; entry["message"] is one line for the console), code an ExitCode: OK, CHECK_FAILED
    when a signal, figure or event is outside its tolerance, BAD_INPUT when the two cannot be compared
    (entry["error"] says why). The report goes to out_dir/compare/. params: the ModelSet the run used
    (None: the package's parameter files), for the warning on a reference from another parameter set.
    """
    spec = getattr(sc, "reference", None)
    if spec is None:
        return None, ExitCode.OK
    out = Path(out_dir) / "compare"
    try:
        tol = load(spec.tolerances)
        ref = load_run(spec.run, needed_signals(tol))
        run = memory_run(str(out_dir), summary, sig, units, provenance(sc, params))
        cut = getattr(sc, "scenario_duration_s", None) is not None  # --duration: judged over the span it ran
        c = compare_runs(ref, run, tol, allow_different=spec.allow_different or cut)
        write_all(c, out)
    except CompareError as exc:
        msg = " ".join(str(exc).split())
        return {"passed": False, "reference": spec.run, "error": msg,
                "message": f"reference: cannot compare: {msg}"}, ExitCode.BAD_INPUT
    entry = summary_entry(c, out)
    entry["message"] = f"reference {Path(spec.run).name}: {verdict_line(c)}; report {out / 'compare.md'}" + "".join(
        f"; WARNING: {w}" for w in c.warnings)
    return entry, ExitCode.OK if c.passed else ExitCode.CHECK_FAILED
