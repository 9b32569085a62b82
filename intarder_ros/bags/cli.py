"""`intarder bag info|export|plot|play|record`, `intarder validate` and `intarder bench bag`.

Every subcommand returns 0 on success; a bag that cannot be read or written raises
BagError, which the `intarder` entry prints as one line naming the file or type (exit 2).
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


def _play_live(args) -> int:
    """`bag play --live`: the bag on the live view's WebSocket server, not on DDS."""
    from intarder_ros.live.replay import serve_bag
    from intarder_ros.live.server import DEFAULT_PORT, LiveError, LiveServer, ecu_cutback_degC

    try:
        server = LiveServer(port=DEFAULT_PORT if args.live_port is None else args.live_port,
                            cutback_degC=ecu_cutback_degC()).start()
    except LiveError as err:
        print(f"error: {err}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    try:
        print(f"serving {args.bag} on ws://{server.host}:{server.port} (Foxglove WebSocket)", file=sys.stderr, flush=True)
        t0 = time.monotonic()
        r = serve_bag(args.bag, server, rate=args.rate, topics=args.topics, loop=args.loop, delay_s=args.delay,
                      wait_for_client_s=args.wait_for_subscribers)
        print(f"served {r.served} of {r.fed} messages (1 kHz topics decimated) on {len(r.topics)} topics in "
              f"{time.monotonic() - t0:.1f} s (latest message {r.worst_late_s * 1e3:.1f} ms late)", file=sys.stderr)
    finally:
        server.stop()
    return 0


def cmd_play(args) -> int:
    if args.live or args.live_port is not None:
        return _play_live(args)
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


def cmd_preview(args) -> int:
    from intarder_ros.live.layout import draw

    print(draw(args.bag, args.out))
    return 0


def cmd_record(args) -> int:
    """Runs the bag_recorder node: a node is a layer above bags/, so the top-level `intarder` entry
    hands its runner in as args.run_recorder."""
    from rclpy.parameter import Parameter

    overrides = [
        Parameter("output", value=str(args.output)),
        Parameter("duration", value=float(args.duration)),
        Parameter("timestamp", value="header" if args.header_stamps else "receive"),
        Parameter("compress", value=not args.no_compress),
        Parameter("use_sim_time", value=bool(args.sim_time)),
    ]
    if args.topics:
        overrides.append(Parameter("topics", value=list(args.topics)))
    return args.run_recorder(parameter_overrides=overrides)


def register(subparsers) -> None:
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

    p = sub.add_parser("play", help="republish a bag with its recorded timing")
    p.add_argument("bag")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (2 = twice as fast), default 1")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    p.add_argument("--loop", action="store_true", help="play again and again (until Ctrl-C)")
    p.add_argument(
        "--clock", type=float, nargs="?", const=1000.0, default=None, metavar="HZ",
        help="publish /clock (bag time) at HZ per second of bag time (default 1000), "
        "for nodes with use_sim_time; replaces a recorded /clock",
    )
    p.add_argument("--delay", type=float, default=0.5, metavar="S", help="wait before the first message, default 0.5 s")
    p.add_argument(
        "--wait-for-subscribers", type=float, default=0.0, metavar="S",
        help="first wait up to S s until every topic has a subscriber (with --live: until a client subscribed)",
    )
    p.add_argument("--live", action="store_true", help="serve the bag to the Foxglove app on ws://127.0.0.1:8765, "
                   "as `intarder graph --live` serves a run (doc/live.md), instead of publishing it on ROS")
    p.add_argument("--live-port", type=int, metavar="N", help="--live on port N (default 8765)")
    p.set_defaults(func=cmd_play)

    p = sub.add_parser("preview", help="the live view's Foxglove layout panels drawn from a bag, as one PNG")
    p.add_argument("bag")
    p.add_argument("--out", required=True, metavar="FILE.png")
    p.set_defaults(func=cmd_preview)

    p = sub.add_parser("record", help="run the bag_recorder node here, until Ctrl-C or --duration")
    p.add_argument("output", help="bag folder to create (must not exist)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="default: the graph's topics, /diagnostics, /clock")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S s (wall time)")
    p.add_argument("--sim-time", action="store_true", help="use_sim_time: stamp with /clock time")
    p.add_argument("--header-stamps", action="store_true", help="stamp with header.stamp instead of receive time")
    p.add_argument("--no-compress", action="store_true", help="do not zstd-compress the MCAP chunks")
    p.set_defaults(func=cmd_record)

    from intarder_ros.bags.validate import register as register_validate

    register_validate(subparsers)  # top level: `intarder validate BAG --model ...`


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
