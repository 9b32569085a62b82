"""`intarder bag plot`: one PNG per topic, one panel per signal, time axis in s."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from intarder_ros.bags.export import Table, topic_filename, write_per_topic

MAX_PANELS = 12  # per figure; a topic with more signals gets several PNGs
MAX_POINTS = 20_000  # per line; longer signals are decimated (every k-th sample)


def plotted_columns(table: Table) -> list[int]:
    """Columns worth a panel: not time or stamps, not all NaN, not constantly zero."""
    keep = []
    for i, name in enumerate(table.columns):
        if name == "time" or name.endswith("stamp"):
            continue
        values = table.data[:, i]
        finite = values[np.isfinite(values)]
        if finite.size and np.any(finite != 0.0):
            keep.append(i)
    return keep


def plot_table(table: Table, out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = plotted_columns(table)
    if not columns or table.data.shape[0] == 0:
        return []
    step = max(1, table.data.shape[0] // MAX_POINTS)
    time = table.data[::step, 0]
    written = []
    for part, start in enumerate(range(0, len(columns), MAX_PANELS)):
        group = columns[start:start + MAX_PANELS]
        fig, axes = plt.subplots(len(group), 1, sharex=True, squeeze=False, figsize=(9, 1.6 + 1.5 * len(group)))
        for ax, i in zip(axes[:, 0], group):
            ax.plot(time, table.data[::step, i], lw=0.8)
            ax.set_ylabel(table.labels[i], rotation=0, ha="right", va="center", fontsize=8)
            ax.grid(True, alpha=0.3)
        axes[-1, 0].set_xlabel("time [s]")
        fig.suptitle(f"{table.topic} ({table.msgtype})", fontsize=10)
        fig.tight_layout()
        suffix = ".png" if part == 0 else f"_{part + 1}.png"
        path = out_dir / topic_filename(table.topic, suffix)
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


def plot_bag(bag_path: str | Path, out_dir: str | Path, topics: Sequence[str] | None = None) -> list[Path]:
    """Write the PNGs into out_dir; returns the files written."""
    return write_per_topic(bag_path, out_dir, topics, plot_table, "plots")
