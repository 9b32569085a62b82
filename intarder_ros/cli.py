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
    "intarder_ros.nodes.cli",  # graph, bench graph
    "intarder_ros.nodes.ecu_program",  # ecu: the emulated ECU on its own side of a CAN bus
    "intarder_ros.sweep.cli",  # sweep, sweeps, bench sweep
]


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
    return parser


INTERRUPTED = 130  # exit code after Ctrl-C (128 + SIGINT), as a shell reports it


_sigint = {"seen": False}


def _interrupt_once(signum, frame):
    """SIGINT handler: the first Ctrl-C raises KeyboardInterrupt, later ones are ignored while we exit."""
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

    Ctrl-C at any point (importing a command's modules, parsing, running) is one line,
    "interrupted", and exit code 130, never a traceback; a second Ctrl-C while exiting is
    ignored. A command may install its own SIGINT handling while it runs. As the program
    (`argv` None: the console script), a Ctrl-C after the command ended exits at once with
    130; called with `argv` (tests, other code), the caller's SIGINT handler is restored.
    """
    previous = None
    _sigint["seen"] = False
    try:
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            previous = signal.signal(signal.SIGINT, _interrupt_once)
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return _interrupted()
    except Exception:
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
