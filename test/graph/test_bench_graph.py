"""`intarder bench graph`'s sitting: its configurations and their round-robin order, each figure's
median with its range from the per-run values, ratios to the floor of the same round, the targets
judged on the medians, the sim-time steady-state speed and the CAN cycles read back from a log, and
the two floor probes (short real runs).

The figures themselves are the benchmark's (JSON), never asserted here: these tests check that the
runs are the ones the issue asks for, that medians, ranges and ratios are computed as documented
and that a target is judged on the right configuration.
"""
from __future__ import annotations

import json
import os

import can
import pytest

from intarder_ros.cli import main
from intarder_ros.exit_codes import ExitCode
from intarder_ros.graph.bench import figures, plan, runs


def test_the_plan_has_every_configuration_of_the_issue_in_round_order():
    assert [s["key"] for s in plan.plan()] == [
        "floor-timer", "floor-thread", "separate", "composed", "composed-rt", "dds-only", "separate-hog",
        "composed-hog", "composed-hog-rt", "bag", "live-client", "live-none", "can", "sim-separate", "sim-composed"]
    by_key = {s["key"]: s for s in plan.plan()}
    assert by_key["composed-rt"]["rt"] == {"rt_priority": 80, "lock_memory": True}
    assert by_key["composed-hog-rt"]["rt"] == {"rt_priority": 80} and by_key["composed-hog-rt"]["hog"]
    assert by_key["floor-thread"]["loop"] == "thread" and by_key["can"]["can"] == "virtual"


def test_the_flags_and_only_select_configurations():
    few = plan.plan(("composed",), hog=False, bag=False, dds_only=False, live=False, rt_runs=False, can=False)
    assert [s["key"] for s in few] == ["floor-timer", "floor-thread", "composed", "sim-composed"]
    assert [s["key"] for s in plan.plan(only=["sim-composed", "composed"])] == ["composed", "sim-composed"]
    with pytest.raises(ValueError, match=r"--only bogus: not a configuration; valid: floor-timer, "):
        plan.plan(only=["composed", "bogus"])


def test_the_configurations_run_round_robin():
    a, b = {"key": "a"}, {"key": "b"}
    assert [(i, s["key"]) for i, s in plan.rounds([a, b], 3)] == [(1, "a"), (1, "b"), (2, "a"), (2, "b"),
                                                                 (3, "a"), (3, "b")]


def test_a_figure_is_the_median_with_its_range_and_every_value():
    assert figures.spread([0.004, 0.001, 0.009]) == {"median": 0.004, "min": 0.001, "max": 0.009,
                                                     "values": [0.004, 0.001, 0.009]}
    assert figures.spread([2.0, None, 1.0, 4.0])["median"] == 2.0  # a run without it does not count
    assert figures.spread([None, None])["median"] is None
    got = figures.gather([{"exit_code": 1, "cpu": 0.3, "latency": {"p99": 1.0}, "bag": True},
                          {"exit_code": 0, "cpu": 0.1, "latency": {"p99": 3.0}, "bag": True},
                          {"exit_code": 0, "cpu": 0.2, "latency": {"p99": None}, "bag": True}])
    assert got == {"cpu": {"median": 0.2, "min": 0.1, "max": 0.3, "values": [0.3, 0.1, 0.2]},
                   "latency.p99": {"median": 2.0, "min": 1.0, "max": 3.0, "values": [1.0, 3.0, None]}}


def test_ratios_to_a_floor_that_may_be_zero():
    assert figures.ratio(0.002, 0.001) == 2.0
    assert figures.ratio(0.0, 0.0) == 1.0  # as good as the floor
    assert figures.ratio(0.001, 0.0) is None  # no ratio to a perfect floor
    assert figures.ratio(None, 0.1) is None


def test_each_run_is_judged_against_the_floor_of_its_own_round():
    sitting = [{"config": "floor-timer", "round": 1, "time": "floor", "deadline_miss_fraction": 0.001,
                "period_p99_ms": 1.0},
               {"config": "floor-thread", "round": 1, "time": "floor", "deadline_miss_fraction": 0.0005,
                "period_p99_ms": 1.1},
               {"config": "composed", "round": 1, "time": "real", "worst_fast_miss_fraction": 0.003,
                "worst_fast_period_p99_ms": 1.5},
               {"config": "floor-timer", "round": 2, "time": "floor", "deadline_miss_fraction": 0.002,
                "period_p99_ms": 2.0},
               {"config": "composed", "round": 2, "time": "real", "worst_fast_miss_fraction": 0.003,
                "worst_fast_period_p99_ms": 1.5},
               {"config": "sim-composed", "round": 2, "time": "sim", "realtime_factor": 9.0}]
    figures.floor_ratios(sitting)
    assert sitting[1]["miss_ratio_to_floor"] == 0.5 and sitting[1]["p99_ratio_to_floor"] == pytest.approx(1.1)
    assert sitting[2]["miss_ratio_to_floor"] == pytest.approx(3.0) and sitting[2]["p99_ratio_to_floor"] == 1.5
    assert sitting[4]["miss_ratio_to_floor"] == pytest.approx(1.5) and sitting[4]["p99_ratio_to_floor"] == 0.75
    assert "miss_ratio_to_floor" not in sitting[0] and "miss_ratio_to_floor" not in sitting[5]


def _figs(**per_config):
    """{configuration: {path: [values]}} -> what gather gives."""
    return {c: {p: figures.spread(v) for p, v in paths.items()} for c, paths in per_config.items()}


def test_each_target_is_judged_on_the_medians_of_its_own_configuration():
    f = _figs(**{"composed": {"container_cpu_cores": [0.2, 0.12, 0.14], "worst_fast_miss_fraction": [0.001, 0.004,
                              0.0019], "worst_fast_period_p99_ms": [1.1, 1.3, 1.2],
                              "latency.command_to_torque_p99_ms": [1.4, 1.6, 1.5],
                              "latency.command_to_torque_p50_ms": [0.1, -0.2, 0.0]},
                 "floor-timer": {"deadline_miss_fraction": [0.001, 0.0009, 0.002]},
                 "composed-hog-rt": {"worst_fast_miss_fraction": [0.003, 0.003, 0.003]},
                 "live-client": {"live_view_cpu_cores": [0.05, 0.07, 0.06],
                                 "worst_fast_miss_fraction": [0.0025, 0.001, 0.003]},
                 "sim-composed": {"steady_realtime_factor": [31.0, 29.0, 35.0], "realtime_factor": [14.0, 16.0]},
                 "can": {"can_cycles.ETC1.p99_over_dbc": [0.1, 0.3, 0.2], "can_cycles.EEC1.p99_over_dbc": [0.5]}})
    v = figures.judge(f)
    assert v["container_cpu_cores"]["figure"] == 0.14 and v["container_cpu_cores"]["met"]
    assert v["container_cpu_cores"]["before"] == 0.33 and v["container_cpu_cores"]["configuration"] == "composed"
    assert v["miss_fraction"]["figure"] == 0.0019 and v["miss_fraction"]["met"]
    assert v["miss_ratio_to_floor"]["figure"] == pytest.approx(0.0019 / 0.001) and v["miss_ratio_to_floor"]["met"]
    assert v["period_p99_ms"] == {**v["period_p99_ms"], "figure": 1.2, "met": True, "bound": "<="}
    assert v["hog_rt80_miss_fraction"]["figure"] == 0.003 and v["hog_rt80_miss_fraction"]["met"] is False  # < 0.3 %
    assert v["latency_p99_ms"]["figure"] == 1.5 and v["latency_p99_ms"]["met"]
    assert v["latency_p50_ms"]["figure"] == 0.0 and v["latency_p50_ms"]["met"]
    assert v["live_view_one_client_cpu_cores"]["met"]
    assert v["live_view_one_client_miss_ratio"]["figure"] == pytest.approx(0.0025 / 0.0019)
    assert v["live_view_one_client_miss_ratio"]["met"] is False
    assert v["simtime_steady_realtime_factor"]["met"] and v["simtime_whole_realtime_factor"]["figure"] == 15.0
    assert v["can_etc1_cycle_p99_over_dbc"]["met"] and v["can_eec1_cycle_p99_over_dbc"]["met"] is False
    for name in ("bag_miss_fraction", "bag_all_processes_cpu_cores", "demo_model_run_s"):  # not in this sitting
        assert v[name]["figure"] is None and v[name]["met"] is None, name
    assert {t.name for t in figures.TARGETS} == set(v)


def test_a_sitting_runs_round_robin_and_keeps_every_run(tmp_path, monkeypatch):
    """run_bench with runs that report known figures: the order, the progress lines, the JSON."""
    made = []

    def fake_one(spec, folder, duration_s, sim_duration_s, rt):
        made.append((folder.name, spec["key"]))
        k = len(made)
        if spec["kind"] == "floor":
            return {"time": "floor", "exit_code": 0, "deadline_miss_fraction": 0.001 * k, "period_p99_ms": 1.0,
                    "cpu_cores": 0.05}
        return {"time": "real", "exit_code": 0, "total_cpu_cores": 0.2, "container_cpu_cores": 0.1 * k,
                "worst_fast_period_p99_ms": 1.0 + k, "worst_fast_miss_fraction": 0.002 * k,
                "latency": {"command_to_torque_p50_ms": 0.1, "command_to_torque_p99_ms": 1.0}}

    monkeypatch.setattr(plan, "_one", fake_one)
    said = []
    out = tmp_path / "bench.json"
    r = plan.run_bench(out, duration_s=2.0, sim_duration_s=2.0, repeats=2, specs=plan.plan(only=["floor-timer",
                       "composed"]), say=lambda *a, **k: said.append(" ".join(map(str, a))), work=tmp_path)
    assert made == [("r1_floor-timer", "floor-timer"), ("r1_composed", "composed"),
                    ("r2_floor-timer", "floor-timer"), ("r2_composed", "composed")]
    assert "run 3/4 (round 2/2): floor: bare rclpy 1 kHz timer ..." in said[5]
    assert "run 4/4 composed: cpu 0.20 cores (container 0.4), p99 5 ms, misses 0.8 %" in said[8]
    assert json.loads(out.read_text()) == r and [x["round"] for x in r["runs"]] == [1, 1, 2, 2]
    comp = r["configurations"]["composed"]["figures"]
    assert comp["container_cpu_cores"]["values"] == [pytest.approx(0.2), pytest.approx(0.4)]
    assert comp["container_cpu_cores"]["median"] == pytest.approx(0.3)
    assert comp["miss_ratio_to_floor"]["values"] == [pytest.approx(4.0), pytest.approx(8.0 / 3.0)]
    assert r["targets"]["miss_ratio_to_floor"]["figure"] == pytest.approx(0.006 / 0.002)  # ratio of the medians


def test_bad_options_are_one_line_and_exit_2(capsys):
    for argv, said in ((["--repeats", "0"], "--repeats 0: valid 1 .. 100"),
                       (["--duration", "0.5"], "--duration 0.5: valid 1 .. 3600 [s]"),
                       (["--only", "composed", "nope"], "--only nope: not a configuration; valid: floor-timer")):
        assert main(["bench", "graph", *argv, "--out", os.devnull]) == ExitCode.BAD_INPUT
        err = capsys.readouterr().err
        assert err.startswith(f"intarder: error: {said}") and err.count("\n") == 1, err


def test_the_steady_state_speed_is_read_from_the_harness_progress(tmp_path):
    log = tmp_path / "test_harness.log"
    lines = []
    for pct in range(5, 101, 5):  # 60 s of model time: the first 6 s at 5x real time (start-up), then 20x
        t = 0.6 * pct
        wall = t / 5.0 if t <= 6.0 else 1.2 + (t - 6.0) / 20.0
        lines.append(f"[INFO] [1.0] [test_harness]: progress: t = {t:.1f} / 60.0 s ({pct} %, {t / wall:.2f}x real time)")
    log.write_text("\n".join(lines + ["[INFO] [test_harness]: done"]) + "\n")
    assert runs.steady_speed(log) == pytest.approx(20.0, rel=2e-3)
    assert runs.steady_speed(log, (0.05, 1.0)) == pytest.approx(57.0 / 3.3, rel=2e-3)  # from 5 %: the start-up in it
    assert runs.steady_speed(tmp_path / "none.log") is None


def test_the_steady_cpu_leaves_the_start_up_out():
    """10 s of a process: 1 core for the first 2 s (imports, start-up), then 0.1 core; a sample every 0.5 s."""
    samples = [(t / 2, min(t / 2, 2.0) + 0.1 * max(t / 2 - 2.0, 0.0)) for t in range(21)]
    assert runs.steady_rate(samples) == pytest.approx(0.1)  # from 2 s to 9 s
    assert runs.steady_rate(samples, (0.0, 1.0)) == pytest.approx(0.28)  # the whole run, as before
    assert runs.steady_rate(samples[:1]) is None


def test_the_can_cycles_come_from_the_log(tmp_path):
    """ETC1 (0x0CF00203, DBC 10 ms) every 10 ms but one gap of 30 ms, EEC1 (0x0CF00400, 20 ms) every 20 ms."""
    log = tmp_path / "can.log"
    writer = can.Logger(str(log))
    t, frames = 100.0, []
    for i in range(400):
        t += 0.030 if i == 350 else 0.010
        frames.append((t, 0x0CF00203))
        if i % 2 == 0:
            frames.append((t + 0.001, 0x0CF00400))
    for ts, fid in sorted(frames):
        writer.on_message_received(can.Message(timestamp=ts, arbitration_id=fid, is_extended_id=True, data=bytes(8)))
    writer.stop()
    got = runs.can_cycles(log, skip_s=0.0)
    assert set(got) == {"ETC1", "EEC1"}
    assert got["ETC1"]["dbc_cycle_ms"] == 10 and got["ETC1"]["frames"] == 400
    assert got["ETC1"]["cycle_p50_ms"] == pytest.approx(10.0, abs=0.01)
    assert got["ETC1"]["cycle_max_ms"] == pytest.approx(30.0, abs=0.01)
    assert got["EEC1"]["cycle_p99_ms"] == pytest.approx(20.0, abs=0.05) and got["EEC1"]["dbc_cycle_ms"] == 20
    assert got["EEC1"]["p99_over_dbc"] == pytest.approx(0.0, abs=0.003)


def test_the_hog_runs_where_the_loop_does_not():
    cpus = sorted(os.sched_getaffinity(0))
    assert runs.hog_cpu(None) == cpus[-1]
    if len(cpus) > 1:
        assert runs.hog_cpu({"cpus": str(cpus[-1])}) == cpus[-2]


@pytest.mark.wallclock
@pytest.mark.parametrize("loop", ["timer", "thread"])
def test_each_floor_probe_ticks_and_reports(tmp_path, loop):
    r = runs.floor_run(2.0, tmp_path, loop=loop)
    assert r["exit_code"] == 0, r
    assert r["loop"] == loop
    assert 1500 <= r["ticks"] <= 2100  # 1 kHz for 2 s
    assert 0.9 <= r["period_p50_ms"] <= 1.1
    assert 0 <= r["deadline_misses"] <= r["ticks"]
    assert ("loop_thread_cpu_cores" in r) == (loop == "thread")


@pytest.mark.wallclock
def test_a_tiny_sitting_of_the_two_floors(tmp_path):
    """Two rounds of the two floors, 2 s each, for real: four runs in turn, figures of two values each."""
    said = []
    r = plan.run_bench(tmp_path / "b.json", duration_s=2.0, repeats=2, specs=plan.plan(only=["floor-timer",
                       "floor-thread"]), say=lambda *a, **k: said.append(" ".join(map(str, a))), work=tmp_path)
    assert [(x["config"], x["round"], x["exit_code"]) for x in r["runs"]] == [
        ("floor-timer", 1, 0), ("floor-thread", 1, 0), ("floor-timer", 2, 0), ("floor-thread", 2, 0)]
    assert [x["loop"] for x in r["runs"]] == ["timer", "thread", "timer", "thread"]
    thread = r["configurations"]["floor-thread"]["figures"]
    assert len(thread["loop_thread_cpu_cores"]["values"]) == 2
    assert len(thread["period_p99_ms"]["values"]) == 2 and len(thread["miss_ratio_to_floor"]["values"]) == 2
    assert thread["period_p99_ms"]["min"] <= thread["period_p99_ms"]["median"] <= thread["period_p99_ms"]["max"]
    assert any("run 4/4 floor-thread: misses" in line for line in said), said


def test_a_real_time_run_and_its_listener_share_one_domain(tmp_path, monkeypatch):
    """Without ROS_DOMAIN_ID the graph went to domain 42 and the /diagnostics listener to 0: every
    timing figure of `intarder bench graph` came out None."""
    seen = {}

    class Listener:
        def __init__(self):
            seen["listener"] = os.environ.get("ROS_DOMAIN_ID")  # what rclpy.init will read
            self.latest, self.first = {}, {}

        def close(self):
            pass

    def fake_run_graph(scenario, out, options):
        seen["graph"] = options.domain_id
        seen["can"] = (options.can, options.can_log)
        return 0

    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    monkeypatch.setattr(runs, "_DiagListener", Listener)
    monkeypatch.setattr(runs, "run_graph", fake_run_graph)
    r = runs.realtime_run(1.0, tmp_path, compose=True, can="virtual")
    assert seen["listener"] is not None and int(seen["listener"]) == seen["graph"], seen
    assert seen["can"] == ("virtual", str(tmp_path / "can.log")) and r["can_cycles"] is None  # no log written
