"""`intarder compare` and `intarder bench compare`."""
from __future__ import annotations

import sys

from ..exit_codes import ExitCode
from .errors import CompareError


def _fail(msg: str) -> int:
    print(f"intarder: error: {' '.join(msg.split())}", file=sys.stderr)
    return ExitCode.BAD_INPUT


def _record(args) -> int:
    from .reference import record

    if args.reference or args.run:
        return _fail("--record-reference RUN --out DIR: give the run to store as the option's value, "
                     "and no REFERENCE or RUN")
    keep = args.signals
    if not keep and args.tolerances:  # only what the tolerances compare: a smaller reference to ship
        from .tolerances import load

        keep = list(load(args.tolerances).signals)
    path = record(args.record_reference, args.out, scenario=args.scenario, config=args.config, signals=keep)
    print(f"recorded {args.record_reference} as a reference in {args.out}")
    print(f"  wrote {path}")
    return ExitCode.OK


def cmd_compare(args) -> int:
    from .comparison import compare_runs, needed_signals
    from .judge import write_all
    from .report import verdict_line
    from .runs import load_run
    from .tolerances import load

    try:
        if args.record_reference:
            return _record(args)
        if not (args.reference and args.run):
            return _fail("compare: give REFERENCE and RUN (run folders or bags), or --record-reference RUN")
        tol = load(args.tolerances)
        if args.signals:
            tol = tol.only(args.signals)
        ref, run = (load_run(p, needed_signals(tol)) for p in (args.reference, args.run))
        c = compare_runs(ref, run, tol, allow_different=args.allow_different)
        files = write_all(c, args.out, plots=not args.no_plots)
    except CompareError as exc:
        return _fail(str(exc))
    for w in c.warnings:
        print(f"  WARNING: {w}", file=sys.stderr)
    print(f"{args.run} against {args.reference}: {verdict_line(c)}")
    for f in files:
        print(f"  wrote {f}")
    return ExitCode.OK if c.passed else ExitCode.CHECK_FAILED


def register(sub) -> None:
    p = sub.add_parser("compare", help="regression: a run against a reference run, signal by signal in "
                       "tolerance tubes, and its summary figures (doc/compare.md)")
    p.add_argument("reference", nargs="?", metavar="REFERENCE",
                   help="the reference: a run folder (summary.json, signals.csv), a reference folder or a bag")
    p.add_argument("run", nargs="?", metavar="RUN", help="the run to judge: a run folder or a bag")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for compare.json, compare.md and a plot per signal outside its tube "
                        "(with --record-reference: the reference folder to write)")
    p.add_argument("--tolerances", metavar="FILE", help="tolerances file (YAML) or a name in config/compare "
                   "(default: config/compare/default.yaml); with --record-reference: store only its signals")
    p.add_argument("--signals", nargs="+", metavar="NAME", help="compare only these signals (each needs a "
                   "tolerance); with --record-reference: store only these")
    p.add_argument("--allow-different", action="store_true",
                   help="compare runs of different scenarios or lengths over the span both cover (a warning)")
    p.add_argument("--no-plots", action="store_true", help="no plots of the signals outside their tube")
    p.add_argument("--record-reference", metavar="RUN", help="store the run folder or bag RUN as a reference "
                   "folder in --out, with the commit, scenario and parameters it came from")
    p.add_argument("--scenario", help="with --record-reference: the scenario RUN ran (default: the one its "
                   "summary names)")
    p.add_argument("--config", metavar="DIR", help="with --record-reference: the folder of <node>.param.yaml "
                   "files RUN ran with (default: the package's)")
    p.set_defaults(func=cmd_compare)


def cmd_bench_compare(args) -> int:
    from ..benchjson import write_bench_json
    from .bench import run_bench

    write_bench_json(run_bench(duration_s=args.duration, repeats=args.repeats), args.out, echo=True)
    return ExitCode.OK


def register_bench(bench) -> None:
    p = bench.add_parser("compare", help="`intarder compare` of two 400 s runs at 1 kHz with 30 signals: "
                         "time and memory")
    p.add_argument("--out", default="out/bench_compare.json", help="JSON file for the figures")
    p.add_argument("--duration", type=float, default=400.0, help="length of the two runs [s]")
    p.add_argument("--repeats", type=int, default=3)
    p.set_defaults(func=cmd_bench_compare)
