"""The whole `intarder frf` measurement written to a folder: frf.json, frf.csv, margins and the plots."""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence

import numpy as np

from .frf_experiment import (
    FrfConfig,
    limit_cycle,
    load_param_folder,
    margins_table,
    phase_plane_runs,
    run_frf,
)

# --------------------------------------------------------------------------
# the whole `intarder frf` measurement, written to a folder
# --------------------------------------------------------------------------

def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_frf_csv(results: Sequence[dict], path) -> None:
    """Every estimate as CSV: amplitude, frequency, L (re, im), coherence, kept."""
    rows = []
    for r in results:
        a = r["analyses"][0]
        n = a["f_hz"].size
        rows.append(np.column_stack([np.full(n, r["amplitude_A"]), a["f_hz"], a["H"].real, a["H"].imag,
                                     a["coherence"], a["keep"].astype(float)]))
    data = np.vstack(rows) if rows else np.zeros((0, 6))
    header = "amplitude [A],f [Hz],L_re [-],L_im [-],coherence [-],kept [-]"
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.6g")


def measure(cfg: FrfConfig, out_dir, workers: int = 2, phase_plane: bool = True,
            phase_duration_s: float | None = None) -> dict:
    """Run the FRF series and the phase-plane runs; write every file to out_dir.

    Files: margins.json (one object per amplitude), frf.json (settings,
    limit cycle, timings), frf.csv, nyquist.png, bode.png, margins.png and,
    with phase_plane, limit_cycle.json, phase_plane.png, limit_cycle.png.
    Returns the frf.json content.
    """
    import json
    from pathlib import Path

    from . import plots

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = run_frf(cfg, workers=workers)
    t_frf = time.perf_counter() - t0
    rows = margins_table(results)
    (out / "margins.json").write_text(json.dumps(_jsonable(rows), indent=2) + "\n", encoding="utf-8")
    write_frf_csv(results, out / "frf.csv")
    ctl = results[0]["controller"] if results else cfg.controller
    title = f"{cfg.scenario}, {ctl} controller"
    files = [out / "margins.json", out / "frf.csv",
             plots.plot_nyquist(results, out / "nyquist.png", title),
             plots.plot_bode(results, out / "bode.png", title),
             plots.plot_margins(rows, out / "margins.png", title)]
    lc = None
    t_pp = 0.0
    if phase_plane:
        t1 = time.perf_counter()
        runs = phase_plane_runs(cfg.scenario, duration_s=phase_duration_s,
                                params=load_param_folder(cfg.param_folder))
        lc = limit_cycle(runs)
        t_pp = time.perf_counter() - t1
        (out / "limit_cycle.json").write_text(json.dumps(_jsonable(lc), indent=2) + "\n", encoding="utf-8")
        files += [out / "limit_cycle.json",
                  plots.plot_phase_plane(runs, out / "phase_plane.png", cfg.scenario),
                  plots.plot_limit_cycle(runs, out / "limit_cycle.png", cfg.scenario)]
    info = {
        "command": "intarder frf",
        "config": dataclasses.asdict(cfg),
        "controller": ctl,
        "sign_convention": "L = -V/U (thesis eq. 6.1, H_ol = -V_f/U_f = C P); margins against -1",
        "limit_cycle": lc,
        "wall_frf_s": t_frf,
        "wall_phase_plane_s": t_pp,
        "wall_per_run_s": [r["wall_total_s"] for r in results],
        "workers": workers,
        "files": [p.name for p in files] + ["frf.json"],
    }
    (out / "frf.json").write_text(json.dumps(_jsonable(info), indent=2) + "\n", encoding="utf-8")
    info["margins"] = rows
    return info
