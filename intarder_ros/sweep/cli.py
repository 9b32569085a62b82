"""`intarder sweep SPEC --out DIR`, `intarder sweep report DIR`, `intarder sweeps`, `intarder bench sweep`."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from .spec import SweepError


def _fail(msg: str) -> int:
    print(f"intarder: error: {msg}", file=sys.stderr)
    return 2


def cmd_sweep(args) -> int:
    if args.spec == "report":
        if not args.dir:
            return _fail("sweep report: give the sweep folder (intarder sweep report DIR)")
        return cmd_report(args.dir)
    if args.dir:
        return _fail(f"sweep: unexpected argument {args.dir!r} (intarder sweep SPEC --out DIR)")
    if not args.out:
        return _fail("sweep: --out DIR is required")
    if args.workers is not None and args.workers < 0:
        return _fail(f"--workers = {args.workers}: valid 0 (this process) .. N")
    if args.chunk is not None and args.chunk < 1:
        return _fail(f"--chunk = {args.chunk}: valid 1 .. N cases per task")
    if args.cluster and args.workers is not None:
        return _fail("--workers and --cluster exclude each other (the cluster's workers run the cases)")
    from . import execute, report, spec

    try:
        sp = spec.load(args.spec)
        figures = execute.run_sweep(sp, Path(args.out), workers=args.workers, cluster=args.cluster,
                                    resume=args.resume, progress=False if args.quiet else None,
                                    chunk=args.chunk)
    except SweepError as exc:
        return _fail(str(exc))
    except KeyboardInterrupt:
        return 130
    files = report.write_report(Path(args.out), figures)
    print(report.text_summary(Path(args.out)))
    for f in files:
        print(f"  wrote {f}")
    return 1 if figures["failed"] else 0


def cmd_report(folder) -> int:
    from . import report

    try:
        files = report.write_report(Path(folder))
    except SweepError as exc:
        return _fail(str(exc))
    print(report.text_summary(Path(folder)))
    for f in files:
        print(f"  wrote {f}")
    return 0


def cmd_sweeps(args) -> int:
    from ..paths import config_dir
    from . import spec

    for path in sorted((config_dir() / "sweeps").glob("*.yaml")):
        try:
            sp = spec.load(path)
            from .cases import build_cases

            n = len(build_cases(sp))
            print(f"{sp.name:28s} {sp.design:7s} {n:6d} case(s)  {sp.description}")
        except SweepError as exc:
            print(f"{path.stem:28s} INVALID: {exc}")
    return 0


def cmd_bench_sweep(args) -> int:
    from .bench import run_bench

    result = run_bench(quick=args.quick, cases=args.cases, case_s=args.case_s)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("sweep", help="parameter sweep over the in-process engine (doc/sweeps.md); "
                       "`intarder sweep report DIR` redraws a sweep's plots")
    p.add_argument("spec", help="sweep name (config/sweeps) or YAML path; or `report`")
    p.add_argument("dir", nargs="?", help="with `report`: the sweep folder")
    p.add_argument("--out", help="output folder (table, summary, plots)")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core; 0: this process)")
    p.add_argument("--cluster", metavar="ADDRESS", help="run on a Dask scheduler, e.g. tcp://HOST:8786")
    p.add_argument("--resume", action="store_true", help="finish a sweep in --out: skip the cases already done")
    p.add_argument("--chunk", type=int, help="cases per task (default: about 8 tasks per worker, at most 16)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
    p = sub.add_parser("sweeps", help="list the shipped sweeps (config/sweeps)")
    p.set_defaults(func=cmd_sweeps)


def register_bench(bench) -> None:
    p = bench.add_parser("sweep", help="sweep throughput: 1 and 2 local workers, Dask with 2 loopback workers")
    p.add_argument("--out", default="out/bench_sweep.json", help="JSON file for the figures")
    p.add_argument("--cases", type=int, default=64, help="cases per measurement (default 64)")
    p.add_argument("--case-s", type=float, default=60.0, help="simulated seconds per case (default 60)")
    p.add_argument("--quick", action="store_true", help="a tiny run (8 cases of 10 s) to check it works")
    p.set_defaults(func=cmd_bench_sweep)
