"""What a user looks at after a sweep: summary.json, plots, sensitivity indices.

Everything here is drawn from the table alone (store.read_rows) and the spec
kept in the folder, so `intarder sweep report DIR` redraws it at any time,
also of an unfinished sweep.
- grid, one axis with several values: lines (one panel per output);
- grid, two axes: a heat map per output (matplotlib; text and boolean axes too), the values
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

from .errors import SweepError
from .evaluate import CENSORED_SUFFIX, STATUS_OK
from .store import META, read_rows

LABELS = {
    "vehicle.mass_kg": "vehicle mass [kg]", "ambient.temperature_degC": "ambient [degC]",
    "initial.coolant_temperature_degC": "initial coolant [degC]", "steepest_grade_held_pct": "steepest descent held [%]",
    "cutback_first_s": "first cutback [s]", "full_torque_first_s": "full-torque time, 1st braking [s]",
    "full_torque_second_s": "full-torque time, 2nd braking [s]", "max_speed_kmh": "max speed [km/h]",
    "max_retarder_outlet_temp_degC": "max retarder outlet [degC]",
}

# why an output can have no value (a blank cell of a map), in words for the legend
NO_VALUE_REASONS = {
    "cutback_first_s": "no cutback before the run ended",
    "full_torque_first_s": "no lever braking in the run", "full_torque_second_s": "no second lever braking in the run",
    "speed_oscillation_pp_kmh": "no Bremsomatic span long enough", "speed_oscillation_period_s": "no Bremsomatic "
    "span long enough, or fewer than two oscillations",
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
    """The spec kept in a sweep folder (SweepError, one line, if DIR is not one or cannot be read)."""
    from . import spec as spec_mod

    meta_path = Path(folder) / META
    if not Path(folder).is_dir():
        raise SweepError(f"{folder}: no such folder")
    if not meta_path.exists():
        raise SweepError(f"{folder}: not a sweep folder (no {META})")
    try:
        meta = json.loads(meta_path.read_text())
        raw = dict(meta["spec"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SweepError(f"{meta_path}: cannot read the sweep's spec ({exc})") from None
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
        cens = censored_mask([by_key.get(k) or {} for k in keys], o)
        if cens.any():  # analysed as values, but they are only lower bounds
            out[o]["censored_cases"] = int(cens.sum())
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
        files.append(_save(fig, folder / f"sensitivity_{o}.png"))
    return files


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _levels(spec, key: str) -> list:
    """An axis's values as the table holds them (numbers as floats, anything else as text), in spec order."""
    from .store import cell_text

    axis = next(a for a in spec.axes if a.key == key)
    if all(_is_number(v) for v in axis.values):
        return [float(v) for v in axis.values]
    return [cell_text(v) for v in axis.values]


def fmt(v) -> str:
    """An axis or output value for a label or a line of text."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.6g}" if _is_number(v) else str(v)


def _column(rows: list[dict], key: str) -> np.ndarray:
    return np.array([np.nan if r.get(key) is None else float(r[key]) for r in rows], dtype=float)


def _positions(rows: list[dict], levels: list, key: str) -> np.ndarray:
    """Each row's index among the axis's levels (a heat map's cells are evenly spaced, whatever the values)."""
    where = {v: i for i, v in enumerate(levels)}
    return np.array([where.get(r[key], -1) for r in rows])


def _no_values(ax, o) -> None:
    ax.text(0.5, 0.5, f"{label(o)}: no value in any case", ha="center", va="center", transform=ax.transAxes,
            fontsize=8)


def censored_mask(rows: list[dict], o: str) -> np.ndarray:
    """The rows whose value of `o` is censored (a lower bound: the run or the braking ended first)."""
    return np.array([bool(r.get(o + CENSORED_SUFFIX)) for r in rows], dtype=bool)


def _points(ax, x, y, censored: np.ndarray, marker: str, legend: bool = True) -> None:
    """Values as filled markers; censored ones hollow, marked as lower bounds in the legend."""
    ax.plot(x[~censored], y[~censored], marker, ls="none", color="tab:blue", ms=4 if marker == "." else 6)
    if censored.any():
        ax.plot(x[censored], y[censored], "^", ls="none", mfc="none", color="tab:red", ms=6,
                label="censored (the run or the braking ended first): a lower bound")
        if legend:
            ax.legend(fontsize=6, loc="best")


def _plot_lines(folder: Path, spec, ok: list[dict], dim: str) -> Path:
    import matplotlib.pyplot as plt

    levels = _levels(spec, dim)
    numeric = all(_is_number(v) for v in levels)
    x = _column(ok, dim) if numeric else _positions(ok, levels, dim).astype(float)
    order = np.argsort(x, kind="stable")
    fig, axs = plt.subplots(len(spec.outputs), 1, figsize=(6.5, 2.4 * len(spec.outputs)), squeeze=False)
    for ax, o in zip(axs[:, 0], spec.outputs):
        y = _column(ok, o)
        if np.isfinite(y).any():
            ax.plot(x[order], y[order], "-", color="tab:blue")
            _points(ax, x, y, censored_mask(ok, o), "o")
        else:
            _no_values(ax, o)
        ax.set_ylabel(label(o), fontsize=8)
        ax.grid(alpha=0.3)
        if not numeric:
            ax.set_xticks(range(len(levels)), [fmt(v) for v in levels])
    axs[-1, 0].set_xlabel(label(dim))
    fig.suptitle(spec.name, fontsize=10)
    return _save(fig, folder / "lines.png")


# a map cell's state: a value; censored (a lower bound: the run or the braking ended first); no value in an ok
# case; the case failed; the case is not in the table (an unfinished sweep)
VALUE, CENSORED, NO_VALUE, FAILED, NOT_RUN = "value", "censored", "no value", "failed", "not run"


def _cells(rows: list[dict], o: str, pos, shape) -> tuple[np.ndarray, np.ndarray]:
    """The value and the state of each cell of output `o`; pos: each row's (panel, y, x) index."""
    grid, state = np.full(shape, np.nan), np.full(shape, NOT_RUN, dtype=object)
    for r, (p, i, j) in zip(rows, pos):
        if min(p, i, j) < 0:
            continue
        v = r.get(o)
        if r["status"] != STATUS_OK:
            state[p, i, j] = FAILED
        elif v is None or not math.isfinite(v):
            state[p, i, j] = NO_VALUE
        else:
            grid[p, i, j] = v
            state[p, i, j] = CENSORED if r.get(o + CENSORED_SUFFIX) else VALUE
    return grid, state


def _cell_mark(ax, i: int, j: int, v: float, state: str, light: bool) -> None:
    from matplotlib.patches import Rectangle

    ink = "k" if light else "w"
    if state == VALUE:
        ax.text(j, i, f"{v:.3g}", ha="center", va="center", fontsize=7, color=ink)
    elif state == CENSORED:
        ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="///", edgecolor="0.6", lw=0))
        ax.text(j, i, f"\u2265 {v:.3g}", ha="center", va="center", fontsize=7, color=ink, gid="censored",
                bbox={"facecolor": "w", "lw": 0, "pad": 1})
    elif state in (FAILED, NOT_RUN):
        ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="0.85", lw=0))
        ax.text(j, i, state, ha="center", va="center", fontsize=7, color="0.3", gid=state)


def _heat_panel(ax, grid: np.ndarray, state: np.ndarray, xl: list, yl: list, vmin: float, vmax: float):
    real = np.where(state == VALUE, grid, np.nan)  # a censored value is no colour of the scale: it is not a value
    mesh = ax.pcolormesh(np.arange(len(xl) + 1) - 0.5, np.arange(len(yl) + 1) - 0.5, np.ma.masked_invalid(real),
                         vmin=vmin, vmax=vmax, cmap="viridis")
    for i in range(len(yl)):
        for j in range(len(xl)):
            v = grid[i, j]
            light = state[i, j] != VALUE or (vmax > vmin and (v - vmin) / (vmax - vmin) > 0.6)
            _cell_mark(ax, i, j, v, state[i, j], light)
    ax.set_xticks(range(len(xl)), [fmt(v) for v in xl], fontsize=7)
    ax.set_yticks(range(len(yl)), [fmt(v) for v in yl], fontsize=7)
    return mesh


def _map_legend(ax, o: str, state: np.ndarray, reasons: set) -> int:
    """The legend of the cells that are not plain values (below `ax`); returns its number of entries."""
    from matplotlib.patches import Patch

    found, handles = set(state.ravel()), []
    if CENSORED in found:
        why = " or ".join(f"the {r}" for r in sorted(reasons)) or "the run ended"
        handles.append(Patch(facecolor="none", edgecolor="0.6", hatch="///", label=(
            f"\u2265 x, hatched: censored, {why} at full torque\nbefore any cutback: x is only a lower bound")))
    if NO_VALUE in found:
        handles.append(Patch(facecolor="w", edgecolor="0.5", label=(
            f"blank: the case has no value ({NO_VALUE_REASONS.get(o, 'its summary has none')})")))
    if FAILED in found:
        handles.append(Patch(facecolor="0.85", label="failed: the case failed (summary.json: failures)"))
    if NOT_RUN in found:
        handles.append(Patch(facecolor="0.85", label="not run: the case is not in the table yet (--resume)"))
    if handles:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.16), fontsize=7, frameon=False)
    return len(handles)


def _map_figure(spec, o: str, grid, state, reasons: set, axes_info):
    """One output's heat map (a panel per facet value) with its legend of censored and empty cells."""
    import matplotlib.pyplot as plt

    x, y, facet, levels, panels = axes_info
    finite = grid[state == VALUE]
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    extra = len({s for s in state.ravel()} - {VALUE})
    fig, axs = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.0 + 0.3 * extra), squeeze=False)
    for k, (ax, pv) in enumerate(zip(axs[0], panels)):
        mesh = _heat_panel(ax, grid[k], state[k], levels[x], levels[y], vmin, vmax)
        if not finite.size:
            _no_values(ax, o)
        ax.set_xlabel(label(x))
        ax.set_ylabel(label(y))
        ax.set_title(f"{label(facet)} = {fmt(pv)}" if facet else spec.name, fontsize=9)
    _map_legend(axs[0][0], o, state, reasons)
    fig.colorbar(mesh, ax=axs[0][-1], label=label(o))
    return fig


def _plot_maps(folder: Path, spec, rows: list[dict], dims: list[str]) -> list[Path]:
    """A heat map per output over two axes (a third: side-by-side panels). A censored value (the run ended
    first) is hatched and written as a lower bound; an empty cell says why in the legend."""
    levels = {k: _levels(spec, k) for k in dims}
    facet = min(dims, key=lambda k: len(levels[k])) if len(dims) == 3 else None
    x, y = [k for k in dims if k != facet][:2]
    ip = _positions(rows, levels[facet], facet) if facet else np.zeros(len(rows), dtype=int)
    pos = list(zip(ip, _positions(rows, levels[y], y), _positions(rows, levels[x], x)))
    panels = levels[facet] if facet else [None]
    files = []
    for o in spec.outputs:
        grid, state = _cells(rows, o, pos, (len(panels), len(levels[y]), len(levels[x])))
        reasons = {r.get(o + CENSORED_SUFFIX) for r in rows if r.get(o + CENSORED_SUFFIX)}
        fig = _map_figure(spec, o, grid, state, reasons, (x, y, facet, levels, panels))
        files.append(_save(fig, folder / f"map_{o}.png"))
    return files


def _plot_grid(folder: Path, spec, rows: list[dict]) -> list[Path]:
    """One varying axis: lines.png; two or three: a heat map per output. Text and boolean axes too."""
    import matplotlib

    matplotlib.use("Agg")
    ok = [r for r in rows if r["status"] == STATUS_OK]
    dims = [a.key for a in spec.axes if len(a.values) > 1]
    if not ok or not dims or len(dims) > 3:
        return []
    if len(dims) == 1:
        return [_plot_lines(folder, spec, ok, dims[0])]
    return _plot_maps(folder, spec, rows, dims)


def _plot_scatter(folder: Path, spec, rows: list[dict]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == STATUS_OK]
    if not ok:
        return []
    fig, axs = plt.subplots(len(spec.outputs), len(spec.axes), squeeze=False,
                            figsize=(3.0 * len(spec.axes), 2.4 * len(spec.outputs)))
    for j, a in enumerate(spec.axes):
        levels = _levels(spec, a.key) if spec.design == "zip" else []
        numeric = all(_is_number(v) for v in levels)
        x = _column(ok, a.key) if numeric else _positions(ok, list(dict.fromkeys(levels)), a.key).astype(float)
        for i, o in enumerate(spec.outputs):
            ax = axs[i, j]
            y = _column(ok, o)
            if np.isfinite(y).any():
                _points(ax, x, y, censored_mask(ok, o), ".", legend=i == 0 and j == 0)
            else:
                _no_values(ax, o)
            if not numeric:
                ax.set_xticks(range(len(dict.fromkeys(levels))), [fmt(v) for v in dict.fromkeys(levels)])
            if i == len(spec.outputs) - 1:
                ax.set_xlabel(label(a.key), fontsize=7)
            if j == 0:
                ax.set_ylabel(label(o), fontsize=7)
            ax.tick_params(labelsize=6)
    fig.suptitle(spec.name, fontsize=10)
    return [_save(fig, folder / "scatter.png")]


def _stats(spec, ok: list[dict]) -> dict:
    stats = {}
    for o in spec.outputs:
        vals = [r[o] for r in ok if r[o] is not None and math.isfinite(r[o])]
        stats[o] = {"n": len(vals), "min": min(vals) if vals else None, "max": max(vals) if vals else None,
                    "mean": float(np.mean(vals)) if vals else None}
        if any(o + CENSORED_SUFFIX in r for r in ok):  # of these values, how many are only lower bounds
            stats[o]["censored"] = int(censored_mask(ok, o).sum())
    return stats


def _inputs(spec, r: dict) -> dict:
    return {a.key: r.get(a.key) for a in spec.axes}


def write_report(folder: Path, figures: dict | None = None) -> list[Path]:
    """summary.json and the plots of a sweep folder, from its table.

    `figures`: the run's own figures (execute.run_sweep); None keeps those of the last run."""
    from .cases import build_cases

    folder = Path(folder)
    spec = load_spec(folder)
    rows = read_rows(folder)
    summary_path = folder / "summary.json"
    try:
        old = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    except (OSError, ValueError):
        old = {}
    run = figures if figures is not None else old.get("run", {})
    cases = build_cases(spec)
    ok = [r for r in rows if r["status"] == STATUS_OK]
    failures = [{"index": r["index"], "case": r["case"], "inputs": _inputs(spec, r), "error": r["error"]}
                for r in rows if r["status"] != STATUS_OK]
    warned = [{"index": r["index"], "case": r["case"], "inputs": _inputs(spec, r), "warning": r["warning"]}
              for r in ok if r.get("warning")]
    summary = {"sweep": spec.name, "description": spec.description, "design": spec.design,
               "cases": len({c.key for c in cases}), "design_points": len(cases),
               "rows": len(rows), "ok": len(ok), "failed": len(failures), "outputs": _stats(spec, ok),
               "failures": failures[:50], "warned": len(warned), "warnings": warned[:50], "run": run}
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


def failed_count(folder: Path) -> int:
    return int(json.loads((Path(folder) / "summary.json").read_text())["failed"])


def _run_text(run: dict) -> str:
    if not run:
        return ""
    rate = run.get("sim_s_per_wall_s")
    return (f"; last run: {run.get('ran', 0)} ran, {run.get('skipped_done', 0)} already done, "
            f"{run.get('wall_s', 0):.1f} s wall" + (f", {rate:.0f} simulated s per wall s" if rate else ""))


def _sensitivity_lines(s: dict) -> list[str]:
    lines = []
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
            continue
        if v.get("censored_cases"):
            lines[-1] += f" ({v['censored_cases']} censored values, lower bounds, analysed as values)"
    return lines


def _inputs_text(inputs: dict) -> str:
    return "{" + ", ".join(f"{k}: {fmt(v)}" for k, v in inputs.items()) + "}"


def text_summary(folder: Path) -> str:
    s = json.loads((Path(folder) / "summary.json").read_text())
    total = s.get("cases", s["rows"])
    lines = [f"{s['sweep']}: {s['rows']} of {total} case(s) in the table, {s['ok']} ok, {s['failed']} failed"
             + _run_text(s.get("run") or {})]
    for o, st in s["outputs"].items():
        if st["n"]:
            cens = f", {st['censored']} censored: lower bounds" if st.get("censored") else ""
            cens += f", {s['ok'] - st['n']} ok case(s) without a value" if st["n"] < s["ok"] else ""
            lines.append(f"  {o}: {st['min']:.4g} .. {st['max']:.4g} (mean {st['mean']:.4g}, n {st['n']}{cens})")
        else:
            lines.append(f"  {o}: no value in any of the {s['ok']} ok case(s)")
    for f in s["failures"][:5]:
        lines.append(f"  FAILED case {f['index']} {_inputs_text(f['inputs'])}: {f['error']}")
    if s.get("warned"):
        lines.append(f"  WARNING: {s['warned']} case(s) left the speed envelope (summary.json: warnings), e.g.")
        for w in s["warnings"][:3]:
            lines.append(f"    case {w['index']} {_inputs_text(w['inputs'])}: {w['warning']}")
    return "\n".join(lines + _sensitivity_lines(s))
