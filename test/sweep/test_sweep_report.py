"""What a user looks at: the report redraws from the table; Sobol indices with intervals; bisection."""
import copy
import json

from sweep_helpers import SMALL, write_spec

from intarder_ros.cli import main
from intarder_ros.sweep import cases, evaluate, spec


def test_report_redraws_from_the_table(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["sweep", str(write_spec(tmp_path, SMALL)), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    maps = sorted(p.name for p in out.glob("map_*.png"))
    assert maps == sorted(f"map_{o}.png" for o in SMALL["outputs"])
    for p in out.glob("*.png"):
        p.unlink()
    (out / "summary.json").unlink()
    capsys.readouterr()
    assert main(["sweep", "report", str(out)]) == 0
    assert sorted(p.name for p in out.glob("map_*.png")) == maps
    assert all(p.stat().st_size > 10_000 for p in out.glob("map_*.png"))
    s = json.loads((out / "summary.json").read_text())
    assert s["rows"] == 6 and s["ok"] == 6 and s["outputs"]["max_speed_kmh"]["n"] == 6
    assert "6 case(s) in the table, 6 ok, 0 failed" in capsys.readouterr().out
    assert main(["sweep", "report", str(tmp_path / "nothing")]) == 2


def test_sobol_indices_rank_the_parameter_that_matters(tmp_path):
    """Mass decides the speed on a descent; the fan clutch stick delay (fan off here) does not."""
    doc = {"name": "sobol_small", "base": "mountain_sine", "design": "sobol", "samples": 16, "seed": 3,
           "overrides": {"duration_s": 20.0},
           "axes": {"vehicle.mass_kg": {"min": 20000, "max": 60000},
                    "params.fan_stick_delay_s": {"min": 5, "max": 40}},
           "outputs": ["max_speed_kmh"]}
    out = tmp_path / "s"
    assert main(["sweep", str(write_spec(tmp_path, doc)), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    sens = json.loads((out / "sensitivity.json").read_text())["max_speed_kmh"]
    assert sens["names"] == ["vehicle.mass_kg", "params.fan_stick_delay_s"] and sens["n_cases"] == 16 * 4
    st, st_conf = sens["ST"], sens["ST_conf"]
    assert st[0] > 0.5 and st[0] > st[1] + st_conf[1] and all(c >= 0 for c in st_conf)
    assert (out / "sensitivity_max_speed_kmh.png").stat().st_size > 10_000


def test_steepest_grade_bisection_brackets_the_limit():
    """The grade found holds; one resolution step steeper does not (checked by direct runs)."""
    doc = {"name": "steep", "base": "bremsomatic_descent", "design": "grid",
           "axes": {"vehicle.mass_kg": [40000]}, "outputs": ["steepest_grade_held_pct"],
           "steepest_grade": {"hold_s": 120.0, "settle_s": 30.0, "max_pct": 16.0, "iterations": 5,
                              "tolerance_kmh": 3.0}}
    (case,) = cases.build_cases(spec.parse(copy.deepcopy(doc)))
    assert case.scenario.duration_s == 120.0 and abs(case.scenario.initial_speed_mps * 3.6 - 61.4) < 1e-9
    g = evaluate.steepest_grade_held_pct(case)
    step = 16.0 / 2 ** 5
    assert 0.0 < g < 16.0 - step
    limit = 61.4 + 3.0
    assert evaluate._held(case, g, limit) and not evaluate._held(case, g + step, limit)
    assert not evaluate._held(case, 16.0, limit)


def _short(design, axes, **extra):
    return {"name": f"short_{design}", "base": "mountain_sine", "design": design, "overrides": {"duration_s": 20.0},
            "axes": axes, "outputs": ["max_speed_kmh", "full_torque_first_s"], **extra}


def test_one_axis_draws_lines_lhs_draws_scatter_morris_gives_mu_star(tmp_path):
    from intarder_ros.sweep import execute
    from intarder_ros.sweep.report import write_report

    runs = {
        "lines": _short("grid", {"vehicle.mass_kg": {"min": 20000, "max": 60000, "n": 3}}),
        "lhs": _short("lhs", {"vehicle.mass_kg": {"min": 20000, "max": 60000},
                              "initial.coolant_temperature_degC": {"min": 70, "max": 95}}, samples=6, seed=2),
        "morris": _short("morris", {"vehicle.mass_kg": {"min": 20000, "max": 60000},
                                    "params.fan_stick_delay_s": {"min": 5, "max": 40}}, samples=4, seed=2),
    }
    for name, doc in runs.items():
        out = tmp_path / name
        fig = execute.run_sweep(spec.parse(doc), out, workers=0, progress=False)
        write_report(out, fig)
    assert (tmp_path / "lines" / "lines.png").stat().st_size > 10_000
    assert (tmp_path / "lhs" / "scatter.png").stat().st_size > 10_000
    assert len(list((tmp_path / "lhs" / "parts").glob("*.parquet"))) == 6
    sens = json.loads((tmp_path / "morris" / "sensitivity.json").read_text())["max_speed_kmh"]
    assert sens["n_cases"] == 4 * 3 and sens["mu_star"][0] > sens["mu_star"][1]  # mass matters, the fan delay not


def test_progress_bar_counts_cases_and_failures(tmp_path, capsys):
    from intarder_ros.sweep import execute

    doc = _short("grid", {"vehicle.mass_kg": [30000, 40000]})
    execute.run_sweep(spec.parse(doc), tmp_path / "p", workers=0, progress=True)
    err = capsys.readouterr().err
    assert "2/2" in err and "failed 0" in err and "case/s" in err
