"""The `intarder` command: one entry point, one subcommand module per area.

Each module in COMMAND_MODULES has `register(subparsers)`, which adds its
subcommand(s) and sets `func` on the parser; `func(args)` returns the exit code.
"""
from __future__ import annotations

import os
import signal
import sys

# only modules the interpreter has loaded already: a Ctrl-C while this module loads has almost no window;
# the command modules are imported inside main(), where Ctrl-C is handled

COMMAND_MODULES = [
    "intarder_ros.sim.cli",  # sim, bench sim, params
    "intarder_ros.analysis.cli",
    "intarder_ros.bags.cli",
    "intarder_ros.can.cli",
    "intarder_ros.graph.cli",  # graph, bench graph
    "intarder_ros.graph.ecu_program",  # ecu: the emulated ECU on its own side of a CAN bus
    "intarder_ros.sweep.cli",  # sweep, sweeps, bench sweep
    "intarder_ros.compare.cli",  # compare, bench compare
]


def _run_recorder(**kwargs) -> int:
    """`intarder bag record`: the bag_recorder node (nodes/ sits above bags/, so it is wired here)."""
    from .nodes.bag_recorder import run

    return run(**kwargs)


def _rewrite_params_doc(path=None):
    """`intarder params --write`: the docs generator (readme.py, the top layer, so it is wired here)."""
    from .readme import update_parameter_table

    return update_parameter_table(path)


# The only arrows up: work that sits in a layer above a command's own area (test_layers). The
# area's CLI module finds it on its parsed arguments (args.run_recorder, ...), handed in here.
def _run_can_processes_bench(*args, **kwargs):
    from intarder_ros.graph.bench.can_processes import run

    return run(*args, **kwargs)


def _judge_reference(*args, **kwargs):
    """`intarder sim` of a scenario with `reference:`: the comparison (compare/) sits above sim/."""
    from .compare.judge import judge_reference

    return judge_reference(*args, **kwargs)


UPWARD = {"run_recorder": _run_recorder, "rewrite_params_doc": _rewrite_params_doc,
          "run_can_processes_bench": _run_can_processes_bench, "judge_reference": _judge_reference}


def build_parser():
    import argparse
    import importlib

    parser = argparse.ArgumentParser(
        prog="intarder",
        description="ZF-Intarder retarder HIL/SIL emulation: simulate, run the node graph, analyse.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    bench = None
    for name in COMMAND_MODULES:
        mod = importlib.import_module(name)
        if hasattr(mod, "register_bench"):
            if bench is None:
                bench_parser = sub.add_parser("bench", help="benchmarks that write their figures as JSON")
                bench = bench_parser.add_subparsers(dest="bench", required=True, metavar="WHAT")
            mod.register_bench(bench)
        mod.register(sub)
    parser.set_defaults(**UPWARD)
    return parser


INTERRUPTED = 130  # exit code after Ctrl-C (128 + SIGINT), as a shell reports it
BAD_INPUT = 2  # a bad file, argument or value: one line naming it and the valid range
STDOUT_CLOSED = 141  # stdout closed by the reader (`intarder params | head`): 128 + SIGPIPE, as a shell reports it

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
)


def input_error_types() -> tuple[type, ...]:
    found = (getattr(sys.modules.get(mod), name, None) for mod, name in INPUT_ERRORS)
    return tuple(cls for cls in found if isinstance(cls, type))


def _bad_input(exc: Exception) -> int:
    print(f"intarder: error: {' '.join(str(exc).split())}", file=sys.stderr)
    return BAD_INPUT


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
    return STDOUT_CLOSED


_sigint = {"seen": False}


REDELIVER_S = 0.05  # [s] a Ctrl-C that came inside a compiler callback is delivered again this much later


def _in_compiler_callback(frame) -> bool:
    """True while Python runs code of llvmlite (numba loading or compiling a kernel calls back into
    Python from C): ctypes prints an exception raised in such a callback and drops it, so a
    KeyboardInterrupt raised there would be a traceback and a lost Ctrl-C."""
    while frame is not None:
        if "llvmlite" in frame.f_code.co_filename:
            return True
        frame = frame.f_back
    return False


def _interrupt_once(signum, frame):
    """SIGINT handler: the first Ctrl-C raises KeyboardInterrupt, later ones are ignored while we exit.
    One that comes inside a compiler callback is sent again REDELIVER_S later, outside it."""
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
    os._exit(INTERRUPTED)


def _interrupted() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C while we say so
    print("interrupted", file=sys.stderr)
    return INTERRUPTED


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
