"""`intarder bag info|export|plot`, `intarder validate` and `intarder bench bag`; `bag play` on ROS.

Every subcommand returns 0 on success; a bag that cannot be read or written raises
BagError, which the `intarder` entry prints as one line naming the file or type (exit 2).
The other `bag` commands join the `bag` group register() makes, from the layer their work
sits in (bags/ imports neither): `bag play` and `bag preview` from live/cli.py (the live
view's server and layout; plain `bag play` runs play_on_ros below), `bag record` from the
`intarder` entry (cli.py: the bag_recorder node).
"""
from __future__ import annotations

import json
import sys
import time

from ..exit_codes import ExitCode


def cmd_info(args) -> int:
    from intarder_ros.bags.info import bag_info, format_info

    info = bag_info(args.bag)
    print(json.dumps(info.as_dict(), indent=2) if args.json else format_info(info))
    return 0


def cmd_export(args) -> int:
    from intarder_ros.bags.export import export_csv

    for path in export_csv(args.bag, args.csv, args.topics):
        print(path)
    return 0


def cmd_plot(args) -> int:
    from intarder_ros.bags.plots import plot_bag

    for path in plot_bag(args.bag, args.out, args.topics):
        print(path)
    return 0


def play_on_ros(args) -> int:
    """`bag play` without --live (live/cli.py's cmd_play calls it): republish on ROS with bags' player."""
    import rclpy

    from intarder_ros.bags.player import ACK_TIMEOUT_S, play

    rclpy.init()
    try:
        t0 = time.monotonic()
        result = play(
            args.bag,
            rate=args.rate,
            topics=args.topics,
            loop=args.loop,
            clock_hz=args.clock or 0.0,
            delay_s=args.delay,
            wait_for_subscribers_s=args.wait_for_subscribers,
        )
        print(
            f"published {result.published} messages on {len(result.topics)} topics in "
            f"{time.monotonic() - t0:.1f} s (latest message {result.worst_late_s * 1e3:.1f} ms late)",
            file=sys.stderr,
        )
        if result.unacked_topics:
            print(f"warning: not acknowledged by every reliable subscriber within "
                  f"{ACK_TIMEOUT_S:.0f} s: {', '.join(result.unacked_topics)}", file=sys.stderr)
    finally:
        rclpy.try_shutdown()
    return 0


def register(subparsers):
    """`bag info|export|plot` and `validate`; returns the `bag` command's subparsers, which the
    commands of live/cli.py and cli.py join (see the module doc)."""
    bag = subparsers.add_parser("bag", help="record, play, inspect, export and plot rosbag2 bags")
    sub = bag.add_subparsers(dest="bag_command", required=True, metavar="SUBCOMMAND")

    p = sub.add_parser("info", help="duration, start/end, per topic type, count and rate")
    p.add_argument("bag", help="bag folder (or a lone .mcap file)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("export", help="one CSV per topic, numeric fields, units in the header")
    p.add_argument("bag")
    p.add_argument("--csv", required=True, metavar="DIR", help="output folder")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("plot", help="one PNG per topic, time axis in s")
    p.add_argument("bag")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    p.set_defaults(func=cmd_plot)

    from intarder_ros.bags.validate import register as register_validate

    register_validate(subparsers)  # top level: `intarder validate BAG --model ...`
    return sub


def cmd_bench(args) -> int:
    from intarder_ros.bags.bench import run

    figures = run(args.out, args.duration)
    print(json.dumps(figures, indent=2))
    return ExitCode.OK if figures["lost"] == 0 else ExitCode.CHECK_FAILED


def register_bench(bench_subparsers) -> None:
    p = bench_subparsers.add_parser("bag", help="record 3 x 1 kHz JointState topics: loss, recorder CPU, bag size")
    p.add_argument("--out", required=True, metavar="FILE.json")
    p.add_argument("--duration", type=float, default=60.0, metavar="S", help="default 60 s")
    p.set_defaults(func=cmd_bench)
