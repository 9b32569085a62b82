"""Parameter identification of the retarder and cooling models (thesis 3.5, eq. 3.2).

The model is replayed open loop from the recorded inputs
(:mod:`intarder_ros.sim.openloop`, the same step functions the engine and
the nodes run) and a few parameters are fitted with Nelder-Mead
(scipy.optimize.minimize, method="Nelder-Mead"):

- retarder: err = (1/T) integral (Mr_ds_meas - Mr_ds_model)^2 dt (eq. 3.2)
  [Nm^2], trapezoidal over the record;
- cooling: RMS of the retarder outlet temperature T_ret_out
  sqrt((1/T) integral (T_meas - T_model)^2 dt) [K].

The optimiser works on x_i = theta_i / theta_start_i (all parameters of
order 1 for the simplex); a value outside the parameter's declared range
gets the cost of the range edge plus a penalty, so the simplex turns back.

Default parameter sets (the "dominant" ones, see doc/analysis.md for the
sensitivity study that picked them):
- retarder: prop_valve_gain_bar_per_A (held torque per ampere),
  shape_factor (torque a full circuit gives: the low-speed limit),
  control_valve_area_m2 (fill and drain rate), booster_area_m2 (booster
  flow: the Fig. 3.7 overshoot), switching_dead_time_s (engagement delay);
- cooling: thermostat_min_degC (regulated level), radiator_ua_fan_W_K (heat
  rejection with the fan), fan_on_degC (when the fan starts),
  retarder_hx_tau_s (oil/metal lag of the heat exchanger).
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from ..models.params import ParameterError, replace, vector
from ..sim import openloop
from ..units import RPM_PER_RAD_S

RETARDER_DEFAULT = ("prop_valve_gain_bar_per_A", "shape_factor", "control_valve_area_m2", "booster_area_m2",
                    "switching_dead_time_s")
COOLING_DEFAULT = ("thermostat_min_degC", "radiator_ua_fan_W_K", "fan_on_degC", "retarder_hx_tau_s")
DEFAULTS = {"retarder": RETARDER_DEFAULT, "cooling": COOLING_DEFAULT}
MEASURED = {"retarder": ("torque_ds_Nm", "torque_ds", "Nm"),
            "cooling": ("retarder_outlet_degC", "retarder_outlet_temp", "degC")}


def mean_square(t: np.ndarray, e: np.ndarray) -> float:
    """(1/T) integral e(t)^2 dt, trapezoidal (eq. 3.2 for e = Mr_meas - Mr_model)."""
    e2 = e * e
    T = t[-1] - t[0]
    return float(np.sum(0.5 * (e2[1:] + e2[:-1]) * np.diff(t)) / T)


def cost_retarder(t: np.ndarray, measured: np.ndarray, modelled: np.ndarray) -> float:
    """Eq. 3.2: err = (1/T) integral (Mr_ds_meas - Mr_ds_model)^2 dt [Nm^2]."""
    return mean_square(t, measured - modelled)


def cost_cooling(t: np.ndarray, measured: np.ndarray, modelled: np.ndarray) -> float:
    """RMS of the retarder outlet temperature error [K]."""
    return math.sqrt(mean_square(t, measured - modelled))


COSTS = {"retarder": (cost_retarder, "Nm^2"), "cooling": (cost_cooling, "K")}


def _fields(obj) -> dict:
    return {f.name: f for f in dataclasses.fields(obj)}


@dataclasses.dataclass
class FitResult:
    model: str
    names: tuple
    initial: dict  # name -> starting value
    fitted: dict  # name -> fitted value
    cost_initial: float
    cost: float
    cost_unit: str
    iterations: int
    evaluations: int
    success: bool
    message: str
    wall_s: float
    params: object  # fitted parameter dataclass
    t_s: np.ndarray
    measured: np.ndarray
    modelled_initial: np.ndarray
    modelled: np.ndarray


def fit_model(model: str, inputs: Mapping, measured: np.ndarray, start_params, names: Sequence[str] | None = None,
              *, max_iter: int = 400, xatol: float = 1e-4, fatol_rel: float = 1e-7, restarts: int = 3) -> FitResult:
    """Fit `names` of `start_params` so the replayed model matches `measured`.

    Parameters
    ----------
    model : "retarder" | "cooling".
    inputs : keyword arguments of openloop.replay_<model> (t_s and the input
        arrays, SI; e.g. from openloop.inputs_from_signals).
    measured : (n,) measured output at inputs["t_s"]: Mr_ds [Nm] for the
        retarder, T_ret_out [degC] for the cooling model.
    start_params : the model's parameter dataclass with the starting values.
    names : the parameters to fit (default: DEFAULTS[model]).
    max_iter : Nelder-Mead iterations (the evaluations are capped at 2x).
    xatol : Nelder-Mead xatol on the scaled parameters (1e-4 = 0.01 %).
    fatol_rel : Nelder-Mead fatol relative to the starting cost.
    restarts : further Nelder-Mead runs from the result with a fresh simplex
        while the cost still falls by more than 0.01 % (a collapsed simplex
        is the usual way Nelder-Mead stops early, e.g. on a dead time that
        the 1 ms model resolves in steps).

    Returns
    -------
    FitResult with the fitted values, costs before/after and both model
    outputs for plotting.
    """
    if model not in DEFAULTS:
        raise ValueError(f"model = {model!r}: valid {sorted(DEFAULTS)}")
    names = tuple(names or DEFAULTS[model])
    fields = _fields(start_params)
    for n in names:
        if n not in fields:
            raise ValueError(f"{model} has no parameter {n!r}; valid: {sorted(fields)}")
        if fields[n].metadata.get("length", 0):
            raise ValueError(f"{n} is a table; only scalar parameters can be fitted")
    replay = openloop.REPLAY[model]
    out_name = MEASURED[model][0]
    cost_fn, unit = COSTS[model]
    t = np.asarray(inputs["t_s"], dtype=float)
    y = np.asarray(measured, dtype=float)
    if y.shape != t.shape:
        raise ValueError(f"measured output has {y.size} samples, inputs {t.size}")
    theta0 = np.array([float(getattr(start_params, n)) for n in names])
    scale = np.where(theta0 != 0.0, np.abs(theta0), 1.0)
    lo = np.array([fields[n].metadata["lo"] for n in names])
    hi = np.array([fields[n].metadata["hi"] for n in names])
    evals = [0]

    def simulate(theta: np.ndarray) -> np.ndarray:
        p = replace(start_params, f"fit.{model}", **{n: float(v) for n, v in zip(names, theta)})
        return replay(**inputs, params=vector(p))[out_name]

    def cost(x: np.ndarray) -> float:
        evals[0] += 1
        theta = x * scale
        clipped = np.clip(theta, lo, hi)
        penalty = float(np.sum(((theta - clipped) / scale) ** 2))
        try:
            c = cost_fn(t, y, simulate(clipped))
        except (ParameterError, FloatingPointError, ValueError):
            return 1e30
        if not math.isfinite(c):
            return 1e30
        return c * (1.0 + 100.0 * penalty) + penalty

    t0 = time.perf_counter()
    x0 = theta0 / scale
    y_init = simulate(theta0)
    c0 = cost_fn(t, y, y_init)
    n = len(names)
    opts = {"maxiter": max_iter, "maxfev": 2 * max_iter + 10, "xatol": xatol, "fatol": max(c0 * fatol_rel, 1e-300)}
    x, best, nit, runs = x0, math.inf, 0, 0
    for _ in range(1 + max(restarts, 0)):
        simplex = np.vstack([x] + [x + 0.1 * (x[i] if x[i] != 0 else 1.0) * np.eye(n)[i] for i in range(n)])
        res = minimize(cost, x, method="Nelder-Mead", options={**opts, "initial_simplex": simplex})
        nit += int(res.nit)
        runs += 1
        improved = res.fun < best * (1.0 - 1e-4)
        if res.fun < best:
            x, best = res.x, float(res.fun)
        if not improved:
            break
    theta = np.clip(x * scale, lo, hi)
    p_fit = replace(start_params, f"fit.{model}", **{nm: float(v) for nm, v in zip(names, theta)})
    y_fit = replay(**inputs, params=vector(p_fit))[out_name]
    return FitResult(
        model=model, names=names, initial=dict(zip(names, theta0.tolist())),
        fitted=dict(zip(names, theta.tolist())), cost_initial=c0, cost=cost_fn(t, y, y_fit), cost_unit=unit,
        iterations=nit, evaluations=evals[0], success=bool(res.success),
        message=f"{res.message} ({runs} Nelder-Mead run(s))",
        wall_s=time.perf_counter() - t0, params=p_fit, t_s=t, measured=y, modelled_initial=y_init,
        modelled=y_fit)


# --------------------------------------------------------------------------
# sensitivities (how the default sets were chosen)
# --------------------------------------------------------------------------

def sensitivities(model: str, inputs: Mapping, params, names: Sequence[str] | None = None,
                  rel_step: float = 0.05) -> dict:
    """Normalised output sensitivities d y / d ln(theta) by central differences.

    Returns {"names", "rms" (RMS of each sensitivity, output unit),
    "correlation" (matrix of the sensitivity directions; |r| near 1 means
    two parameters cannot be told apart from this record)}.
    """
    fields = _fields(params)
    names = list(names or [n for n, f in fields.items() if not f.metadata.get("length", 0)])
    replay = openloop.REPLAY[model]
    out_name = MEASURED[model][0]
    cols, kept = [], []
    for n in names:
        v = float(getattr(params, n))
        if v == 0.0:
            continue
        try:
            up = replace(params, "sens", **{n: v * (1 + rel_step)})
            dn = replace(params, "sens", **{n: v * (1 - rel_step)})
        except ParameterError:
            continue
        d = (replay(**inputs, params=vector(up))[out_name] - replay(**inputs, params=vector(dn))[out_name]) \
            / (2 * rel_step)
        cols.append(d)
        kept.append(n)
    S = np.array(cols)
    rms = np.sqrt(np.mean(S * S, axis=1))
    norm = np.where(rms > 0, rms, 1.0)
    U = S / norm[:, None] / math.sqrt(S.shape[1])
    return {"names": kept, "rms": rms.tolist(), "correlation": (U @ U.T).tolist()}


# --------------------------------------------------------------------------
# identification experiment (synthetic data for tests, benchmarks and docs)
# --------------------------------------------------------------------------

def retarder_experiment(duration_per_speed_s: float = 10.0, speeds_rpm: Sequence[float] = (500.0, 1500.0),
                        dt_s: float = 1e-3, psys_bar: float = 8.0) -> dict:
    """Inputs of a bench identification run: Ip steps at fixed driveshaft speeds.

    Per speed: Ip 0 -> 0.35 -> 0.65 -> 0.95 (booster pulse on this step) ->
    0.5 -> 0 A, each held for a sixth of `duration_per_speed_s` (thesis Fig.
    3.6/3.7: stepwise engagement at 500 and 1500 rpm). Returns the keyword
    arguments of openloop.replay_retarder (t_s at 1 kHz).
    """
    levels = (0.0, 0.35, 0.65, 0.95, 0.5, 0.0)
    n_per = int(round(duration_per_speed_s / dt_s))
    n_lvl = n_per // len(levels)
    ip, ib, w = [], [], []
    for rpm in speeds_rpm:
        for j, lv in enumerate(levels):
            ip.append(np.full(n_lvl, lv))
            b = np.zeros(n_lvl)
            if j == 3:
                b[: int(1.0 / dt_s)] = 1.0
            ib.append(b)
            w.append(np.full(n_lvl, rpm / RPM_PER_RAD_S))
    ip = np.concatenate(ip)
    t = dt_s * (1 + np.arange(ip.size))
    return {"t_s": t, "ip_A": ip, "ib": np.concatenate(ib), "psys_bar": psys_bar, "w_ds_rad_s": np.concatenate(w)}


def cooling_experiment(duration_s: float = 1200.0, dt_s: float = 0.1) -> dict:
    """Inputs of a long retarder braking (thesis Fig. 5.15 style) for the cooling model.

    90 km/h, engine at 1200 rpm motoring, retarder power stepping 0 -> 250
    -> 120 -> 300 -> 0 kW (outlet temperatures about 80-120 degC). Returns openloop.replay_cooling keyword arguments
    (without params).
    """
    t = dt_s * (1 + np.arange(int(round(duration_s / dt_s))))
    frac = t / duration_s
    p = np.select([frac < 0.05, frac < 0.35, frac < 0.55, frac < 0.8], [0.0, 250e3, 120e3, 300e3], 0.0)
    w_eng = np.full(t.size, 1200.0 / RPM_PER_RAD_S)
    return {"t_s": t, "retarder_power_W": p, "engine_speed_rad_s": w_eng,
            "engine_power_W": np.full(t.size, -20e3), "engine_load": np.zeros(t.size),
            "vehicle_speed_mps": np.full(t.size, 25.0), "ambient_degC": 20.0, "initial_temp_degC": 85.0}


# --------------------------------------------------------------------------
# files: read data, write fit.json + plot
# --------------------------------------------------------------------------

def load_data(path: Path) -> tuple[dict, dict, str]:
    """(signals, units, kind) from a signals.csv-style CSV or a rosbag2 bag."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} not found")
    if path.is_dir() or path.suffix in (".mcap", ".db3"):
        from ..bags.errors import BagError
        from .bagdata import bag_signals

        try:
            sig, units = bag_signals(path)
        except BagError as exc:
            raise ValueError(str(exc)) from None
        return sig, units, "bag"
    from ..sim.output import read_signals_csv

    try:
        sig, units = read_signals_csv(path)
    except (ValueError, IndexError) as exc:
        raise ValueError(f"{path}: not a CSV with a 'name [unit]' header and numeric rows ({exc})") from None
    return sig, units, "csv"


REQUIRED = {
    "retarder": ("t", "ip", "ib", "driveshaft_speed", "torque_ds"),
    "cooling": ("t", "retarder_power", "engine_speed", "speed", "retarder_outlet_temp"),
}


def _window(sig: dict, t_range) -> dict:
    if t_range is None:
        return sig
    t = np.asarray(sig["t"])
    m = (t >= t_range[0]) & (t <= t_range[1])
    if m.sum() < 10:
        raise ValueError(f"--t-range {t_range[0]} .. {t_range[1]} s holds fewer than 10 samples")
    return {k: np.asarray(v)[m] for k, v in sig.items()}


def fit_file(data: Path, model: str, params: Sequence[str] | None, out_dir: Path, *, max_iter: int = 400,
             t_range=None, config: str | None = None, air_pressure_bar: float | None = None,
             ambient_degC: float = 20.0, engine_log: bool | None = None) -> dict:
    """`intarder fit`: read DATA, fit, write fit.json and fit.png; returns the fit.json content."""
    from ..models import parameter_set

    sig, units, kind = load_data(data)
    missing = [c for c in REQUIRED[model] if c not in sig]
    if missing:
        raise ValueError(f"{data}: the {model} fit needs column(s) {missing}; found {sorted(sig)}")
    sig = _window(sig, t_range)
    ps = parameter_set.load(Path(config)) if config else parameter_set.load()
    start = getattr(ps, model)
    air = air_pressure_bar if air_pressure_bar is not None else ps.air_pressure_bar
    if engine_log is None:
        engine_log = kind == "csv" and "mode" in sig  # the engine's signals.csv
    inputs = openloop.inputs_from_signals(sig, model, air_pressure_bar=air, ambient_degC=ambient_degC,
                                          engine_log=engine_log, params=ps)
    measured = np.asarray(sig[MEASURED[model][1]], dtype=float)
    res = fit_model(model, inputs, measured, start, names=params, max_iter=max_iter)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    png = plot_fit(res, out_dir / "fit.png", f"{Path(data).name}: {model} fit")
    fields = _fields(start)
    doc = {
        "command": "intarder fit",
        "data": Path(data).name,
        "data_kind": kind,
        "model": model,
        "engine_log_convention": bool(engine_log),
        "n_samples": int(res.t_s.size),
        "t_range_s": [float(res.t_s[0]), float(res.t_s[-1])],
        "cost_definition": ("eq. 3.2: (1/T) int (Mr_ds_meas - Mr_ds_model)^2 dt" if model == "retarder"
                            else "RMS of T_ret_out: sqrt((1/T) int (T_meas - T_model)^2 dt)"),
        "cost_unit": res.cost_unit,
        "cost_initial": res.cost_initial,
        "cost": res.cost,
        "parameters": {n: {"initial": res.initial[n], "fitted": res.fitted[n],
                           "change_rel": (res.fitted[n] / res.initial[n] - 1.0) if res.initial[n] else None,
                           "unit": fields[n].metadata["unit"]} for n in res.names},
        "iterations": res.iterations,
        "evaluations": res.evaluations,
        "success": res.success,
        "message": res.message,
        "wall_s": res.wall_s,
        "files": ["fit.json", png.name],
    }
    if model == "cooling":
        doc["ambient_degC"] = ambient_degC
    else:
        doc["air_pressure_bar"] = air
    (out_dir / "fit.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return doc


def plot_fit(res: FitResult, path: Path, title: str) -> Path:
    """Measured against modelled output, before and after the fit, and the error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    unit = MEASURED[res.model][2]
    label = "Mr,ds" if res.model == "retarder" else "T_ret,out"
    fig, ax = plt.subplots(2, 1, figsize=(10, 7), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax[0].plot(res.t_s, res.measured, color="0.4", lw=1.0, label=f"{label} measured")
    ax[0].plot(res.t_s, res.modelled_initial, "--", color="C1", lw=1.0,
               label=f"model, start values (cost {res.cost_initial:.4g} {res.cost_unit})")
    ax[0].plot(res.t_s, res.modelled, color="C0", lw=1.2, label=f"model, fitted (cost {res.cost:.4g} {res.cost_unit})")
    ax[0].set_ylabel(f"{label} [{unit}]")
    ax[1].plot(res.t_s, res.measured - res.modelled, color="C0", lw=0.8)
    ax[1].set_ylabel(f"error [{unit}]")
    ax[1].set_xlabel("time [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[0].legend(fontsize=8)
    txt = "\n".join(f"{n}: {res.initial[n]:.4g} -> {res.fitted[n]:.4g}" for n in res.names)
    ax[0].text(0.01, 0.02, txt, transform=ax[0].transAxes, fontsize=7, va="bottom", family="monospace",
               bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.8"})
    ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)

