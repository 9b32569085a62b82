"""`intarder validate`: open-loop replay of one model from a recorded graph run.

Two composed sim-time graph runs are recorded once for the suite, side by side
(test/conftest.py graph_bags; test_graph counts the step run's messages):
retarder_step_1500rpm_100pct (10 s, the thesis Fig. 3.7 bench step) and
mountain_sine cut to 30 s (lever braking from 10 s downhill: retarder at low
speed, coolant heating, driver and gears).

Bounds on the replays with the recorded parameters, and why:
- retarder: the replay runs the same compiled step on the same float64
  inputs in the same order, so it is bit-identical (measured: 0 Nm); the
  bound 1e-6 Nm only leaves room for a different compilation;
- cooling: 1e-6 K; the mean retarder power of a step reaches
  openloop.replay_cooling through a trapezoidal integral, exact to a
  relative 5e-8 of a step-to-step change (measured: 2e-8 K);
- vehicle: the driver's accelerator, brake and gear request are recorded at
  10 Hz only (the vehicle node computes them at 1 kHz), so the speed is off
  by a few mm/s (measured: max 2.7 mm/s); bound 0.01 m/s (0.036 km/h).
"""
import json

import numpy as np
import pytest

from intarder_ros import topics
from intarder_ros.bags.validate import validate
from intarder_ros.bags.validate_io import load_params, parse_sets
from intarder_ros.bags.validate_spec import ValidationError
from intarder_ros.bags.writer import joint_state, record_messages
from intarder_ros.cli import main
from intarder_ros.models import retarder
from intarder_ros.models.params import ParameterError, vector

JS = "sensor_msgs/msg/JointState"


def sig(result, name):
    return result["signals"][name]


# --- replays of the graph runs -------------------------------------------------

def test_retarder_recorded_parameters_replay_exactly(graph_bags, tmp_path):
    res = validate(graph_bags["step"], "retarder", tmp_path / "out")
    context = json.dumps({k: res.get(k) for k in ("topics", "inputs_filled", "steps")})
    assert res["time_base"].startswith("model time")
    assert all(f["gaps"] == 0 for f in res["topics"].values()), context  # the recorder lost nothing
    assert res["steps"] >= 9990, context  # 10 s at 1 kHz
    t = sig(res, "torque_ds_Nm")
    assert t["rate_hz"] == 1000.0 and t["samples"] >= 9990, (t, context)
    assert 3000.0 < t["recorded_max"] < 5500.0  # the scenario's torque: a real engagement was recorded
    assert t["max_abs_error"] < 1e-6, (t, context)
    for name, f in res["signals"].items():
        assert f["max_abs_error"] <= 1e-9 * max(abs(f["recorded_min"]), abs(f["recorded_max"]), 1.0), (name, f, context)
    assert set(res["signals"]) == set(retarder.OUTPUT_NAMES)  # every output compared
    assert res["air_pressure_bar"] == 8.0
    saved = json.loads((tmp_path / "out" / "validation.json").read_text())
    assert saved["signals"]["torque_ds_Nm"]["max_abs_error"] == t["max_abs_error"]
    assert (tmp_path / "out" / "validation.png").stat().st_size > 10_000


def test_retarder_smaller_shape_factor_brakes_less_while_filling(graph_bags, tmp_path):
    """shape_factor x 0.8 (lambda of eq. 2.1): less torque for the same fill, so the
    engagement of Fig. 3.7 is slower; once engaged the outlet-pressure control holds the
    torque (the valve sets it, not lambda), and the drain takes longer."""
    lam = load_params("retarder").params.shape_factor
    bag = graph_bags["step"]
    res = validate(bag, "retarder", None, sets={"shape_factor": 0.8 * lam})
    assert res["parameters_changed"]["shape_factor"] == {"from": lam, "to": 0.8 * lam, "unit": "-"}
    t = sig(res, "torque_ds_Nm")
    assert t["rms_error"] > 20.0 and t["max_abs_error"] > 300.0
    # the error over time, from the same replay as arrays
    from intarder_ros.bags.validate_compute import compare, replay_retarder
    from intarder_ros.bags.validate_io import read_bag

    rp = load_params("retarder", sets={"shape_factor": 0.8 * lam})
    series, _ = read_bag(bag, "retarder")
    t_end, out = replay_retarder(series, rp, {})
    c = next(c for c in compare(series, "retarder", t_end, out) if c.name == "torque_ds_Nm")
    filling = (c.t_s > 1.0) & (c.t_s < 1.4)
    assert c.error[filling].mean() < -50.0 and c.error[filling].min() < -300.0  # less torque
    held = (c.t_s > 3.0) & (c.t_s < 6.9)
    assert np.all(np.abs(c.error[held]) < 0.002 * c.recorded[held])  # (demand 100 % from 1 s to 7 s)


def test_retarder_low_speed_torque_scales_with_shape_factor(graph_bags):
    """At the mountain's low driveshaft speed the full circuit limits the torque, so a
    smaller lambda gives less torque on average; the recorded parameters replay exactly."""
    bag = graph_bags["mountain"]
    assert sig(validate(bag, "retarder", None), "torque_ds_Nm")["max_abs_error"] < 1e-6
    lam = load_params("retarder").params.shape_factor
    t = sig(validate(bag, "retarder", None, sets={"shape_factor": 0.8 * lam}), "torque_ds_Nm")
    assert t["mean_error"] < -50.0 and t["rms_error"] > 100.0


def test_cooling_recorded_and_weaker_fan(graph_bags, tmp_path):
    bag = graph_bags["mountain"]
    res = validate(bag, "cooling", tmp_path / "c")
    assert res["steps"] == 300 and res["initial_state"]["temperature_degC"] == 85.0
    temps = [n for n in res["signals"] if n.endswith("_degC")]
    assert len(temps) >= 8
    for n in temps:
        assert sig(res, n)["max_abs_error"] < 1e-6, n
    assert sig(res, "retarder_outlet_degC")["recorded_max"] > 90.0  # it heated: the test can see a change
    ua = load_params("cooling").params.radiator_ua_fan_W_K
    weak = validate(bag, "cooling", None, sets={"radiator_ua_fan_W_K": 0.5 * ua})
    out = sig(weak, "retarder_outlet_degC")
    assert out["rms_error"] > 0.1 and out["mean_error"] > 0.0  # less heat to air: hotter coolant
    assert sig(weak, "radiator_degC")["mean_error"] > 0.5
    assert sig(weak, "heat_to_air_W")["mean_error"] < 0.0


def test_vehicle_recorded_and_heavier(graph_bags):
    bag = graph_bags["mountain"]
    res = validate(bag, "vehicle", None, scenario="mountain_sine")
    v = sig(res, "speed_mps")
    assert v["rate_hz"] == 1000.0 and v["recorded_max"] > v["recorded_min"] + 0.5  # it moved
    assert v["max_abs_error"] < 0.01
    assert sig(res, "distance_m")["max_abs_error"] < 0.1
    assert sig(res, "gear")["max_abs_error"] == 0.0  # the 10 Hz gear (0 while shifting) matches
    heavy = sig(validate(bag, "vehicle", None, scenario="mountain_sine", sets={"mass_kg": 48000.0}), "speed_mps")
    # downhill with the same (recorded) retarder torque a heavier truck runs faster
    assert heavy["mean_error"] > 0.3 and heavy["max_abs_error"] > 100 * v["max_abs_error"]


def test_cli_validate(graph_bags, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["validate", str(graph_bags["mountain"]), "--model", "cooling", "--out", str(out),
                 "--set", "radiator_ua_fan_W_K=1250"]) == 0
    text = capsys.readouterr().out
    assert "retarder_outlet_degC" in text and "radiator_ua_fan_W_K: 2500 -> 1250" in text
    res = json.loads((out / "validation.json").read_text())
    assert res["model"] == "cooling" and res["parameters_changed"]["radiator_ua_fan_W_K"]["to"] == 1250.0
    assert res["signals"]["retarder_outlet_degC"]["rms_error"] > 0.1
    assert {"validation.png", "validation.json"} <= {p.name for p in out.iterdir()}


# --- a synthetic bag with wall-clock stamps (no ROS) ------------------------------

def synthetic_retarder_bag(path, shape_factor=None, t0_ns=1_700_000_000_123_000_000, seconds=2.0):
    """Retarder inputs and outputs stamped like a real-time graph (epoch stamps), the
    outputs computed with the node's order (step k uses the inputs of step k-1)."""
    p = load_params("retarder").params
    if shape_factor is not None:
        from intarder_ros.models.params import replace

        p = replace(p, shape_factor=shape_factor)
    pv = vector(p)
    dt = 1e-3
    x = retarder.make_state(pv, dt)
    y = np.zeros(retarder.N_Y)
    n = int(seconds / dt)
    ip = np.where(np.arange(n + 1) * dt >= 0.3, 0.8, 0.0)
    w = 60.0 + 10.0 * np.sin(np.arange(n + 1) * dt)

    def messages():
        for k in range(n + 1):
            t = t0_ns + k * 1_000_000
            if k > 0:
                retarder.step(x, pv, ip[k - 1], 0.0, 8.0, w[k - 1], dt, y)
            yield "/retarder/command", JS, t, joint_state(t, topics.COMMAND_JOINTS, effort=[ip[k], 0.0])
            yield "/vehicle/joint_states", JS, t, joint_state(
                t, topics.VEHICLE_JOINTS, [0.0, 0.0, 0.0], [w[k] / 5.0, w[k], 3 * w[k]], [0.0, 0.0, 0.0])
            yield "/retarder/joint_states", JS, t, joint_state(
                t, topics.RETARDER_JOINTS, velocity=[y[retarder.Y_W_R], w[k]], effort=[y[retarder.Y_MR], y[retarder.Y_MR_DS]])
    record_messages(path, messages())
    return path


def test_wall_clock_stamps(tmp_path):
    bag = synthetic_retarder_bag(tmp_path / "rt")
    res = validate(bag, "retarder", None)
    assert res["time_base"].startswith("wall clock") and res["origin_s"] == pytest.approx(1_700_000_000.123)
    t = sig(res, "torque_ds_Nm")
    assert t["recorded_max"] > 500.0 and t["max_abs_error"] < 1e-6
    assert "/retarder/state" not in {f["topic"] for f in res["signals"].values()}
    assert "fill" in res["not_compared"]  # no /retarder/state in this bag
    lam = load_params("retarder").params.shape_factor
    other = validate(synthetic_retarder_bag(tmp_path / "rt2", shape_factor=0.8 * lam), "retarder", None)
    assert sig(other, "torque_ds_Nm")["mean_error"] > 10.0  # the recording had the smaller lambda


# --- errors: exit code 2 and a message that names what is wrong --------------------

def cli(capsys, *argv):
    code = main(["validate", *map(str, argv)])
    return code, capsys.readouterr().err


def test_missing_topics(sample_bag, tmp_path, capsys):
    bag = sample_bag  # conftest: vehicle joints, harness, cooling state, Temperature, clock
    code, err = cli(capsys, bag, "--model", "retarder", "--out", tmp_path / "o")
    assert code == 2 and err.startswith("intarder: error: ")
    assert "/retarder/command (input ip_A, ib)" in err and "/retarder/joint_states (output torque_ds_Nm" in err
    assert "needs /retarder/command, /vehicle/joint_states, /retarder/joint_states" in err
    assert "the bag has /clock" in err
    code, err = cli(capsys, bag, "--model", "cooling", "--out", tmp_path / "o")
    assert code == 2 and "/retarder/state (input energy_J)" in err and "/vehicle/state" in err
    assert not (tmp_path / "o" / "validation.json").exists()


def test_missing_column(tmp_path, capsys):
    def messages():
        for k in range(50):
            t = k * 1_000_000
            yield "/retarder/command", JS, t, joint_state(t, ("proportional_valve",), effort=[0.1])
            yield "/vehicle/joint_states", JS, t, joint_state(t, ("driveshaft",), velocity=[50.0])
            yield "/retarder/joint_states", JS, t, joint_state(t, ("driveshaft",), effort=[0.0])
    bag = tmp_path / "cols"
    record_messages(bag, messages())
    code, err = cli(capsys, bag, "--model", "retarder", "--out", tmp_path / "o")
    assert code == 2 and "'booster_valve.effort'" in err and "needed: ib" in err


def test_unknown_model(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["validate", str(tmp_path), "--model", "brakes", "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'brakes'" in err and "'retarder', 'cooling', 'vehicle'" in err
    with pytest.raises(ValidationError, match="valid retarder, cooling, vehicle"):
        validate(tmp_path, "brakes", None)


@pytest.mark.parametrize("setting, message", [
    ("shape_factor=5", "out of range: valid"),
    ("shape_factr=0.02", "--set shape_factr: not one of them; the retarder model's scalar parameters are: "),
    ("shape_factor", "expected NAME=VALUE"),
    ("shape_factor=abc", "is not a number"),
    ("shape_factor=nan", "must be finite"),
    ("air_pressure_bar=30", "air_pressure_bar = 30 is out of range: valid 0 .. 20 [bar]"),
])
def test_bad_set(tmp_path, capsys, setting, message):
    bag = synthetic_retarder_bag(tmp_path / "b", seconds=0.1)
    code, err = cli(capsys, bag, "--model", "retarder", "--out", tmp_path / "o", "--set", setting)
    assert code == 2 and message in err, err
    if "scalar parameters" in message:
        assert "shape_factor" in err and "air_pressure_bar" in err


def test_bad_set_api():
    with pytest.raises(ParameterError, match=r"shape_factor = 5.0 is out of range"):
        load_params("retarder", sets={"shape_factor": 5.0})
    with pytest.raises(ValidationError, match="gear_ratios: a table"):
        load_params("vehicle", sets={"gear_ratios": 1.0})
    with pytest.raises(ValidationError, match="not one of them.*mass_kg"):
        load_params("vehicle", sets={"air_pressure_bar": 8.0})  # a retarder_plant setting only
    assert parse_sets(["a=1", "b = 2e-3"]) == {"a": 1.0, "b": 2e-3}


def test_config_folder(tmp_path, capsys):
    bag = synthetic_retarder_bag(tmp_path / "b", seconds=0.5)
    code, err = cli(capsys, bag, "--model", "retarder", "--out", tmp_path / "o", "--config", tmp_path / "nothing")
    assert code == 2 and "no retarder_plant.param.yaml there" in err
    from intarder_ros.paths import config_dir

    cfg = tmp_path / "cfg"
    cfg.mkdir()
    text = (config_dir() / "retarder_plant.param.yaml").read_text()
    (cfg / "retarder_plant.param.yaml").write_text(text.replace("shape_factor: 0.024", "shape_factor: 0.03"))
    assert main(["validate", str(bag), "--model", "retarder", "--out", str(tmp_path / "o2"), "--config", str(cfg),
                 "--no-plots"]) == 0
    res = json.loads((tmp_path / "o2" / "validation.json").read_text())
    assert res["signals"]["torque_ds_Nm"]["mean_error"] > 0.0  # larger lambda than recorded: more torque
    assert not (tmp_path / "o2" / "validation.png").exists()


def test_bag_not_found(tmp_path, capsys):
    code, err = cli(capsys, tmp_path / "none", "--model", "vehicle", "--out", tmp_path / "o")
    assert code == 2 and "not found" in err


def test_too_short(tmp_path, capsys):
    bag = synthetic_retarder_bag(tmp_path / "b", seconds=0.001)
    code, err = cli(capsys, bag, "--model", "retarder", "--out", tmp_path / "o")
    assert code == 2 and "too short" in err
