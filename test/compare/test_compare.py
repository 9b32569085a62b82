"""`intarder compare` and scenarios judged by their signals (issue 35), on in-process engine runs.

The graph against the engine, and bags, are in test/graph/test_compare_graph.py (shared graph runs)."""
import dataclasses
import json

import numpy as np
import pytest
import yaml

from intarder_ros.cli import main
from intarder_ros.compare.tolerances import SignalTolerance
from intarder_ros.compare.tube import judge_signal
from intarder_ros.models import parameter_set
from intarder_ros.paths import config_dir, scenario_path
from intarder_ros.sim import engine, scenario
from intarder_ros.sim.output import read_signals_csv, write_run

STEP = "retarder_step_500rpm_20pct"  # 12 s on the dyno: the torque demand steps to 20 % at 1 s, to 0 at 8 s
HELD_BY_THE_DYNO = ("speed", "driveshaft_speed", "engine_speed", "gear", "distance", "grade", "lever")


def _gain(name: str, factor: float = 1.1):
    ps = parameter_set.load()
    return dataclasses.replace(ps, ecu=dataclasses.replace(ps.ecu, **{name: getattr(ps.ecu, name) * factor}))


def _run(out, name=STEP, *, params=None, delay_s=0.0, duration_s=None):
    sc = scenario.load(name)
    if delay_s:  # every command after the start comes delay_s later
        sc = dataclasses.replace(sc, commands=tuple(
            dataclasses.replace(c, t_s=c.t_s + delay_s) if c.t_s > 0 else c for c in sc.commands))
    if duration_s:
        sc = dataclasses.replace(sc, duration_s=duration_s)
    res = engine.run(sc, params=params, progress=False)
    write_run(out, res.summary, res.signals, res.units, sc.name, plots=False)
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    return {"ref": _run(root / "ref"), "gain": _run(root / "gain", params=_gain("ip_per_torque_A_per_Nm")),
            "late_inside": _run(root / "late_inside", delay_s=0.1), "late_beyond": _run(root / "late_beyond", delay_s=0.3),
            "short": _run(root / "short", duration_s=6.0), "other": _run(root / "other", "retarder_step_1500rpm_100pct"),
            "root": root}


def _compare(capsys, ref, run, out, *extra):
    code = main(["compare", str(ref), str(run), "--out", str(out), *extra])
    captured = capsys.readouterr()
    report = json.loads((out / "compare.json").read_text()) if (out / "compare.json").is_file() else None
    return code, report, captured.err


def _changed(a, b) -> set:
    """The signals whose numbers differ at all between two run folders."""
    (sa, _), (sb, _) = read_signals_csv(a / "signals.csv"), read_signals_csv(b / "signals.csv")
    return {n for n in sa if n != "t" and np.nanmax(np.abs(sa[n] - sb[n])) > 0.0}


def test_a_run_compared_with_itself_passes(runs, capsys, tmp_path):
    code, report, _ = _compare(capsys, runs["ref"], runs["ref"], tmp_path)
    assert code == 0 and report["passed"] and report["failed_signals"] == []
    assert len(report["signals"]) == 31 and all(s["max_deviation"] == 0.0 for s in report["signals"])
    md = (tmp_path / "compare.md").read_text()
    assert md.startswith("# Comparison: PASS") and md.count("| pass |") == 31 + len(report["figures"]) + len(report["events"])
    assert not list(tmp_path.glob("*.png"))  # plots only for signals outside their tube


def test_a_10_percent_higher_gain_fails_on_the_signals_that_changed_and_no_others(runs, capsys, tmp_path):
    """The ECU's torque-to-current gain 10 % higher: the torque fails (and the outlet pressure that follows
    it); what the dyno holds passes; nothing fails that did not change. Failing signals first, each a plot."""
    code, report, _ = _compare(capsys, runs["ref"], runs["gain"], tmp_path)
    failed = set(report["failed_signals"])
    assert code == 1 and "torque_ds" in failed and failed <= _changed(runs["ref"], runs["gain"]), failed
    assert not failed & set(HELD_BY_THE_DYNO)
    assert [s["signal"] for s in report["signals"][:len(failed)]] == report["failed_signals"]
    assert {p.stem for p in tmp_path.glob("*.png")} == failed and (tmp_path / "torque_ds.png").stat().st_size > 20_000
    torque = next(s for s in report["signals"] if s["signal"] == "torque_ds")
    assert 1.0 < torque["first_outside_s"] < 8.0 and torque["time_outside_s"] > 1.0 and torque["tube_use"] > 1.0, torque
    assert "max_torque_ds_Nm" in report["failed_figures"]


def test_a_command_late_within_the_time_tolerance_passes_and_200_ms_beyond_fails(runs, capsys, tmp_path):
    """The demand 0.1 s late (the torque's dt_s) passes; 0.3 s late (0.2 s beyond) fails on what follows it."""
    code, report, _ = _compare(capsys, runs["ref"], runs["late_inside"], tmp_path / "inside")
    assert code == 0 and report["passed"], report["failed_signals"]
    code, report, _ = _compare(capsys, runs["ref"], runs["late_beyond"], tmp_path / "beyond")
    failed = set(report["failed_signals"])
    assert code == 1 and {"torque_ds", "ip", "mode"} <= failed <= _changed(runs["ref"], runs["late_beyond"]), failed
    assert not failed & set(HELD_BY_THE_DYNO)
    assert report["failed_events"] == ["braking_starts"]
    assert next(e for e in report["events"] if e["event"] == "braking_starts")["worst_shift_s"] == pytest.approx(0.3)


@pytest.mark.parametrize("delay_s, passed", [(0.08, True), (0.10, True), (0.25, False)])
def test_the_time_shift_rule(delay_s, passed):
    """A step late by up to dt_s (0.1 s) stays in the tube; 0.25 s late leaves it from dt_s after the step until
    the run's step (0.15 s)."""
    t = np.round(np.arange(0.0, 10.0, 0.01), 9)
    ref = np.where(t >= 5.0, 1000.0, 0.0)
    run = np.where(t >= 5.0 + delay_s - 1e-9, 1000.0, 0.0)
    e = judge_signal(t, ref, run, SignalTolerance("torque_ds", "Nm", abs=10.0, rel=0.0, dt_s=0.1), 0.01)
    assert e["passed"] is passed and e["max_deviation"] == (0.0 if delay_s == 0 else 1000.0)
    if not passed:
        assert e["first_outside_s"] == pytest.approx(5.1) and e["time_outside_s"] == pytest.approx(0.15)


def test_the_band_is_the_larger_of_abs_and_rel():
    t = np.arange(0.0, 1.0, 0.01)
    tol = SignalTolerance("torque_ds", "Nm", abs=10.0, rel=0.03, dt_s=0.0)
    assert judge_signal(t, np.full(t.size, 1000.0), np.full(t.size, 1029.0), tol, 0.01)["passed"]  # 3 % of 1000
    assert not judge_signal(t, np.full(t.size, 1000.0), np.full(t.size, 1031.0), tol, 0.01)["passed"]
    assert judge_signal(t, np.full(t.size, 100.0), np.full(t.size, 109.0), tol, 0.01)["passed"]  # 10 Nm > 3 %
    nan = np.full(t.size, 100.0)
    nan[50] = np.nan
    assert judge_signal(t, np.full(t.size, 100.0), nan, tol, 0.01)["time_outside_s"] == pytest.approx(0.01)


def test_events_count_only_changes_inside_the_common_span():
    """A graph run's row 0 is the state before the first step (mode 0, then 2 with a Bremsomatic command at
    0 s); the engine's log starts after it: no braking start in either (found on bremsomatic_regression)."""
    from intarder_ros.compare.figures import event_times
    from intarder_ros.compare.runs import memory_run
    from intarder_ros.compare.tube import common_grid

    t_graph, t_engine = np.arange(0.0, 5.05, 0.1), np.arange(1, 501) * 0.01
    graph = memory_run("graph", {}, {"t": t_graph, "mode": np.where(t_graph > 0, 2.0, 0.0)}, {"mode": "-"})
    eng = memory_run("engine", {}, {"t": t_engine, "mode": np.where(t_engine > 3.0, 0.0, 2.0)}, {"mode": "-"})
    grid = common_grid(t_engine, t_graph)
    assert event_times(graph, "braking_starts", grid.start_s, grid.end_s) == []
    assert event_times(eng, "braking_starts", grid.start_s, grid.end_s) == []
    eng.signals["mode"][np.flatnonzero(t_engine > 4.0)] = 1.0
    assert event_times(eng, "braking_starts", grid.start_s, grid.end_s) == [pytest.approx(4.01)]


def test_a_10_hz_log_passes_against_a_1_khz_log_of_the_same_run():
    """On the common grid both see the same instants: also the peak figures (the 1500 rpm step's torque
    overshoot, which its 10 Hz summary misses by about 370 Nm)."""
    from intarder_ros.compare.comparison import compare_runs
    from intarder_ros.compare.runs import memory_run
    from intarder_ros.compare.tolerances import load

    sc = scenario.load("retarder_step_1500rpm_100pct")
    fine, coarse = (engine.run(sc, log_hz=hz, progress=False) for hz in (1000.0, 10.0))
    assert fine.summary["max_torque_ds_Nm"] - coarse.summary["max_torque_ds_Nm"] > 300.0
    c = compare_runs(*(memory_run(str(r.log_hz), r.summary, r.signals, r.units) for r in (fine, coarse)), load())
    assert c.passed and c.grid.dt_s == pytest.approx(0.1)
    assert next(f for f in c.figures if f["figure"] == "max_torque_ds_Nm")["on"] == "the common grid"


def _edit_csv(src, dst, edit):
    dst.mkdir()
    (dst / "summary.json").write_text((src / "summary.json").read_text())
    (dst / "signals.csv").write_text(edit((src / "signals.csv").read_text()))
    return dst


def _drop_column(text: str, name: str) -> str:
    rows = [r.split(",") for r in text.splitlines()]
    k = next(i for i, h in enumerate(rows[0]) if h.startswith(name + " ["))
    return "\n".join(",".join(r[:k] + r[k + 1:]) for r in rows) + "\n"


TOL_BAD = {  # tolerances file text -> what the message must say (besides the file)
    "signals:\n  torqe_ds: {unit: Nm, abs: 50}\n": ["line 2", "signals.torqe_ds", "unknown signal"],
    "signals:\n  speed: {unit: km/h, abs: -1.0}\n": ["line 2", "signals.speed.abs = -1.0", "must be >= 0"],
    "signals:\n  speed: {unit: m/s, abs: 1.0}\n": ["signals.speed.unit", "is in km/h"],
    "signals:\n  speed: {unit: km/h, abs: 1.0, dt: 0.1}\n": ["signals.speed", "unknown key(s) ['dt']"],
    "figures:\n  max_speed: {abs: 1.0}\nsignals:\n  speed: {unit: km/h}\n": ["figures.max_speed", "unknown summary figure"],
}


@pytest.mark.parametrize("text", TOL_BAD, ids=["unknown signal", "negative band", "unit", "unknown key", "figure"])
def test_a_bad_tolerances_file_is_one_line_and_exit_2(runs, capsys, tmp_path, text):
    path = tmp_path / "tol.yaml"
    path.write_text(text)
    code, _, err = _compare(capsys, runs["ref"], runs["ref"], tmp_path / "out", "--tolerances", str(path))
    assert code == 2 and err.startswith(f"intarder: error: {path}") and err.count("\n") == 1, err
    assert all(w in err for w in TOL_BAD[text]), err


def test_bad_runs_are_one_line_and_exit_2(runs, capsys, tmp_path):
    """Each rule of the pairing: the file, the signal and the rule in one line, exit 2."""
    ref, root = runs["ref"], runs["root"]
    cases = {  # name: (reference, run, extra args, words of the message)
        "scenario": (ref, runs["other"], [], ["different scenarios", STEP, "retarder_step_1500rpm_100pct",
                                              "--allow-different"]),
        "length": (ref, runs["short"], [], ["differ in length", "12 s", "6 s", "--allow-different"]),
        "missing": (ref, _edit_csv(ref, root / "no_torque", lambda s: _drop_column(s, "torque_ds")), [],
                    ["no_torque/signals.csv", "signal torque_ds [Nm] is missing", "default.yaml"]),
        "unit": (ref, _edit_csv(ref, root / "mps", lambda s: s.replace("speed [km/h]", "speed [m/s]", 1)), [],
                 ["mps/signals.csv", "signal speed is in m/s", "gives it in km/h"]),
        "not a run": (ref, root, [], [str(root), "neither a run folder"]),
        "--signals": (ref, ref, ["--signals", "torqe_ds"], ["--signals torqe_ds", "not in the tolerances file"]),
    }
    for name, (a, b, extra, words) in cases.items():
        code, _, err = _compare(capsys, a, b, tmp_path / name, *extra)
        assert code == 2 and err.startswith("intarder: error: ") and err.count("\n") == 1, (name, err)
        assert all(w in err for w in words), (name, err)


def test_allow_different_compares_the_common_span_and_warns(runs, capsys, tmp_path):
    code, report, err = _compare(capsys, runs["ref"], runs["short"], tmp_path, "--allow-different")
    assert code == 0 and report["grid"]["end_s"] == pytest.approx(6.0) and report["figures"] == []
    assert "WARNING: the runs differ in length" in err and "without the summary figures" in err


def test_record_reference_and_a_scenario_judged_by_it(runs, capsys, tmp_path):
    """--record-reference stores the commit, scenario and parameters; a scenario naming it judges `intarder
    sim` at the end, and a run with another parameter set warns and names the parameter."""
    ref = tmp_path / "refs" / "step"
    assert main(["compare", "--record-reference", str(runs["ref"]), "--out", str(ref)]) == 0
    meta = json.loads((ref / "reference.json").read_text())
    assert meta["scenario"]["name"] == STEP and meta["scenario"]["content"]["duration_s"] == 12.0
    assert meta["parameters"]["ecu.ip_per_torque_A_per_Nm"] == parameter_set.load().ecu.ip_per_torque_A_per_Nm
    assert meta["commit"] is None or len(meta["commit"]["id"]) == 40
    doc = yaml.safe_load(scenario_path(STEP).read_text())
    doc["reference"] = {"run": "refs/step"}  # relative to the scenario's folder
    (tmp_path / "step.yaml").write_text(yaml.safe_dump(doc))
    capsys.readouterr()
    assert main(["sim", str(tmp_path / "step.yaml"), "--out", str(tmp_path / "same"), "--quiet"]) == 0
    entry = json.loads((tmp_path / "same" / "summary.json").read_text())["reference"]
    assert entry["passed"] and entry["warnings"] == [] and (tmp_path / "same" / "compare" / "compare.md").is_file()
    config = tmp_path / "gain"
    config.mkdir()
    for f in config_dir().glob("*.param.yaml"):
        (config / f.name).write_text(f.read_text().replace("ip_per_torque_A_per_Nm: 1.948e-4", "ip_per_torque_A_per_Nm: 2.1428e-4"))
    assert main(["sim", str(tmp_path / "step.yaml"), "--out", str(tmp_path / "gained"), "--config", str(config), "--quiet"]) == 1
    entry = json.loads((tmp_path / "gained" / "summary.json").read_text())["reference"]
    assert not entry["passed"] and entry["worst"][0]["signal"] == "torque_ds" and "torque_ds" in entry["failed_signals"]
    assert entry["warnings"] == ["the reference comes from another parameter set (1 differ): ecu.ip_per_torque_A_per_Nm "
                                 "0.0001948 in the reference, 0.00021428 in the run"]
    assert "WARNING: the reference comes from another parameter set" in capsys.readouterr().err


def test_the_shipped_reference_passes_and_a_higher_bremsomatic_gain_fails_on_the_torque(tmp_path, capsys):
    """doc/compare.md's example: bremsomatic_regression against the shipped EST42 reference; the nonlinear
    controller's gain 10 % higher fails, first and longest on the torque, and on no signal that did not change."""
    assert main(["sim", "bremsomatic_regression", "--out", str(tmp_path / "ok"), "--quiet"]) == 0
    assert json.loads((tmp_path / "ok" / "summary.json").read_text())["reference"]["passed"]
    config = tmp_path / "gain"
    config.mkdir()
    for f in config_dir().glob("*.param.yaml"):
        (config / f.name).write_text(f.read_text().replace("bremso_kp_nl_A_s_per_m: 0.04", "bremso_kp_nl_A_s_per_m: 0.044"))
    assert main(["sim", "bremsomatic_regression", "--out", str(tmp_path / "kp"), "--config", str(config), "--quiet"]) == 1
    entry = json.loads((tmp_path / "kp" / "summary.json").read_text())["reference"]
    assert entry["worst"][0]["signal"] in ("torque_ds", "torque_cmd") and "bremso_kp_nl_A_s_per_m" in entry["warnings"][0]
    assert set(entry["failed_signals"]) <= _changed(tmp_path / "ok", tmp_path / "kp")
    assert not set(entry["failed_signals"]) & {"grade", "lever", "set_speed", "driver_speed", "gear", "mode"}


def test_a_scenario_reference_that_is_not_there_is_an_error_before_the_run(tmp_path, capsys):
    doc = yaml.safe_load(scenario_path(STEP).read_text())
    for ref, words in (({"run": "nowhere"}, "reference.run = 'nowhere': not found"),
                       ({"run": "bremsomatic_regression", "tolerance": "x"}, "reference: unknown key(s) ['tolerance']"),
                       ({"run": "bremsomatic_regression", "tolerances": "strict"}, "reference.tolerances = 'strict'")):
        (tmp_path / "s.yaml").write_text(yaml.safe_dump({**doc, "reference": ref}))
        assert main(["sim", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "o"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1 and not (tmp_path / "o").exists(), err
