"""The shipped scenarios reproduce the thesis phenomena (in-process engine)."""
import dataclasses

import numpy as np
import pytest

from intarder_ros.sim import engine, scenario

SUMMARY_KEYS = {
    "scenario", "sim_time_s", "wall_time_s", "realtime_factor", "max_speed_kmh", "mean_speed_kmh",
    "max_retarder_outlet_temp_degC", "cutback_first_s", "energy_retarder_driveshaft_J", "energy_into_coolant_J",
    "energy_balance_rel_error", "speed_oscillation_pp_kmh", "speed_oscillation_period_s",
    "nan_detected", "expect",
}


@pytest.fixture(scope="module")
def mountain():
    return engine.run(scenario.load("mountain_sine"), progress=False)


def test_every_shipped_scenario_runs_and_passes_its_expects():
    from intarder_ros.paths import config_dir

    names = sorted(p.stem for p in (config_dir() / "scenarios").glob("*.yaml"))
    assert {"mountain_sine", "bremsomatic_descent", "retarder_step_500rpm_20pct",
            "retarder_step_1500rpm_100pct", "descent_90kmh"} <= set(names)
    for name in names:
        res = engine.run(scenario.load(name), progress=False)
        assert SUMMARY_KEYS <= set(res.summary), name
        assert res.summary["nan_detected"] is False
        assert all(e["passed"] for e in res.summary["expect"]), (name, res.summary["expect"])


def test_mountain_sine_shows_fig_6_1(mountain):
    s, sig = mountain.summary, mountain.signals
    t = sig["t"]
    # a temperature cutback happens on the first descent and Ip is lowered
    assert s["cutback_first_s"] is not None and 10.0 < s["cutback_first_s"] < 95.0
    # second braking (t 210-295 s): starts hotter, so full torque lasts shorter
    assert s["braking_count"] == 2
    assert s["full_torque_second_s"] < s["full_torque_first_s"]
    second = (t > 210.0) & (t < 295.0)
    assert sig["retarder_inlet_temp"][np.argmax(t >= 210.0)] > sig["retarder_inlet_temp"][np.argmax(t >= 10.0)]
    # after the cutback of the second braking, torque drops and the speed keeps rising
    cut2 = t[second & (sig["derate"] < 0.999)][0]
    i_cut = np.argmax(t >= cut2)
    i_later = np.argmax(t >= cut2 + 30.0)
    peak = sig["torque_ds"][second].max()
    assert sig["torque_ds"][i_later] < 0.75 * peak
    assert sig["ip"][i_later] < 0.8 * sig["ip"][second].max()
    assert sig["speed"][i_later] > sig["speed"][i_cut] + 3.0
    assert 70.0 < s["max_retarder_outlet_temp_degC"] < 120.0


def test_energy_balance_closes(mountain):
    s = mountain.summary
    assert s["energy_retarder_driveshaft_J"] > 1e7
    assert s["energy_balance_rel_error"] < 0.02
    assert s["energy_into_coolant_J"] == pytest.approx(s["energy_retarder_driveshaft_J"] - s["energy_stored_hx_J"], rel=1e-6)


def test_power_stays_within_limit(mountain):
    sig = mountain.signals
    # 1 s mean (the booster transient may exceed it for a few 100 ms)
    p_mean = np.convolve(sig["retarder_power"], np.ones(100) / 100, mode="valid")
    assert p_mean.max() <= 500.0 * 1.02


def _bremso(controller):
    sc = scenario.load("bremsomatic_descent")
    c0 = sc.commands[0]
    cmd = scenario.Command(0.0, {**c0.changes, "controller_linear": 1.0 if controller == "linear" else 0.0})
    return engine.run(dataclasses.replace(sc, commands=(cmd,)), progress=False).summary


def test_bremsomatic_limit_cycle_nonlinear_vs_linear():
    nl, lin = _bremso("nonlinear"), _bremso("linear")
    # nonlinear EST42: a sustained oscillation of roughly a km/h (Fig. 6.3)
    assert 0.5 < nl["speed_oscillation_pp_kmh"] < 3.0
    assert nl["speed_oscillation_period_s"] is not None and 3.0 < nl["speed_oscillation_period_s"] < 60.0
    # the linear PI settles: the limit cycle vanishes
    assert lin["speed_oscillation_pp_kmh"] < 0.1 * nl["speed_oscillation_pp_kmh"]
    assert abs(lin["mean_speed_kmh"] - 61.4) < 1.5


def test_runs_are_deterministic():
    sc = scenario.load("bremsomatic_descent")
    a = engine.run(sc, progress=False).summary
    b = engine.run(sc, progress=False).summary
    for k in ("max_speed_kmh", "mean_speed_kmh", "max_retarder_outlet_temp_degC", "energy_retarder_driveshaft_J"):
        assert a[k] == b[k]


def test_dyno_holds_shaft_speed():
    res = engine.run(scenario.load("retarder_step_1500rpm_100pct"), progress=False)
    assert np.allclose(res.signals["driveshaft_speed"], 1500.0)
