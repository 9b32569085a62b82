"""`intarder bag play` and `intarder bag preview`: the bag commands the live view serves or draws.

They are registered here, in the `bag` group bags/cli.py makes, because their work uses live/,
which sits above bags/ (live/ reads bags; bags/ never imports live/): `bag play --live` serves a
bag on the live view's WebSocket server (replay.py), `bag preview` draws the live view's layout
from one (layout.py). Plain `bag play` republishes on ROS with bags' player (bags/cli.py's
play_on_ros).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from ..exit_codes import ExitCode


def play_live(args) -> int:
    """`bag play --live`: the bag on the live view's WebSocket server, not on DDS."""
    from .replay import serve_bag
    from .server import DEFAULT_PORT, LiveError, LiveServer, ecu_cutback_degC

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
    return ExitCode.OK


def cmd_play(args) -> int:
    if args.live or args.live_port is not None:
        return play_live(args)
    from ..bags.cli import play_on_ros

    return play_on_ros(args)


def cmd_preview(args) -> int:
    from ..bags.errors import BagError
    from .layout import draw

    check_figure_out(args.out)  # before reading the bag (20 s for a long run), not after
    if not Path(args.bag).exists():
        raise BagError(f"{args.bag}: no such bag (a folder or an .mcap file)")
    print(draw(args.bag, args.out))
    return ExitCode.OK


def check_figure_out(out: str) -> None:
    """`--out FILE`: a BagError (exit 2, one line) unless FILE's folder exists and matplotlib writes its
    format (png, pdf, svg, ... by suffix)."""
    from matplotlib.backend_bases import FigureCanvasBase

    from ..bags.errors import BagError

    path = Path(out)
    formats = sorted(FigureCanvasBase.get_supported_filetypes())
    fmt = path.suffix[1:].lower()
    if fmt not in formats:
        raise BagError(f"--out {out}: format {fmt or '(no suffix)'!r} not supported; valid suffixes: "
                       f"{', '.join('.' + f for f in formats)}")
    if path.is_dir():
        raise BagError(f"--out {out}: is a folder; give a file, e.g. {path / 'preview.png'}")
    if not path.resolve().parent.is_dir():
        raise BagError(f"--out {out}: folder {path.parent} does not exist; create it or give an existing one")


def register_bag(sub) -> None:
    """`bag play` and `bag preview`, in the `bag` command's subparsers `sub` (bags/cli.py's register)."""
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
