"""`intarder graph`, `intarder bench graph` and `intarder bench can`.

`bench can` is here, not in can/cli.py, as its --processes run starts graphs (bench/can_processes.py);
without it, it times the bus roles on the virtual bus (can/bench.py).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..exit_codes import ExitCode


def cmd_graph(args) -> int:
    from ..fmi.errors import FmuError
    from ..models.params import ParameterError
    from ..sim.scenario import ScenarioError
    from .plan import GraphOptions
    from .supervisor import run_graph

    try:
        if args.can and getattr(args, "sim_time_asked", False):
            print("intarder graph: note: --can runs in real time (the bus has its own timing); --sim-time ignored",
                  file=sys.stderr)
        rt = {"rt_priority": args.rt_priority, "cpus": args.cpus, "lock_memory": args.lock_memory}
        if args.rt_priority is not None and not 1 <= args.rt_priority <= 99:
            raise ValueError(f"--rt-priority {args.rt_priority}: valid 1 .. 99 (SCHED_FIFO priority)")
        if args.cpus:
            from ..runtime.realtime_settings import parse_cpus

            parse_cpus(args.cpus)
        live_port = None
        if args.live or args.live_port is not None:
            live_port = 8765 if args.live_port is None else args.live_port
            if not 1 <= live_port <= 65535:
                raise ValueError(f"--live-port {live_port}: valid 1 .. 65535")
        code = run_graph(args.scenario, Path(args.out), GraphOptions(sim_time=not args.realtime,
            without=tuple(args.without or ()), can=args.can, can_log=args.can_log, bag=args.bag, bag_process=args.bag_process,
            duration_s=args.duration, compose=not args.separate, rt=rt, live_port=live_port, plots=not args.no_plots,
            fmu=fmu_option(args.fmu)))
    except (ScenarioError, ParameterError, FmuError, FileNotFoundError, ValueError, RuntimeError) as exc:
        print(f"intarder: error: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    summary = Path(args.out) / "summary.json"
    if summary.exists() and code in (ExitCode.OK, ExitCode.CHECK_FAILED):
        say_run(args, json.loads(summary.read_text()), rt)
    return code


def say_run(args, s: dict, rt: dict) -> None:
    """A completed run's console: its figures, the files, the real-time fallbacks, the reference's verdict,
    and last the checks (each not judged, each failed with value and limit: sim/cli.say_checks)."""
    from ..sim.cli import say_checks
    from ..sim.output import cutback_text

    print(f"{s['scenario']} on the node graph ({s['engine']}): {s['sim_time_s']:.1f} s in {s['wall_time_s']:.1f} s "
          f"({s['realtime_factor']:.2f}x real time); max speed {s['max_speed_kmh']:.1f} km/h, "
          f"max retarder outlet {s['max_retarder_outlet_temp_degC']:.1f} degC, {cutback_text(s)}")
    for f in sorted(Path(args.out).glob("*")):
        if f.is_file():
            print(f"  wrote {f}")
    log = Path(args.can_log).resolve() if args.can_log else None
    if log is not None and log.parent != Path(args.out).resolve():
        print(f"  wrote {log}")
    say_rt(s, rt)
    if s.get("reference"):  # judged like a check: its verdict beside theirs
        print(f"  {s['reference']['message']}", file=sys.stdout if s["reference"]["passed"] else sys.stderr)
    say_checks(s.get("expect") or [])


def say_rt(summary: dict, rt: dict) -> None:
    """After the run: each fallback of --rt-priority, --cpus, --lock-memory that the nodes reported
    (summary.json `rt_settings`), or that none reported what it was granted."""
    if not any(rt.values()):
        return
    rec = summary.get("rt_settings")
    lines = rec["fallbacks"] if rec else ["--rt-priority/--cpus/--lock-memory: no node reported what it was granted"]
    if rec and rec.get("not_reported"):
        lines.append(f"{', '.join(rec['not_reported'])}: had not reported what they were granted when the run ended")
    for line in lines:
        print(f"  WARNING: {line}", flush=True)


def fmu_option(values) -> dict:
    """`--fmu NAME=FILE ...` as {NAME: FILE} (ValueError for an entry without '=' or a name given twice)."""
    out: dict = {}
    for v in values or ():
        name, sep, path = v.partition("=")
        if not sep or not name or not path:
            raise ValueError(f"--fmu {v}: expected NAME=FILE.fmu (a model node and an FMU) or NAME=MAPPING.yaml")
        if name in out:
            raise ValueError(f"--fmu {v}: {name} given twice")
        out[name] = path
    return out


class _SimTimeAsked(argparse.Action):
    """--sim-time (the default anyway): remember that it was asked for, to note that --can ignores it."""

    def __call__(self, parser, namespace, values, option_string=None):
        namespace.sim_time = True
        namespace.sim_time_asked = True


def register(sub) -> None:
    p = sub.add_parser("graph", help="run a scenario on the ROS 2 node graph (nodes composed in one process, "
                       "or one process per node)")
    p.add_argument("scenario", help="scenario name or YAML path")
    p.add_argument("--out", required=True, help="output folder (summary.json, signals.csv, plots, logs/)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--sim-time", action=_SimTimeAsked, nargs=0, default=True,
                      help="lockstep in sim time, reproducible, as fast as the machine allows (default)")
    mode.add_argument("--realtime", action="store_true", help="wall-clock time (a bench with a real ECU)")
    p.add_argument("--without", nargs="+", metavar="NODE", help="leave nodes out (e.g. bremsomatic_controller)")
    p.add_argument("--can", metavar="SPEC", help="run the retarder command and its inputs through the CAN gateway, "
                   "in real time: 'virtual' (both bus roles in the gateway process) or e.g. 'socketcan:can0' with "
                   "--without bremsomatic_controller (a real ECU on the bus); see doc/can.md")
    p.add_argument("--can-log", metavar="FILE", help="with --can: write every frame to FILE "
                   "(.log candump, .asc, .blf by suffix)")
    p.add_argument("--bag", metavar="PATH", help="record every graph topic into a rosbag2 (MCAP) bag at PATH "
                   "(composed: by the recorder in the container, which takes the messages as handed over)")
    p.add_argument("--bag-process", action="store_true", help="with --bag, composed: the recorder in a process of "
                   "its own (every message to it through DDS)")
    p.add_argument("--fmu", action="append", metavar="NAME=FILE", help="step an FMU in the fmu_node in place of the "
                   "model node NAME (FILE.fmu, with its shipped mapping config/fmu/NAME.yaml), or a mapping FILE.yaml "
                   "(a node NAME of its own); repeatable (doc/fmi.md)")
    p.add_argument("--duration", type=float, metavar="S", help="run only the first S seconds of the scenario "
                   "(sim time); a check whose window the run does not cover is not judged")
    p.add_argument("--no-plots", action="store_true", help="no overview.png and retarder.png (batch runs)")
    p.add_argument("--live", action="store_true", help="serve the graph's topics to the Foxglove app on "
                   "ws://127.0.0.1:8765 (the live_view node, its own process; doc/live.md)")
    p.add_argument("--live-port", type=int, metavar="N", help="--live on port N (default 8765)")
    proc = p.add_mutually_exclusive_group()
    proc.add_argument("--compose", dest="separate", action="store_false", default=False,
                      help="the model nodes (and the CAN gateway) in one process on one executor (default; "
                      "README: the measured comparison)")
    proc.add_argument("--separate", dest="separate", action="store_true",
                      help="one process per node, as `ros2 run` starts them")
    p.add_argument("--rt-priority", type=int, metavar="N",
                   help="real time: run the model nodes SCHED_FIFO at priority N (1..99) if the OS permits")
    p.add_argument("--cpus", metavar="LIST", help="real time: pin the model nodes to these CPUs (e.g. 1 or 0,1)")
    p.add_argument("--lock-memory", action="store_true", help="real time: mlockall the model nodes if permitted")
    p.set_defaults(func=cmd_graph)


def cmd_bench_graph(args) -> int:
    from .bench.plan import check_options, plan, run_bench

    rt = {"rt_priority": args.rt_priority, "cpus": args.cpus, "lock_memory": args.lock_memory}
    try:
        check_options(args.duration, args.sim_duration, args.repeats)
        if args.rt_priority is not None and not 1 <= args.rt_priority <= 99:
            raise ValueError(f"--rt-priority {args.rt_priority}: valid 1 .. 99 (SCHED_FIFO priority)")
        if args.cpus:
            from ..runtime.realtime_settings import parse_cpus

            parse_cpus(args.cpus)
        specs = plan(tuple(args.modes), hog=not args.no_hog, bag=not args.no_bag, dds_only=not args.no_dds_only,
                     live=not args.no_live, rt_runs=not args.no_rt, can=not args.no_can, only=args.only)
    except ValueError as exc:
        print(f"intarder: error: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    result = run_bench(Path(args.out), duration_s=args.duration, sim_duration_s=args.sim_duration, rt=rt,
                       say=lambda *a, **k: print(*a, file=sys.stderr, **k), repeats=args.repeats, specs=specs)
    for name, t in result["targets"].items():
        verdict = {True: "met", False: "MISSED", None: "not measured"}[t["met"]]
        print(f"{name}: {t['figure']} (median; target {t['bound']} {t['target']}, before {t['before']}): {verdict}")
    print(f"wrote {args.out}")
    return ExitCode.OK


def register_bench(bench) -> None:
    from .bench.plan import KEYS

    p = bench.add_parser("graph", help="node graph: rates, timer periods, deadline misses, CPU, latency, sim-time "
                         "speed; every configuration --repeats times round-robin, medians with their range")
    p.add_argument("--out", default="out/bench_graph.json")
    p.add_argument("--duration", type=float, default=60.0, help="real-time run length [s] (1 .. 3600)")
    p.add_argument("--sim-duration", type=float, default=60.0, help="sim-time run length [s] (1 .. 3600)")
    p.add_argument("--repeats", type=int, default=3, metavar="N",
                   help="rounds: every configuration once a round, in turn (1 .. 100; default 3)")
    p.add_argument("--only", nargs="+", metavar="KEY", help=f"only these configurations: {', '.join(KEYS)} (name floor-timer for the ratios to the floor)")
    p.add_argument("--modes", nargs="+", choices=("separate", "composed"), default=["separate", "composed"],
                   help="which process layouts to bench (default both)")
    p.add_argument("--no-hog", action="store_true", help="leave out the runs with a CPU hog")
    p.add_argument("--no-bag", action="store_true", help="leave out the composed run with a bag of every topic")
    p.add_argument("--no-live", action="store_true", help="leave out the runs with the live view")
    p.add_argument("--no-dds-only", action="store_true",
                   help="leave out the composed run with every message through DDS (no in-process delivery)")
    p.add_argument("--no-rt", action="store_true", help="leave out the runs with --rt-priority 80")
    p.add_argument("--no-can", action="store_true", help="leave out the composed run with the CAN gateway")
    p.add_argument("--rt-priority", type=int, metavar="N", help="SCHED_FIFO priority for the model nodes")
    p.add_argument("--cpus", metavar="LIST", help="CPU affinity for the model nodes")
    p.add_argument("--lock-memory", action="store_true", help="mlockall the model nodes")
    p.set_defaults(func=cmd_bench_graph)


def cmd_bench_fmu(args) -> int:
    from ..benchjson import write_bench_json
    from .bench.fmu import fmu_cost

    result = fmu_cost(args.duration, args.steps, graph=not args.no_graph, say=lambda *a: print(*a, file=sys.stderr))
    g = result.get("graph")
    if g is not None:
        verdict = "met" if g["met"] else "MISSED"
        print(f"graph CPU with the cooling FMU / native: {g['graph_cpu_ratio_fmu_to_native']} (target <= 1.5): {verdict}")
    write_bench_json(result, args.out)
    print(f"wrote {args.out}")
    return ExitCode.OK


def register_bench_fmu(bench) -> None:
    p = bench.add_parser("fmu", help="FMUs: doStep cost per model; the composed real-time graph with the cooling FMU "
                         "against the native graph, same sitting (CPU, deadline misses)")
    p.add_argument("--out", required=True, metavar="FILE.json")
    p.add_argument("--duration", type=float, default=30.0, help="each real-time graph run [s]")
    p.add_argument("--steps", type=int, default=5000, help="doStep calls per model")
    p.add_argument("--no-graph", action="store_true", help="only the doStep costs")
    p.set_defaults(func=cmd_bench_fmu)


def cmd_bench_can(args) -> int:
    if args.flood:
        return cmd_bench_can_flood(args)
    if args.processes:
        return cmd_bench_can_processes(args)
    from ..can.bench import run

    res = run(args.out, args.duration or 10.0)
    c = res["cycle"]
    print(f"wrote {args.out}: CPU {c['process_cpu_fraction_of_one_core']:.2f} core, "
          f"{c['frames_per_s']} frames/s, decode median {res['codec_us_median']['decode_us']} us")
    return ExitCode.OK


def cmd_bench_can_processes(args) -> int:
    """`bench can --processes`: the bus server, `intarder ecu`, the plant graph and a listener (bench/can_processes.py)."""
    from .bench.can_processes import run

    res = run(args.out, args.scenario, args.duration or 60.0, virtual=not args.no_virtual)
    for t in res["targets"]:
        verdict = {True: "met", False: "MISSED", None: "not measured"}[t["met"]]
        print(f"{t['figure']}: {t['value']} (target {t['target']}): {verdict}")
    print(f"wrote {args.out}")
    return ExitCode.OK


def cmd_bench_can_flood(args) -> int:
    """`bench can --flood`: the two programs with and without a flood of bad frames (bench/can_flood.py)."""
    from .bench.can_flood import run

    layouts = ("composed", "separate") if args.layout == "both" else (args.layout,)
    res = run(args.out, args.scenario, args.duration or 70.0, args.flood_load, layouts)
    for t in res["targets"]:
        verdict = {True: "met", False: "MISSED", None: "not measured"}[t["met"]]
        print(f"{t['layout']}: {t['figure']}: {t['value']} (target {t['target']}): {verdict}")
    print(f"wrote {args.out}")
    return ExitCode.OK


def register_bench_can(bench) -> None:
    p = bench.add_parser("can", help="CAN roles on the virtual bus: cycle-time error per TX message, codec cost, CPU; "
                         "--processes: plant and ECU programs on one bus served over WebSocket, seen by a listener")
    p.add_argument("--out", required=True, metavar="FILE.json")
    p.add_argument("--duration", type=float, metavar="S",
                   help="timing run [s] (default 10; with --processes the real-time runs, default 60)")
    p.add_argument("--processes", action="store_true", help="bus server, `intarder ecu`, the plant graph and a "
                   "listener process in real time (doc/can.md, 'Across processes')")
    p.add_argument("--scenario", default="mountain_sine", help="with --processes: the scenario (default mountain_sine)")
    p.add_argument("--no-virtual", action="store_true", help="with --processes: leave out the --can virtual run")
    p.add_argument("--flood", action="store_true", help="the two programs with and without a third client flooding "
                   "the bus with bad frames (doc/can.md, 'Bad frames'); default duration 70 s (the flood: 64 s)")
    p.add_argument("--flood-load", type=float, default=0.5, metavar="SHARE",
                   help="with --flood: the flood's share of 250 kbit/s (default 0.5)")
    p.add_argument("--layout", choices=("composed", "separate", "both"), default="both",
                   help="with --flood: the plant graph composed, one process per node, or both (default)")
    p.set_defaults(func=cmd_bench_can)
