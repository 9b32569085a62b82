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


# counters in `stats`; the first group is "malformed or rejected input"
MALFORMED = ("rx_dlc", "rx_range", "rx_reserved", "rx_decode", "rx_checksum", "rx_counter",
             "rx_error_frames", "rx_remote_frames", "rx_unexpected_sa", "rx_unknown_id", "rx_tp_errors")
CALLER_REJECTS = ("tx_rejected_nan", "tx_rejected_range")
STAT_KEYS = MALFORMED + CALLER_REJECTS + (
    "rx_frames", "rx_ignored", "rx_internal_errors", "rx_timeouts",
    "tx_frames", "tx_errors", "tx_refused", "tx_encode_errors",
    "bus_off", "bus_lost", "error_passive", "address_lost", "address_contests",
    "requests_answered", "requests_nacked", "tp_sent", "tp_received", "tp_unavailable", "service_errors",
)
