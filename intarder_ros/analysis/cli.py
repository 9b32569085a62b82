"""`intarder frf`, `intarder fit`, `intarder report`, `intarder bench frf`."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..exit_codes import ExitCode


def _fail(msg: str) -> int:
    print(f"intarder: error: {msg}", file=sys.stderr)
    return ExitCode.BAD_INPUT


def _fmt(x, spec: str = ".2f") -> str:
    """Format a number, or '-' right-aligned to the spec's width for None."""
    if x is None:
        width = spec.split(".")[0]
        return "-".rjust(int(width)) if width.isdigit() else "-"
    return format(x, spec)


def cmd_frf(args) -> int:
    from intarder_ros.analysis import frf_experiment, frf_io, frf_signal

    from ..models.params import ParameterError
    from ..sim.scenario import ScenarioError

    cfg = frf_experiment.FrfConfig(
        scenario=args.scenario, amplitudes_A=tuple(args.amplitudes or frf_signal.THESIS_AMPLITUDES_A), f0_hz=args.f_range[0],
        f1_hz=args.f_range[1], duration_s=args.duration, settle_s=args.settle, sweep_s=args.sweep,
        segment_s=args.segment, controller=args.controller, coherence_min=args.coherence_min,
        estimator=args.estimator, smooth_decades=args.smooth, param_folder=args.config)
    try:
        cfg.validate()
        from ..sim import scenario

        scenario.load(cfg.scenario)
        frf_experiment.load_param_folder(cfg.param_folder)
    except (ValueError, ScenarioError, ParameterError, FileNotFoundError) as exc:
        return _fail(str(exc))
    info = frf_io.measure(cfg, args.out, workers=args.workers, phase_plane=not args.no_phase_plane,
                       phase_duration_s=args.phase_duration)
    print(f"{cfg.scenario}, {info['controller']} controller: {len(cfg.amplitudes_A)} x "
          f"{cfg.duration_s:.0f} s at 1 kHz in {info['wall_frf_s']:.1f} s wall ({args.workers} workers), "
          f"estimator {cfg.estimator}, coherence >= {cfg.coherence_min}")
    print(f"  {'|w| [A]':>8} {'PM [deg]':>9} {'GM [dB]':>8} {'f_c [Hz]':>9} {'coh':>5} {'kept':>6}")
    for row in info["margins"]:
        print(f"  {row['amplitude_A']:8.4f} {_fmt(row['phase_margin_deg'], '9.2f')} "
              f"{_fmt(row['gain_margin_db'], '8.2f')} {_fmt(row['crossover_hz'], '9.4f')} "
              f"{_fmt(row['coherence_mean'], '5.2f')} {row['points_kept']:>3}/{row['points_in_range']}")
    for lc in info["limit_cycle"] or []:
        if lc["limit_cycle"]:
            print(f"  limit cycle ({lc['controller']}): {lc['speed_pp_kmh']:.2f} km/h peak-to-peak, "
                  f"period {lc['period_s']:.1f} s")
        else:
            print(f"  limit cycle ({lc['controller']}): none (speed p-p {_fmt(lc['speed_pp_kmh'], '.3g')} km/h)")
    print(f"  wrote {', '.join(info['files'])} in {args.out}")
    return 0


def cmd_fit(args) -> int:
    from . import fit

    try:
        result = fit.fit_file(Path(args.data), args.model, params=args.params or None, out_dir=Path(args.out),
                              max_iter=args.max_iter, t_range=args.t_range, config=args.config,
                              air_pressure_bar=args.air_pressure, ambient_degC=args.ambient,
                              engine_log=False if args.measured else None)
    except (ValueError, KeyError, FileNotFoundError, OSError) as exc:
        return _fail(str(exc))
    print(f"fit {args.model} on {args.data}: {result['n_samples']} samples, "
          f"{result['iterations']} iterations, {result['evaluations']} model runs, {result['wall_s']:.1f} s")
    print(f"  cost {result['cost_initial']:.6g} -> {result['cost']:.6g} {result['cost_unit']}")
    for name, p in result["parameters"].items():
        print(f"  {name:36s} {p['initial']:.6g} -> {p['fitted']:.6g} [{p['unit']}]")
    print(f"  wrote {', '.join(result['files'])} in {args.out}")
    return 0


def cmd_report(args) -> int:
    from . import report

    try:
        path = report.write_report(Path(args.dir), out=Path(args.out) if args.out else None)
    except (FileNotFoundError, ValueError) as exc:
        return _fail(str(exc))
    print(f"wrote {path}")
    return 0


def cmd_bench_frf(args) -> int:
    from ..benchjson import write_bench_json
    from .bench import run_bench

    result = run_bench(workers=args.workers, duration_s=args.duration, with_linear=not args.no_linear)
    write_bench_json(result, args.out, echo=True)
    return ExitCode.OK if result["target_met"] else ExitCode.CHECK_FAILED


def register(sub) -> None:
    # nothing heavy here: `intarder <any command>` builds every parser (frf's scipy loads on use)
    p = sub.add_parser(
        "frf", help="summing-node open-loop FRF of the Bremsomatic loop: Nyquist, Bode, margins.json",
        description="Inject a repeating sweep w at Ip (u = v + w, thesis Fig. 6.6), one engine run per "
                    "amplitude, decimate u and v (Fig. 6.7), estimate L = -V/U with Hann-windowed spectra, "
                    "drop low-coherence points, read phase/gain margins; also the plain scenario's limit "
                    "cycle and speed phase plane (Fig. 6.9).")
    p.add_argument("scenario", help="scenario name (config/scenarios) or YAML path, e.g. bremsomatic_descent")
    p.add_argument("--amplitudes", type=float, nargs="+", default=None,
                   metavar="A", help="excitation amplitudes [A] (default: thesis 0.1 0.05 0.025 0.0125)")
    p.add_argument("--f-range", type=float, nargs=2, default=[0.02, 1.0], metavar=("F0", "F1"),
                   help="sweep range [Hz] (default 0.02 1.0)")
    p.add_argument("--duration", type=float, default=4000.0, help="measurement length per amplitude [s] (default 4000)")
    p.add_argument("--settle", type=float, default=120.0,
                   help="closed loop before the excitation starts, not analysed [s] (default 120)")
    p.add_argument("--sweep", type=float, default=200.0, help="period of the repeating sweep [s] (default 200)")
    p.add_argument("--segment", type=float, default=None,
                   help="Welch segment [s]; must divide the sweep period (default: one sweep)")
    p.add_argument("--controller", choices=["nonlinear", "linear"], default=None,
                   help="Bremsomatic controller (default: as the scenario says)")
    p.add_argument("--estimator", choices=["direct", "instrument"], default="direct",
                   help="direct: -P_uv/P_uu (thesis); instrument: -P_wv/P_wu with w = u - v (default direct)")
    p.add_argument("--coherence-min", type=float, default=0.5, help="drop points below this coherence (default 0.5)")
    p.add_argument("--smooth", type=float, default=0.05,
                   help="smoothing kernel for the margins [decades of frequency], 0 = raw (default 0.05)")
    p.add_argument("--workers", type=int, default=2, help="parallel engine processes (default 2)")
    p.add_argument("--phase-duration", type=float, default=600.0,
                   help="length of the plain (phase-plane, limit-cycle) runs [s]; the limit cycle is read "
                        "over their second half (default 600)")
    p.add_argument("--no-phase-plane", action="store_true", help="skip the plain runs (limit cycle, phase plane)")
    p.add_argument("--config", help="folder with alternative <node>.param.yaml files")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_frf)

    p = sub.add_parser(
        "fit", help="identify model parameters from recorded data (Nelder-Mead, thesis eq. 3.2)",
        description="Replay one model open loop from the recorded inputs (intarder_ros.sim.openloop) and "
                    "fit parameters with Nelder-Mead: retarder: err = 1/T int (Mr_ds_meas - Mr_ds_model)^2 dt "
                    "(eq. 3.2); cooling: RMS of the retarder outlet temperature. DATA: a CSV with a "
                    "'name [unit]' header (the signals.csv of `intarder sim`) or a rosbag2 bag of the node "
                    "graph (folder, .mcap or .db3).")
    p.add_argument("data", help="CSV file (signals.csv layout) or rosbag2 bag")
    p.add_argument("--model", choices=["retarder", "cooling"], required=True)
    p.add_argument("--params", nargs="+", metavar="NAME",
                   help="parameters to fit (default: the model's dominant set, see doc/analysis.md)")
    p.add_argument("--t-range", type=float, nargs=2, metavar=("T0", "T1"), default=None,
                   help="fit only this time window [s]")
    p.add_argument("--max-iter", type=int, default=400, help="Nelder-Mead iterations (default 400)")
    p.add_argument("--config", help="folder with <node>.param.yaml files for the starting values")
    p.add_argument("--air-pressure", type=float, default=None,
                   help="booster air pressure [bar] (default: retarder_plant.param.yaml)")
    p.add_argument("--ambient", type=float, default=20.0, help="ambient temperature for the cooling fit [degC]")
    p.add_argument("--measured", action="store_true",
                   help="DATA is a measurement: no 1 ms Jacobi shift of the inputs (automatic for bags; "
                        "an engine signals.csv gets the shift)")
    p.add_argument("--out", required=True, help="output folder (fit.json, fit.png)")
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("report", help="one-page Markdown report of a run folder (sim and/or frf output)")
    p.add_argument("dir", help="folder written by `intarder sim` and/or `intarder frf`")
    p.add_argument("--out", help="report file (default DIR/report.md)")
    p.set_defaults(func=cmd_report)


def register_bench(bench) -> None:
    p = bench.add_parser("frf", help="the four 4000 s FRF experiments at 1 kHz: wall time, margins")
    p.add_argument("--out", default="out/bench_frf.json", help="JSON file for the figures")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--duration", type=float, default=4000.0, help="measurement length per amplitude [s]")
    p.add_argument("--no-linear", action="store_true", help="skip the linear-PI series")
    p.set_defaults(func=cmd_bench_frf)


def main(argv: list[str] | None = None) -> int:
    """Run only this module's commands (for `python -m intarder_ros.analysis.cli`)."""
    parser = argparse.ArgumentParser(prog="intarder")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
