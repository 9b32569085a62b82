"""`intarder bench graph`'s plan, ratios and verdicts, and its floor probe (a short real run).

The figures themselves are the benchmark's (JSON), never asserted here: these tests check that the
runs are the ones the issue asks for, that ratios to the floor are computed as documented and that a
target is judged on the right run.
"""
from __future__ import annotations

import os

import pytest

from intarder_ros.graph.bench import plan, runs


def test_the_plan_starts_with_the_floor_and_has_every_run():
    labels = [s["label"] for s in plan.plan()]
    assert labels[0] == "floor: bare 1 kHz timer"
    assert labels[1:] == [
        "separate real time", "composed real time", "composed real time, every message through DDS",
        "separate real time + CPU hog", "composed real time + CPU hog", "composed real time + bag of every topic",
        "composed real time + live view, one client", "composed real time + live view, no client",
        "separate sim time", "composed sim time"]
    assert [s["label"] for s in plan.plan(("composed",), hog=False, bag=False, dds_only=False, live=False)] == [
        "floor: bare 1 kHz timer", "composed real time", "composed sim time"]


def test_ratios_to_a_floor_that_may_be_zero():
    assert plan.ratio(0.002, 0.001) == 2.0
    assert plan.ratio(0.0, 0.0) == 1.0  # as good as the floor
    assert plan.ratio(0.001, 0.0) is None  # no ratio to a perfect floor
    assert plan.ratio(None, 0.1) is None


def _real(mode="composed", misses=0.0005, p99=1.1, cpu=0.25, lat=(0.6, 1.4), **kw):
    return {"time": "real", "mode": mode, "cpu_hog": None, "bag": False, "in_process_delivery": mode == "composed",
            "worst_fast_miss_fraction": misses, "worst_fast_period_p99_ms": p99, "container_cpu_cores": cpu,
            "latency": {"command_to_torque_p50_ms": lat[0], "command_to_torque_p99_ms": lat[1]},
            "model_time_skipped_s": {"vehicle_dynamics": 0.0}, **kw}


def test_each_target_is_judged_on_its_own_run():
    floor = {"time": "floor", "deadline_miss_fraction": 0.0004, "period_p99_ms": 1.03}
    runs = [floor, _real("separate", misses=0.02, cpu=None), _real(),
            _real(in_process_delivery=False, misses=0.004),
            _real(cpu_hog={"cpu": 1}, misses=0.004), _real(bag=True, misses=0.003),
            {"time": "live", "mode": "composed", "with_client": True, "live_view_cpu_cores": 0.05,
             "worst_fast_miss_fraction": 0.0005},
            {"time": "sim", "mode": "composed", "realtime_factor": 12.0}]
    plan._ratios(runs, floor)
    v = plan.verdict(runs, floor)
    assert v["miss_fraction"] == {"figure": 0.0005, "target_max": 0.001, "met": True}  # the composed run's
    assert v["miss_ratio_to_floor"]["figure"] == 0.0005 / 0.0004 and v["miss_ratio_to_floor"]["met"]
    assert v["hog_miss_fraction"]["figure"] == 0.004 and v["hog_miss_fraction"]["met"]
    assert v["bag_miss_fraction"]["figure"] == 0.003 and not v["bag_miss_fraction"]["met"]
    assert v["latency_p50_ms"]["met"] and v["latency_p99_ms"]["met"]
    assert v["live_view_one_client_cpu_cores"]["met"] and v["live_view_one_client_miss_ratio"]["figure"] == 1.0
    assert v["simtime_realtime_factor"] == {"figure": 12.0, "target_min": 10.0, "met": True}
    assert runs[1]["miss_ratio_to_floor"] == 0.02 / 0.0004


def test_the_hog_runs_where_the_loop_does_not():
    import os

    cpus = sorted(os.sched_getaffinity(0))
    assert runs.hog_cpu(None) == cpus[-1]
    if len(cpus) > 1:
        assert runs.hog_cpu({"cpus": str(cpus[-1])}) == cpus[-2]


@pytest.mark.wallclock
def test_the_floor_probe_ticks_and_reports(tmp_path):
    r = plan.floor_run(2.0, tmp_path)
    assert r["exit_code"] == 0, r
    assert 1500 <= r["ticks"] <= 2100  # 1 kHz for 2 s
    assert 0.9 <= r["period_p50_ms"] <= 1.1
    assert 0 <= r["deadline_misses"] <= r["ticks"]


def test_a_real_time_run_and_its_listener_share_one_domain(tmp_path, monkeypatch):
    """Without ROS_DOMAIN_ID the graph went to domain 42 and the /diagnostics listener to 0: every
    timing figure of `intarder bench graph` came out None."""
    from intarder_ros.graph.bench import runs

    seen = {}

    class Listener:
        def __init__(self):
            seen["listener"] = os.environ.get("ROS_DOMAIN_ID")  # what rclpy.init will read
            self.latest, self.first = {}, {}

        def close(self):
            pass

    def fake_run_graph(scenario, out, options):
        seen["graph"] = options.domain_id
        return 0

    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    monkeypatch.setattr(runs, "_DiagListener", Listener)
    monkeypatch.setattr(runs, "run_graph", fake_run_graph)
    runs.realtime_run(1.0, tmp_path, compose=True)
    assert seen["listener"] is not None and int(seen["listener"]) == seen["graph"], seen
