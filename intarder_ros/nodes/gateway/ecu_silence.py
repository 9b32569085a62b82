"""What the can_gateway node needs when the ECU runs on its own side of the bus (another
process, another PC, a real ECU): the ECU's silent (and not-available) spans, the lost bus,
and the driver's settings read from the bus for the ECU program (`intarder ecu`).

The keys below are the gateway's /diagnostics values; the test harness reads them into
the summary (`can`) and ends a run on a lost bus (exit_codes.ExitCode.CAN_LINK).
"""
from __future__ import annotations

HEARD_KEY = "ecu heard"
SPANS_KEY = "ecu silent spans [s]"  # "start-end,start-end" in ROS time (wall clock) [s]
SINCE_KEY = "ecu silent since [s]"  # ROS time [s] of the ongoing silence, "" when none
TOTAL_KEY = "ecu silent [s]"
# the same for the spans in which the ECU's frames came but its valve current was not available
# (for longer than its not_available_s, with not_available: safe): the command was zero, reason "not available"
NA_SPANS_KEY = "ecu not available spans [s]"
NA_SINCE_KEY = "ecu not available since [s]"
NA_TOTAL_KEY = "ecu not available [s]"
BUS_LOST_KEY = "bus lost"
# terminal 15 (can/ignition.py), plant role: its state, how long it was off, when it went on (ROS time [s]),
# the ECU's ERC1 frames while it was off, the warnings about the ECU's power-down and power-on (" | " between)
IGNITION_KEYS = {"state": "ignition", "off_s": "ignition off [s]", "on_at_s": "ignition on at [s]",
                 "frames_while_off": "ignition ERC1 while off", "warnings": "ignition warnings"}
COUNTS_LOG_PREFIX = "CAN counts: "  # the gateway's last log line: every role's receive counts as JSON after it
NOT_AVAILABLE = "not available"  # the command's reason (can.roles.RetarderCommand.reason)
KEYS = {"silent": (SPANS_KEY, SINCE_KEY, TOTAL_KEY), "not available": (NA_SPANS_KEY, NA_SINCE_KEY, NA_TOTAL_KEY)}


class SilenceLog:
    """The plant side's record of when the ECU's command was missing after the ECU had been heard once:
    spans in ROS time [s], by why: "silent" (its frames stopped, or the bus was lost) or "not available"
    (its frames came, the valve current in them did not)."""

    def __init__(self):
        self.heard = False
        self.open: tuple[str, float] | None = None  # (kind, since) of the ongoing span
        self.spans: dict[str, list[tuple[float, float]]] = {k: [] for k in KEYS}

    def update(self, valid: bool, now_s: float, reason: str = "silent") -> None:
        kind = NOT_AVAILABLE if reason == NOT_AVAILABLE else "silent"
        if self.open is not None and (valid or self.open[0] != kind):
            self.spans[self.open[0]].append((self.open[1], now_s))
            self.open = None
        if valid:
            self.heard = True
        elif self.heard and self.open is None:
            self.open = (kind, now_s)

    def values(self, now_s: float) -> dict[str, str]:
        out = {HEARD_KEY: str(self.heard)}
        for kind, (spans_key, since_key, total_key) in KEYS.items():
            since = self.open[1] if self.open is not None and self.open[0] == kind else None
            spans = self.spans[kind]
            total = sum(b - a for a, b in spans) + (now_s - since if since is not None else 0.0)
            out.update({spans_key: ",".join(f"{a:.3f}-{b:.3f}" for a, b in spans),
                        since_key: "" if since is None else f"{since:.3f}", total_key: f"{total:.3f}"})
        return out


def ignition_values(record: dict, now_s: float) -> dict[str, str]:
    """The plant role's ignition_record() as diagnostics values; now_s: ROS time [s] (the on time is given in it)."""
    k = IGNITION_KEYS
    age = record["on_age_s"]
    return {k["state"]: record["state"], k["off_s"]: f"{record['off_s']:.3f}",
            k["on_at_s"]: "" if age is None else f"{now_s - age:.3f}",
            k["frames_while_off"]: str(record["frames_while_off"]), k["warnings"]: " | ".join(record["warnings"])}


def parse_ignition(values: dict, t0_s: float) -> dict | None:
    """The summary's `can.ignition` from the gateway's diagnostics values: `state`, `off_s` [s], `on_s` (when the
    line went on, in run time [s]: before the run's start, negative), `ecu_erc1_while_off`, `warnings`; None when
    the gateway reported none (an older gateway)."""
    k = IGNITION_KEYS
    if k["state"] not in values:
        return None
    on_at = values.get(k["on_at_s"]) or None
    warnings = [w for w in values.get(k["warnings"], "").split(" | ") if w]
    return {"state": values[k["state"]], "off_s": float(values.get(k["off_s"], 0.0)),
            "on_s": None if on_at is None else round(float(on_at) - t0_s, 3),
            "ecu_erc1_while_off": int(values.get(k["frames_while_off"], 0)), "warnings": warnings}


def parse_spans(values: dict, kind: str = "silent") -> tuple[list[tuple[float, float]], float | None, bool]:
    """The gateway's diagnostics values -> (closed spans, start of an ongoing one, ECU heard), of the
    silences ("silent") or of the spans the command was not available ("not available")."""
    spans_key, since_key, _ = KEYS[kind]
    spans = []
    for part in filter(None, values.get(spans_key, "").split(",")):
        a, _, b = part.partition("-")
        spans.append((float(a), float(b)))
    since = values.get(since_key) or None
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
