"""A plot per signal outside its tube: the reference, the run and the shaded tube above, the difference
run - reference with the tube's band around zero below, the samples outside marked in both."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .report import band_text
from .tube import Resampler, tube

MAX_POINTS = 20_000  # per line: a 400 s run at 1 kHz is drawn from every 20th sample (the outside marks: all)


def _every(n: int) -> slice:
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


def plot_signal(c, entry: dict, out: Path) -> Path:
    """`<signal>.png` in `out` for one entry of c.signals (c: comparison.Comparison)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name, unit = entry["signal"], entry["unit"]
    tol = c.tolerances.signals[name]
    t = c.grid.t
    ref = Resampler(c.reference.signals["t"], t)(c.reference.signals[name])
    run = Resampler(c.run.signals["t"], t)(c.run.signals[name])
    tb = tube(ref, tol, c.grid.dt_s)
    lo, hi, valid = tb.lower, tb.upper, tb.valid
    outside = valid & ~((run >= lo) & (run <= hi))
    lo, hi = np.where(valid, lo, np.nan), np.where(valid, hi, np.nan)
    s = _every(t.size)
    fig, (ax, ad) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    ax.fill_between(t[s], lo[s], hi[s], color="tab:blue", alpha=0.18, lw=0, label=f"tube ({band_text(entry['tolerance'], unit)})")
    ax.plot(t[s], ref[s], color="tab:blue", lw=1.0, label=f"reference ({Path(c.reference.label).name})")
    ax.plot(t[s], run[s], color="tab:red", lw=1.0, label=f"run ({Path(c.run.label).name})")
    ax.plot(t[outside], run[outside], ".", color="black", ms=2.5, label="outside the tube")
    ax.set_ylabel(f"{name} [{unit}]")
    ax.set_title(f"{name}: {entry['time_outside_s']:.2f} s outside the tube, first at {entry['first_outside_s']:.2f} s; "
                 f"max deviation {entry['max_deviation']:.4g} {unit}")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    ad.fill_between(t[s], (lo - ref)[s], (hi - ref)[s], color="tab:blue", alpha=0.18, lw=0)
    ad.plot(t[s], (run - ref)[s], color="tab:red", lw=1.0)
    ad.plot(t[outside], (run - ref)[outside], ".", color="black", ms=2.5)
    ad.axhline(0.0, color="tab:blue", lw=0.8)
    ad.set_ylabel(f"run - reference [{unit}]")
    ad.set_xlabel("t [s]")
    ad.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(out) / f"{name}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_failures(c, out: Path) -> list[Path]:
    """One plot per signal outside its tube, worst first."""
    from .report import worst_first

    Path(out).mkdir(parents=True, exist_ok=True)
    return [plot_signal(c, e, out) for e in worst_first(c.signals) if not e["passed"]]
