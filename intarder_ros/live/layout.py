"""The Foxglove layout (config/foxglove/intarder_bench.json): what it shows, and a picture of it from a bag.

`plot_panels(layout)` lists the Plot panels with their message paths
(`/signals/vehicle/state.speed_kmh` = topic, field); `draw(bag, png)` draws
those panels and the diagnostics panel from a recorded run with matplotlib,
from the same messages the live view would serve (channels.signals, 1 kHz
topics decimated), so doc/live.md shows what the app will show.
"""
from __future__ import annotations

import json
from pathlib import Path

from ..bags.reader import open_bag
from ..paths import config_dir
from . import channels as ch
from .server import DEFAULT_DECIMATE_HZ, ecu_cutback_degC

DIAG_LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def layout_path() -> Path:
    return config_dir() / "foxglove" / "intarder_bench.json"


def load(path: Path | None = None) -> dict:
    return json.loads(Path(path or layout_path()).read_text())


def split_path(value: str) -> tuple[str, str]:
    """`/signals/vehicle/state.speed_kmh` -> (`/signals/vehicle/state`, `speed_kmh`)."""
    topic, _, fieldname = value.partition(".")
    return topic, fieldname


def panel_order(layout: dict) -> list[str]:
    """Panel ids in the layout tree's order (left to right, top to bottom)."""
    def walk(node):
        if isinstance(node, str):
            return [node]
        return walk(node["first"]) + walk(node["second"])
    return walk(layout["layout"])


def plot_panels(layout: dict) -> list[tuple[str, str, list[tuple[str, str, str]]]]:
    """(panel id, title, [(topic, field, label)]) of each Plot panel, in layout order."""
    out = []
    for pid in panel_order(layout):
        if pid.startswith("Plot!"):
            cfg = layout["configById"][pid]
            out.append((pid, cfg.get("foxglovePanelTitle", pid),
                        [(*split_path(p["value"]), p.get("label", p["value"])) for p in cfg["paths"]]))
    return out


def served_series(bag_path, decimate_hz: float = DEFAULT_DECIMATE_HZ) -> dict[str, dict[str, list[float]]]:
    """channel topic -> field -> values, as the live view serves a bag (signals channels and the band)."""
    series: dict[str, dict[str, list[float]]] = {}
    band = dict(zip(ch.CUTBACK_FIELDS, ecu_cutback_degC()))
    with open_bag(bag_path) as bag:
        types = {c.topic: c.msgtype for c in bag.connections}
        wanted = [t for t in types if ch.has_signals(t)]
        decimators = {t: ch.Decimator(round(1e9 / decimate_hz)) for t in wanted if ch.is_fast(t)}
        for msg in bag.messages(wanted):
            stamp = ch.log_time_ns(msg.msgtype, msg.data, msg.timestamp_ns)
            if msg.topic in decimators and not decimators[msg.topic].keep(stamp):
                continue
            rows = [(ch.signals_topic(msg.topic), ch.signals(msg.topic, msg.msgtype, msg.data))]
            if msg.topic == "/cooling/state":
                rows.append((ch.CUTBACK_TOPIC, {ch.STAMP_FIELD: stamp * 1e-9, **band}))
            for topic, values in rows:
                cols = series.setdefault(topic, {})
                for k, v in values.items():
                    cols.setdefault(k, []).append(v)
    return series


def last_diagnostics(bag_path) -> list[tuple[str, str, str]]:
    """(name, level, message) of each node's newest /diagnostics status."""
    newest = {}
    with open_bag(bag_path) as bag:
        if "/diagnostics" not in bag.topics():
            return []
        for msg in bag.messages(["/diagnostics"]):
            for st in bag.decode(msg).status:
                newest[st.name] = (st.name, DIAG_LEVELS.get(int(st.level), str(st.level)), st.message)
    return [newest[k] for k in sorted(newest)]


def draw(bag_path, png: Path, layout: dict | None = None) -> Path:
    """The layout's panels from a recorded run, as one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    layout = layout or load()
    panels = plot_panels(layout)
    series = served_series(bag_path)
    t0 = min((min(c[ch.STAMP_FIELD]) for c in series.values() if c.get(ch.STAMP_FIELD)), default=0.0)
    fig, axes = plt.subplots(len(panels) + 1, 1, figsize=(10, 2.3 * (len(panels) + 1)),
                             gridspec_kw={"height_ratios": [3] * len(panels) + [2]})
    for ax, (_, title, paths) in zip(axes, panels):
        for topic, fieldname, label in paths:
            cols = series.get(topic, {})
            if fieldname in cols:
                t = [s - t0 for s in cols[ch.STAMP_FIELD]]
                dashed = topic == ch.CUTBACK_TOPIC or "limit" in fieldname
                ax.plot(t, cols[fieldname], "--" if dashed else "-", label=label, lw=1.2)
        ax.set_title(title, fontsize=9, loc="left")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
        ax.tick_params(labelsize=8)
    axes[-2].set_xlabel("time [s] (log time: the messages' ROS stamps)", fontsize=8)
    _draw_diagnostics(axes[-1], last_diagnostics(bag_path))
    name = Path(bag_path).resolve()
    fig.suptitle(f"live view layout {layout_path().name}: {name.parent.name}/{name.name}", fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=80)
    plt.close(fig)
    return Path(png)


def _draw_diagnostics(ax, rows) -> None:
    ax.axis("off")
    ax.set_title("node diagnostics (/diagnostics, newest per node)", fontsize=9, loc="left")
    colors = {"OK": "#2e7d32", "WARN": "#f9a825", "ERROR": "#c62828", "STALE": "#757575"}
    for i, (name, level, message) in enumerate(rows):
        y = 1.0 - (i + 1) / (len(rows) + 1)
        ax.text(0.0, y, level, color=colors.get(level, "black"), fontsize=8, weight="bold", transform=ax.transAxes)
        ax.text(0.08, y, f"{name}: {message}"[:110], fontsize=8, transform=ax.transAxes)
