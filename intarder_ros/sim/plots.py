"""The plots of a run, readable without the code: overview.png (thesis Fig. 6.1 layout, with the driver
and the gear) and retarder.png (Fig. 3.6/3.7 signals).

One code path for `intarder sim` and the node graph's harness (both through output.write_run). Every
axis holds one quantity with its unit in [..]; legends are words; traces that lie close differ in
style; the temperature cutback, the gear shifts and the R13 Type II-A window are marked when the run
has them; a line under the title says what ran (from summary.json's `engine` and `can`), when the plot
was written and from which commit of the package's checkout.
"""
from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..paths import source_commit
from .summary import DERATE_CUT, _intervals

CUTBACK_LABEL = "temperature cutback (ECU limit below full torque)"
BOOSTER_LABEL = "booster valve open"
R13_LABEL = "R13 Type II-A judged distance"
SHADE = {"cutback": ("tab:red", 0.10), "booster": ("tab:orange", 0.25), "r13": ("tab:green", 0.08)}


@dataclass(frozen=True)
class RunInfo:
    """What the plots say about the run: the title and the line under it."""

    title: str  # the scenario's name
    kind: str  # what ran: the in-process engine, the node graph in sim or real time, an ECU over CAN
    date: str  # when the plots were written [UTC]
    commit: str  # short commit of the package's checkout ("unknown" outside one), "+ changes" when dirty
    r13: Mapping | None = None  # summary.json's `r13` entry (its judged distance), if the scenario has one

    @property
    def subtitle(self) -> str:
        return f"{self.kind}  |  {self.date}  |  commit {self.commit}"


def run_kind(summary: Mapping) -> str:
    """What ran, in words, from what summary.json records (`engine`; `can.role` on a --can run)."""
    engine = str(summary.get("engine") or "")
    if engine == "in-process":
        return "in-process engine"
    if not engine.startswith("node graph"):
        return engine or "unknown run kind"
    kind = "node graph in " + ("sim time" if "sim time" in engine else "real time")
    role = (summary.get("can") or {}).get("role")
    if role == "plant":
        kind += ", the ECU over CAN (its own process or hardware)"
    elif role == "both":
        kind += ", the emulated ECU over CAN"
    return kind


def commit_text() -> str:
    c = source_commit()
    if c is None:
        return "unknown"
    return c["id"][:7] + (" + uncommitted changes" if c["dirty"] else "")


def run_info(summary: Mapping, title: str) -> RunInfo:
    return RunInfo(title=title, kind=run_kind(summary), date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                   commit=commit_text(), r13=summary.get("r13"))


def _has(sig: Mapping, name: str) -> bool:
    return name in sig and bool(np.isfinite(np.asarray(sig[name], dtype=float)).any())


def _spans(ax, t: np.ndarray, mask: np.ndarray, what: str, label: str | None) -> None:
    """Shade the time spans where `mask` holds; one legend entry (`label`) for all of them."""
    color, alpha = SHADE[what]
    for a, b in _intervals(mask):
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color=color, alpha=alpha, lw=0, label=label)
        label = None


def cutback_mask(sig: Mapping) -> np.ndarray:
    """The rows in which the temperature cutback acts (as summary.figures' cutback_first_s)."""
    return (np.asarray(sig["mode"]) > 0.5) & (np.asarray(sig["derate"]) < DERATE_CUT)


def r13_mask(sig: Mapping, r13: Mapping | None) -> np.ndarray | None:
    """The rows of the R13 judged distance (None: no R13 test, or not reached)."""
    if not r13 or "start_distance_m" not in r13 or not _has(sig, "distance"):
        return None
    s, a = np.asarray(sig["distance"]), r13["start_distance_m"]
    mask = (s >= a) & (s <= a + r13["distance_m"])
    return mask if mask.any() else None


def _mark_run(axes, sig: Mapping, info: RunInfo, legend_ax) -> None:
    """The cutback and the R13 window shaded on every panel; their legend entries on `legend_ax`."""
    t = np.asarray(sig["t"])
    cut = cutback_mask(sig)
    r13 = r13_mask(sig, info.r13)
    for ax in axes:
        _spans(ax, t, cut, "cutback", CUTBACK_LABEL if ax is legend_ax else None)
        if r13 is not None:
            _spans(ax, t, r13, "r13", R13_LABEL if ax is axes[0] else None)


def _finish(fig, axes, info: RunInfo) -> None:
    for a in axes:
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=7, borderaxespad=0.0)
    axes[-1].set_xlabel("time [s]")
    inch = 1.0 / fig.get_figheight()  # the title and the line under it: fixed sizes whatever the figure's height
    fig.suptitle(info.title, y=1.0 - 0.08 * inch, va="top")
    fig.text(0.5, 1.0 - 0.42 * inch, info.subtitle, ha="center", va="top", fontsize=8, gid="subtitle")
    fig.tight_layout(rect=(0, 0, 1, 1.0 - 0.62 * inch))


def _speed_panel(ax, sig: Mapping, info: RunInfo) -> None:
    t = sig["t"]
    ax.plot(t, sig["speed"], color="tab:blue", label="vehicle speed")
    if _has(sig, "driver_speed") and np.nanmax(sig["driver_speed"]) > 0:  # none on the dyno
        # often equal to the set speed: a wide pale band under the set speed's dashes
        ax.plot(t, sig["driver_speed"], color="0.6", lw=4.0, alpha=0.45, label="speed the driver wants (accelerator)")
    if _has(sig, "set_speed") and np.nanmax(sig["set_speed"]) > 0:
        ax.plot(t, np.where(sig["set_speed"] > 0, sig["set_speed"], np.nan), "--", color="tab:purple",
                label="Bremsomatic set speed")
    r13 = r13_mask(sig, info.r13)
    if r13 is not None:
        lo = info.r13["target_speed_kmh"] - info.r13["tolerance_kmh"]
        hi = info.r13["target_speed_kmh"] + info.r13["tolerance_kmh"]
        tt = np.where(r13, t, np.nan)
        ax.plot(tt, np.full_like(tt, hi), "-.", color="tab:green", lw=1, label="R13 target speed +- tolerance")
        ax.plot(tt, np.full_like(tt, lo), "-.", color="tab:green", lw=1)
    ax.set_ylabel("speed [km/h]")


def _grade_panel(ax, sig: Mapping) -> None:
    t, g = sig["t"], sig["grade"]
    ax.plot(t, g, color="tab:brown", label="road grade (+ uphill, - downhill)")
    if np.any(g < 0):
        ax.fill_between(t, g, 0.0, where=g < 0, color="tab:brown", alpha=0.2, lw=0, label="descent")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("grade, + uphill [%]")


def _driver_panel(ax, sig: Mapping) -> None:
    t = sig["t"]
    ax.step(t, sig["lever"], where="post", color="tab:red", lw=1.8, label="retarder lever stage (0, 33, 66, 100)")
    if _has(sig, "accelerator"):
        ax.plot(t, 100.0 * sig["accelerator"], color="tab:green", label="accelerator pedal")
    if _has(sig, "service_brake"):
        ax.plot(t, 100.0 * sig["service_brake"], "--", color="k", label="service brake pedal")
    ax.set_ylim(-5, 108)
    ax.set_ylabel("driver input [%]")


def shifts(sig: Mapping) -> list[tuple[int, float, float]]:
    """(row the shift starts, gear before, gear after) of each gear shift (the gear is 0 while shifting)."""
    g = np.nan_to_num(np.asarray(sig["gear"], dtype=float))
    out = []
    for a, b in _intervals(g == 0):
        if a > 0 and b < len(g) and g[a - 1] != g[b]:
            out.append((a, float(g[a - 1]), float(g[b])))
    return out


def _gear_panel(ax, sig: Mapping) -> None:
    t = np.asarray(sig["t"])
    g = np.asarray(sig["gear"], dtype=float)
    ax.step(t, np.where(g > 0, g, np.nan), where="post", color="tab:gray", label="gear engaged (gap: shifting)")
    for marker, down, label in (("v", True, "downshift"), ("^", False, "upshift")):
        pts = [(t[a], g0) for a, g0, g1 in shifts(sig) if (g1 < g0) == down]
        if pts:
            ax.plot(*zip(*pts), marker, ls="none", color="tab:blue" if down else "tab:orange", label=label)
    engaged = g[g > 0]
    if engaged.size:  # whole gears, also when the run keeps one
        lo, hi = int(engaged.min()), int(engaged.max())
        ax.set_ylim(lo - 0.6, hi + 0.6)
        ax.set_yticks(range(lo, hi + 1, max(1, (hi - lo) // 6 + 1)))
    ax.set_ylabel("gear [-]")


def _valve_panel(ax, sig: Mapping) -> None:
    t = np.asarray(sig["t"])
    ax.plot(t, sig["ip"], color="tab:blue", label="current to the proportional valve")
    if _has(sig, "ib"):
        _spans(ax, t, np.asarray(sig["ib"]) > 0.5, "booster", BOOSTER_LABEL)
    ax.set_ylabel("valve current [A]")


def _torque_panel(ax, sig: Mapping) -> None:
    t = sig["t"]
    ax.plot(t, sig["torque_ds"], color="tab:blue", label="retarder torque at the driveshaft")
    ax.plot(t, sig["torque_limit"], "--", color="tab:red", label="ECU torque limit (power, temperature)")
    if _has(sig, "engine_brake_torque") and np.nanmax(sig["engine_brake_torque"]) > 0:
        ax.plot(t, sig["engine_brake_torque"], "-.", color="tab:purple", label="engine brake torque at the crankshaft")
    ax.set_ylabel("torque [Nm]")


def _temperature_panel(ax, sig: Mapping) -> None:
    t = sig["t"]
    ax.plot(t, sig["retarder_outlet_temp"], color="tab:red", label="coolant out of the retarder")
    # engine outlet and retarder inlet lie on top of each other: a wide pale band under a thin dashed line
    ax.plot(t, sig["engine_outlet_temp"], color="tab:green", lw=4.0, alpha=0.4, label="coolant out of the engine")
    ax.plot(t, sig["retarder_inlet_temp"], "--", color="k", lw=1.1, label="coolant into the retarder")
    ax.plot(t, sig["radiator_temp"], "-.", color="tab:blue", label="coolant out of the radiator")
    ax.set_ylabel("temperature [degC]")


def overview_figure(sig: Mapping[str, np.ndarray], info: RunInfo):
    """Speed, grade, driver, gear, valve current, torque, coolant temperatures against time."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 17))
    axes = fig.subplots(7, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2, 2, 1.6, 2, 3, 3]})
    _speed_panel(axes[0], sig, info)
    _grade_panel(axes[1], sig)
    _driver_panel(axes[2], sig)
    _gear_panel(axes[3], sig)
    _valve_panel(axes[4], sig)
    _torque_panel(axes[5], sig)
    _temperature_panel(axes[6], sig)
    _mark_run(axes, sig, info, legend_ax=axes[5])
    _finish(fig, axes, info)
    return fig


def retarder_figure(sig: Mapping[str, np.ndarray], info: RunInfo):
    """Retarder internals: torque, pressures, fill, valve current (thesis Fig. 3.6/3.7 signals)."""
    from matplotlib.figure import Figure

    t = np.asarray(sig["t"])
    fig = Figure(figsize=(13, 10))
    ax = fig.subplots(4, 1, sharex=True)
    ax[0].plot(t, sig["torque_ds"], color="tab:blue", label="retarder torque at the driveshaft")
    ax[0].plot(t, sig["torque_cmd"], "--", color="k", label="torque the ECU intends")
    ax[0].plot(t, sig["torque_limit"], ":", color="tab:red", label="ECU torque limit (power, temperature)")
    ax[0].set_ylabel("torque [Nm]")
    ax[1].plot(t, sig["steering_pressure"], color="tab:purple", label="steering pressure (after the valve)")
    ax[1].plot(t, sig["outlet_pressure"], "--", color="tab:olive", label="retarder outlet pressure")
    ax[1].set_ylabel("pressure [bar]")
    ax[2].plot(t, 100.0 * np.asarray(sig["fill"]), color="tab:cyan", label="oil fill of the working chamber")
    ax[2].set_ylabel("fill [%]")
    _valve_panel(ax[3], sig)
    _mark_run(ax, sig, info, legend_ax=ax[0])
    _finish(fig, ax, replace(info, title=info.title + ": retarder internals"))
    return fig


def plot_run(sig: Mapping[str, np.ndarray], out_dir: Path, info: RunInfo) -> list[Path]:
    """overview.png and retarder.png of a run into `out_dir`."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    for name, build in (("overview.png", overview_figure), ("retarder.png", retarder_figure)):
        build(sig, info).savefig(out_dir / name, dpi=90, bbox_inches="tight")  # the legends right of the axes
        files.append(out_dir / name)
    return files
