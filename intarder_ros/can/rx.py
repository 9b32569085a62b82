"""What a bus role keeps of one received message (RxSlot): the newest values, each signal's last valid
value held through "not available" and "error", the silence timer, and the per-message counts.

The counts of a message (RX_KINDS, explained in RX_KIND_TEXT for `intarder can info`):

- accepted frames (from the expected sender, the right length, decodable): `valid`, or
  `not_available` / `error` when a signal the role reads (its READS) that this sender has sent as a
  number came as "not available" or "error" (the signal kept its last valid value; `error` wins when
  a frame has both).
  Each accepted frame restarts the message's silence timer; nothing else does;
- refused frames (nothing of them is used): `wrong_dlc`, `undecodable` (a reserved or out-of-range
  value, bits that do not decode, a TSC1 checksum or counter that is wrong), `foreign` (the
  message's PGN from another source address);
- `late`: accepted frames that came more than LATE_FACTOR periods after the one before;
- the cycle figures of the accepted frames (`cycles`, can.cycles.CycleStats: count, p50/p99/max of
  the intervals, late, missing), on the role's clock as the receive thread took them; `late` above is
  their `late`.

No CAN and no threads here: the role calls it under its lock.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .cycles import LATE_TOLERANCE, CycleStats
from .dbc import ERROR, Mark

RX_KINDS = ("valid", "not_available", "error", "wrong_dlc", "undecodable", "foreign", "late")
RX_KIND_TEXT = {
    "valid": "frames from the expected sender, used as they came",
    "not_available": "accepted frames in which a signal the sender had sent as a number was 'not available' "
                     "(0xFF.., 2-bit 11): the signal kept its last valid value",
    "error": "accepted frames in which such a signal was 'error' (0xFE.., 2-bit 10): the signal kept its last "
             "valid value",
    "wrong_dlc": "refused: wrong data length",
    "undecodable": "refused: a reserved or out-of-range value, or a bad TSC1 checksum or repeated counter",
    "foreign": "refused: the message's PGN from a source address other than the expected sender's",
    "late": "accepted frames that came more than 1.5 periods after the one before (informational)",
}
RX_COUNTS_PREFIX = "rx "  # status value key of a message's counts: "rx ERC1" -> "valid=... late=..."
LATE_FACTOR = 1.0 + LATE_TOLERANCE  # an accepted frame more than this many periods after the previous one is late
POLICIES = ("hold", "safe")


@dataclass(frozen=True)
class NotAvailablePolicy:
    """What a held signal does when its sender keeps sending it as not available (or error).

    mode: "hold" keeps the last valid value as long as frames come; "safe": after `after_s` [s]
    without a valid value the signal reads as `safe_values[signal]` (DBC unit), or as not available
    (None, the role's own safe state: the plant's command goes to zero) when not listed."""

    mode: str = "hold"
    after_s: float = 0.3
    safe_values: dict = field(default_factory=dict)


class RxSlot:
    """One RX message of a role (see the module docstring). sa: the expected sender (None: any);
    watch: its silence is a fault; timeout_s: the silence timeout [s]; period_s: the sender's period
    [s] (None: on request); dbc_cycle_s: the DBC's GenMsgCycleTime [s], reported beside the period."""

    def __init__(self, message: str, sa: int | None, watch: bool, timeout_s: float, period_s: float | None,
                 policy: NotAvailablePolicy | None = None, reads: tuple | None = None,
                 dbc_cycle_s: float | None = None):
        self.message = message
        self.sa = sa
        self.watch = watch
        self.timeout_s = timeout_s
        self.period_s = period_s
        self.policy = policy or NotAvailablePolicy(after_s=timeout_s)
        self.reads = None if reads is None else frozenset(reads)  # the signals the role uses (None: all)
        self.last_rx: float | None = None  # the newest accepted frame [clock s]: the silence timer
        self.values: dict = {}  # signal -> the newest valid value (None: never valid, or not available)
        self.valid_at: dict[str, float] = {}  # signal -> when its value was last valid [clock s]
        self.stale = True
        self.counts = {k: 0 for k in RX_KINDS}
        self.cycles = CycleStats(period_s, dbc_cycle_s)  # of the accepted frames
        # (source address, destination) -> the last message counter of that sender's stream (TSC1)
        self.last_counter: dict[tuple[int, int], int | None] = {}

    def accept(self, marked: dict, now: float) -> tuple[str, dict, list[str]]:
        """Take an accepted frame's values (codec.decode_marked): (its kind, the frame's own values with
        None for marks, the signals held over a mark)."""
        if self.cycles.add(now):
            self.counts["late"] += 1
        frame, held, kind = {}, [], "valid"
        for name, v in marked.items():
            if isinstance(v, Mark):
                frame[name] = None
                if name in self.valid_at and (self.reads is None or name in self.reads):  # a number before: keep it
                    held.append(name)
                    kind = "error" if v is ERROR or kind == "error" else "not_available"
                else:
                    self.values[name] = None
            else:
                frame[name] = self.values[name] = v
                self.valid_at[name] = now
        self.counts[kind] += 1
        self.last_rx = now
        self.stale = False
        return kind, frame, held

    def fresh(self, now: float) -> bool:
        return self.last_rx is not None and now - self.last_rx <= self.timeout_s

    def view(self, now: float) -> dict:
        """The values the role uses: held values, with the safe policy applied."""
        if self.policy.mode != "safe":
            return self.values
        out = dict(self.values)
        for name in self.unavailable(now):
            out[name] = self.policy.safe_values.get(name)
        return out

    def unavailable(self, now: float) -> list[str]:
        """Signals that had a valid value and have had none for longer than the policy's after_s (only
        while frames come: a silent message is stale, not unavailable)."""
        if self.policy.mode != "safe":
            return []
        limit = self.policy.after_s
        return [n for n, t in self.valid_at.items() if now - t > limit and (self.reads is None or n in self.reads)]

    def unavailable_for(self, name: str, now: float) -> float:
        """How long [s] a signal has gone without a valid value (inf: never had one)."""
        t = self.valid_at.get(name)
        return math.inf if t is None else now - t

    def counts_text(self) -> str:
        return " ".join(f"{k}={self.counts[k]}" for k in RX_KINDS)


def parse_counts(text: str) -> dict[str, int]:
    """RxSlot.counts_text() back into a dict (the harness reads /diagnostics values)."""
    out = {}
    for part in text.split():
        k, _, v = part.partition("=")
        if k in RX_KINDS and v.isdigit():
            out[k] = int(v)
    return out



def role_counts(values: dict, prefix: str = "") -> dict:
    """A role's counts from its status values (the keys after `prefix`, e.g. "plant."): {"rx": {message:
    {kind: n}}, "other": {counter: n}} (status.SUMMARY_KEYS)."""
    from .status import SUMMARY_KEYS

    head = prefix + RX_COUNTS_PREFIX
    rx = {k[len(head):]: parse_counts(v) for k, v in values.items() if k.startswith(head)}
    other = {k: int(values[prefix + k]) for k in SUMMARY_KEYS if str(values.get(prefix + k, "")).isdigit()}
    return {"rx": rx, "other": other}
