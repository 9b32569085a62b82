"""Small sweep specs and table helpers shared by the sweep tests."""
import yaml

from intarder_ros.sweep.store import read_rows

SMALL = {
    "name": "small",
    "base": "mountain_sine",
    "design": "grid",
    "overrides": {"duration_s": 40.0},
    "axes": {"vehicle.mass_kg": [30000, 45000, 60000], "ambient.temperature_degC": [0.0, 35.0]},
    "outputs": ["max_speed_kmh", "max_retarder_outlet_temp_degC", "full_torque_first_s", "energy_retarder_driveshaft_J"],
}

# long enough (24 x 300 s) that a worker can be killed, or the sweep interrupted, mid-run
LONG = {
    "name": "long",
    "base": "mountain_sine",
    "design": "grid",
    "overrides": {"duration_s": 300.0},
    "axes": {"vehicle.mass_kg": [20000, 30000, 40000, 50000, 60000, 70000],
             "params.fan_on_degC": [85.0, 88.0, 91.0, 94.0]},
    "outputs": ["max_speed_kmh", "cutback_first_s", "full_torque_first_s", "max_retarder_outlet_temp_degC"],
}


def write_spec(folder, doc, name="spec.yaml"):
    path = folder / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def outputs_by_case(folder, sp):
    """{case key: (inputs..., outputs...)} of the finished table; status must be ok everywhere."""
    rows = read_rows(folder)
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows if r["status"] != "ok"]
    return {r["case"]: tuple(r[a.key] for a in sp.axes) + tuple(r[o] for o in sp.outputs) for r in rows}
