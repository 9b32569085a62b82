"""Writing a run's results: summary.json, signals.csv (units in the header), plots."""
from __future__ import annotations

import json
import shutil
import time
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np


def cutback_text(summary: Mapping) -> str:
    """The one-line result's words on the first temperature cutback (both CLIs' summary line)."""
    t = summary.get("cutback_first_s")
    return "no temperature cutback" if t is None else f"first cutback at {t:.1f} s"


def write_summary(summary: dict, out_dir: Path) -> Path:
    path = Path(out_dir) / "summary.json"
    path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return path


def write_signals_csv(sig: Mapping[str, np.ndarray], units: Mapping[str, str], out_dir: Path) -> Path:
    """One column per signal, header `name [unit]`."""
    path = Path(out_dir) / "signals.csv"
    names = list(sig)
    data = np.column_stack([np.asarray(sig[n], dtype=float) for n in names])
    header = ",".join(f"{n} [{units.get(n, '-')}]" for n in names)
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.6g")
    return path


def read_signals_csv(path: Path) -> tuple[dict, dict]:
    """Inverse of write_signals_csv: (signals, units)."""
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    sig, units = {}, {}
    for i, h in enumerate(header):
        name, _, unit = h.partition(" [")
        sig[name] = data[:, i]
        units[name] = unit.rstrip("]")
    return sig, units


def write_run(out_dir: Path, summary: dict, sig, units, title: str, *, plots: bool = True) -> list[Path]:
    """signals.csv, the plots (unless not `plots`), then summary.json last: a summary.json means the
    run's outputs are complete. `title`: the plots' title (the scenario's name); the line under it
    says what ran from the summary's `engine` and `can` (plots.run_kind)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [write_signals_csv(sig, units, out_dir)]
    if plots:
        from .plots import plot_run, run_info

        files += plot_run(sig, out_dir, run_info(summary, title))
    return [write_summary(summary, out_dir)] + files


# what `intarder sim` writes into --out (write_run, and compare/ for a scenario's `reference:`); the node
# graph adds bag/, logs/, checkpoints/
RUN_OUTPUTS = ("summary.json", "signals.csv", "overview.png", "retarder.png", "compare")
PREVIOUS_DIR = "previous_run"
PREVIOUS_NOTE = "MOVED_ASIDE.txt"


def set_aside_previous(out_dir: Path, names: Iterable[str] = RUN_OUTPUTS) -> Path | None:
    """Before a run writes into `out_dir`, move the outputs it will rewrite out of the way.

    Every entry of `names` (files or folders, relative to `out_dir`) that exists is moved
    into `out_dir/previous_run/` (replacing what an earlier call put there), with a note
    saying when and why. So a run that fails or is interrupted never leaves an older
    summary.json and plots looking like its own; the older run stays readable. Call it
    after the input is checked, just before the run starts. Returns the folder, or None
    when there was nothing to move (an earlier previous_run/ is then kept as it is).
    """
    out_dir = Path(out_dir)
    present = [n for n in dict.fromkeys(names) if n != PREVIOUS_DIR and (out_dir / n).exists()]
    if not present:
        return None
    prev = out_dir / PREVIOUS_DIR
    if prev.is_dir() and not prev.is_symlink():
        shutil.rmtree(prev)
    elif prev.exists() or prev.is_symlink():
        prev.unlink()
    prev.mkdir()
    for n in present:
        shutil.move(str(out_dir / n), str(prev / n))
    (prev / PREVIOUS_NOTE).write_text(
        f"These are the outputs of an earlier run in {out_dir.name}/, moved aside at "
        f"{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())} when a new run started there:\n"
        + "".join(f"  {n}\n" for n in present), encoding="utf-8")
    return prev
