"""Open-loop replays reproduce the closed-loop engine from its own 1 kHz log."""
import dataclasses

import numpy as np
import pytest

from intarder_ros.models import parameter_set
from intarder_ros.sim import engine, openloop, scenario


def _log(name, duration_s=None, log_hz=1000.0):
    sc = scenario.load(name)
    if duration_s:
        sc = dataclasses.replace(sc, duration_s=duration_s)
    return sc, engine.run(sc, log_hz=log_hz, progress=False).signals


@pytest.fixture(scope="module")
def descent():
    return _log("bremsomatic_descent", 60.0)


@pytest.fixture(scope="module")
def mountain():
    return _log("mountain_sine", 150.0)


@pytest.mark.parametrize("name", ["retarder_step_1500rpm_100pct", "retarder_step_500rpm_20pct"])
def test_retarder_replay_of_a_bench_step_is_exact(name):
    _, sig = _log(name)
    out = openloop.replay_retarder(**openloop.inputs_from_signals(sig, "retarder"))
    assert out["torque_ds_Nm"].shape == sig["torque_ds"].shape
    assert np.max(np.abs(out["torque_ds_Nm"] - sig["torque_ds"])) < 1e-6
    assert np.max(sig["torque_ds"]) > 500.0  # a real engagement, not zeros
    assert np.allclose(out["steering_pressure_bar"], sig["steering_pressure"], atol=1e-9)


def test_retarder_and_vehicle_replay_of_the_closed_loop(descent):
    sc, sig = descent
    out = openloop.replay_retarder(**openloop.inputs_from_signals(sig, "retarder"))
    assert np.max(np.abs(out["torque_ds_Nm"] - sig["torque_ds"])) < 0.01  # rpm round trip only
    veh = openloop.replay_vehicle(**openloop.inputs_from_signals(
        sig, "vehicle", initial_speed_mps=sc.initial_speed_mps))
    assert np.max(np.abs(veh["speed_mps"] * 3.6 - sig["speed"])) < 1e-9


def test_without_the_jacobi_shift_the_replay_is_close_but_not_exact(descent):
    _, sig = descent
    out = openloop.replay_retarder(**openloop.inputs_from_signals(sig, "retarder", engine_log=False))
    err = np.abs(out["torque_ds_Nm"] - sig["torque_ds"])
    assert 1e-6 < np.max(err) < 50.0


def test_cooling_replay_with_vehicle_derived_engine_power(mountain):
    sc, sig = mountain
    kw = openloop.inputs_from_signals(sig, "cooling", ambient_degC=sc.ambient_degC,
                                      initial_speed_mps=sc.initial_speed_mps)
    assert kw["outputs_after_step_end"] is True
    out = openloop.replay_cooling(**kw)
    assert np.ptp(sig["retarder_outlet_temp"]) > 10.0
    assert np.max(np.abs(out["retarder_outlet_degC"] - sig["retarder_outlet_temp"])) < 0.02
    assert np.max(np.abs(out["engine_outlet_degC"] - sig["engine_outlet_temp"])) < 0.02


def test_cooling_needs_the_ambient(mountain):
    _, sig = mountain
    with pytest.raises(ValueError, match="ambient"):
        openloop.inputs_from_signals(sig, "cooling")


def test_a_100_hz_log_with_jittered_stamps_replays_closely(descent):
    _, sig = descent
    rows = np.arange(5, sig["t"].size, 10)  # 100 Hz
    rng = np.random.default_rng(0)
    sub = {k: v[rows] for k, v in sig.items()}
    sub["t"] = sub["t"] + rng.uniform(-2e-4, 2e-4, rows.size)  # message jitter
    out = openloop.replay_retarder(**openloop.inputs_from_signals(sub, "retarder", engine_log=False))
    err = out["torque_ds_Nm"] - sub["torque_ds"]
    assert np.sqrt(np.mean(err ** 2)) < 10.0  # Nm, of about 2 kNm


def test_replay_accepts_parameter_dataclass_vector_or_default():
    ps = parameter_set.load()
    t = np.arange(1, 2001) * 1e-3
    args = (t, 0.6, 0.0, 8.0, 100.0)
    a = openloop.replay_retarder(*args)["torque_ds_Nm"]
    b = openloop.replay_retarder(*args, params=ps.retarder)["torque_ds_Nm"]
    from intarder_ros.models.params import replace, vector

    c = openloop.replay_retarder(*args, params=vector(ps.retarder))["torque_ds_Nm"]
    assert np.array_equal(a, b) and np.array_equal(a, c)
    d = openloop.replay_retarder(*args, params=replace(ps.retarder, "t", shape_factor=0.03))["torque_ds_Nm"]
    assert not np.array_equal(a, d)


@pytest.mark.parametrize("bad, word", [
    (dict(t_s=np.array([0.0, 0.2, 0.1])), "increasing"),
    (dict(ip_A=np.zeros(3)), "expected"),
    (dict(w_ds_rad_s=np.array([1.0, np.nan] + [1.0] * 98)), "NaN"),
    (dict(t_s=np.array([0.0001, 0.0002])), "shorter than one model step"),
])
def test_replay_input_errors(bad, word):
    kw = dict(t_s=np.arange(100) * 1e-3, ip_A=0.5, ib=0.0, psys_bar=8.0, w_ds_rad_s=100.0)
    kw.update(bad)
    with pytest.raises(ValueError, match=word):
        openloop.replay_retarder(**kw)


def test_mean_over_steps_preserves_energy():
    t = np.linspace(0.0, 1.0, 101)
    p = 1000.0 * t  # ramp [W]
    te = np.array([0.1, 0.5, 1.0])
    m = openloop.mean_over_steps(t, p, te, 0.1)
    assert np.allclose(m, [50.0, 450.0, 950.0])


def test_held_gear_takes_the_target_of_a_shift():
    assert openloop.held_gear([3, 3, 0, 0, 4, 4, 0]).tolist() == [3, 3, 4, 4, 4, 4, 4]


def test_resample_hold_and_linear():
    t = np.array([0.0, 1.0, 2.0])
    x = np.array([0.0, 10.0, 20.0])
    tq = np.array([0.5, 1.0, 1.5, 3.0])
    assert openloop.resample(t, x, tq, "hold").tolist() == [0.0, 10.0, 10.0, 20.0]
    assert openloop.resample(t, x, tq, "linear").tolist() == [5.0, 10.0, 15.0, 20.0]
    with pytest.raises(ValueError):
        openloop.resample(t, x, tq, "cubic")
