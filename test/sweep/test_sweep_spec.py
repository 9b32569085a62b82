"""Bad sweep files: exit 2 with the key (and the valid range or names) in one line, before anything runs."""
import copy

import pytest
from sweep_helpers import SMALL, write_spec

from intarder_ros.cli import main
from intarder_ros.sweep import cases, spec
from intarder_ros.sweep.errors import SweepError


def _with(**changes):
    d = copy.deepcopy(SMALL)
    for k, v in changes.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = v
    return d


def _axes(**axes):
    return _with(axes={k.replace("__", "."): v for k, v in axes.items()})


@pytest.mark.parametrize("doc, words", [
    (_with(axis={"x": [1]}), ["unknown key", "axis", "did you mean 'axes'"]),
    (_with(base=None), ["missing key", "base"]),
    (_with(base="no_such_scenario"), ["base", "not found", "mountain_sine"]),
    (_with(design="factorial"), ["design", "grid, zip, lhs, sobol, morris"]),
    (_axes(vehicle__mas_kg=[30000]), ["vehicle", "unknown key", "mas_kg", "mass_kg"]),
    (_axes(vehicle__mass_kg=[30000, 500000]), ["vehicle.mass_kg", "500000", "1000.0 .. 80000.0", "kg"]),
    (_axes(ambient__temperature_degC={"min": -10, "max": 90, "n": 3}),
     ["ambient.temperature_degC", "90", "-40.0 .. 55.0"]),
    (_axes(weather__wind=[1, 2]), ["axes.weather.wind", "unknown key 'weather'", "params.<name"]),
    (_axes(params__fan_switch_on_temperature_degC=[85, 90]),
     ["axes.params.fan_switch_on_temperature_degC", "unknown model parameter", "fan_on_degC"]),
    (_axes(params__fan_on_degC=[85, 200]), ["params.fan_on_degC", "200", "50.0 .. 130.0", "degC"]),
    (_axes(params__pump_flow_gain_m3_per_rad=[1e-5]), ["pump_flow_gain_m3_per_rad", "retarder, cooling",
                                                       "params.<model>."]),
    (_axes(params__gear_ratios=[1.0]), ["gear_ratios", "table"]),
    (_axes(**{"commands[1]__lever_pct": [50, 100]}), ["commands[1].lever_pct", "0, 33, 66, 100"]),
    (_axes(**{"commands[9]__lever_pct": [100]}), ["commands[9]", "does not exist"]),
    (_axes(vehicle__mass_kg=[30000, 30000]), ["vehicle.mass_kg", "repeated"]),
    (_with(outputs=["max_speed", "cutback_first_s"]), ["outputs[0]", "max_speed", "max_speed_kmh"]),
    (_with(outputs=["energy_engine_brake_J"]), ["outputs[0]", "did you mean 'energy_engine_brake_crank_J'"]),
    (_with(design="sobol", samples=10, axes={"vehicle.mass_kg": {"min": 2e4, "max": 6e4},
                                             "params.fan_on_degC": {"min": 85, "max": 95}}),
     ["samples", "power of 2"]),
    (_with(design="lhs", samples=8), ["axes.vehicle.mass_kg", "needs a range {min"]),
    (_with(design="lhs", samples=8, axes={"vehicle.mass_kg": {"min": 2e4, "max": 9e4}}),
     ["vehicle.mass_kg", "out of range", "80000"]),
    (_with(design="zip", axes={"vehicle.mass_kg": [3e4, 4e4], "ambient.temperature_degC": [0]}),
     ["zip", "equal length"]),
    (_with(overrides={"duration_s": 1e9}), ["duration_s", "out of range"]),
    (_with(steepest_grade={"tolerance_kmh": 5}), ["steepest_grade", "steepest_grade_held_pct", "not in outputs"]),
    (_with(outputs=["steepest_grade_held_pct"]), ["overrides", "duration_s", "steepest_grade sets"]),
    (_with(outputs=["steepest_grade_held_pct"], overrides=None), ["steepest_grade", "bremsomatic_kmh"]),
])
def test_bad_spec_exits_2_naming_the_key(tmp_path, capsys, doc, words):
    path = write_spec(tmp_path, doc)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("intarder: error: ") and "\n" not in err, err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists(), "nothing may run (or be written) for a bad spec"


def test_dotted_keys_set_what_they_name():
    doc = copy.deepcopy(SMALL)
    doc["axes"] = {"commands[*].lever_pct": [66], "road.grade_scale": [0.5], "initial.coolant_temperature_degC": [70.0],
                   "params.cooling.fan_on_degC": [87.0], "params.cutback_start_degC": [101.0]}
    sp = spec.parse(doc)
    (case,) = cases.build_cases(sp)
    sc = case.scenario
    levers = [c.changes["lever_pct"] for c in sc.commands if "lever_pct" in c.changes]
    assert levers == [66.0, 66.0]  # every entry that names lever_pct (0 at t=0, 100 at t=10 s) now says 66
    assert sc.commands[0].changes["driver_speed_mps"] == pytest.approx(60.0 / 3.6)  # the rest untouched
    assert sc.road.amplitude_pct == pytest.approx(3.0)  # 6 % sine amplitude scaled by 0.5
    assert sc.initial_coolant_degC == 70.0 and sc.duration_s == pytest.approx(40.0)
    assert case.params.cooling.fan_on_degC == 87.0 and case.params.ecu.cutback_start_degC == 101.0
    assert all(c.t_s <= 40.0 for c in sc.commands)  # the shortened run keeps only its commands


def test_case_key_changes_with_any_input_and_not_with_the_file():
    sp = spec.parse(copy.deepcopy(SMALL))
    keys = [c.key for c in cases.build_cases(sp)]
    assert len(set(keys)) == len(keys) == 6
    again = [c.key for c in cases.build_cases(spec.parse(copy.deepcopy(SMALL), "elsewhere.yaml"))]
    assert again == keys
    other = copy.deepcopy(SMALL)
    other["overrides"]["duration_s"] = 41.0
    assert not set(c.key for c in cases.build_cases(spec.parse(other))) & set(keys)


def test_sampled_designs_are_seeded_and_in_range():
    doc = _with(design="lhs", samples=16, seed=7, axes={"vehicle.mass_kg": {"min": 2e4, "max": 6e4},
                                                         "params.fan_on_degC": {"min": 85, "max": 95}})
    a = cases.design_points(spec.parse(copy.deepcopy(doc)))
    assert a == cases.design_points(spec.parse(copy.deepcopy(doc)))
    assert len(a) == 16 and all(2e4 <= p["vehicle.mass_kg"] <= 6e4 and 85 <= p["params.fan_on_degC"] <= 95 for p in a)
    doc["seed"] = 8
    assert cases.design_points(spec.parse(doc)) != a
    sob = _with(design="sobol", samples=8, axes=doc["axes"])
    assert len(cases.design_points(spec.parse(sob))) == 8 * (2 + 2)  # N (D + 2) without second order


def test_every_shipped_sweep_is_valid(capsys):
    assert main(["sweeps"]) == 0
    out = capsys.readouterr().out
    assert "INVALID" not in out
    names = [ln.split()[0] for ln in out.splitlines()]
    assert any("smoke" in n for n in names) and len(names) >= 4
    with pytest.raises(SweepError, match="not found"):
        spec.load("no_such_sweep")


def test_bad_arguments_exit_2(tmp_path, capsys):
    path = write_spec(tmp_path, SMALL)
    for extra, word in ((["--workers", "-1"], "--workers"), (["--chunk", "0"], "--chunk"),
                        (["--workers", "2", "--cluster", "tcp://127.0.0.1:1"], "exclude")):
        assert main(["sweep", str(path), "--out", str(tmp_path / "o"), *extra]) == 2
        assert word in capsys.readouterr().err
    assert main(["sweep", str(path)]) == 2 and "--out" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
