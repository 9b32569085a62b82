"""`intarder sim`, `intarder scenarios`, `intarder bench sim` (`intarder params` is readme.py's: --write rewrites the docs)."""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

from ..exit_codes import ExitCode
from .scenario import ScenarioError


def _fail(msg: str) -> int:
    print(f"intarder: error: {msg}", file=sys.stderr)
    return ExitCode.BAD_INPUT


@dataclass
class SimRun:
    """A finished in-process run, not yet written: what `report` writes and says."""

    scenario: object  # scenario.Scenario
    result: object  # engine.RunResult
    out: Path
    params: object  # the ModelSet of --config, or None (the package's parameter files)


def simulate(args) -> SimRun | int:
    """`intarder sim`'s run: the checked inputs, the engine run; a SimRun, or the exit code of bad input.
    The `intarder` entry (cli.cmd_sim) judges a scenario's `reference:` between this and `report`."""
    from . import engine, scenario
    from .output import set_aside_previous

    try:
        sc = scenario.load(args.scenario)
        params = engine.load_params(Path(args.config)) if args.config else None
    except FileNotFoundError as exc:  # no such scenario (ScenarioError, ParameterError: intarder.cli, exit 2)
        return _fail(str(exc))
    hz = args.log_hz
    if not (math.isfinite(hz) and 0.0 < hz <= 1000.0 and (1000.0 / hz).is_integer()):
        return _fail(f"--log-hz {hz:g}: must divide 1000 [Hz] (e.g. 1000, 100, 50, 10)")
    d = getattr(args, "duration", None)
    if d is not None:
        if not (math.isfinite(d) and 0.0 < d <= 1e6):
            return _fail(f"--duration {d:g}: valid 0 .. 1e6 [s] of sim time (more than 0)")
        sc = scenario.shortened(sc, d)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        return _fail(f"--out {out}: is a file; give a folder for the run's outputs")
    try:  # a rerun: an earlier run's summary and plots must not look like this run's if it fails
        moved = set_aside_previous(out)
    except OSError as exc:
        return _fail(f"--out {out}: cannot move the earlier outputs aside: {exc}")
    if moved is not None:
        print(f"  earlier outputs in {out} moved to {moved}")
    import warnings

    from .summary import OverspeedWarning

    with warnings.catch_warnings():  # printed below, once, with the run's other figures
        warnings.simplefilter("ignore", OverspeedWarning)
        res = engine.run(sc, params=params, log_hz=args.log_hz, progress=None if not args.quiet else False)
    return SimRun(sc, res, out, params)


def report(run: SimRun) -> int:
    """Write the run's outputs and say its figures; the exit code of its expect checks."""
    from .output import cutback_text, write_run

    sc, res, out = run.scenario, run.result, run.out
    files = write_run(out, res.summary, res.signals, res.units, sc.name)
    s = res.summary
    print(f"{sc.name}: {s['sim_time_s']:.1f} s simulated in {s['wall_time_s']:.2f} s "
          f"({s['realtime_factor']:.0f}x real time); max speed {s['max_speed_kmh']:.1f} km/h, "
          f"max retarder outlet {s['max_retarder_outlet_temp_degC']:.1f} degC, "
          + cutback_text(s))
    for f in files:
        print(f"  wrote {f}")
    if s.get("overspeed"):
        from .summary import overspeed_message

        print(f"  WARNING: {overspeed_message(sc.name, s['overspeed'])}", file=sys.stderr)
    if s.get("r13"):
        r = s["r13"]
        verdict = "PASS" if r["passed"] else "FAIL"
        print(f"  R13 Type II-A: {verdict} ({r['reason']})")
    ref = s.get("reference")  # judged like a check (cli.cmd_sim, compare/): its verdict beside theirs
    if ref is not None:
        print(f"  {ref['message']}", file=sys.stdout if ref["passed"] else sys.stderr)
    return say_checks(s["expect"])


def say_checks(expect: list[dict]) -> int:
    """The console's last lines: the checks not judged and those failed, with value and limit (on
    stderr when one failed, after what stdout holds); the exit code of the checks."""
    from .checks import console_lines, failed

    bad = failed(expect)
    stream = sys.stderr if bad else sys.stdout
    sys.stdout.flush()
    for line in console_lines(expect):
        print(f"  {line}", file=stream, flush=True)
    return ExitCode.CHECK_FAILED if bad else ExitCode.OK


def cmd_scenarios(args) -> int:
    from ..paths import config_dir
    from . import scenario

    for path in sorted((config_dir() / "scenarios").glob("*.yaml")):
        try:
            sc = scenario.load(path)
            print(f"{sc.name:32s} {sc.duration_s:8.1f} s  {sc.description}")
        except ScenarioError as exc:
            print(f"{path.stem:32s} INVALID: {exc}")
    return 0


def cmd_bench_sim(args) -> int:
    from ..benchjson import write_bench_json
    from .bench import run_bench

    write_bench_json(run_bench(workers=args.workers, batch=args.batch, repeats=args.repeats), args.out, echo=True)
    return 0


def register(sub):
    """`sim` and `scenarios`; returns the `sim` parser (cli.py sets what it runs)."""
    p = sub.add_parser("sim", help="run a scenario in-process (fast engine): summary.json, signals.csv, plots")
    p.add_argument("scenario", help="scenario name (config/scenarios) or YAML path")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--log-hz", type=float, default=100.0, help="signals.csv rate, divides 1000 (default 100)")
    p.add_argument("--config", help="folder with alternative <node>.param.yaml files")
    p.add_argument("--duration", type=float, metavar="S", help="run only the first S seconds of the scenario "
                   "(sim time); a check whose window the run does not cover is not judged")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    sim = p  # its func is the `intarder` entry's (cli.cmd_sim: simulate, the reference judged, report)
    p = sub.add_parser("scenarios", help="list the shipped scenarios")
    p.set_defaults(func=cmd_scenarios)
    return sim


def register_bench(bench) -> None:
    p = bench.add_parser("sim", help="in-process engine speed: realtime factor, 1 vs 2 worker throughput")
    p.add_argument("--out", default="out/bench_sim.json", help="JSON file for the figures")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--batch", type=int, default=8, help="scenario variants in the batch")
    p.add_argument("--repeats", type=int, default=5)
    p.set_defaults(func=cmd_bench_sim)
