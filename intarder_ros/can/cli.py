"""`intarder can info` (what each bus role claims, sends and reads), `intarder can stats LOG` (the cycle
figures of a log: stats.py) and `intarder can serve`.

`intarder bench can` is graph/cli.py's: its --processes run starts graphs (a layer above can/).
"""
from __future__ import annotations

import json
import sys

from ..exit_codes import ExitCode


def role_plan(config: str | None = None) -> dict:
    """Per role: claimed addresses, periodic TX (ID, period), on-request TX and RX, from the config and the DBC."""
    from .config import ROLES, load_role_config
    from .dbc import load as load_codec

    codec = load_codec()
    out = {}
    for role in ROLES:
        cfg = load_role_config(role, config)
        cfg.validate(codec)
        out[role] = {
            "nodes": {n.name: f"{n.address:#04x}" for n in cfg.nodes.values()},
            "tx": [{"message": e.message, "sender": e.sender,
                    "id": f"{codec.frame_id(e.message, sa=cfg.nodes[e.sender].address):#010x}",
                    "period_ms": e.period_ms or codec.message(e.message).cycle_time} for e in cfg.tx],
            "on_request": [{"message": e.message, "sender": e.sender} for e in cfg.on_request],
            "rx": [{"message": e.message, "sender": e.sender, "watch": e.watch, "not_available": e.not_available,
                    "not_available_s": e.not_available_s if e.not_available_s is not None else max(
                        cfg.timeout_s, 3.0 * (e.period_ms or codec.message(e.message).cycle_time or 1000) / 1000.0),
                    "safe_values": e.safe_values} for e in cfg.rx],
            "timeout_s": cfg.timeout_s,
            "raw_passthrough": cfg.raw_passthrough,
            "answers_per_s": cfg.answers_per_s,
        }
    return out


def counts_explained() -> dict:
    """What each receive count means: per RX message (rx.RX_KINDS) and per role (status.STAT_TEXT)."""
    from .rx import RX_KIND_TEXT
    from .status import STAT_TEXT

    return {"per_message": dict(RX_KIND_TEXT), "per_role": dict(STAT_TEXT)}


def _print_counts() -> None:
    c = counts_explained()
    print("counts (/diagnostics: <role>.rx <MESSAGE> = 'valid=.. not_available=.. ...', <role>.cycle tx|rx <MESSAGE> "
          "= 'count=.. p50_ms=.. late=.. missing=..' and <role>.<counter>; summary.json: can.rx.<role>.<MESSAGE>, "
          "can.tx.<role>.<MESSAGE>, can.other.<role>; cycle figures: doc/can.md):")
    print("  per RX message:")
    for k, text in c["per_message"].items():
        print(f"    {k:<14} {text}")
    print("  per role:")
    for k, text in c["per_role"].items():
        print(f"    {k:<18} {text}")


def cmd_info(args) -> int:
    from .config import ConfigError

    try:
        plan = role_plan(args.config)
    except (ConfigError, OSError) as exc:
        print(f"intarder: error: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    if args.json:
        print(json.dumps({**plan, "counts": counts_explained()}, indent=2))
        return 0
    for role, p in plan.items():
        print(f"role {role}: claims " + ", ".join(f"{n} {a}" for n, a in p["nodes"].items())
              + f"; silence timeout {p['timeout_s']} s; raw frames {'allowed' if p['raw_passthrough'] else 'refused'}"
              + f"; at most {p['answers_per_s']:g} answers a second")
        for t in p["tx"]:
            print(f"  tx {t['message']:<6} {t['id']} every {t['period_ms']:>5} ms from {t['sender']}")
        for t in p["on_request"]:
            print(f"  tx {t['message']:<6} on request from {t['sender']}")
        for r in p["rx"]:
            na = "not available: hold" if r["not_available"] == "hold" else (
                f"not available: safe after {r['not_available_s']:g} s"
                + (f", then {r['safe_values']}" if r["safe_values"] else " (then not available)"))
            print(f"  rx {r['message']:<6} from {r['sender'] or 'any'}{'' if r['watch'] else ' (not watched)'}; {na}")
    _print_counts()
    return 0


def cmd_stats(args) -> int:
    from .config import ConfigError
    from .stats import MAX_TOLERANCE, LogError, format_stats, log_stats

    if not 0.0 < args.tolerance <= MAX_TOLERANCE:
        print(f"intarder: error: --tolerance {args.tolerance:g}: valid 0 < tolerance <= {MAX_TOLERANCE:g} "
              "(cycles a frame may be late by)", file=sys.stderr)
        return ExitCode.BAD_INPUT
    try:
        doc = log_stats(args.log, args.config, args.tolerance)
    except (LogError, ConfigError, OSError) as exc:
        print(f"intarder: error: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    print(json.dumps(doc, indent=2) if args.json else "\n".join(format_stats(doc)))
    return ExitCode.OK


def cmd_serve(args) -> int:
    from .serve import main

    return main(["--port", str(args.port), "--host", args.host, "--channel", args.channel])


def register(sub) -> None:
    p = sub.add_parser("can", help="CAN gateway: what each bus role claims, sends and reads")
    csub = p.add_subparsers(dest="can_command", required=True, metavar="WHAT")
    info = csub.add_parser("info", help="claimed addresses, TX messages with ID and period, RX messages per role")
    info.add_argument("--config", help="role/TX YAML (default: the package's config/can_gateway.yaml)")
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(func=cmd_info)
    from .cycles import LATE_TOLERANCE

    stats = csub.add_parser("stats", help="per message of a CAN log (.asc, .blf, .log, ...): frames, cycle "
                            "p50/p99/max against its cycle, late and missing frames (doc/can.md)")
    stats.add_argument("log", metavar="LOG", help="a log python-can reads, by its suffix (.asc, .blf, .log, .trc, ...)")
    stats.add_argument("--json", action="store_true", help="print JSON")
    stats.add_argument("--tolerance", type=float, default=LATE_TOLERANCE,
                       help=f"late: an interval over cycle * (1 + TOLERANCE) (default {LATE_TOLERANCE:g})")
    stats.add_argument("--config", help="role/TX YAML whose periods judge the gateway's IDs "
                       "(default: the package's config/can_gateway.yaml)")
    stats.set_defaults(func=cmd_stats)
    from .bus import DEFAULT_REMOTE_PORT, DEFAULT_VIRTUAL_CHANNEL
    from .serve import DEFAULT_HOST

    serve = csub.add_parser("serve", help="serve one CAN bus over WebSocket (python-can-remote) that several "
                            "processes join with --can remote:ws://HOST:PORT/; NO authentication: loopback only")
    serve.add_argument("--port", type=int, default=DEFAULT_REMOTE_PORT,
                       help=f"TCP port (default {DEFAULT_REMOTE_PORT}; 0: any free port, printed)")
    serve.add_argument("--host", default=DEFAULT_HOST,
                       help=f"address to listen on (default {DEFAULT_HOST}); the server has no authentication: "
                       "never beyond loopback on a vehicle or office network without a firewall")
    serve.add_argument("--channel", default=DEFAULT_VIRTUAL_CHANNEL, help="name of the served virtual channel")
    serve.set_defaults(func=cmd_serve)
