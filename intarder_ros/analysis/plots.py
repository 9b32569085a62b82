"""Thesis-style analysis figures (Fig. 6.3, 6.8, 6.9, 6.10, App. 9 Bode), as PNG files."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .frf_signal import phase_deg


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(r: dict) -> str:
    return f"|w| = {r['amplitude_A']:.4f} A"


def plot_nyquist(results: Sequence[dict], path: Path, title: str) -> Path:
    """Nyquist plot of the loop L = -V/U, one curve per amplitude (thesis Fig. 6.8).

    Points: the kept (coherent) raw estimates; line: the smoothed FRF the
    margins are read from. The unit circle and the critical point -1 are drawn.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 7))
    th = np.linspace(0.0, 2.0 * np.pi, 361)
    ax.plot(np.cos(th), np.sin(th), "k:", lw=0.8, label="unit circle")
    ax.plot([-1.0], [0.0], "r+", ms=14, mew=2, label="-1 (critical point)")
    for i, r in enumerate(results):
        a = r["analyses"][0]
        c = f"C{i}"
        H = a["H"][a["keep"]]
        ax.plot(H.real, H.imag, ".", color=c, ms=3, alpha=0.5)
        hs = a["H_smooth"]
        m = a["margins"]
        pm = m["phase_margin_deg"]
        lab = _label(r) + (f", PM {pm:.1f} deg" if pm is not None else ", no crossover")
        ax.plot(hs.real, hs.imag, "-", color=c, lw=1.5, label=lab)
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.axvline(0.0, color="0.6", lw=0.5)
    ax.set_xlim(-3.0, 1.5)
    ax.set_ylim(-2.5, 2.0)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    est = results[0]["analyses"][0]["estimator"] if results else ""
    ax.set_title(f"{title}\nNyquist of L = -V/U ({est} estimator), coherent points only")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)


def plot_bode(results: Sequence[dict], path: Path, title: str) -> Path:
    """Bode diagram (magnitude, phase) and coherence of L, one curve per amplitude."""
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(9, 10), sharex=True)
    for i, r in enumerate(results):
        a = r["analyses"][0]
        c = f"C{i}"
        k = a["keep"]
        f, H = a["f_hz"][k], a["H"][k]
        fk, hs = a["f_kept"], a["H_smooth"]
        ax[0].semilogx(f, 20 * np.log10(np.abs(H)), ".", color=c, ms=3, alpha=0.5)
        ax[0].semilogx(fk, 20 * np.log10(np.abs(hs)), "-", color=c, label=_label(r))
        if hs.size:
            ph_s = phase_deg(hs)
            # raw points on the same branch as the smoothed curve
            ph = np.degrees(np.angle(H))
            ph = ph + 360.0 * np.round((ph_s - ph) / 360.0)
            ax[1].semilogx(f, ph, ".", color=c, ms=3, alpha=0.5)
            ax[1].semilogx(fk, ph_s, "-", color=c)
        m = a["margins"]
        if m["crossover_hz"] is not None:
            ax[0].axvline(m["crossover_hz"], color=c, ls=":", lw=0.8)
            ax[1].plot([m["crossover_hz"]], [m["phase_margin_deg"] - 180.0], "o", color=c, mfc="none")
        band = (a["f_hz"] > 0) & (a["f_hz"] <= max(a["f_hz"][a["keep"]].max() if a["keep"].any() else 1.0, 1.0))
        ax[2].semilogx(a["f_hz"][band], a["coherence"][band], "-", color=c, lw=0.8)
    if results:
        cmin = results[0]["analyses"][0].get("coherence_min")
        if cmin is not None:
            ax[2].axhline(cmin, color="k", ls="--", lw=0.8, label="threshold")
    ax[0].axhline(0.0, color="k", lw=0.8)
    ax[1].axhline(-180.0, color="k", lw=0.8)
    ax[0].set_ylabel("|L| [dB]")
    ax[1].set_ylabel("phase L [deg]")
    ax[2].set_ylabel("coherence [-]")
    ax[2].set_xlabel("frequency [Hz]")
    ax[2].set_ylim(0.0, 1.05)
    for x in ax:
        x.grid(True, which="both", alpha=0.3)
    ax[0].legend(fontsize=8)
    if ax[2].get_legend_handles_labels()[0]:
        ax[2].legend(fontsize=8)
    ax[0].set_title(f"{title}\nBode of L = -V/U (dots: coherent estimates, lines: smoothed; o: phase margin)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)


def plot_phase_plane(runs, path: Path, title: str) -> Path:
    """Speed error against acceleration per controller (thesis Fig. 6.9)."""
    plt = _plt()
    ctls = list(dict.fromkeys(r.controller for r in runs))
    fig, ax = plt.subplots(1, len(ctls), figsize=(6 * len(ctls), 5.5), squeeze=False)
    for j, ctl in enumerate(ctls):
        a = ax[0, j]
        for i, r in enumerate([r for r in runs if r.controller == ctl]):
            a.plot(r.error_mps, r.accel_mps2, "-", lw=0.8 if i else 1.4, color=f"C{i}",
                   label=f"start {r.initial_speed_kmh:.1f} km/h")
            a.plot(r.error_mps[:1], r.accel_mps2[:1], "o", color=f"C{i}", ms=4)
        a.plot([0.0], [0.0], "k+", ms=12, mew=2, label="set point")
        a.set_xlabel("speed error v - v_set [m/s]")
        a.set_ylabel("acceleration [m/s^2]")
        a.set_title(f"{ctl} controller")
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    # the initial transient is large: zoom on the settled part, same scale in every panel
    n = len(runs[0].t_s) // 3
    ex = np.concatenate([r.error_mps[n:] for r in runs])
    ea = np.concatenate([r.accel_mps2[n:] for r in runs])
    hx = max(np.max(np.abs(ex)) * 1.6, 0.1)
    ha = max(np.max(np.abs(ea)) * 1.6, 0.03)
    for a in ax[0]:
        a.set_xlim(-hx, hx)
        a.set_ylim(-ha, ha)
    fig.suptitle(f"{title}: phase plane of the vehicle speed (thesis Fig. 6.9)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)


def plot_limit_cycle(runs, path: Path, title: str, window_s: float = 60.0) -> Path:
    """Speed and valve current over the last `window_s` of the nominal runs (Fig. 6.3, 6.10)."""
    plt = _plt()
    nominal = {}
    for r in runs:
        nominal.setdefault(r.controller, r)
    fig, ax = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for i, (ctl, r) in enumerate(nominal.items()):
        sel = r.t_s >= r.t_s[-1] - window_s
        t = r.t_s[sel] - r.t_s[sel][0]
        ax[0].plot(t, r.speed_kmh[sel], color=f"C{i}", label=f"{ctl}")
        ax[1].plot(t, r.ip_A[sel], color=f"C{i}", label=f"{ctl}")
    r0 = next(iter(nominal.values()))
    ax[0].axhline(r0.set_kmh[-1], color="k", ls="--", lw=0.8, label="set speed")
    ax[0].set_ylabel("vehicle speed [km/h]")
    ax[1].set_ylabel("Ip [A]")
    ax[1].set_xlabel(f"time [s] (last {window_s:.0f} s of the run)")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    ax[0].set_title(f"{title}: Bremsomatic speed and valve current (thesis Fig. 6.3, 6.10)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)


def plot_margins(rows: Sequence[dict], path: Path, title: str) -> Path:
    """Phase margin and crossover frequency against excitation amplitude."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    by_ctl: dict = {}
    for row in rows:
        by_ctl.setdefault(row["controller"], []).append(row)
    for i, (ctl, rs) in enumerate(by_ctl.items()):
        rs = sorted(rs, key=lambda x: x["amplitude_A"])
        amp = [x["amplitude_A"] for x in rs]
        pm = [np.nan if x["phase_margin_deg"] is None else x["phase_margin_deg"] for x in rs]
        fc = [np.nan if x["crossover_hz"] is None else x["crossover_hz"] for x in rs]
        ax[0].semilogx(amp, pm, "o-", color=f"C{i}", label=ctl)
        ax[1].semilogx(amp, fc, "o-", color=f"C{i}", label=ctl)
    ax[0].set_ylabel("phase margin [deg]")
    ax[1].set_ylabel("gain crossover [Hz]")
    for a in ax:
        a.set_xlabel("excitation amplitude |w| [A]")
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)
