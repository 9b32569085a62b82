"""Terminal 15 (the ignition line) around the retarder ECU: each run starts the ECU fresh.

The HIL host (the plant role) sends the line in its HILIO (`IgnitionTerminal15`: 0 off, 1 on, 3 not
available = not switched) and the I/O box drives it at the ECU's ignition input. Two sides here, no
ROS and no threads of their own:

- :class:`IgnitionSwitch`, the plant's: off for `ignition_off_s` from the role's start, then on; what
  the ECU did meanwhile (ERC1 from it while the line was off, later than POWER_DOWN_GRACE_S: it did not
  power down) and whether its first frames after the line went on were at power-on defaults
  (:func:`power_on_warnings`). The gateway judges the run only from then (doc/can.md).
- :class:`EcuPower`, the power supply of `intarder ecu`: reads the host's line from the bus, powers the
  ECU's nodes down when it goes off (they are stopped: a powered-down ECU sends nothing) and starts them
  afresh when it goes on (a cold start: new model state, address claims, nothing kept). An old host that
  never switches the line (not available), or none heard yet: the ECU is powered, as before the line existed.
  A host that drove the line and fell silent for HOST_SILENT_OFF_S (its run ended) leaves it off.
"""
from __future__ import annotations

import time
from collections.abc import Callable

import can

from . import j1939
from .dbc import Mark

SIGNAL = "IgnitionTerminal15"  # HILIO, from the HIL host
OFF, ON = 0, 1
#: [s] after the line goes off, the ECU may go on sending this long (an ECU's supply hold-up is tens of
#: ms; the rest is the emulated ECU's stop and the bus's latency on a loaded host): assumed, not measured
POWER_DOWN_GRACE_S = 0.3
#: the ECU's first frames after power-on, what a freshly started ECU sends (not available counts too:
#: nothing computed yet). Ip [A] and the % torques [%] at most this far from zero
POWER_ON_IP_MAX_A = 0.01
POWER_ON_TORQUE_MAX_PCT = 0.5
POWER_ON_TORQUES = ("IntendedRetarderPercentTorque", "ActualRetarderPercentTorque")
#: [s] the I/O box's watchdog: a host that drove the line (off or on) and then fell silent this long (its run
#: ended) leaves the line off, so that the ECU does not go on braking between runs. Assumed (a box with a host
#: watchdog that sets its outputs to their defaults): longer than any stall a run survives (the harness ends a
#: run whose nodes stop for 5 s) and than the 100 ms of the host's HILIO by far
HOST_SILENT_OFF_S = 5.0


def power_on_warnings(erc1: dict | None, hilio: dict | None) -> list[str]:
    """What is not at power-on defaults in the ECU's first ERC1 and first I/O-box HILIO after ignition on
    (each a frame's own values, DBC units, None for not available / error; None: no such frame yet).
    A fresh ECU commands nothing before it has computed: valve current 0 A (or not available), booster off,
    intended and actual retarder torque 0 %."""
    out = []
    if hilio is not None:
        ip, booster = hilio.get("ProportionalValveCurrent"), hilio.get("BoosterValve")
        if ip is not None and ip > POWER_ON_IP_MAX_A:
            out.append(f"valve current {ip:.3f} A in the I/O box's first HILIO after ignition on (power-on: "
                       f"0 .. {POWER_ON_IP_MAX_A} A or not available)")
        if booster == 1:
            out.append("booster valve on in the I/O box's first HILIO after ignition on (power-on: off)")
    if erc1 is not None:
        for name in POWER_ON_TORQUES:
            v = erc1.get(name)
            if v is not None and abs(v) > POWER_ON_TORQUE_MAX_PCT:
                out.append(f"ERC1 {name} {-v:.0f} % braking in the ECU's first ERC1 after ignition on (power-on: "
                           "0 % or not available)")
    return out


class IgnitionSwitch:
    """The plant's terminal 15 (see the module docstring). off_s [s]: off this long from begin(), then on;
    0: never switched (the line stays not available, the ECU is judged from its first frames). Times are the
    role's clock [s]; the role calls it under its lock."""

    def __init__(self, off_s: float):
        self.off_s = float(off_s)
        self.switched = self.off_s > 0.0
        self.off_at: float | None = None  # when the line went off (the role's start)
        self.on_at: float | None = None  # when it went on
        self.frames_while_off = 0  # ERC1 from the ECU while off, after the grace
        self.first: dict[str, dict] = {}  # "ERC1" / "HILIO" -> the frame's values, the first after on
        self.warnings: list[str] = []

    @property
    def initial(self) -> int | None:
        """The line's value from the first frame: off when switched, else None (not available)."""
        return OFF if self.switched else None

    def begin(self, now: float) -> None:
        if self.switched and self.off_at is None:
            self.off_at = now

    def due(self, now: float) -> bool:
        """True once, when the line is to go on (the caller sends it, then calls turned_on)."""
        return self.switched and self.on_at is None and self.off_at is not None and now - self.off_at >= self.off_s

    def turned_on(self, now: float) -> None:
        self.on_at = now
        if self.frames_while_off:
            self.warnings.append(
                f"the ECU sent {self.frames_while_off} ERC1 frames while its ignition (terminal 15) was off: it did "
                "not power down (is terminal 15 wired to the bench's output?); its state may be the previous run's")

    @property
    def ready(self) -> bool:
        """The run may be judged: the line is on, or never switched."""
        return not self.switched or self.on_at is not None

    @property
    def state(self) -> str:
        return "not switched" if not self.switched else "on" if self.on_at is not None else "off"

    def on_ecu_frame(self, message: str, values: dict, now: float) -> None:
        """An accepted ERC1 from the ECU or HILIO from its I/O box (the frame's own values)."""
        if not self.switched or self.off_at is None:
            return
        if self.on_at is None:
            if message == "ERC1" and now - self.off_at > POWER_DOWN_GRACE_S:
                self.frames_while_off += 1
            return
        if message in self.first:
            return
        self.first[message] = dict(values)
        if len(self.first) == 2:
            self.warnings.extend(power_on_warnings(self.first.get("ERC1"), self.first.get("HILIO")))


class EcuPower:
    """The power supply of an ECU program (see the module docstring).

    bus: a python-can bus to read the host's HILIO from (never sent on); codec: the DBC; host_sa: the HIL
    host's address; start_ecu(): starts the ECU's nodes and returns a handle with `poll()` (None while
    running, else its exit code) and `kill()` (power cut). `step(timeout_s)` reads frames and switches;
    `powered` says whether the ECU runs; `boots` counts its starts."""

    def __init__(self, bus: can.BusABC, codec, host_sa: int, start_ecu: Callable[[], object],
                 clock: Callable[[], float] = time.monotonic):
        self.bus, self.codec, self.host_sa, self.start_ecu, self.clock = bus, codec, host_sa, start_ecu, clock
        self.pgn = codec.pgn("HILIO")
        self.line: int | None = None  # the host's newest value of the line (None: not driven / not heard)
        self.heard_at: float | None = None  # the host's newest HILIO [clock s]
        self.host_silent = False  # the line is off because a host that drove it fell silent (the box's watchdog)
        self.ecu = None
        self.boots = 0
        self.power_offs = 0

    @property
    def powered(self) -> bool:
        return self.line != OFF

    def switch(self) -> None:
        """Make the ECU's state follow the line: stopped while off, started (afresh) otherwise."""
        if self.line is not None and self.heard_at is not None and self.clock() - self.heard_at > HOST_SILENT_OFF_S:
            self.line, self.host_silent = OFF, True
        if not self.powered and self.ecu is not None:
            self.ecu.kill()
            self.ecu = None
            self.power_offs += 1
        elif self.powered and self.ecu is None:
            self.ecu = self.start_ecu()
            self.boots += 1

    def feed(self, msg: can.Message) -> bool:
        """One frame from the bus; True when it was the host's HILIO and set the line."""
        if msg.is_error_frame or not msg.is_extended_id or len(msg.data) != 8:
            return False
        fid = j1939.unpack_id(msg.arbitration_id)
        if fid.pgn != self.pgn or fid.sa != self.host_sa:
            return False
        try:
            v = self.codec.decode_marked("HILIO", msg.data).get(SIGNAL)
        except Exception:  # a frame that does not decode: the line keeps its value
            return False
        self.line = None if isinstance(v, Mark) or v not in (OFF, ON) else int(v)
        self.heard_at, self.host_silent = self.clock(), False
        return True

    def step(self, timeout_s: float = 0.1, max_frames: int = 1000) -> None:
        """Read what the bus has (up to timeout_s for the first frame, at most max_frames), then switch."""
        msg = self.bus.recv(timeout_s)
        for _ in range(max_frames):
            if msg is None:
                break
            self.feed(msg)
            msg = self.bus.recv(0.0)
        self.switch()

    def exit_code(self) -> int | None:
        """The ECU's exit code when it ended by itself (bus lost, bad input), else None."""
        return None if self.ecu is None else self.ecu.poll()
