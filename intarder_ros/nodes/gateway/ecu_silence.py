"""What the can_gateway node needs when the ECU runs on its own side of the bus (another
process, another PC, a real ECU): the ECU's silent spans, the lost bus, and the driver's
settings read from the bus for the ECU program (`intarder ecu`).

The keys below are the gateway's /diagnostics values; the test harness reads them into
the summary (`can`) and ends a run on a lost bus (exit_codes.ExitCode.CAN_LINK).
"""
from __future__ import annotations

HEARD_KEY = "ecu heard"
SPANS_KEY = "ecu silent spans [s]"  # "start-end,start-end" in ROS time (wall clock) [s]
SINCE_KEY = "ecu silent since [s]"  # ROS time [s] of the ongoing silence, "" when none
TOTAL_KEY = "ecu silent [s]"
BUS_LOST_KEY = "bus lost"


class SilenceLog:
    """The plant side's record of when the ECU's command was missing (ECU frames silent, or the bus
    lost) after the ECU had been heard once: spans in ROS time [s]."""

    def __init__(self):
        self.heard = False
        self.since: float | None = None
        self.spans: list[tuple[float, float]] = []

    def update(self, valid: bool, now_s: float) -> None:
        if valid:
            self.heard = True
            if self.since is not None:
                self.spans.append((self.since, now_s))
                self.since = None
        elif self.heard and self.since is None:
            self.since = now_s

    def values(self, now_s: float) -> dict[str, str]:
        total = sum(b - a for a, b in self.spans) + (now_s - self.since if self.since is not None else 0.0)
        return {HEARD_KEY: str(self.heard),
                SPANS_KEY: ",".join(f"{a:.3f}-{b:.3f}" for a, b in self.spans),
                SINCE_KEY: "" if self.since is None else f"{self.since:.3f}",
                TOTAL_KEY: f"{total:.3f}"}


def parse_spans(values: dict) -> tuple[list[tuple[float, float]], float | None, bool]:
    """The gateway's diagnostics values -> (closed spans, start of an ongoing one, ECU heard)."""
    spans = []
    for part in filter(None, values.get(SPANS_KEY, "").split(",")):
        a, _, b = part.partition("-")
        spans.append((float(a), float(b)))
    since = values.get(SINCE_KEY) or None
    return spans, float(since) if since else None, values.get(HEARD_KEY) == "True"


def harness_from_bus(inputs):
    """An ECU program's /harness/inputs from what the bus says a driver set (EcuSide.inputs()):
    the lever from the I/O box's HILIO, the Bremsomatic set speed from CCVS1 SPN 86. The other axes
    (road, driver, ambient) mean nothing to the controller; None while either message is stale."""
    from ... import topics
    from ...runtime import harness_inputs  # rclpy messages: not for the supervisor, which imports this module too

    if inputs.lever_pct is None or inputs.set_speed_mps is None:
        return None
    h = harness_inputs.default_inputs()
    h[topics.AX["lever_pct"]] = min(max(inputs.lever_pct, 0.0), 100.0)
    h[topics.AX["bremsomatic_set_mps"]] = min(max(inputs.set_speed_mps, 0.0), harness_inputs.RANGES["bremsomatic_set_mps"][1])
    return h
