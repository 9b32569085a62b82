"""`intarder sweep SPEC --out DIR`, `intarder sweep report DIR`, `intarder sweeps`, `intarder bench sweep`."""
from __future__ import annotations

from pathlib import Path

from ..exit_codes import ExitCode
from .errors import SweepError


def _check_arguments(args) -> None:
    """SweepError (one line) for a bad argument, before the spec is read."""
    if args.dir:
        raise SweepError(f"sweep: unexpected argument {args.dir!r} (intarder sweep SPEC --out DIR)")
    if not args.out:
        raise SweepError("sweep: --out DIR is required")
    if args.workers is not None and args.workers < 0:
        raise SweepError(f"--workers = {args.workers}: valid 0 (this process) .. N")
    if args.chunk is not None and args.chunk < 1:
        raise SweepError(f"--chunk = {args.chunk}: valid 1 .. N cases per task")
    if args.cluster is not None and args.workers is not None:
        raise SweepError("--workers and --cluster exclude each other (the cluster's workers run the cases)")
    if args.cluster is not None:
        from .cluster import check_cluster_address

        check_cluster_address(args.cluster)


def cmd_sweep(args) -> int:
    """Errors are SweepError (or ScenarioError, ParameterError): the `intarder` entry prints the line, exit 2."""
    if args.spec == "report":
        if not args.dir:
            raise SweepError("sweep report: give the sweep folder (intarder sweep report DIR)")
        return cmd_report(args.dir)
    _check_arguments(args)
    from . import execute, spec

    sp = spec.load(args.spec)
    try:
        figures = execute.run_sweep(sp, Path(args.out), workers=args.workers, cluster=args.cluster,
                                    resume=args.resume, progress=False if args.quiet else None,
                                    chunk=args.chunk)
    except KeyboardInterrupt:
        return ExitCode.INTERRUPTED
    return _report(Path(args.out), figures)


def _report(folder: Path, figures: dict | None = None) -> int:
    from . import report

    files = report.write_report(folder, figures)
    print(report.text_summary(folder))
    for f in files:
        print(f"  wrote {f}")
    return ExitCode.CHECK_FAILED if report.failed_count(folder) else ExitCode.OK


def cmd_report(folder) -> int:
    from .report import load_spec
    from .store import check_writable

    folder = Path(folder)
    load_spec(folder)
    check_writable(folder, "sweep report")
    _report(folder)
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
    from ..benchjson import write_bench_json
    from .bench import run_bench

    if args.repeats < 1 or args.min_wall < 0 or (args.cases is not None and args.cases < 1) or not args.case_s > 0:
        raise SweepError(f"bench sweep: --repeats {args.repeats} (valid 1 .. N), --min-wall {args.min_wall} "
                         f"(0 .. N s), --cases {args.cases} (1 .. N), --case-s {args.case_s} (> 0 s)")
    result = run_bench(quick=args.quick, cases=args.cases, case_s=args.case_s, repeats=args.repeats,
                       min_wall_s=args.min_wall)
    write_bench_json(result, args.out, echo=True)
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
    p = bench.add_parser("sweep", help="sweep throughput: 1 and 2 local workers, Dask with 2 loopback workers "
                         "(about 10 minutes)")
    p.add_argument("--out", default="out/bench_sweep.json", help="JSON file for the figures")
    p.add_argument("--cases", type=int, default=None,
                   help="cases per measurement (default: enough for 2 workers to take --min-wall)")
    p.add_argument("--case-s", type=float, default=60.0, help="simulated seconds per case (default 60)")
    p.add_argument("--repeats", type=int, default=3, help="rounds of every configuration (default 3)")
    p.add_argument("--min-wall", type=float, default=20.0, help="wall time of every run at least [s] (default 20)")
    p.add_argument("--quick", action="store_true", help="a tiny run (8 cases of 10 s, once) to check it works")
    p.set_defaults(func=cmd_bench_sweep)
