"""Fixtures that drive the loop machinery in this process (loop_toy.py): one rclpy context per test
module (loopback DDS and the domain test/conftest.py set), a fake monotonic clock, and a factory of
toy loop nodes on them."""
from __future__ import annotations

import itertools

import pytest
from rclpy.parameter import Parameter

from intarder_ros.runtime import period_stats

T0_NS = 1_000 * 1_000_000_000  # the fake clock's start: 1000 s
_names = itertools.count()


class FakeClock:
    """The monotonic clock the loop reads (period_stats.mono_ns); real time's ROS time is the same
    number here (period_stats.ros_ns patched to the identity), so a stamp is a time on this clock."""

    def __init__(self, now_ns: int):
        self.now = now_ns

    def advance_ms(self, ms: float) -> int:
        self.now += round(ms * 1e6)
        return self.now


@pytest.fixture
def clock(monkeypatch):
    c = FakeClock(T0_NS)
    monkeypatch.setattr(period_stats, "mono_ns", lambda: c.now)
    monkeypatch.setattr(period_stats, "ros_ns", lambda mono: mono)
    return c


@pytest.fixture
def make_node(ros_context, clock):
    """make_node(cls, sim_time=False, raw=False, **parameters): a node of cls (loop_toy) built and
    started at the fake clock's time; destroyed after the test."""
    made = []

    def make(cls, sim_time: bool = False, raw: bool = False, **parameters):
        overrides = [Parameter("use_sim_time", value=sim_time)] + [Parameter(k, value=v) for k, v in parameters.items()]
        node = cls(f"toy_{next(_names)}", raw=raw, context=ros_context, parameter_overrides=overrides)
        made.append(node)
        return node

    yield make
    for node in made:
        node.destroy_node()
