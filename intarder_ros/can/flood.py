"""A third client on the bus that sends what a bench meets from a tool left on the bus, a miswired node or
an ECU that reports a signal as not available (issue 32), at a given bus load:

    python -m intarder_ros.can.flood --can remote:ws://127.0.0.1:54701/ --load 0.5 --duration 60 --out flood.json

Kinds, in turn (KINDS): `short` (DLC 0..7) on each ID that a role reads; `not_available` (8 x 0xFF) and
`error` (8 x 0xFE) on those IDs (not TSC1: all 0xFF is a valid TSC1); `foreign` (a PGN a role reads, from
the foreign address 0xF9; not TSC1, read from any sender); `unknown` (a PGN not in the DBC from 0xF9);
`bam` (a TP.CM BAM announcement from 0xF9 never followed by data); `request_specific` (a Request for a PGN
nobody answers to each claimed address) and `request_global` (the same to global).

The load counts nominal bits (67 + 8 x DLC a 29-bit frame, no stuff bits) against the bitrate. What it sent
goes to --out: per kind and per target (`plant.ERC1`, the role addressed, or `all`), and `expected`: what a
J1939 receiver of the YAML's rx lists counts per message (`plant.HILIO`: wrong_dlc, not_available, error,
foreign): a frame on an ID that role reads from another sender, such as the other side's HILIO, is foreign
to it. Like the listener it uses python-can, cantools and the YAML only, never the roles' code.
"""
from __future__ import annotations

import argparse
import json
import random
import signal
import sys
import time
from pathlib import Path

import can
import cantools
import yaml

from ..exit_codes import ExitCode

FOREIGN_SA = 0xF9  # J1939: off-board diagnostic-service tool #1
KINDS = ("short", "not_available", "error", "foreign", "unknown", "bam", "request_specific", "request_global")
PROTOCOL_PFS = (0xE8, 0xEA, 0xEB, 0xEC, 0xEE)
NEVER_ANSWERED_BY_US = (0xFEE1, 0xEE00)  # RC, the address claim: requests for these get answers, not NACKs
SLICE_S = 0.005  # the sender wakes this often and sends what the load allows


def frame_bits(dlc: int) -> int:
    """Nominal bits of a 29-bit data frame (no stuff bits), interframe space included."""
    return 67 + 8 * dlc


def _pgn_of(can_id: int) -> int:
    pf = (can_id >> 16) & 0xFF
    return (can_id >> 8) & (0x3FF00 if pf < 240 else 0x3FFFF)


def targets(config: str | Path | None = None) -> dict:
    """From the YAML and the DBC: the IDs each role reads ({can_id: (role, message)}), who reads each PGN
    ({pgn: [(role, message, expected sender's address or None)]}), the claimed addresses per role, and the
    DBC's PGNs."""
    from ..paths import config_dir

    path = Path(config) if config else config_dir() / "can_gateway.yaml"
    cfg = yaml.safe_load(path.read_text(encoding="utf-8"))
    db = cantools.database.load_file(str(path.parent / cfg.get("dbc", "intarder_j1939.dbc")))
    roles = cfg["roles"]
    nodes = {role: {n: int(v["address"]) for n, v in r["nodes"].items()} for role, r in roles.items()}
    reads: dict[int, tuple[str, str]] = {}
    every = {n: a for addrs in nodes.values() for n, a in addrs.items()}
    readers: dict[int, list] = {}
    for role, r in roles.items():
        for e in r.get("rx", []):
            pgn = _pgn_of(db.get_message_by_name(e["message"]).frame_id)
            readers.setdefault(pgn, []).append((role, e["message"], every.get(e.get("sender"))))
        for other, o in roles.items():
            if other == role:
                continue
            rx = {e["message"] for e in r.get("rx", [])}
            for e in o.get("tx", []):
                if e["message"] in rx:
                    fid = (db.get_message_by_name(e["message"]).frame_id & ~0xFF) | nodes[other][e["sender"]]
                    reads[fid] = (role, e["message"])
    pgns = {_pgn_of(m.frame_id) for m in db.messages}
    return {"reads": reads, "readers": readers, "addresses": {role: sorted(a.values()) for role, a in nodes.items()},
            "pgns": pgns}


class Flood:
    """The frames of each kind in turn (see the module docstring); `sent[kind][target]` counts them."""

    def __init__(self, plan: dict, kinds=KINDS, seed: int = 32):
        self.rng = random.Random(seed)
        self.reads = plan["reads"]
        self.readers = plan["readers"]
        self.own = {role: set(a) for role, a in plan["addresses"].items()}
        self.expected: dict[str, dict[str, int]] = {}
        self.data_ids = [i for i, (_, m) in self.reads.items() if m != "TSC1"]
        self.addresses = [(role, a) for role, addrs in plan["addresses"].items() for a in addrs]
        self.pgns = plan["pgns"]
        self.kinds = list(kinds)
        self.sent = {k: {} for k in self.kinds}
        self._i = 0

    def _count(self, kind: str, target: str) -> None:
        self.sent[kind][target] = self.sent[kind].get(target, 0) + 1

    def _expect(self, kind: str, can_id: int) -> None:
        """What each reader of this frame's PGN counts (a PDU1 frame only where it is addressed)."""
        pgn, sa, da = _pgn_of(can_id), can_id & 0xFF, (can_id >> 8) & 0xFF
        for role, message, expected_sa in self.readers.get(pgn, ()):
            if ((can_id >> 16) & 0xFF) < 240 and da != 0xFF and da not in self.own[role]:
                continue
            key = "foreign" if expected_sa is not None and sa != expected_sa else {
                "short": "wrong_dlc", "not_available": "not_available", "error": "error"}.get(kind, "foreign")
            e = self.expected.setdefault(f"{role}.{message}", {})
            e[key] = e.get(key, 0) + 1

    def _pgn(self, pdu2: bool | None = None) -> int:
        """A random PGN not in the DBC, not a protocol PGN, not one we answer."""
        while True:
            pf = self.rng.randrange(240, 256) if pdu2 else self.rng.randrange(0, 256)
            pgn = (self.rng.randrange(2) << 16) | (pf << 8) | (self.rng.randrange(256) if pf >= 240 else 0)
            if pf not in PROTOCOL_PFS and pgn not in self.pgns and pgn not in NEVER_ANSWERED_BY_US:
                return pgn

    def next(self) -> can.Message:
        kind = self.kinds[self._i % len(self.kinds)]
        self._i += 1
        n = self._i // len(self.kinds)
        rng = self.rng
        if kind in ("short", "not_available", "error", "foreign"):
            ids = list(self.reads) if kind == "short" else self.data_ids
            can_id = ids[n % len(ids)]
            role, message = self.reads[can_id]
            self._count(kind, f"{role}.{message}")
            if kind == "short":
                data = bytes(rng.randrange(256) for _ in range(rng.randrange(8)))
            elif kind == "foreign":
                can_id, data = (can_id & ~0xFF) | FOREIGN_SA, bytes(rng.randrange(256) for _ in range(8))
            else:
                data = (b"\xff" if kind == "not_available" else b"\xfe") * 8
            self._expect(kind, can_id)
            return can.Message(arbitration_id=can_id, is_extended_id=True, data=data)
        if kind == "unknown":
            pgn = self._pgn()
            da = rng.randrange(256) if ((pgn >> 8) & 0xFF) < 240 else 0
            self._count(kind, "all")
            return can.Message(arbitration_id=(6 << 26) | (pgn << 8) | (da << 8) | FOREIGN_SA,
                               is_extended_id=True, data=bytes(8))
        if kind == "bam":
            size = rng.randrange(9, 1786)
            pgn = self._pgn(pdu2=True)
            self._count(kind, "all")
            return can.Message(arbitration_id=0x1CECFF00 | FOREIGN_SA, is_extended_id=True,
                               data=bytes([32, size & 0xFF, size >> 8, -(-size // 7), 0xFF]) + pgn.to_bytes(3, "little"))
        pgn = self._pgn()
        if kind == "request_specific":
            role, da = self.addresses[n % len(self.addresses)]
            self._count(kind, role)
        else:
            da = 0xFF
            self._count(kind, "all")
        return can.Message(arbitration_id=(6 << 26) | (0xEA << 16) | (da << 8) | FOREIGN_SA, is_extended_id=True,
                           data=pgn.to_bytes(3, "little"))


def run(spec: str, load: float, duration_s: float | None, bitrate: int = 250_000, kinds=KINDS, seed: int = 32,
        ready=None) -> dict:
    """Send the flood on the bus of `spec` at `load` (0..1 of `bitrate`) until duration_s or SIGINT/SIGTERM."""
    interface, _, channel = spec.partition(":")
    bus = can.Bus(interface=interface, channel=channel or None)  # the library's own client
    flood = Flood(targets(), kinds, seed)
    stop = [False]
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.__setitem__(0, True))
    bits = frames = errors = 0
    wall0, t0 = time.time(), time.monotonic()
    end = t0 + duration_s if duration_s else None
    if ready is not None:
        ready()
    try:
        while not stop[0] and (end is None or time.monotonic() < end):
            allowed = load * bitrate * (time.monotonic() - t0)
            while bits < allowed:
                m = flood.next()
                try:
                    bus.send(m)
                except Exception as exc:  # the bus went away: what was sent is counted
                    errors += 1
                    if errors > 100:
                        print(f"flood: bus {spec}: {exc}", file=sys.stderr, flush=True)
                        stop[0] = True
                        break
                bits += frame_bits(len(m.data))
                frames += 1
            time.sleep(SLICE_S)
    finally:
        span = time.monotonic() - t0
        try:
            bus.shutdown()
        except Exception:  # a bus that is gone cannot be shut down cleanly
            pass
    return {"spec": spec, "load": load, "bitrate": bitrate, "duration_s": round(span, 3), "frames": frames,
            "wall_start_s": wall0, "wall_end_s": wall0 + span,
            "frames_per_s": round(frames / span, 1) if span > 0 else None,
            "bits_per_s": round(bits / span) if span > 0 else None, "send_errors": errors,
            "foreign_sa": f"{FOREIGN_SA:#04x}", "sent": flood.sent, "expected": flood.expected}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m intarder_ros.can.flood", description=__doc__.splitlines()[0])
    ap.add_argument("--can", required=True, metavar="SPEC", help="INTERFACE:CHANNEL, e.g. remote:ws://127.0.0.1:54701/")
    ap.add_argument("--load", type=float, default=0.5, help="share of the bitrate the flood takes (default 0.5)")
    ap.add_argument("--bitrate", type=int, default=250_000, help="[bit/s] the bus bitrate (default 250000)")
    ap.add_argument("--duration", type=float, help="[s] stop after this long (default: at SIGINT/SIGTERM)")
    ap.add_argument("--kinds", default=",".join(KINDS), help=f"comma-separated subset of {','.join(KINDS)}")
    ap.add_argument("--out", help="JSON: what was sent, per kind and target")
    a = ap.parse_args(argv)
    kinds = [k for k in a.kinds.split(",") if k]
    if not 0.0 < a.load <= 1.0 or not kinds or set(kinds) - set(KINDS):
        print(f"flood: error: --load {a.load} (0..1], --kinds {a.kinds} (of {','.join(KINDS)})", file=sys.stderr)
        return ExitCode.BAD_INPUT
    r = run(a.can, a.load, a.duration, a.bitrate, kinds, ready=lambda: print("flood: sending", flush=True))
    print(f"flood: {r['frames']} frames, {r['bits_per_s']} bit/s in {r['duration_s']} s", flush=True)
    if a.out:
        Path(a.out).write_text(json.dumps(r, indent=2) + "\n", encoding="utf-8")
    return ExitCode.OK


if __name__ == "__main__":
    sys.exit(main())
