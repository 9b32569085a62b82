"""The cycle figures of one periodic CAN message (CycleStats): how many frames came, the intervals
between them (p50, p99, max) against the message's cycle, and how many came late or went missing.

One definition for every user: a bus role's sent and received messages (/diagnostics, summary.json
`can`) and `intarder can stats LOG` (any log python-can reads). doc/can.md, "Cycle figures":

- `count`: the frames;
- an *interval* is the time from one frame of the message to the next;
- `late`: intervals longer than the cycle times (1 + LATE_TOLERANCE), i.e. 1.5 cycles: the frame
  came late (the same rule as before in the roles' per-message `late` count);
- `missing`: the frames the cycle says were due that never came: from the first frame to the last,
  round((last - first) / cycle) + 1 were due; after the last, one more for each full cycle past the
  late tolerance up to the end of the record (`end_s`: 1.6 cycles of silence, one; 3.2, two), so a
  sender that stopped is seen; minus the frames that came (never below 0). A sender that stalls and then
  catches up (python-can's thread tasks send the frames they owe at once, on their fixed grid) has its
  stall in `late` and `max_ms` but nothing missing: the frames came, late. Nothing is due before the
  first frame (a message never heard has count 0);
- p50, p99: from a histogram of the intervals in bins of cycle / BINS_PER_CYCLE, centred on multiples
  of that width (+-0.05 % of the cycle: 5 us for a 10 ms message), O(1) a frame, so a role can keep it
  for hours and read it once a second; intervals longer than HIST_CYCLES cycles are kept exactly; max
  is exact.

No CAN here and no threads: each sender feeds its own CycleStats (one thread per stats), a reader
takes figures() now and then.
"""
from __future__ import annotations

import math

import numpy as np

LATE_TOLERANCE = 0.5  # an interval longer than cycle * (1 + this) is late
BINS_PER_CYCLE = 1000  # histogram resolution of p50/p99: cycle / 1000
HIST_CYCLES = 4  # the histogram covers intervals up to 4 cycles; longer ones are kept exactly
FIELDS = ("count", "cycle_ms", "dbc_cycle_ms", "p50_ms", "p99_ms", "max_ms", "late", "missing")


def missing_frames(count: int, first_s: float, last_s: float, cycle_s: float, end_s: float | None = None,
                   tolerance: float = LATE_TOLERANCE) -> int:
    """The frames of a message with this cycle [s] that were due and did not come (module docstring):
    `count` frames from first_s to last_s [s], the record ending at end_s [s] (None: at the last frame)."""
    due = 1 + int(math.floor((last_s - first_s) / cycle_s + 0.5))
    if end_s is not None and end_s > last_s:
        due += max(0, int(math.floor((end_s - last_s) / cycle_s - tolerance)))
    return max(0, due - count)


class CycleStats:
    """The cycle figures of one message (module docstring). cycle_s: the period it is judged against
    [s] (the config's period_ms or the DBC's GenMsgCycleTime; None or 0: on request, counted only);
    dbc_cycle_s: the DBC's, reported beside it."""

    def __init__(self, cycle_s: float | None, dbc_cycle_s: float | None = None, tolerance: float = LATE_TOLERANCE):
        self.cycle_s = cycle_s if cycle_s and cycle_s > 0 else None
        self.dbc_cycle_s = dbc_cycle_s if dbc_cycle_s is not None else self.cycle_s
        self.tolerance = tolerance
        self.count = 0
        self.late = 0
        self.first_s: float | None = None
        self.last_s: float | None = None
        self.max_s: float | None = None
        n = HIST_CYCLES * BINS_PER_CYCLE if self.cycle_s else 0
        self._hist = np.zeros(n, dtype=np.int64)
        self._bin_s = (self.cycle_s or 1.0) / BINS_PER_CYCLE
        self._over: list[float] = []  # intervals beyond the histogram [s], exact

    def fresh(self) -> CycleStats:
        """New figures for the same message (judged from now on: the ECU's power-on, terminal 15)."""
        return CycleStats(self.cycle_s, self.dbc_cycle_s, self.tolerance)

    def add(self, t_s: float) -> bool:
        """A frame at t_s [s] (one clock for every frame of the message); True when it came late."""
        last = self.last_s
        self.count += 1
        self.last_s = t_s
        if last is None:
            self.first_s = t_s
            return False
        d = max(t_s - last, 0.0)  # a log's timestamps can step back: an interval of 0
        if self.max_s is None or d > self.max_s:
            self.max_s = d
        if self.cycle_s is None:
            return False
        i = int(d / self._bin_s + 0.5)  # bins centred on multiples of the bin width
        if i < self._hist.size:
            self._hist[i] += 1
        else:
            self._over.append(d)
        late = d > self.cycle_s * (1.0 + self.tolerance)
        self.late += late
        return late

    def figures(self, end_s: float | None = None) -> dict:
        """{count, cycle_ms, dbc_cycle_ms, p50_ms, p99_ms, max_ms, late, missing} (None where there is no
        figure: fewer than two frames, no cycle); end_s: the end of the record [s, the frames' clock]."""
        missing = None
        if self.cycle_s:
            missing = 0 if self.last_s is None else missing_frames(
                self.count, self.first_s, self.last_s, self.cycle_s, end_s, self.tolerance)
        p50, p99 = self._percentiles((50.0, 99.0))
        return {"count": self.count, "cycle_ms": _ms(self.cycle_s), "dbc_cycle_ms": _ms(self.dbc_cycle_s),
                "p50_ms": _ms(p50), "p99_ms": _ms(p99), "max_ms": _ms(self.max_s),
                "late": self.late if self.cycle_s else None, "missing": missing}

    def _percentiles(self, qs) -> list[float | None]:
        """The intervals' percentiles as numpy's linear rule has them, each sample at its bin's centre."""
        n_hist = int(self._hist.sum())
        n = n_hist + len(self._over)
        if n == 0:
            return [None for _ in qs]
        cum = np.cumsum(self._hist)
        over = sorted(self._over)

        def sample(j: int) -> float:
            if j < n_hist:
                return int(np.searchsorted(cum, j, side="right")) * self._bin_s
            return over[j - n_hist]

        out = []
        for q in qs:
            k = q / 100.0 * (n - 1)
            lo, hi = int(math.floor(k)), int(math.ceil(k))
            v = sample(lo) + (sample(hi) - sample(lo)) * (k - lo)
            out.append(min(v, self.max_s))
        return out


def _ms(s: float | None) -> float | None:
    return None if s is None else round(s * 1e3, 4)


def figures_text(fig: dict) -> str:
    """figures() as one /diagnostics value: "count=.. cycle_ms=.. ... missing=.." ('-' for None)."""
    return " ".join(f"{k}={'-' if fig.get(k) is None else fig[k]}" for k in FIELDS)


def role_cycles(values: dict, prefix: str = "") -> dict:
    """A role's cycle figures from its status values (the keys after `prefix`, e.g. "plant."):
    {"tx": {message: figures}, "rx": {message: figures}}."""
    from .status import CYCLE_RX_PREFIX, CYCLE_TX_PREFIX

    out = {}
    for side, head in (("tx", CYCLE_TX_PREFIX), ("rx", CYCLE_RX_PREFIX)):
        head = prefix + head
        out[side] = {k[len(head):]: parse_figures(v) for k, v in values.items() if k.startswith(head)}
    return out


def parse_figures(text: str) -> dict:
    """figures_text() back into a dict (the harness reads the gateway's /diagnostics)."""
    out = {}
    for part in text.split():
        k, _, v = part.partition("=")
        if k not in FIELDS:
            continue
        try:
            out[k] = None if v == "-" else int(v) if k in ("count", "late", "missing") else float(v)
        except ValueError:
            out[k] = None
    return out
