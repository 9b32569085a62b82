"""`intarder can stats LOG`: the cycle figures of every message in a CAN log that python-can reads
(.asc, .blf, .log candump, .trc, .csv, .mf4, .db), as a bus role reports them for its own messages.

Each frame is named by the DBC (PGN, with its source address: `ERC1@0x10`) and judged by one
can.cycles.CycleStats on the log's own timestamps, against the period the gateway's TX plan gives
that CAN ID (`config/can_gateway.yaml`: its `period_ms`, else the DBC's GenMsgCycleTime), or the
DBC's cycle for an ID outside the plan. The record ends at the log's last frame (a message that stopped
before has its missing frames counted up to there). J1939 protocol frames (address claim, request,
transport protocol, acknowledgement), messages sent on request and IDs the DBC does not know are
counted only.
"""
from __future__ import annotations

from pathlib import Path

import can

from . import j1939
from .cycles import LATE_TOLERANCE, CycleStats

PROTOCOL_NAMES = {j1939.PGN_ADDRESS_CLAIM: "AddressClaim", j1939.PGN_REQUEST: "Request",
                  j1939.PGN_TP_CM: "TP.CM", j1939.PGN_TP_DT: "TP.DT", j1939.PGN_ACK: "Acknowledgement"}
MAX_TOLERANCE = 10.0  # --tolerance: at most 10 cycles' lateness


class LogError(ValueError):
    """A log that cannot be read: the message names the file and what is wrong (exit 2)."""


def readable_suffixes() -> tuple[str, ...]:
    from can.io.player import MESSAGE_READERS

    return tuple(sorted(MESSAGE_READERS))


def planned_periods(config: str | None = None) -> dict[int, float]:
    """CAN ID -> period [s] of every periodic frame in the gateway's TX plan (both roles)."""
    from .config import ROLES, load_role_config
    from .dbc import load as load_codec

    codec = load_codec()
    out = {}
    for role in ROLES:
        cfg = load_role_config(role, config)
        for e in cfg.tx:
            period_ms = e.period_ms or codec.message(e.message).cycle_time
            if period_ms:
                out[codec.frame_id(e.message, sa=cfg.nodes[e.sender].address)] = period_ms / 1000.0
    return out


def _frames(path: Path) -> list[can.Message]:
    if not path.is_file():
        raise LogError(f"{path}: no such log file")
    suffix = path.suffix.lower()
    if suffix not in readable_suffixes():
        raise LogError(f"{path}: python-can reads {', '.join(readable_suffixes())} (by the suffix), not {suffix or 'no suffix'!r}")
    try:
        return list(can.LogReader(str(path)))
    except Exception as exc:  # each reader fails its own way (ValueError, struct.error, BLFParseError, ...)
        raise LogError(f"{path}: not a readable {suffix} log ({type(exc).__name__}: {exc})") from None


def _name(codec, can_id: int, extended: bool) -> tuple[str, object]:
    """(kind, key): ("protocol", name), ("message", DBC message) or ("unknown", ID text)."""
    if not extended:
        return "unknown", f"{can_id:#05x} (11-bit)"
    fid = j1939.unpack_id(can_id)
    if fid.pgn in PROTOCOL_NAMES:
        return "protocol", PROTOCOL_NAMES[fid.pgn]
    msg = codec.by_pgn(fid.pgn)
    return ("message", msg) if msg is not None else ("unknown", f"{can_id:#010x}")


def _key(name: str, can_id: int) -> str:
    """ERC1@0x10; a destination-specific message with its destination too: TSC1@0x0b>0x10."""
    fid = j1939.unpack_id(can_id)
    da = f">{fid.da:#04x}" if j1939.is_pdu1(fid.pgn) and fid.da != j1939.ADDRESS_GLOBAL else ""
    return f"{name}@{fid.sa:#04x}{da}"


def log_stats(path: str | Path, config: str | None = None, tolerance: float = LATE_TOLERANCE) -> dict:
    """The figures of the log at `path` (module docstring): {"log", "frames", "span_s", "tolerance",
    "messages": {"ERC1@0x10": {"id", "message", "sa", **CycleStats.figures()}}, "protocol": {name: n},
    "unknown": {id: n}, "error_frames": n}. LogError for a file that cannot be read."""
    from .dbc import load as load_codec

    codec = load_codec()
    plan = planned_periods(config)
    frames = _frames(Path(path))
    stats: dict[int, tuple[object, CycleStats]] = {}
    counts = {"protocol": {}, "unknown": {}}
    errors = 0
    for m in frames:
        if m.is_error_frame:
            errors += 1
            continue
        kind, key = _name(codec, m.arbitration_id, m.is_extended_id)
        if kind != "message":
            counts[kind][key] = counts[kind].get(key, 0) + 1
            continue
        if m.arbitration_id not in stats:
            dbc_s = (key.cycle_time or 0) / 1000.0 or None
            stats[m.arbitration_id] = (key, CycleStats(plan.get(m.arbitration_id, dbc_s), dbc_s, tolerance))
        stats[m.arbitration_id][1].add(m.timestamp)
    end = frames[-1].timestamp if frames else None
    messages = {_key(msg.name, fid): {"id": f"{fid:#010x}", "message": msg.name, "sa": f"{fid & 0xFF:#04x}",
                                      **cs.figures(end)}
                for fid, (msg, cs) in sorted(stats.items())}
    return {"log": str(path), "frames": len(frames), "span_s": round(end - frames[0].timestamp, 6) if frames else 0.0,
            "tolerance": tolerance, "messages": messages, **counts, "error_frames": errors}


def _dash(v) -> str:
    return "-" if v is None else f"{v:g}"


def format_stats(doc: dict) -> list[str]:
    """The text `intarder can stats` prints: one line a message, then the counted-only frames."""
    lines = [f"{doc['log']}: {doc['frames']} frames over {doc['span_s']:.3f} s; late: an interval over "
             f"{1 + doc['tolerance']:g} cycles; missing: frames due by the cycle that never came (doc/can.md)",
             f"  {'message':<17} {'id':<10} {'frames':>7} {'cycle':>7} {'p50':>9} {'p99':>9} {'max':>9} "
             f"{'late':>5} {'missing':>7}   [ms]"]
    for key, f in doc["messages"].items():
        lines.append(f"  {key:<17} {f['id']:<10} {f['count']:>7} {_dash(f['cycle_ms']):>7} {_dash(f['p50_ms']):>9} "
                     f"{_dash(f['p99_ms']):>9} {_dash(f['max_ms']):>9} {_dash(f['late']):>5} {_dash(f['missing']):>7}")
    for kind in ("protocol", "unknown"):
        if doc[kind]:
            lines.append(f"  {kind}: " + ", ".join(f"{k} {n}" for k, n in doc[kind].items()))
    if doc["error_frames"]:
        lines.append(f"  error frames: {doc['error_frames']}")
    return lines
