"""Issue 33 item 1: checks follow the run. A check whose window a shortened run (`--duration`) did not
cover is "not judged" (passed null, `not_judged` says the run's end and what the check needs) and fails
nothing; the others are judged. The console's last lines name each failed check with value and limit.
The rules (sim/checks.py) are the engine's and the graph harness's alike (test/graph/test_run_checks.py)."""
import json

import pytest
import yaml

from intarder_ros.cli import main
from intarder_ros.paths import config_dir, scenario_path
from intarder_ros.sim import checks, scenario


def _by_key(expect):
    return {e["key"]: e for e in expect}


def test_a_cut_mountain_sine_run_is_judged_by_the_checks_it_covered(tmp_path, capsys):
    """`intarder sim mountain_sine --duration 40`: one braking of two so far. braking_count (expected 2)
    needs the second descent's braking start (210 s): not judged; the first cutback (about 19 s), NaN
    and the energy balance are judged; exit 0."""
    out = tmp_path / "cut"
    assert main(["sim", "mountain_sine", "--duration", "40", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    exp = _by_key(s["expect"])
    count = exp["braking_count"]
    assert count["passed"] is None and count["value"] == 1 and count["equals"] == 2, count
    assert count["not_judged"].startswith("the run ended at 40.0 s, the check needs 210.1 s"), count
    judged = {k: e for k, e in exp.items() if k != "braking_count"}
    assert set(judged) == {"cutback_first_s", "nan_detected", "energy_balance_rel_error"}
    assert all(e["passed"] is True and "not_judged" not in e for e in judged.values()), judged
    assert s["sim_time_s"] == pytest.approx(40.0) and s["run_duration"] == {
        "run_s": 40.0, "scenario_s": 400.0, "not_judged": ["braking_count"]}
    last = capsys.readouterr().out.strip().splitlines()[-2:]
    assert last[0].strip().startswith("check not judged: braking_count = 1 so far, expected 2; the run ended at 40.0 s")
    assert last[1].strip() == "checks: 3 passed, 0 failed, 1 not judged (summary.json `expect`)", last


def test_a_failed_check_is_named_with_its_value_and_limit_in_the_last_lines(tmp_path, capsys):
    """A scenario copy with an impossible limit: exit 1, and the console ends with the check, its value
    (the summary's) and its limit."""
    doc = yaml.safe_load(scenario_path("retarder_step_500rpm_20pct").read_text())
    doc["expect"] = [{"key": "max_torque_ds_Nm", "max": 10.0}, {"key": "nan_detected", "equals": False}]
    path = tmp_path / "impossible.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert main(["sim", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 1
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    value = s["expect"][0]["value"]
    assert value > 10.0 and s["expect"][0]["passed"] is False
    err = capsys.readouterr().err.strip().splitlines()
    assert [ln.strip() for ln in err[-2:]] == [f"check FAILED: max_torque_ds_Nm = {value:.6g}, limit max 10",
                                               "checks: 1 passed, 1 failed (summary.json `expect`)"], err


@pytest.mark.parametrize("given", ["-5", "0", "nan", "inf", "2e6"])
def test_a_bad_duration_is_one_line_naming_it_and_the_range(tmp_path, capsys, given):
    assert main(["sim", "mountain_sine", "--duration", given, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "--duration" in err and "0 .. 1e6 [s]" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def _check(sc, key, summary, end_s, **bound):
    e = scenario.Expect(key, bound.get("min"), bound.get("max"), bound.get("equals"))
    return checks.check_expect([e], summary, sc, end_s)[0]


def test_each_kind_of_check_has_its_window():
    """The rule of each kind of figure, on the shipped scenarios' time lines (no run needed)."""
    mountain = scenario.shortened(scenario.load("mountain_sine"), 100.0)
    # the first cutback: judged once it happened; not yet: judged when the run reached the check's max
    assert _check(mountain, "cutback_first_s", {"cutback_first_s": 19.0}, 10.0, max=100.0)["passed"] is True
    late = _check(mountain, "cutback_first_s", {"cutback_first_s": None}, 40.0, max=100.0)
    assert late["passed"] is None and "needs 100.0 s" in late["not_judged"]
    assert _check(mountain, "cutback_first_s", {"cutback_first_s": None}, 100.0, max=100.0)["passed"] is False
    # the episodes: the count at the last braking start, the first full-torque span at the first braking's end
    assert "needs 95.1 s" in _check(mountain, "full_torque_first_s", {"full_torque_first_s": 9.0}, 60.0,
                                    min=5.0)["not_judged"]
    assert _check(mountain, "full_torque_first_s", {"full_torque_first_s": 9.0}, 100.0, min=5.0)["passed"] is True
    assert "needs 295.1 s" in _check(mountain, "full_torque_second_s", {}, 100.0, min=1.0)["not_judged"]
    # a running maximum: a bound to stay under is judged on any span, one to reach once reached
    hot = scenario.shortened(scenario.load("descent_90kmh"), 100.0)
    temp = {"max_retarder_outlet_temp_degC": 85.0}
    assert "needs 450.0 s" in _check(hot, "max_retarder_outlet_temp_degC", temp, 100.0, min=90.0, max=125.0)["not_judged"]
    temp = {"max_retarder_outlet_temp_degC": 130.0}
    assert _check(hot, "max_retarder_outlet_temp_degC", temp, 100.0, min=90.0, max=125.0)["passed"] is False
    temp = {"max_retarder_outlet_temp_degC": 95.0}
    assert _check(hot, "max_retarder_outlet_temp_degC", temp, 100.0, min=90.0, max=125.0)["passed"] is True
    assert _check(hot, "nan_detected", {"nan_detected": False}, 1.0, equals=False)["passed"] is True
    # the limit cycle: the end of the longest Bremsomatic span (to the scenario's end here)
    cycle = _check(scenario.load("bremsomatic_descent"), "speed_oscillation_pp_kmh", {}, 120.0, min=0.3)
    assert "needs 300.0 s" in cycle["not_judged"]
    # R13: the test distance covered
    r13 = {"r13_passed": False, "r13": {"distance_covered_m": 900.0, "distance_m": 6000.0}}
    r = _check(scenario.load("r13_type_2a_30kmh"), "r13_passed", r13, 120.0, equals=True)
    assert r["passed"] is None and "900 m of the 6000 m" in r["not_judged"]
    r13["r13"]["distance_covered_m"] = 6000.0
    assert _check(scenario.load("r13_type_2a_30kmh"), "r13_passed", r13, 120.0, equals=True)["passed"] is False
    # a figure of the whole scenario
    assert "needs 400.0 s" in _check(mountain, "final_speed_kmh", {"final_speed_kmh": 50.0}, 100.0, max=90.0)["not_judged"]


def test_a_run_of_the_whole_scenario_judges_every_check():
    """At the scenario's end (or past it) nothing is left unjudged, whatever the figures say."""
    for path in sorted((config_dir() / "scenarios").glob("*.yaml")):
        sc = scenario.load(path)
        blank = {e.key: None for e in sc.expect}
        for end in (sc.duration_s, sc.duration_s + 10.0):
            assert all("not_judged" not in e for e in checks.check_expect(sc.expect, blank, sc, end)), path.stem


def test_the_report_of_a_run_says_not_judged():
    from intarder_ros.analysis.report import summary_section

    expect = [{"key": "braking_count", "passed": None, "value": 1, "equals": 2, "not_judged": "the run ended"},
              {"key": "nan_detected", "passed": False, "value": True, "equals": False}]
    rows = [ln for ln in summary_section({"expect": expect}) if ln.startswith("| `")]
    assert rows[0].endswith("| not judged |") and rows[1].endswith("| **FAIL** |"), rows


def test_a_cut_run_of_a_reference_scenario_is_compared_over_the_span_it_ran(tmp_path, capsys):
    """`reference:` is judged like a check: a run cut to 60 s of bremsomatic_regression's 120 s is compared
    with the reference over the 60 s both cover (not refused as runs of different length, exit 2)."""
    out = tmp_path / "cut"
    assert main(["sim", "bremsomatic_regression", "--duration", "60", "--out", str(out), "--quiet"]) == 0
    ref = json.loads((out / "summary.json").read_text())["reference"]
    assert ref["passed"] is True and "error" not in ref, ref
    assert any("compared over the 60 s both cover" in w for w in ref["warnings"]), ref
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-2].strip() == ref["message"] and lines[-1].strip() == "checks: 1 passed, 0 failed", lines[-3:]
