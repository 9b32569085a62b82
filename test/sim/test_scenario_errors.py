"""Bad scenario input gives a clear error naming the key and the valid range."""
import copy

import pytest
import yaml

from intarder_ros.cli import main
from intarder_ros.paths import scenario_path
from intarder_ros.sim import scenario
from intarder_ros.sim.scenario import ScenarioError


@pytest.fixture
def doc():
    with open(scenario_path("mountain_sine")) as fh:
        return yaml.safe_load(fh)


@pytest.mark.parametrize("mutate, words", [
    (lambda d: d.update(speed=3), ["unknown key", "speed", "valid keys"]),
    (lambda d: d.update(duration_s=-5), ["duration_s", "out of range", "valid"]),
    (lambda d: d["vehicle"].update(mass_kg=500000.0), ["vehicle.mass_kg", "1000.0 .. 80000.0", "kg"]),
    (lambda d: d["commands"][1].update(lever_pct=50), ["lever_pct", "0, 33, 66, 100"]),
    (lambda d: d["commands"][1].update(bremsomatic=60), ["commands[1]", "unknown key", "bremsomatic"]),
    (lambda d: d["commands"][0].update(controller="fuzzy"), ["controller", "nonlinear, linear"]),
    (lambda d: d["road"]["grade_vs_time"].update(amplitude_pct=float("nan")), ["amplitude_pct", "out of range"]),
    (lambda d: d["road"]["grade_vs_time"].update(type="square"), ["type", "constant, sine, table"]),
    (lambda d: d.update(road={"grade_vs_distance": {"type": "table", "distance_m": [0, 10], "grade_pct": [0, -40]}}),
     ["grade_pct[1]", "-30.0 .. 30.0"]),
    (lambda d: d.update(dyno={"driveshaft_speed_rpm": 0}), ["dyno.driveshaft_speed_rpm", "out of range"]),
    (lambda d: d.update(expect=[{"key": "bogus", "max": 1}]), ["expect[0].key", "valid keys"]),
    (lambda d: d.update(expect=[{"key": "energy_retarder_J", "max": 1}]),
     ["expect[0].key", "'energy_retarder_J' was renamed 'energy_retarder_driveshaft_J'"]),
    (lambda d: d["commands"][1].update(t_s=1e9), ["t_s", "out of range"]),
    (lambda d: d["commands"][0].update(service_brake="yes"), ["service_brake", "true, false"]),
])
def test_bad_input_names_key_and_range(doc, mutate, words):
    d = copy.deepcopy(doc)
    mutate(d)
    with pytest.raises(ScenarioError) as err:
        scenario.parse(d)
    msg = str(err.value)
    for w in words:
        assert w in msg, msg


def test_not_yaml_and_unknown_name(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        scenario.load(bad)
    with pytest.raises(FileNotFoundError, match="mountain_sine"):
        scenario.load("no_such_scenario")


def test_distance_table_and_commands_accumulate(doc):
    d = copy.deepcopy(doc)
    d["road"] = {"grade_vs_distance": {"type": "table", "distance_m": [0.0, 2000.0], "grade_pct": [0.0, -6.0]}}
    sc = scenario.parse(d)
    assert sc.road.grade_pct_at(0.0, 1000.0) == pytest.approx(-3.0)
    st = scenario.command_state_at(sc, 250.0)
    assert st["lever_pct"] == 100.0 and st["driver_speed_mps"] == pytest.approx(60 / 3.6)


# --- the file itself: every bad scenario file is one line on stderr naming the file, and exit code 2 ---------
MS = scenario_path("mountain_sine").read_text(encoding="utf-8")
EXPECT_AT = MS.index("expect:")


def _with_expect(entries: str) -> str:
    return MS[:EXPECT_AT] + "expect:\n" + entries


def _run_sim(capsys, path, out):
    code = main(["sim", str(path), "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert "Traceback" not in captured.out + captured.err
    return code, err


# (id, file content: str, bytes or None for a folder, words the message must hold)
BAD_FILES = [
    ("expect_key_list", _with_expect("  - {key: [max_speed_kmh], max: 1.0}\n"), ["expect[0].key", "valid keys"]),
    ("expect_key_dict", _with_expect("  - {key: {max_speed_kmh: 1}, max: 1.0}\n"), ["expect[0].key", "valid keys"]),
    ("folder", None, ["is a folder"]),
    ("not_utf8", b"name: caf\xe9\nduration_s: 10.0\n", ["not UTF-8", "byte 9"]),
    ("binary_junk", bytes(range(256)) * 4, ["not UTF-8"]),
    ("control_char", "name: a\x01\nduration_s: 10.0\n", ["line 1", "#x0001", "not allowed"]),
    ("duplicate_top_key", MS + "duration_s: 10.0\n",
     ["duplicate key 'duration_s'", f"line {MS.count(chr(10)) + 1}", "first given on line 7"]),
    ("duplicate_nested_key", MS.replace("{mass_kg: 40000.0}", "{mass_kg: 40000.0, mass_kg: 1000.0}"),
     ["duplicate key 'mass_kg'", "line 8", "(in vehicle)"]),
    ("vehicle_zero", MS.replace("vehicle: {mass_kg: 40000.0}", "vehicle: 0"), ["vehicle", "mapping", "got 0"]),
    ("ambient_false", MS.replace("ambient: {temperature_degC: 20.0}", "ambient: false"), ["ambient", "mapping"]),
    ("expect_empty_mapping", _with_expect("  {}\n"), ["expect", "list"]),
    ("expect_zero", MS[:EXPECT_AT] + "expect: 0\n", ["expect", "list", "got 0"]),
    ("expect_min_nan", _with_expect("  - {key: max_speed_kmh, min: .nan}\n"), ["expect[0].min", "finite"]),
    ("expect_max_inf", _with_expect("  - {key: max_speed_kmh, max: .inf}\n"), ["expect[0].max", "finite"]),
    ("expect_equals_nan", _with_expect("  - {key: braking_count, equals: .nan}\n"), ["expect[0].equals", "finite"]),
    ("expect_equals_list", _with_expect("  - {key: braking_count, equals: [2]}\n"), ["expect[0].equals", "number"]),
    ("expect_equals_null", _with_expect("  - {key: cutback_first_s, equals: null}\n"), ["expect[0].equals", "number"]),
    ("expect_min_above_max", _with_expect("  - {key: max_speed_kmh, min: 90.0, max: 80.0}\n"),
     ["expect[0]", "min", "above max"]),
    ("multi_line_yaml_error", MS[:EXPECT_AT] + "expect: {key: max_speed_kmh}\n  - {key: braking_count, equals: 2}\n",
     [f"line {MS[:EXPECT_AT].count(chr(10)) + 2}", "(in expect)", "not valid YAML"]),  # the list item's line
    ("empty_file", "", ["file is empty"]),
    ("only_comments", "# nothing here\n", ["file is empty"]),
    ("huge_integer", MS.replace("duration_s: 400.0", "duration_s: 1" + "0" * 400), ["duration_s", "out of range"]),
    ("mixed_unknown_keys", MS + "1: one\nzz: two\n", ["unknown key", "zz", "valid keys"]),
    ("exponent_without_dot", MS.replace("mass_kg: 40000.0", "mass_kg: 4e4"), ["vehicle.mass_kg", "1.0e+5"]),
    ("nested_too_deeply", "name: " + "[" * 5000 + "\n", ["nested too deeply"]),
]


@pytest.mark.parametrize("name, content, words", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_scenario_file_one_line_exit_2(tmp_path, capsys, name, content, words):
    path = tmp_path / f"{name}.yaml"
    if content is None:
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    code, err = _run_sim(capsys, path, tmp_path / "out")
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith("intarder: error: "), err
    assert path.name in err, err
    for w in words:
        assert w in err, err
    assert not (tmp_path / "out").exists()  # refused before the run


# these were refused cleanly before the scenario-file fixes too: kept as guards
GUARDS = [
    ("top_level_list", "- 1\n- 2\n", ["scenario", "mapping"]),
    ("top_level_number", "42\n", ["scenario", "mapping"]),
    ("negative_duration", MS.replace("duration_s: 400.0", "duration_s: -400.0"), ["duration_s", "out of range"]),
    ("string_for_number", MS.replace("duration_s: 400.0", "duration_s: ten"), ["duration_s", "expected a number"]),
    ("huge_float", MS.replace("mass_kg: 40000.0", "mass_kg: 1.0e+999"), ["vehicle.mass_kg", "out of range"]),
]


@pytest.mark.parametrize("name, content, words", GUARDS, ids=[c[0] for c in GUARDS])
def test_bad_scenario_values_stay_refused(tmp_path, capsys, name, content, words):
    path = tmp_path / f"{name}.yaml"
    path.write_text(content, encoding="utf-8")
    code, err = _run_sim(capsys, path, tmp_path / "out")
    assert code == 2 and len(err.splitlines()) == 1 and path.name in err, err
    for w in words:
        assert w in err, err


def test_scenario_name_too_long_for_the_file_system(tmp_path, capsys):
    code, err = _run_sim(capsys, "a" * 300, tmp_path / "out")
    assert code == 2 and len(err.splitlines()) == 1 and "cannot open" in err, err


def test_graph_names_the_file_that_is_not_utf8(tmp_path, capsys):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(b"name: caf\xe9\n")
    code = main(["graph", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert str(path) in err and "not UTF-8" in err, err
