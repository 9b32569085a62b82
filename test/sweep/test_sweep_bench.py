"""`intarder bench sweep`'s arithmetic (issue 20 item 8): median and range over the repeats, the ratios
taken within each round, the shortest run checked against min_wall_s. No timing is asserted."""
from intarder_ros.sweep.bench import CONFIGS, spread, summarize


def _round(engine_per_case, rates, wall_s=25.0):
    r = {"engine_in_process": {"wall_s": wall_s, "cases": 100, "wall_per_case_s": engine_per_case}}
    for (name, _kw), rate in zip(CONFIGS, rates):
        r[name] = {"wall_s": wall_s, "sim_s_per_wall_s": rate * 0.9, "steady_sim_s_per_wall_s": rate,
                   "coordinator_cpu_share": 0.02}
    return r


def test_spread_is_median_and_range_of_what_exists():
    assert spread([3.0, 1.0, 2.0, None]) == {"median": 2.0, "min": 1.0, "max": 3.0, "n": 3}
    assert spread([None])["median"] is None


def test_ratios_are_per_round_and_targets_read_the_medians():
    # 60 s cases; the engine 28 ms a case; one worker at 1,800 / 2,000 / 1,900x: 19 %, 7 %, 13 % overhead
    rounds = [_round(0.028, (1800.0, 3400.0, 3100.0)), _round(0.028, (2000.0, 3000.0, 2800.0)),
              _round(0.028, (1900.0, 3610.0, 3500.0))]
    s = summarize(rounds, case_s=60.0, min_wall_s=20.0)
    assert s["speedup_2_local_vs_1"]["min"] == 3000.0 / 2000.0 and s["speedup_2_local_vs_1"]["max"] == 3610 / 1900
    assert s["speedup_2_local_vs_1"]["median"] == 3400.0 / 1800.0  # not the ratio of the medians (3400 / 1900)
    assert s["local_2_workers"]["steady_sim_s_per_wall_s"]["median"] == 3400.0
    assert s["targets_met"] == {"speedup_2_local_vs_1": True, "dask_2_vs_local_2": True,
                                "per_case_overhead_1_worker": False}
    assert abs(s["per_case_overhead_1_worker"]["median"] - (60 / 1900 - 0.028) / 0.028) < 1e-12
    assert s["every_run_at_least_min_wall_s"] and s["shortest_run_wall_s"] == 25.0
    short = summarize([_round(0.03, (1800.0, 3400.0, 3100.0), wall_s=12.0)], 60.0, 20.0)
    assert not short["every_run_at_least_min_wall_s"]


def test_a_round_with_a_short_run_starts_over_with_more_cases(monkeypatch):
    """The machine got faster than the probe said: the runs of the first round were too short."""
    from intarder_ros.sweep import bench

    seen = []

    def fake_repeat(sp, cluster, tmp, case_s, min_wall_s, r):
        n = len(sp.axes[0].values)
        seen.append(n)
        wall = 0.1 * n  # 0.1 s a case in every configuration
        return {"engine_in_process": {"wall_s": wall, "cases": n, "wall_per_case_s": 0.1},
                **{name: {"wall_s": wall} for name, _kw in CONFIGS}}

    monkeypatch.setattr(bench, "_repeat", fake_repeat)
    rounds, cases, resized = bench._rounds(100, None, None, 60.0, 20.0, 3)  # 10 s runs: too short
    assert resized == 1 and cases == 260 and seen == [100, 260, 260, 260] and len(rounds) == 3
    assert min(r["local_2_workers"]["wall_s"] for r in rounds) >= 20.0
