"""The harness's /diagnostics in sim time follows its state (issue 33): WARN only while the lockstep
actually waits for a node, naming it; OK again once the run moves. Before, a slow start (8 s for
vehicle_dynamics at t = 0.0 s) stayed the harness's status for the whole run, in the bag and Foxglove."""
from __future__ import annotations

import logging

from intarder_ros.graph.plan import GraphOptions
from intarder_ros.graph.supervisor import run_graph
from intarder_ros.live.layout import last_diagnostics
from intarder_ros.nodes.harness.watchdog import SIM_WAIT_WARN_S, RunProgress, Watchdog
from intarder_ros.runtime.graph_node import DIAG_PREFIX, OK, WARN, Condition, Health


class FakeGraph:
    """What the watchdog asks of its node: a logger, the publishers of a topic (one each here)."""

    def get_name(self):
        return "test_harness"

    def get_logger(self):
        return logging.getLogger("test_harness")

    def get_publishers_info_by_topic(self, topic):
        return []


def progress(idle_s: float, started: bool, at_s: float = 0.0) -> RunProgress:
    waiting = [("vehicle_dynamics", "/vehicle/state")] if idle_s > 0.5 else []
    return RunProgress(idle_s=idle_s, started=started, has_rows=started, at_ns=int(at_s * 1e9), waiting_for=waiting)


def test_sim_time_status_is_warn_only_while_the_lockstep_waits():
    health = Health(FakeGraph())
    dog = Watchdog(FakeGraph(), health, sim_time=True, stall_timeout_s=30.0, hung_timeout_s=5.0, start_timeout_s=60.0)
    assert dog.check(progress(SIM_WAIT_WARN_S + 3.0, started=False)) is None  # a slow start: the nodes compile
    assert health.level == WARN and "vehicle_dynamics" in health.message and "t = 0.0 s" in health.message
    assert dog.check(progress(0.1, started=True, at_s=0.1)) is None  # the run moves
    assert (health.level, health.condition, health.message) == (OK, Condition.OK, "running")
    assert health.status().level == OK
    dog.check(progress(SIM_WAIT_WARN_S + 1.0, started=True, at_s=12.3))  # a node lags during the run
    assert health.level == WARN and "at t = 12.3 s" in health.message
    dog.check(progress(0.2, started=True, at_s=12.4))
    assert health.level == OK
    dog.check(progress(SIM_WAIT_WARN_S - 1.0, started=True, at_s=12.5))  # a short wait is no WARN
    assert health.level == OK


def test_a_node_silent_is_not_cleared_by_the_sim_time_status():
    """The sim-time status clears only its own WARN (a stall's ERROR stays)."""
    health = Health(FakeGraph())
    dog = Watchdog(FakeGraph(), health, sim_time=True, stall_timeout_s=10.0, hung_timeout_s=5.0, start_timeout_s=60.0)
    assert dog.check(progress(11.0, started=True, at_s=3.0)).startswith("stalled: waiting 11 s for vehicle_dynamics")
    dog.check(progress(0.1, started=True, at_s=3.1))
    assert health.condition is Condition.STALLED


def test_harness_status_in_a_sim_time_run_with_a_slow_start_is_ok_at_the_end(tmp_path):
    """A real run: the harness holds slot 0 for 7 s (start_delay_s, as nodes that compile for 8 s), so its
    status says WARN waiting; once the run moves it is OK, and the bag's newest harness status is OK."""
    out = tmp_path / "run"
    code = run_graph("bench_descent_60s", out, GraphOptions(
        sim_time=True, duration_s=30.0, quiet=True, compose=True, plots=False,
        bag=str(tmp_path / "bag"), node_params={"test_harness": {"start_delay_s": 7.0}}))
    assert code == 0, (out / "logs" / "test_harness.log").read_text()[-2000:]
    newest = {name: (level, message) for name, level, message in last_diagnostics(tmp_path / "bag")}
    assert newest[DIAG_PREFIX + "test_harness"][0] == "OK", newest[DIAG_PREFIX + "test_harness"]
