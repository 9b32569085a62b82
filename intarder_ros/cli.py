"""The `intarder` command: one entry point, one subcommand module per area.

build_parser() calls each area's `register(subparsers)` (and `register_bench(bench)`), which adds
its subcommands and sets `func` on each parser; `func(args)` returns the exit code. A command
is registered by the layer that owns its work: `bench can` by graph/cli.py (its --processes run
starts graphs), `bag play` and `bag preview` by live/cli.py, `params` by readme.py (--write
rewrites the docs), and here `bag record`, as it runs the bag_recorder node (a layer above bags/,
with no command module of its own), and `sim`'s run (sim/cli.py) with its scenario's `reference:`
judged (compare/, a layer above sim/).
"""
from __future__ import annotations

import os
import signal
import sys

from .exit_codes import ExitCode

# only modules the interpreter has loaded already (exit_codes needs only enum, which site loads): a Ctrl-C
# while this module loads has almost no window; the command modules are imported inside build_parser(),
# called in main(), where Ctrl-C is handled


def cmd_bag_record(args) -> int:
    """`intarder bag record`: the bag_recorder node in this process, its parameters from the flags."""
    import math

    from rclpy.parameter import Parameter

    from .bags.errors import BagError

    if not (math.isfinite(args.duration) and 0.0 <= args.duration <= 1e6):
        raise BagError(f"--duration {args.duration}: valid 0 .. 1e6 [s wall] (0: until Ctrl-C)")
    from .nodes.bag_recorder import run

    overrides = [
        Parameter("output", value=str(args.output)),
        Parameter("duration", value=float(args.duration)),
        Parameter("timestamp", value="header" if args.header_stamps else "receive"),
        Parameter("compress", value=not args.no_compress),
        Parameter("use_sim_time", value=bool(args.sim_time)),
    ]
    if args.topics:
        overrides.append(Parameter("topics", value=list(args.topics)))
    return run(parameter_overrides=overrides)


def cmd_sim(args) -> int:
    """`intarder sim`: the run (sim/cli.py), then, for a scenario that names a `reference:`, its
    signals judged against that run (compare/, a layer above sim/) like an expect check: the verdict
    goes into summary.json (`reference`) and the exit code (doc/compare.md)."""
    from .compare.judge import judge_reference
    from .sim import cli as sim_cli

    run = sim_cli.simulate(args)
    if not isinstance(run, sim_cli.SimRun):
        return run  # bad input: the exit code
    ref, ref_code = judge_reference(run.scenario, run.result.summary, run.result.signals, run.result.units,
                                    run.out, params=run.params)
    if ref is not None:
        run.result.summary["reference"] = ref
    code = sim_cli.report(run)  # says the reference's verdict too, before the checks
    return max(code, ExitCode(ref_code))


def register_bag_record(bag_commands) -> None:
    """`bag record`, in the `bag` command's subparsers (bags/cli.py's register returns them)."""
    p = bag_commands.add_parser("record", help="run the bag_recorder node here, until Ctrl-C or --duration")
    p.add_argument("output", help="bag folder to create (must not exist)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="default: the graph's topics, /diagnostics, /clock")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s (wall time)")
    p.add_argument("--sim-time", action="store_true", help="use_sim_time: stamp with /clock time")
    p.add_argument("--header-stamps", action="store_true", help="stamp with header.stamp instead of receive time")
    p.add_argument("--no-compress", action="store_true", help="do not zstd-compress the MCAP chunks")
    p.set_defaults(func=cmd_bag_record)


def build_parser():
    """Every command, in the order of `intarder --help` (and `intarder bench --help`)."""
    import argparse

    from . import readme
    from .analysis import cli as analysis_cli
    from .bags import cli as bags_cli
    from .can import cli as can_cli
    from .compare import cli as compare_cli
    from .fmi import cli as fmi_cli
    from .graph import cli as graph_cli
    from .graph import ecu_program
    from .live import cli as live_cli
    from .sim import cli as sim_cli
    from .sweep import cli as sweep_cli

    parser = argparse.ArgumentParser(
        prog="intarder",
        description="ZF-Intarder retarder HIL/SIL emulation: simulate, run the node graph, analyse.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    bench_parser = sub.add_parser("bench", help="benchmarks that write their figures as JSON")
    bench = bench_parser.add_subparsers(dest="bench", required=True, metavar="WHAT")
    sim_cli.register_bench(bench)  # bench sim
    sim_cli.register(sub).set_defaults(func=cmd_sim)  # sim (its reference judged here), scenarios
    readme.register(sub)  # params
    analysis_cli.register_bench(bench)  # bench frf
    analysis_cli.register(sub)  # frf, fit, report
    bags_cli.register_bench(bench)  # bench bag
    bag_commands = bags_cli.register(sub)  # bag info|export|plot, validate
    live_cli.register_bag(bag_commands)  # bag play, bag preview
    register_bag_record(bag_commands)  # bag record
    can_cli.register(sub)  # can info, can serve
    graph_cli.register_bench_can(bench)  # bench can
    graph_cli.register_bench(bench)  # bench graph
    graph_cli.register_bench_fmu(bench)  # bench fmu
    graph_cli.register(sub)  # graph
    ecu_program.register(sub)  # ecu: the emulated ECU on its own side of a CAN bus
    sweep_cli.register_bench(bench)  # bench sweep
    sweep_cli.register(sub)  # sweep, sweeps
    compare_cli.register_bench(bench)  # bench compare
    compare_cli.register(sub)  # compare
    fmi_cli.register(sub)  # fmu build|list|info
    return parser


# The package's own error types: each means bad input (a file, key, value or argument) and carries
# a one-line message naming it. main() prints that line and exits 2. A class is looked up only in
# a module already imported: an error type whose module never loaded cannot have been raised.
INPUT_ERRORS = (
    ("intarder_ros.sim.scenario", "ScenarioError"),
    ("intarder_ros.models.params", "ParameterError"),
    ("intarder_ros.sweep.errors", "SweepError"),
    ("intarder_ros.bags.errors", "BagError"),
    ("intarder_ros.bags.validate_spec", "ValidationError"),
    ("intarder_ros.can.config", "ConfigError"),
    ("intarder_ros.can.dbc", "CodecError"),
    ("intarder_ros.fmi.errors", "FmuError"),
)


def input_error_types() -> tuple[type, ...]:
    found = (getattr(sys.modules.get(mod), name, None) for mod, name in INPUT_ERRORS)
    return tuple(cls for cls in found if isinstance(cls, type))


def _bad_input(exc: Exception) -> int:
    print(f"intarder: error: {' '.join(str(exc).split())}", file=sys.stderr)
    return ExitCode.BAD_INPUT


def _stdout_gone() -> bool:
    """True when stdout is a pipe whose reader has closed it (or cannot be looked at)."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & select.POLLERR for _fd, ev in poller.poll(0))
    except (OSError, ValueError, AttributeError):  # no real file descriptor (a test's captured stdout)
        return True


def _stdout_closed() -> int:
    """The reader of stdout went away: stop quietly, as the tools of a pipeline do."""
    try:  # the interpreter flushes stdout at exit: let that go to /dev/null instead of failing again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # no real file descriptor (a test's captured stdout)
        pass
    return ExitCode.STDOUT_CLOSED


_sigint = {"seen": False}


REDELIVER_S = 0.05  # [s] a Ctrl-C that came inside a compiler callback is delivered again this much later


# importlib's module-lock bookkeeping: a module lock's weakref callback runs _lock_unlock_module's
# kind of code, and an exception raised in a weakref callback is printed and dropped (seen once in CI:
# `intarder params` interrupted 0.2 s after its start printed a traceback from _lock_unlock_module)
_IMPORT_LOCK_CODE = ("_lock_unlock_module", "cb", "_get_module_lock", "acquire", "release")


def _in_compiler_callback(frame) -> bool:
    """True while Python runs code of llvmlite (numba loading or compiling a kernel calls back into
    Python from C), or importlib's module-lock bookkeeping: an exception raised there is printed and
    dropped (ctypes, weakref callbacks), so a KeyboardInterrupt raised there would be a traceback and a
    lost Ctrl-C."""
    if frame is not None and frame.f_code.co_filename == "<frozen importlib._bootstrap>" \
            and frame.f_code.co_name in _IMPORT_LOCK_CODE:
        return True
    while frame is not None:
        if "llvmlite" in frame.f_code.co_filename:
            return True
        frame = frame.f_back
    return False


def _interrupt_once(signum, frame):
    """SIGINT handler: the first Ctrl-C raises KeyboardInterrupt, later ones are ignored while we exit.
    One that comes inside a compiler callback (or importlib's lock bookkeeping) is sent again
    REDELIVER_S later, outside it."""
    if _in_compiler_callback(frame):
        import threading

        threading.Timer(REDELIVER_S, os.kill, (os.getpid(), signal.SIGINT)).start()
        return
    _sigint["seen"] = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


def _exit_quietly(signum, frame):
    """SIGINT handler once the command is done and the process is exiting: end now, no traceback."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # a closed pipe: nothing left to say
            pass
    os._exit(ExitCode.INTERRUPTED)


def _interrupted() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C while we say so
    print("interrupted", file=sys.stderr)
    return ExitCode.INTERRUPTED


def main(argv: list[str] | None = None) -> int:
    """Run one `intarder` command; returns its exit code.

    Bad input that a command reports with one of the package's error types (INPUT_ERRORS)
    is one line, `intarder: error: ...`, and exit code 2. A closed stdout (`| head`) ends
    the command quietly with 141. Ctrl-C at any point (importing a command's modules,
    parsing, running) is one line, "interrupted", and exit code 130, never a traceback;
    a second Ctrl-C while exiting is ignored. A command may install its own SIGINT
    handling while it runs. As the program (`argv` None: the console script), a Ctrl-C
    after the command ended exits at once with 130; called with `argv` (tests, other
    code), the caller's SIGINT handler is restored.
    """
    previous = None
    _sigint["seen"] = False
    try:
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            previous = signal.signal(signal.SIGINT, _interrupt_once)
        parser = build_parser()
        args = parser.parse_args(argv)
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed stdout shows here at the latest (BrokenPipeError), not at exit
        return code
    except SystemExit:  # argparse: --help, or a usage error (exit 2, its own message on stderr)
        try:
            sys.stdout.flush()
        except BrokenPipeError:
            return _stdout_closed()
        raise
    except KeyboardInterrupt:
        return _interrupted()
    except BrokenPipeError:
        if not _stdout_gone():  # another pipe broke (a child process's): not ours to hide
            raise
        return _stdout_closed()
    except Exception as exc:
        if isinstance(exc, input_error_types()) and not _sigint["seen"]:
            return _bad_input(exc)
        if not _sigint["seen"]:
            raise
        # the Ctrl-C broke something on its way: an extension module's import turns the
        # KeyboardInterrupt into an ImportError (numpy: "PyCapsule_Import could not import module")
        return _interrupted()
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, _exit_quietly if argv is None else previous)


if __name__ == "__main__":
    sys.exit(main())
