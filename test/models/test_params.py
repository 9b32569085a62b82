"""Every model parameter has a unit, range and source; files are checked on load."""
import dataclasses

import pytest
import yaml

from intarder_ros.models import parameter_set
from intarder_ros.models.params import ParameterError, describe
from intarder_ros.paths import config_dir


def test_every_parameter_has_unit_range_and_source():
    for name, (_, _, cls) in parameter_set.SECTIONS.items():
        for d in describe(cls):
            assert d["unit"], (name, d["name"])
            assert d["lo"] <= d["hi"], (name, d["name"])
            assert len(d["source"]) > 15, (name, d["name"])


def test_default_values_are_in_range_and_loaded_from_the_node_files():
    ps = parameter_set.load()
    assert ps.retarder.step_up_ratio == 2.0
    assert ps.vehicle.mass_kg == 40000.0 and len(ps.vehicle.gear_ratios) == 12


def _copy_config(tmp_path, node, edit):
    for f in config_dir().glob("*.param.yaml"):
        (tmp_path / f.name).write_text(f.read_text())
    path = tmp_path / f"{node}.param.yaml"
    doc = yaml.safe_load(path.read_text())
    edit(doc[node]["ros__parameters"])
    path.write_text(yaml.safe_dump(doc))


@pytest.mark.parametrize("edit, words", [
    (lambda p: p["model"].update(shape_factor=7.0), ["retarder_plant.model.shape_factor", "out of range", "1.0"]),
    (lambda p: p["model"].update(colour=1.0), ["unknown parameter", "colour"]),
    (lambda p: p["model"].pop("rotor_diameter_m"), ["missing", "rotor_diameter_m"]),
    (lambda p: p["model"].update(shape_factor="big"), ["expected a number"]),
])
def test_broken_config_is_rejected_with_a_clear_error(tmp_path, edit, words):
    _copy_config(tmp_path, "retarder_plant", edit)
    with pytest.raises(ParameterError) as err:
        parameter_set.load(tmp_path)
    for w in words:
        assert w in str(err.value)


def test_table_length_checked(tmp_path):
    _copy_config(tmp_path, "vehicle_dynamics", lambda p: p["model"].update(gear_ratios=[1.0, 2.0]))
    with pytest.raises(ParameterError, match="list of 12"):
        parameter_set.load(tmp_path)


def test_frozen():
    ps = parameter_set.load()
    with pytest.raises(dataclasses.FrozenInstanceError):
        ps.retarder.shape_factor = 1.0


@pytest.mark.parametrize("node, name, table, words", [
    ("vehicle_dynamics", "engine_speed_table_rpm", [600.0, 800.0, 1000.0, 1400.0, 1400.0, 1800.0, 2000.0, 2100.0, 2200.0],
     ["vehicle_dynamics.model.engine_speed_table_rpm", "strictly increasing", "[3] = 1400 and [4] = 1400"]),
    ("vehicle_dynamics", "engine_speed_table_rpm", [2200.0, 2100.0, 2000.0, 1800.0, 1600.0, 1400.0, 1000.0, 800.0, 600.0],
     ["engine_speed_table_rpm", "strictly increasing", "rpm"]),
    ("cooling_system", "coolant_share_load", [0.0, 1.0, 0.5], ["cooling_system.model.coolant_share_load", "increasing"]),
    ("vehicle_dynamics", "gear_ratios", [1.0, 1.28, 1.60, 2.05, 2.65, 3.39, 4.40, 5.64, 7.04, 9.02, 11.64, 14.93],
     ["vehicle_dynamics.model.gear_ratios", "strictly decreasing"]),
])
def test_out_of_order_tables_are_rejected_naming_the_parameter(tmp_path, capsys, node, name, table, words):
    _copy_config(tmp_path, node, lambda p: p["model"].update({name: table}))
    with pytest.raises(ParameterError) as err:
        parameter_set.load(tmp_path)
    for w in words:
        assert w in str(err.value), err.value
    # the CLI: one line, exit 2
    from intarder_ros.cli import main

    assert main(["sim", "retarder_step_500rpm_20pct", "--config", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and name in err and "strictly" in err, err


def test_out_of_order_table_rejected_at_run_time_too():
    """A node's parameter change goes through from_mapping: a bad table is refused, naming it."""
    from intarder_ros.models.params import replace

    ps = parameter_set.load()
    with pytest.raises(ParameterError, match=r"cooling.coolant_share_load: must be strictly increasing"):
        replace(ps.cooling, "cooling", coolant_share_load=(0.0, 0.5, 0.5))
    assert replace(ps.cooling, "cooling", coolant_share_load=(0.0, 0.4, 1.0)).coolant_share_load == (0.0, 0.4, 1.0)


def test_node_value_accepts_integers_and_says_what_is_wrong_in_one_line():
    from intarder_ros.models.params import as_double, double_value, node_value
    from intarder_ros.models.vehicle import VehicleParams

    assert node_value(VehicleParams, "mass_kg", 30000, "vehicle_dynamics.model") == 30000.0
    assert isinstance(node_value(VehicleParams, "mass_kg", 30000, "vehicle_dynamics.model"), float)
    ratios = node_value(VehicleParams, "gear_ratios", [15, 12, 9, 7, 6, 4, 3, 2.6, 2, 1.6, 1.3, 1], "m")
    assert ratios[0] == 15.0 and all(isinstance(r, float) for r in ratios)
    for value, words in [
        (500, ["vehicle_dynamics.model.mass_kg = 500.0", "out of range", "kg"]),
        ("heavy", ["vehicle_dynamics.model.mass_kg", "expected a number", "kg"]),
        (float("nan"), ["mass_kg", "out of range"]),
        (10 ** 400, ["mass_kg", "out of range"]),
        (True, ["mass_kg", "expected a number"]),
    ]:
        with pytest.raises(ParameterError) as err:
            node_value(VehicleParams, "mass_kg", value, "vehicle_dynamics.model")
        msg = str(err.value)
        assert len(msg.splitlines()) == 1, msg
        for w in words:
            assert w in msg, msg
    with pytest.raises(ParameterError, match=r"m.gear_ratios: expected a list of 12 numbers"):
        node_value(VehicleParams, "gear_ratios", [1.0, 2.0], "m")
    with pytest.raises(ParameterError, match="strictly decreasing"):
        node_value(VehicleParams, "gear_ratios", [1] * 12, "m")
    with pytest.raises(ParameterError, match="unknown parameter 'colour'"):
        node_value(VehicleParams, "colour", 1.0, "m")
    assert double_value("rate_hz", 500, 1.0, 2000.0, "Hz") == 500.0
    with pytest.raises(ParameterError, match=r"rate_hz = 0.0 is out of range: valid 1 .. 2000 \[Hz\]"):
        double_value("rate_hz", 0, 1.0, 2000.0, "Hz")
    assert as_double(3) == 3.0 and as_double([1, 2.5]) == [1.0, 2.5] and as_double("x") == "x" and as_double(True) is True
