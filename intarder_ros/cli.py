"""The `intarder` command: one entry point, one subcommand module per area.

Each module in COMMAND_MODULES has `register(subparsers)`, which adds its
subcommand(s) and sets `func` on the parser; `func(args)` returns the exit code.
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMAND_MODULES = [
    "intarder_ros.sim.cli",  # sim, bench sim, params
    "intarder_ros.analysis.cli",
    "intarder_ros.bags.cli",
    "intarder_ros.can.cli",
    "intarder_ros.nodes.cli",  # graph, bench graph
    "intarder_ros.sweep.cli",  # sweep, sweeps, bench sweep
]


def build_parser() -> argparse.ArgumentParser:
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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
