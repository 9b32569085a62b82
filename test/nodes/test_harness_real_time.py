"""The harness's account of real time (summary.json "real_time"): the loop nodes' skipped
model time and catch-up ticks from /diagnostics, counted from the start of the run."""
from __future__ import annotations

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from intarder_ros.nodes import test_harness as harness_node  # (not TestHarness: pytest would collect it)


def diag(name, **values):
    st = DiagnosticStatus(name=f"intarder_ros: {name}")
    st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    return DiagnosticArray(status=[st])


def timing(skipped_s, catchup):
    return {"model time skipped [s]": skipped_s, "catch-up ticks": catchup, "period p99 [ms]": "1.2"}


@pytest.fixture
def harness(tmp_path):
    rclpy.init(args=["--ros-args", "-p", "scenario:=mountain_sine", "-p", f"output_dir:={tmp_path}"])
    node = harness_node.TestHarness()
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


def test_counts_from_the_start_of_the_run(harness):
    # before the start: the retarder's start-up stall is not the run's
    harness._on_diagnostics(diag("retarder_plant", **timing("0.650", "3")))
    harness._on_diagnostics(diag("cooling_system", **timing("0.000", "0")))
    harness.timing_at_start = {n: dict(c) for n, c in harness.timing.items()}
    harness._on_diagnostics(diag("retarder_plant", **timing("0.812", "40")))
    harness._on_diagnostics(diag("vehicle_dynamics", **timing("0.010", "7")))  # first seen after the start
    harness._on_diagnostics(diag("test_harness"))  # not a loop node: no timing values, ignored
    kept = harness.real_time_kept()
    assert kept == {"retarder_plant": {"model_time_skipped_s": 0.162, "catchup_ticks": 37},
                    "cooling_system": {"model_time_skipped_s": 0.0, "catchup_ticks": 0},
                    "vehicle_dynamics": {"model_time_skipped_s": 0.01, "catchup_ticks": 7}}


def test_malformed_timing_values_are_rejected_and_counted(harness):
    harness._on_diagnostics(diag("retarder_plant", **timing("0.100", "5")))
    harness._on_diagnostics(diag("retarder_plant", **timing("lots", "5")))
    assert harness.timing["retarder_plant"] == {"model_time_skipped_s": 0.1, "catchup_ticks": 5}
    st = harness.health.status()
    values = {kv.key: kv.value for kv in st.values}
    assert values["rejected /diagnostics"] == "1" and "lots" in values["last rejection /diagnostics"]
