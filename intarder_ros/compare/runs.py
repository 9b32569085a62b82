"""The two sides of a comparison: a run folder (`intarder sim`/`intarder graph` output: summary.json and
signals.csv), a reference folder (the same plus reference.json, compare/reference.py), or a bag.

signals.csv is read with pandas' C parser: the same file as sim.output.read_signals_csv reads (header
`name [unit]`), about twice as soon as numpy's loadtxt, which for two 400 s runs at 1 kHz took most of
the comparison's 2 s budget (issue 35); only the columns the comparison needs (pandas' parser holds
about 2.5 times the columns' size while it reads: 376 MiB for all 46 columns of such a file).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import CompareError

REFERENCE_FILE = "reference.json"  # what makes a run folder a reference folder (compare/reference.py)


@dataclass
class Run:
    """One side of a comparison: its signals (name -> array, `t` the time [s]), their units, its summary
    (the figures of summary.json), and where they came from (provenance: a reference folder's
    reference.json, or what a scenario-judged run knows about itself)."""
    label: str  # the path as given, for messages
    kind: str  # "folder", "reference", "bag" or "run" (in memory, at the end of a run)
    signals: dict
    units: dict
    summary: dict
    file: str = ""  # the file its signals come from
    provenance: dict = field(default_factory=dict)

    def has(self, name: str) -> bool:
        """The run carries the signal: a column with at least one number (the graph leaves columns it
        does not log all NaN)."""
        x = self.signals.get(name)
        return x is not None and bool(np.isfinite(x).any())

    @property
    def scenario(self):
        return self.summary.get("scenario") or (self.provenance.get("scenario") or {}).get("name")


def read_csv(path: Path, signals=None) -> tuple[dict, dict]:
    """(signals, units) of a signals.csv (only `t` and the named signals, if given); CompareError naming
    the file if it is not one."""
    import pandas as pd

    try:
        with open(path, encoding="utf-8") as fh:
            header = fh.readline().strip().split(",")
        names = [label.partition(" [")[0] for label in header]
        use = [i for i, n in enumerate(names) if signals is None or n == "t" or n in signals]
        frame = pd.read_csv(path, engine="c", dtype=np.float64, na_values=["nan"], usecols=use)
    except (OSError, UnicodeDecodeError, ValueError, pd.errors.ParserError) as exc:
        raise CompareError(f"{path}: not a signals.csv (`name [unit]` columns of numbers): "
                           f"{' '.join(str(exc).split())}") from None
    sig, units = {}, {}
    for i, column in zip(use, frame.columns):
        name, _, unit = header[i].partition(" [")
        sig[name] = frame[column].to_numpy(dtype=np.float64, copy=False)
        units[name] = unit.rstrip("]")
    if "t" not in sig or sig["t"].size < 2:
        raise CompareError(f"{path}: no time column `t [s]` with at least two rows")
    return sig, units


def _json(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise CompareError(f"{path}: cannot read it as JSON: {' '.join(str(exc).split())}") from None
    if not isinstance(doc, dict):
        raise CompareError(f"{path}: expected a JSON object")
    return doc


def is_bag(path: Path) -> bool:
    return (path.is_dir() and ((path / "metadata.yaml").exists() or any(path.glob("*.mcap"))
                               or any(path.glob("*.db3")))) or (path.is_file() and path.suffix in (".mcap", ".db3"))


def load_run(path: str | Path, signals=None) -> Run:
    """A run folder, a reference folder or a bag; CompareError (one line naming it) for anything else.
    signals: read only these (and `t`) from a signals.csv (None: all)."""
    p = Path(path)
    if p.is_file() and p.name == "signals.csv":
        p = p.parent
    if p.is_dir() and (p / "signals.csv").is_file():
        if not (p / "summary.json").is_file():
            raise CompareError(f"{p}: has signals.csv but no summary.json: not a complete run folder "
                               f"(a run writes summary.json last)")
        sig, units = read_csv(p / "signals.csv", signals)
        ref = p / REFERENCE_FILE
        provenance = _json(ref) if ref.is_file() else {}
        return Run(str(path), "reference" if provenance else "folder", sig, units, _json(p / "summary.json"),
                   str(p / "signals.csv"), provenance)
    if is_bag(p):
        from .bagrun import read_bag

        sig, units, summary = read_bag(p)
        return Run(str(path), "bag", sig, units, summary, str(p))
    if not p.exists():
        raise CompareError(f"{path}: no such run folder or bag")
    raise CompareError(f"{path}: neither a run folder (summary.json, signals.csv) nor a bag (metadata.yaml "
                       f"or a .mcap/.db3 file)")


def memory_run(label: str, summary: dict, sig: dict, units: dict, provenance: dict | None = None) -> Run:
    """The run that just ended, as its signals and summary in memory (a scenario's `reference:`)."""
    return Run(label, "run", {k: np.asarray(v, dtype=float) for k, v in sig.items()}, dict(units), summary,
               label, provenance or {})
