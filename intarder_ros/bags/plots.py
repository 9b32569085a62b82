"""`intarder bag plot`: one PNG per topic, one panel per signal, time axis in s; a CAN topic (/can/tx,
/can/rx) as its frames per message ID: frames per second and the interval between frames, over time."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from intarder_ros.bags.can_frames import CAN_FRAME_TYPE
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


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_frames(table: Table, out_dir: Path) -> list[Path]:
    """A can_msgs/msg/Frame topic: per message ID, frames per second (1 s bins) and the interval from each
    frame to the next [ms], over time; one PNG, a line (colour, dash) per ID sent more than once, the IDs
    seen once (address claims, requests) as crosses."""
    if table.data.shape[0] == 0:
        return []
    plt = _pyplot()
    t, ids = table.column("time"), table.column("id").astype(np.int64)
    fig, (ax_rate, ax_gap) = plt.subplots(2, 1, sharex=True, figsize=(11, 7))
    edges = np.arange(0.0, float(t.max()) + 1.0 + 1e-9, 1.0)
    unique, counts = np.unique(ids, return_counts=True)
    colours = plt.get_cmap("tab20").colors
    for k, can_id in enumerate(unique[counts > 1]):
        mine = t[ids == can_id]
        style = dict(color=colours[k % len(colours)], ls=("-", "--", ":")[k // len(colours) % 3])
        per_s, _ = np.histogram(mine, bins=edges)
        ax_rate.step(edges[:-1], per_s, where="post", lw=0.9, label=f"0x{int(can_id):X}", **style)
        ax_gap.plot(mine[1:], np.diff(mine) * 1e3, ".", ms=2, color=style["color"])
    once = np.isin(ids, unique[counts == 1])
    if once.any():
        ax_rate.plot(t[once], np.ones(int(once.sum())), "kx", ms=4, label=f"{int(once.sum())} IDs once")
    ax_rate.set_ylabel("frames per s")
    ax_gap.set_ylabel("interval to the\nprevious frame [ms]")
    ax_gap.set_yscale("log")
    ax_gap.set_xlabel("time [s]")
    for ax in (ax_rate, ax_gap):
        ax.grid(True, alpha=0.3)
    ax_rate.legend(title="CAN ID", fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle(f"{table.topic} ({table.msgtype}): {ids.size} frames, {unique.size} IDs", fontsize=10)
    fig.subplots_adjust(left=0.08, right=0.84, top=0.93, bottom=0.08, hspace=0.08)
    path = out_dir / topic_filename(table.topic, ".png")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return [path]


def plot_table(table: Table, out_dir: Path) -> list[Path]:
    if table.msgtype == CAN_FRAME_TYPE:
        return plot_frames(table, out_dir)
    plt = _pyplot()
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
