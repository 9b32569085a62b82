"""What a user looks at after a sweep: summary.json, plots, sensitivity indices.

Everything here is drawn from the table alone (store.read_rows) and the spec
kept in the folder, so `intarder sweep report DIR` redraws it at any time,
also of an unfinished sweep.
- grid, one axis with several values: lines (one panel per output);
- grid, two axes: a heat map per output (xarray + matplotlib), the values
  written in the cells; a third axis becomes the columns of a facet grid;
- zip / lhs: each output against each axis (scatter);
- sobol / morris: SALib indices with their confidence intervals
  (sensitivity.json, sensitivity_<output>.png).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .evaluate import STATUS_OK
from .spec import SweepError
from .store import META, read_rows

LABELS = {
    "vehicle.mass_kg": "vehicle mass [kg]", "ambient.temperature_degC": "ambient [degC]",
    "initial.coolant_temperature_degC": "initial coolant [degC]", "steepest_grade_held_pct": "steepest descent held [%]",
    "cutback_first_s": "first cutback [s]", "full_torque_first_s": "full-torque time, 1st braking [s]",
    "full_torque_second_s": "full-torque time, 2nd braking [s]", "max_speed_kmh": "max speed [km/h]",
    "max_retarder_outlet_temp_degC": "max retarder outlet [degC]",
}


def label(key: str) -> str:
    """Axis label: a known key's words, or a parameter's name with its unit from the dataclass."""
    if key in LABELS:
        return LABELS[key]
    if key.startswith("params."):
        from .cases import param_index, resolve_param

        try:
            section, name = resolve_param(key, key)
        except SweepError:
            return key
        unit = next(f.metadata["unit"] for s, f in param_index()[name] if s == section)
        return f"{name} [{unit}]"
    return key


def load_spec(folder: Path):
    from . import spec as spec_mod

    meta_path = Path(folder) / META
    if not meta_path.exists():
        raise SweepError(f"{folder}: not a sweep folder (no {META})")
    meta = json.loads(meta_path.read_text())
    raw = dict(meta["spec"])
    if meta.get("base") and Path(meta["base"]).exists():  # the base as resolved when the sweep ran
        raw["base"] = meta["base"]
    return spec_mod.parse(raw, meta.get("source", "<sweep>"))


def _value(row, out, fill):
    v = row.get(out) if row and row.get("status") == STATUS_OK else None
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return fill.get(out, math.nan)
    return v


def sensitivity(spec, rows: list[dict]) -> dict:
    """SALib indices per output (Sobol S1/ST or Morris mu*/sigma) with confidence intervals."""
    from .cases import build_cases, salib_problem

    by_key = {r["case"]: r for r in rows}
    cases = build_cases(spec)  # design order: what SALib's analysis expects
    points = [c.inputs for c in cases]
    keys = [c.key for c in cases]
    problem = salib_problem(spec)
    out = {}
    for o in spec.outputs:
        y = np.array([_value(by_key.get(k), o, spec.fill_missing) for k in keys], dtype=float)
        missing = int(np.count_nonzero(~np.isfinite(y)))
        if missing:
            out[o] = {"skipped": f"{missing} of {len(y)} case(s) have no value (not run, failed, or "
                                 f"undefined; set fill_missing.{o} to analyse anyway)"}
            continue
        if np.ptp(y) == 0.0:
            out[o] = {"skipped": "the output does not vary over the design"}
            continue
        if spec.design == "sobol":
            from SALib.analyze import sobol

            res = sobol.analyze(problem, y, calc_second_order=spec.second_order, seed=spec.seed)
            out[o] = {k: [float(x) for x in res[k]] for k in ("S1", "S1_conf", "ST", "ST_conf")}
        else:
            from SALib.analyze import morris

            x = np.array([[p[a.key] for a in spec.axes] for p in points])
            res = morris.analyze(problem, x, y, num_levels=spec.levels, seed=spec.seed)
            out[o] = {k: [float(v) for v in res[k]] for k in ("mu_star", "mu_star_conf", "sigma")}
        out[o]["names"] = problem["names"]
        out[o]["n_cases"] = len(y)
    return out


def _plot_sensitivity(folder: Path, spec, sens: dict) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for o, s in sens.items():
        if "skipped" in s:
            continue
        names = [n.replace("params.", "") for n in s["names"]]
        x = np.arange(len(names))
        fig, ax = plt.subplots(figsize=(7.5, 4.0))
        if "S1" in s:
            ax.bar(x - 0.2, s["S1"], 0.4, yerr=s["S1_conf"], capsize=3, label="first order S1")
            ax.bar(x + 0.2, s["ST"], 0.4, yerr=s["ST_conf"], capsize=3, label="total ST")
            ax.set_ylabel("Sobol index (95 % CI)")
        else:
            ax.bar(x, s["mu_star"], 0.5, yerr=s["mu_star_conf"], capsize=3, label="mu*")
            ax.set_ylabel(f"Morris mu* [{label(o)}]")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xticks(x, names, rotation=25, ha="right", fontsize=8)
        ax.set_title(f"{spec.name}: sensitivity of {label(o)} ({s['n_cases']} runs)", fontsize=10)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = folder / f"sensitivity_{o}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)
    return files


def _plot_grid(folder: Path, spec, rows: list[dict]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    ok = [r for r in rows if r["status"] == STATUS_OK]
    if not ok:
        return []
    dims = [a.key for a in spec.axes if len(a.values) > 1]
    if not dims or len(dims) > 3:
        return []
    df = pd.DataFrame(ok)
    files = []
    if len(dims) == 1:
        fig, axs = plt.subplots(len(spec.outputs), 1, figsize=(6.5, 2.4 * len(spec.outputs)), squeeze=False)
        d = df.sort_values(dims[0])
        for ax, o in zip(axs[:, 0], spec.outputs):
            ax.plot(d[dims[0]], d[o], "o-")
            ax.set_ylabel(label(o), fontsize=8)
            ax.grid(alpha=0.3)
        axs[-1, 0].set_xlabel(label(dims[0]))
        fig.suptitle(spec.name, fontsize=10)
        fig.tight_layout()
        path = folder / "lines.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return [path]
    sizes = {k: df[k].nunique() for k in dims}
    facet = min(dims, key=lambda k: sizes[k]) if len(dims) == 3 else None
    x, y = [k for k in dims if k != facet][:2]
    for o in spec.outputs:
        da = df.set_index(dims)[o].groupby(level=dims).last().to_xarray()
        da.name = label(o)
        panels = list(da[facet].values) if facet else [None]
        fig, axs = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.0), squeeze=False)
        vmin, vmax = float(np.nanmin(da.values)), float(np.nanmax(da.values))
        for ax, pv in zip(axs[0], panels):
            sub = da.sel({facet: pv}) if facet else da
            sub = sub.transpose(y, x)
            sub.plot.pcolormesh(ax=ax, x=x, y=y, vmin=vmin, vmax=vmax, cmap="viridis",
                                add_colorbar=ax is axs[0][-1], cbar_kwargs={"label": label(o)} if ax is axs[0][-1] else None)
            for i, yv in enumerate(sub[y].values):
                for j, xv in enumerate(sub[x].values):
                    v = sub.values[i, j]
                    if np.isfinite(v):
                        light = vmax > vmin and (v - vmin) / (vmax - vmin) > 0.6
                        ax.text(xv, yv, f"{v:.3g}", ha="center", va="center", fontsize=7,
                                color="k" if light else "w")
            ax.set_xlabel(label(x))
            ax.set_ylabel(label(y))
            ax.set_title(f"{label(facet)} = {pv:g}" if facet else spec.name, fontsize=9)
        fig.tight_layout()
        path = folder / f"map_{o}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)
    return files


def _plot_scatter(folder: Path, spec, rows: list[dict]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == STATUS_OK]
    if not ok:
        return []
    fig, axs = plt.subplots(len(spec.outputs), len(spec.axes), squeeze=False,
                            figsize=(3.0 * len(spec.axes), 2.4 * len(spec.outputs)))
    for i, o in enumerate(spec.outputs):
        for j, a in enumerate(spec.axes):
            ax = axs[i, j]
            ax.plot([r[a.key] for r in ok], [np.nan if r[o] is None else r[o] for r in ok], ".", ms=4)
            if i == len(spec.outputs) - 1:
                ax.set_xlabel(label(a.key), fontsize=7)
            if j == 0:
                ax.set_ylabel(label(o), fontsize=7)
            ax.tick_params(labelsize=6)
    fig.suptitle(spec.name, fontsize=10)
    fig.tight_layout()
    path = folder / "scatter.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def write_report(folder: Path, figures: dict | None = None) -> list[Path]:
    """summary.json and the plots of a sweep folder, from its table."""
    folder = Path(folder)
    spec = load_spec(folder)
    rows = read_rows(folder)
    summary_path = folder / "summary.json"
    old = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    run = figures if figures is not None else old.get("run", {})
    ok = [r for r in rows if r["status"] == STATUS_OK]
    stats = {}
    for o in spec.outputs:
        vals = [r[o] for r in ok if r[o] is not None and math.isfinite(r[o])]
        stats[o] = {"n": len(vals), "min": min(vals) if vals else None, "max": max(vals) if vals else None,
                    "mean": float(np.mean(vals)) if vals else None}
    failures = [{"index": r["index"], "case": r["case"],
                 "inputs": {a.key: r[a.key] for a in spec.axes}, "error": r["error"]}
                for r in rows if r["status"] != STATUS_OK]
    summary = {"sweep": spec.name, "description": spec.description, "design": spec.design,
               "rows": len(rows), "ok": len(ok), "failed": len(failures), "outputs": stats,
               "failures": failures[:50], "run": run}
    files: list[Path] = []
    if spec.design == "grid":
        files += _plot_grid(folder, spec, rows)
    elif spec.design in ("zip", "lhs"):
        files += _plot_scatter(folder, spec, rows)
    else:
        sens = sensitivity(spec, rows)
        summary["sensitivity"] = sens
        (folder / "sensitivity.json").write_text(json.dumps(sens, indent=2) + "\n")
        files.append(folder / "sensitivity.json")
        files += _plot_sensitivity(folder, spec, sens)
    summary_path.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return [summary_path, folder / "results.parquet", folder / "results.csv"] + files


def text_summary(folder: Path) -> str:
    s = json.loads((Path(folder) / "summary.json").read_text())
    run = s.get("run") or {}
    lines = [f"{s['sweep']}: {s['rows']} case(s) in the table, {s['ok']} ok, {s['failed']} failed"]
    if run:
        rate = run.get("sim_s_per_wall_s")
        lines[0] += (f"; this run: {run.get('ran', 0)} ran, {run.get('skipped_done', 0)} already done, "
                     f"{run.get('wall_s', 0):.1f} s wall" + (f", {rate:.0f} simulated s per wall s" if rate else ""))
    for o, st in s["outputs"].items():
        if st["n"]:
            lines.append(f"  {o}: {st['min']:.4g} .. {st['max']:.4g} (mean {st['mean']:.4g}, n {st['n']})")
    for f in s["failures"][:5]:
        lines.append(f"  FAILED case {f['index']} {f['inputs']}: {f['error']}")
    for o, v in (s.get("sensitivity") or {}).items():
        if "ST" in v:
            top = sorted(zip(v["names"], v["ST"], v["ST_conf"]), key=lambda t: -t[1])[:3]
            lines.append(f"  {o}: largest total Sobol indices " +
                         ", ".join(f"{n} {st:.2f} +- {c:.2f}" for n, st, c in top))
        elif "mu_star" in v:
            top = sorted(zip(v["names"], v["mu_star"]), key=lambda t: -t[1])[:3]
            lines.append(f"  {o}: largest Morris mu* " + ", ".join(f"{n} {m:.3g}" for n, m in top))
        else:
            lines.append(f"  {o}: sensitivity skipped: {v.get('skipped')}")
    return "\n".join(lines)
