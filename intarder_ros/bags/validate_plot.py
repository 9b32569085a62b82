"""Plots of `intarder validate`: recorded against replayed, and the error, per signal."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .validate_compute import (
    Compared,
)
from .validate_spec import (
    PLOT_FIRST,
)

# --------------------------------------------------------------------------
# plots
# --------------------------------------------------------------------------

PANELS = 6  # signals per figure (each a row: recorded vs replayed, error)
MAX_POINTS = 20_000


def _decimate(t, *ys, keep_peaks=None):
    """Every k-th point; keep_peaks: per block the sample of largest |keep_peaks| instead."""
    n = t.size
    step = max(1, n // MAX_POINTS)
    if step == 1:
        return (t,) + ys
    if keep_peaks is None:
        return (t[::step],) + tuple(y[::step] for y in ys)
    m = (n // step) * step
    blocks = np.abs(keep_peaks[:m]).reshape(-1, step)
    idx = np.arange(0, m, step) + np.argmax(blocks, axis=1)
    if m < n:  # the last, partial block
        idx = np.append(idx, m + int(np.argmax(np.abs(keep_peaks[m:]))))
    return (t[idx],) + tuple(y[idx] for y in ys)


def plot(compared: list[Compared], model: str, out_dir: Path, title: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = list(PLOT_FIRST[model])
    order = sorted(compared, key=lambda c: first.index(c.name) if c.name in first else len(first))
    order = [c for c in order if np.any(c.recorded != 0.0) or np.any(c.replayed != 0.0)]
    written = []
    for part, start in enumerate(range(0, len(order), PANELS)):
        group = order[start:start + PANELS]
        fig, axes = plt.subplots(len(group), 2, sharex=True, squeeze=False, figsize=(12, 1.0 + 1.8 * len(group)))
        for row, c in zip(axes, group):
            label = f"{c.name} [{c.unit}]" if c.unit else c.name
            t, rec, rep = _decimate(c.t_s, c.recorded, c.replayed)
            row[0].plot(t, rec, lw=1.6, color="0.55", label="recorded")
            row[0].plot(t, rep, lw=0.8, color="C0", ls="--", label="replayed")
            row[0].set_ylabel(label, fontsize=8)
            row[0].grid(True, alpha=0.3)
            te, e = _decimate(c.t_s, c.error, keep_peaks=c.error)
            row[1].plot(te, e, lw=0.8, color="C3")
            f = c.figures()
            row[1].set_title(f"error (replayed - recorded): RMS {f['rms_error']:.3g}, max {f['max_abs_error']:.3g}"
                             f" {c.unit}, {c.source.topic} {c.rate_hz:g} Hz", fontsize=8)
            row[1].grid(True, alpha=0.3)
        axes[0, 0].legend(fontsize=8, loc="best")
        axes[-1, 0].set_xlabel("time [s]")
        axes[-1, 1].set_xlabel("time [s]")
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        path = out_dir / ("validation.png" if part == 0 else f"validation_{part + 1}.png")
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


