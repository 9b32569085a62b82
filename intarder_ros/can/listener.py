"""An outside listener on the bus: what a candump beside the bench would see, judged on its own.

    python -m intarder_ros.can.listener --can remote:ws://127.0.0.1:54701/ --log frames.blf --out bus.json

It records every frame with python-can's own writer (`.blf` or `.asc`, by the
suffix) until SIGINT/SIGTERM (or `--duration`), then reads its log back with
`can.LogReader`, decodes it with cantools and our DBC, and writes its verdict:
per CAN ID the cycle time's p50/p99/max against the DBC's GenMsgCycleTime and
the planned period, the frames outside the gateway's TX plan, and the valve
current Ip steps of the I/O box's HILIO ([bus time, new Ip, previous Ip], for
the ECU-to-plant latency).

Independent of the gateway on purpose: it uses python-can, cantools and the
YAML of `config/can_gateway.yaml` only, never the roles' code
(intarder_ros.can.roles / base / dbc / j1939), so a mistake there cannot hide
itself here. The TX plan it checks against is rebuilt from that YAML: each
role's `tx` messages from its claimed addresses (DBC frame ID with the
sender's address), plus J1939 protocol frames (address claim, request, TP,
acknowledgement) from the claimed addresses.
"""
from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

import can
import cantools
import numpy as np
import yaml

from ..exit_codes import ExitCode

PROTOCOL_PFS = {0xEE: "AddressClaim", 0xEA: "Request", 0xEC: "TP.CM", 0xEB: "TP.DT", 0xE8: "Acknowledgement"}
HILIO_BOX_ID = 0x18FF10E0  # HILIO from the I/O box (SA 0xE0): the ECU's valve outputs


def _config_dir() -> Path:
    from ..paths import config_dir  # finds config/ in a checkout or the installed share folder

    return config_dir()


def tx_plan(config: str | Path | None = None, dbc: cantools.database.Database | None = None) -> dict:
    """{CAN ID: {"message", "role", "sender", "planned_ms", "dbc_ms"}} of every periodic frame a role
    may send, and the set of claimed source addresses (for protocol frames), from the YAML and DBC."""
    path = Path(config) if config else _config_dir() / "can_gateway.yaml"
    cfg = yaml.safe_load(path.read_text(encoding="utf-8"))
    db = dbc or cantools.database.load_file(str(path.parent / cfg.get("dbc", "intarder_j1939.dbc")))
    plan, addresses = {}, set()
    for role, r in cfg["roles"].items():
        nodes = {name: int(n["address"]) for name, n in r["nodes"].items()}
        addresses.update(nodes.values())
        for e in r.get("tx", []):
            msg = db.get_message_by_name(e["message"])
            fid = (msg.frame_id & ~0xFF) | nodes[e["sender"]]
            dbc_ms = msg.cycle_time
            plan[fid] = {"message": e["message"], "role": role, "sender": e["sender"],
                         "planned_ms": float(e.get("period_ms") or dbc_ms), "dbc_ms": dbc_ms}
    return {"periodic": plan, "addresses": addresses}


def in_plan(arbitration_id: int, is_extended: bool, plan: dict) -> bool:
    if not is_extended:
        return False
    if arbitration_id in plan["periodic"]:
        return True
    pf, sa = (arbitration_id >> 16) & 0xFF, arbitration_id & 0xFF
    return pf in PROTOCOL_PFS and (sa in plan["addresses"] or (pf == 0xEE and sa == 0xFE))


def _stats(x) -> dict:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {}
    return {"p50": round(float(np.percentile(x, 50)), 3), "p99": round(float(np.percentile(x, 99)), 3),
            "max": round(float(x.max()), 3), "n": int(x.size)}


def analyse(log: str | Path, config=None, skip_s: float = 0.0, since: float | None = None) -> dict:
    """Read the log back (can.LogReader) and judge it: see the module docstring. Frames before
    `since` (a bus timestamp [s]: the run's start) or in the first `skip_s` after the first frame
    (address claims, start-up) are left out of the cycle figures; every frame counts for the plan."""
    dbc = cantools.database.load_file(str(_config_dir() / "intarder_j1939.dbc"))
    plan = tx_plan(config, dbc)
    frames = [m for m in can.LogReader(str(log)) if not m.is_error_frame]
    t0 = frames[0].timestamp if frames else 0.0
    by_id: dict[int, list[float]] = {}
    outside: dict[str, int] = {}
    hilio = []
    for m in frames:
        if not in_plan(m.arbitration_id, m.is_extended_id, plan):
            key = f"{m.arbitration_id:#010x}"
            outside[key] = outside.get(key, 0) + 1
            continue
        if m.timestamp - t0 >= skip_s and (since is None or m.timestamp >= since):
            by_id.setdefault(m.arbitration_id, []).append(m.timestamp)
        if m.arbitration_id == HILIO_BOX_ID:
            try:
                ip = dbc.decode_message(m.arbitration_id, bytes(m.data),
                                        decode_choices=False)["ProportionalValveCurrent"]
            except Exception:  # a frame that does not decode is the gateway's problem, counted there
                continue
            if 0.0 <= ip <= 5.0:  # the DBC's range; above it: not available / error codes
                hilio.append((m.timestamp, float(ip)))
    per_id = {}
    for fid, p in sorted(plan["periodic"].items()):
        ts = by_id.get(fid, [])
        cyc = _stats(np.diff(ts) * 1e3)
        per_id[f"{p['message']}@{fid & 0xFF:#04x}"] = {
            "id": f"{fid:#010x}", "role": p["role"], "frames": len(ts), "dbc_cycle_ms": p["dbc_ms"],
            "planned_ms": p["planned_ms"], "cycle_ms": cyc,
            "p99_over_planned": round(cyc["p99"] / p["planned_ms"] - 1.0, 3) if cyc else None,
            "max_over_planned": round(cyc["max"] / p["planned_ms"] - 1.0, 3) if cyc else None}
    steps = [(t, ip, prev) for (t, ip), (_, prev) in zip(hilio[1:], hilio[:-1]) if abs(ip - prev) > 0.0005]
    return {"log": str(log), "frames": len(frames), "span_s": round(frames[-1].timestamp - t0, 3) if frames else 0.0,
            "frames_outside_plan": sum(outside.values()), "outside_plan_ids": outside, "per_id": per_id,
            "hilio_ip_steps": [[round(t, 6), ip, prev] for t, ip, prev in steps]}


def record(spec: str, log: str | Path, duration_s: float | None = None, ready=None) -> int:
    """Record every frame on the bus into `log` until SIGINT/SIGTERM or duration_s; frames written."""
    interface, _, channel = spec.partition(":")
    bus = can.Bus(interface=interface, channel=channel or None)  # the library's own client, not ours
    writer = can.Logger(str(log))
    stop = [False]

    def on_signal(signum, frame):
        stop[0] = True

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    n = 0
    end = time.monotonic() + duration_s if duration_s else None
    if ready is not None:
        ready()
    try:
        while not stop[0] and (end is None or time.monotonic() < end):
            try:
                m = bus.recv(0.1)
            except Exception as exc:  # the bus went away: what was recorded stays
                print(f"listener: bus {spec} lost: {exc}", file=sys.stderr, flush=True)
                break
            if m is not None:
                writer.on_message_received(m)
                n += 1
    finally:
        writer.stop()
        try:
            bus.shutdown()
        except Exception:  # a bus that is gone cannot be shut down cleanly
            pass
    return n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m intarder_ros.can.listener", description=__doc__.splitlines()[0])
    ap.add_argument("--can", required=True, metavar="SPEC", help="INTERFACE:CHANNEL, e.g. remote:ws://127.0.0.1:54701/")
    ap.add_argument("--log", required=True, help="frame log, python-can's writer by suffix: .blf or .asc")
    ap.add_argument("--out", help="JSON verdict (read back from the log)")
    ap.add_argument("--duration", type=float, help="stop after S seconds (default: at SIGINT/SIGTERM)")
    ap.add_argument("--skip", type=float, default=0.0, help="leave the first S seconds out of the cycle figures")
    ap.add_argument("--config", help="role/TX YAML (default: the package's config/can_gateway.yaml)")
    a = ap.parse_args(argv)
    if Path(a.log).suffix.lower() not in (".blf", ".asc"):
        print(f"listener: error: --log {a.log}: use .blf or .asc", file=sys.stderr)
        return ExitCode.BAD_INPUT
    n = record(a.can, a.log, a.duration, ready=lambda: print("listener: recording", flush=True))
    print(f"listener: {n} frames in {a.log}", flush=True)
    if a.out:
        Path(a.out).write_text(json.dumps(analyse(a.log, a.config, a.skip), indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
