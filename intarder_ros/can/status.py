"""What a bus role reports: its level, its status line and the names of its counters (no CAN, no rclpy)."""
from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple


class Level(IntEnum):
    """Same numbers as diagnostic_msgs/DiagnosticStatus OK, WARN, ERROR."""

    OK = 0
    WARN = 1
    ERROR = 2


class Status(NamedTuple):
    """What a ROS node turns into a diagnostic_msgs/DiagnosticStatus."""

    level: Level
    message: str
    values: dict  # str -> str


# status value keys of a message's cycle figures (can.cycles.figures_text): "cycle tx ERC1", "cycle rx HILIO"
CYCLE_TX_PREFIX = "cycle tx "
CYCLE_RX_PREFIX = "cycle rx "
# counters in `stats`; the first group is "malformed or rejected input" (WARN for warn_hold_s)
MALFORMED = ("rx_dlc", "rx_range", "rx_reserved", "rx_decode", "rx_checksum", "rx_counter",
             "rx_error_frames", "rx_remote_frames", "rx_unexpected_sa", "rx_unknown_id", "rx_tp_errors")
# a sender said "not available" / "error" for a signal it had sent as a number: the value was held (WARN)
HELD = ("rx_not_available", "rx_error")
# traffic that is not ours, normal on a full truck bus (WARN only with warn_on_unknown_id, like rx_unknown_id)
FOREIGN = ("tp_refused",)
CALLER_REJECTS = ("tx_rejected_nan", "tx_rejected_range")
STAT_KEYS = MALFORMED + HELD + FOREIGN + CALLER_REJECTS + (
    "rx_frames", "rx_ignored", "rx_not_for_us", "rx_internal_errors", "rx_timeouts",
    "tx_frames", "tx_errors", "tx_refused", "tx_encode_errors",
    "bus_off", "bus_lost", "error_passive", "address_lost", "address_contests",
    "requests_answered", "requests_nacked", "requests_ignored", "requests_dropped",
    "tp_sent", "tp_received", "tp_timeouts", "tp_aborted", "tp_unavailable", "service_errors",
)
# the role counters beside the per-message counts that the harness puts in summary.json `can.other`
SUMMARY_KEYS = ("rx_frames", "rx_timeouts", "rx_unknown_id", "rx_ignored", "rx_not_for_us", "rx_tp_errors",
                "rx_error_frames", "rx_remote_frames", "requests_answered", "requests_nacked", "requests_ignored",
                "requests_dropped", "tp_received", "tp_refused", "tp_timeouts", "tp_aborted", "tx_refused")
# what each counter means, for `intarder can info` (the per-message counts: rx.RX_KIND_TEXT)
STAT_TEXT = {
    "rx_frames": "frames accepted from an expected sender (valid, not available or error: each restarts its "
                 "message's silence timer)",
    "rx_dlc": "refused: wrong data length (any message, a request, an address claim)",
    "rx_range": "refused: a value outside the DBC's range", "rx_reserved": "refused: a reserved J1939 value",
    "rx_decode": "refused: bits that do not decode",
    "rx_checksum": "refused: TSC1 with a wrong checksum (or a reserved counter)",
    "rx_counter": "refused: TSC1 with its sender's previous counter",
    "rx_not_available": "accepted, a signal 'not available' that was a number before: its last valid value held",
    "rx_error": "accepted, a signal 'error' that was a number before: its last valid value held",
    "rx_unexpected_sa": "refused: a message we read, from a source address other than its sender's",
    "rx_unknown_id": "ignored: a PGN not in the DBC, or an 11-bit ID",
    "rx_ignored": "ignored: a PGN in the DBC that this role does not read",
    "rx_not_for_us": "ignored: a destination-specific frame to another address",
    "rx_error_frames": "CAN error frames", "rx_remote_frames": "remote frames (not used by J1939)",
    "rx_tp_errors": "malformed transport-protocol frames (size, packet count, sequence)",
    "rx_timeouts": "a watched message fell silent (no accepted frame for its timeout)",
    "requests_answered": "requests answered (RC through the transport protocol)",
    "requests_nacked": "destination-specific requests for a PGN we do not answer: NACK (J1939-21)",
    "requests_ignored": "global requests for a PGN we do not answer: no reply (J1939-21)",
    "requests_dropped": "requests not answered: more than answers_per_s answers a second",
    "tp_refused": "transport-protocol frames not for a transfer we expect (a BAM or RTS of another PGN or "
                  "sender, data without an announcement): no buffer, no reply",
    "tp_timeouts": "transfers we expected that stopped (J1939-21 T1 750 ms / T2 1,250 ms): buffer freed",
    "tp_aborted": "transfers ended by their sender (an abort, or a new announcement)",
    "tp_received": "multi-packet messages received", "tp_sent": "multi-packet messages sent",
    "tx_refused": "frames of ours the TX guard refused (not in the plan), or an answer while a transfer was busy",
    "tx_frames": "frames sent: the periodic frames (each counted as it went onto the bus; on SocketCAN, where "
                 "the kernel sends them, one at the start and one a period after) and the one-off frames "
                 "(address claims, requests, answers, raw frames)",
}
