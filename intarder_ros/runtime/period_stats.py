"""Timing of the 1 kHz loop: O(1) statistics of periods and ages, and the wall clock it reads.

The wall clock: one monotonic read (0.25 us here) per step, from which real time's ROS time (the
system clock, what rclpy's ROS clock gives without use_sim_time) is derived by a fixed offset,
refreshed once a second (`refresh_offset`, from /diagnostics). rclpy's `Clock.now()` costs 26 us a
call on this host: six of those a millisecond were 6 % of a composed process's time.
"""
from __future__ import annotations

import math
import time

import numpy as np

_offset_ns = time.time_ns() - time.monotonic_ns()


def mono_ns() -> int:
    """The monotonic clock [ns]: what the loop's periods, ages and staleness are measured on."""
    return time.monotonic_ns()


def ros_ns(mono: int) -> int:
    """Real time's ROS time [ns] (system clock) at the monotonic time `mono` [ns]."""
    return mono + _offset_ns


def refresh_offset() -> None:
    """Follow a slewed system clock (NTP): once a second is enough for stamps and windows of 20 ms."""
    global _offset_ns
    _offset_ns = time.time_ns() - time.monotonic_ns()


class Samples:
    """Timing samples [s] as a histogram of 10 us bins from -10 ms to 200 ms (one more bin each side
    for what falls outside; the maximum is kept exactly).

    O(1) per sample and a percentile in microseconds: the once-a-second /diagnostics of a composed
    process must not stall its 1 kHz loop. np.percentile over a 30,000-sample buffer (the first
    version) took about 1 ms a call, four calls a node: a stall of several ms every second, measured
    as 2 % deadline misses of the composed pacer. Two histograms take turns every `window` samples,
    so the figures cover the last one to two windows (30-60 s at 1 kHz).
    """

    LO_S, HI_S, BIN_S = -0.01, 0.2, 1e-5

    def __init__(self, window: int = 30_000):
        self.nbins = int(round((self.HI_S - self.LO_S) / self.BIN_S)) + 2
        self.hist = [np.zeros(self.nbins, dtype=np.int64), np.zeros(self.nbins, dtype=np.int64)]
        self.peak = [-math.inf, -math.inf]
        # the bins each histogram has used: a summary reads those only (a 1 kHz period fills some
        # hundreds of the 21,000; all of them took 0.15 ms a summary, five a node each second)
        self.used = [[self.nbins, -1], [self.nbins, -1]]
        self.cur = 0
        self.in_cur = 0
        self.window = window
        self.n = 0

    def add(self, v: float) -> None:
        i = int((v - self.LO_S) / self.BIN_S) + 1 if v == v else self.nbins - 1
        i = 0 if i < 0 else (self.nbins - 1 if i >= self.nbins else i)
        c = self.cur
        self.hist[c][i] += 1
        u = self.used[c]
        if i < u[0]:
            u[0] = i
        if i > u[1]:
            u[1] = i
        if v > self.peak[c]:
            self.peak[c] = v
        self.n += 1
        self.in_cur += 1
        if self.in_cur >= self.window:  # the other histogram starts afresh
            self.cur = c = 1 - c
            u = self.used[c]
            if u[1] >= u[0]:
                self.hist[c][u[0]:u[1] + 1] = 0
            self.used[c] = [self.nbins, -1]
            self.peak[c] = -math.inf
            self.in_cur = 0

    def _span(self) -> tuple[int, int]:
        lo = min(self.used[0][0], self.used[1][0])
        hi = max(self.used[0][1], self.used[1][1])
        return lo, hi

    def _value(self, i: int) -> float:
        return self.LO_S + (i - 0.5) * self.BIN_S

    def summary(self, scale: float = 1e3) -> dict:
        lo, hi = self._span()
        if hi < lo:
            return {}
        h = self.hist[0][lo:hi + 1] + self.hist[1][lo:hi + 1]
        total = int(h.sum())
        if total == 0:
            return {}
        c = np.cumsum(h)
        p50, p99 = (self._value(lo + int(np.searchsorted(c, q * total))) for q in (0.5, 0.99))
        peak = max(self.peak)
        return {"p50": min(p50, peak) * scale, "p99": min(p99, peak) * scale, "max": peak * scale, "n": total}

    def count_above(self, limit_s: float) -> int:
        """Samples in the window above limit_s (to the bin)."""
        lo, hi = self._span()
        i = max(int((limit_s - self.LO_S) / self.BIN_S) + 1, lo)
        if hi < i:
            return 0
        return int(self.hist[0][i:hi + 1].sum() + self.hist[1][i:hi + 1].sum())
