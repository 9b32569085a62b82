"""Issue 13 on the in-process engine: lever stages, the Bremsomatic engine-brake
stage, energy balance with the engine brake, overspeed, R13 Type II-A verdict."""
import dataclasses
import warnings

import pytest

from intarder_ros.sim import engine, scenario
from intarder_ros.sim.summary import OverspeedWarning


def run(sc):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = engine.run(sc, progress=False)
    return res, [w for w in caught if issubclass(w.category, OverspeedWarning)]


def descent(lever, mapping="daf", duration=40.0, mass=55000.0):
    return scenario.parse({
        "name": f"lever_{lever}_{mapping}", "duration_s": duration, "vehicle": {"mass_kg": mass},
        "initial": {"speed_kmh": 60.0}, "road": {"grade_vs_time": {"type": "constant", "grade_pct": -6.0}},
        "brakes": {"lever_mapping": mapping},
        "commands": [{"t_s": 0.0, "driver_speed_kmh": 60.0, "lever_pct": lever}]})


def braking_energy(res):
    sig = res.signals
    return (sig["energy_retarder_wheel"][-1] + sig["energy_engine_brake_wheel"][-1]) * 1e6


def test_lever_stage_c_brakes_more_than_b_and_a():
    e = {lever: braking_energy(run(descent(lever))[0]) for lever in (33, 66, 100)}
    assert e[100] > e[66] > e[33] > 0.0
    res_c = run(descent(100))[0]
    assert res_c.summary["energy_engine_brake_crank_J"] > 0.0  # C: the engine brake works too
    assert run(descent(66))[0].summary["energy_engine_brake_crank_J"] == 0.0  # B: the Intarder alone


def test_thesis_lever_has_no_engine_brake_and_its_stages_are_33_66_100():
    res = run(descent(66, "thesis", duration=5.0))[0]
    assert res.summary["energy_engine_brake_crank_J"] == 0.0
    assert set(res.signals["retarder_lever"].tolist()) == {66.0}
    res = run(descent(66, "daf", duration=5.0))[0]
    assert set(res.signals["retarder_lever"].tolist()) == {80.0}


def test_runaway_reports_overspeed_and_warns_the_engine_brake_keeps_it_inside():
    sc = scenario.load("descent_55t_lever_c")
    runaway, warned = run(dataclasses.replace(sc, lever_mapping="thesis"))
    ov = runaway.summary["overspeed"]
    assert runaway.summary["overspeed_detected"] is True and warned
    assert ov["engine"]["max_rpm"] > ov["engine"]["limit_rpm"] == 2500.0
    assert ov["engine"]["over_rpm"] == pytest.approx(ov["engine"]["max_rpm"] - 2500.0)
    assert ov["vehicle"]["max_kmh"] == pytest.approx(runaway.summary["max_speed_kmh"])
    assert 0.0 < ov["vehicle"]["first_s"] < ov["engine"]["first_s"] < sc.duration_s
    held, warned = run(sc)
    assert held.summary["overspeed"] is None and held.summary["overspeed_detected"] is False and not warned
    assert held.summary["max_engine_speed_rpm"] <= 2500.0
    # energy balance closes with the engine brake's heat paths (exhaust + coolant)
    s = held.summary
    assert s["energy_engine_brake_crank_J"] > 1e7
    assert s["energy_engine_brake_balance_rel_error"] < 0.02
    assert s["energy_balance_rel_error"] < 0.02
    assert s["energy_engine_brake_coolant_J"] == pytest.approx(0.1 * s["energy_engine_brake_crank_J"], rel=0.02)
    assert s["energy_engine_brake_exhaust_J"] + s["energy_engine_brake_coolant_J"] == pytest.approx(
        s["energy_engine_brake_crank_J"], rel=0.02)


def test_a_vehicle_speed_limit_is_configurable():
    doc = {"name": "lim", "duration_s": 20.0, "initial": {"speed_kmh": 60.0},
           "road": {"grade_vs_time": {"type": "constant", "grade_pct": 0.0}},
           "commands": [{"t_s": 0.0, "driver_speed_kmh": 60.0}]}
    inside, warned = run(scenario.parse(doc))
    assert inside.summary["overspeed"] is None and not warned
    outside, warned = run(scenario.parse({**doc, "limits": {"max_speed_kmh": 50.0}}))
    assert outside.summary["overspeed"]["vehicle"]["limit_kmh"] == 50.0 and warned
    assert "engine" not in outside.summary["overspeed"]


def test_bremsomatic_engine_brake_stage_holds_where_the_retarder_alone_falls_back():
    sc = scenario.load("r13_type_2a_60kmh")
    with_eb = run(sc)[0].summary
    alone = run(dataclasses.replace(sc, bremsomatic_engine_brake=False))[0].summary
    # the retarder alone: temperature cutback, then the speed runs away from the set speed
    assert alone["cutback_first_s"] is not None
    assert alone["final_speed_kmh"] > 60.0 + 20.0 and alone["r13_passed"] is False
    # with the engine brake as a further stage: held over the judged 6 km
    r = with_eb["r13"]
    assert abs(r["mean_speed_kmh"] - 60.0) < 2.0 and r["max_speed_kmh"] < 65.0
    assert r["energy_engine_brake_wheel_J"] > 0.0 and r["energy_service_brake_wheel_J"] == 0.0


def test_r13_type_2a_verdict_follows_from_the_physics():
    """The laden 40 t truck holds 30 km/h on 7 % with its endurance brakes; an 80 t
    one cannot (its grade power at 30 km/h exceeds what the brakes give there)."""
    sc = scenario.load("r13_type_2a_30kmh")
    light = run(sc)[0].summary
    r = light["r13"]
    assert light["r13_passed"] is True and r["passed"] is True
    assert r["distance_covered_m"] == pytest.approx(6000.0)
    assert abs(r["mean_speed_kmh"] - 30.0) <= 5.0 and r["max_speed_kmh"] <= 35.0
    assert r["energy_retarder_wheel_J"] > 0.0 and r["energy_engine_brake_wheel_J"] > 0.0
    assert r["energy_service_brake_wheel_J"] == 0.0
    # the endurance brakes take most of the grade's work (40 t x g x sin 7 % x 6 km); rolling,
    # aero and the engine's own motoring friction the rest
    grade_work = 40000.0 * 9.80665 * 0.07 / (1.0 + 0.07 ** 2) ** 0.5 * 6000.0
    assert 0.5 * grade_work < r["energy_retarder_wheel_J"] + r["energy_engine_brake_wheel_J"] < grade_work
    assert r["road_energy"]["grade_J"] == pytest.approx(grade_work, rel=0.01)
    heavy = run(dataclasses.replace(sc, mass_kg=80000.0))[0].summary
    assert heavy["r13_passed"] is False
    assert heavy["r13"]["max_speed_kmh"] > 35.0 and "above" in heavy["r13"]["reason"]
    assert heavy["overspeed_detected"] is True


def test_r13_criterion_itself():
    """The verdict is computed from the speed trace: a slow or short run fails too."""
    import numpy as np

    from intarder_ros.sim.summary import r13_type_2a

    test = scenario.R13Test(target_speed_kmh=30.0, tolerance_kmh=5.0, distance_m=1000.0)
    t = np.arange(0.0, 200.0, 0.1)
    for kmh, ok in ((30.0, True), (34.0, True), (36.0, False), (20.0, False)):
        v = np.full_like(t, kmh)
        sig = {"t": t, "speed": v, "distance": np.cumsum(v / 3.6 * 0.1), "retarder_outlet_temp": 0 * t,
               "engine_outlet_temp": 0 * t}
        assert r13_type_2a(sig, test)["passed"] is ok, kmh
    short = {**sig, "speed": np.full_like(t, 10.0), "distance": np.cumsum(np.full_like(t, 10.0) / 3.6 * 0.1)}
    assert r13_type_2a(short, scenario.R13Test(target_speed_kmh=10.0, distance_m=1000.0))["passed"] is False
    braked = {**sig, "speed": np.full_like(t, 30.0), "distance": np.cumsum(np.full_like(t, 30.0) / 3.6 * 0.1),
              "energy_service_brake_wheel": np.linspace(0.0, 1.0, len(t))}
    out = r13_type_2a(braked, test)
    assert out["passed"] is False and "service brake" in out["reason"]


def test_scenario_keys_are_checked():
    base = {"name": "x", "duration_s": 1.0, "road": {"grade_vs_time": {"type": "constant", "grade_pct": 0.0}},
            "commands": [{"t_s": 0.0}]}
    for bad, words in (({"brakes": {"lever_mapping": "volvo"}}, "lever_mapping"),
                       ({"brakes": {"bremsomatic_engine_brake": 1}}, "bremsomatic_engine_brake"),
                       ({"limits": {"max_speed_kmh": 1.0}}, "limits.max_speed_kmh"),
                       ({"r13": {"test": "type_I"}}, "r13.test"),
                       ({"commands": [{"t_s": 0.0, "engine_brake_pct": 150.0}]}, "engine_brake_pct")):
        with pytest.raises(scenario.ScenarioError, match=words):
            scenario.parse({**base, **bad})
    sc = scenario.parse(base)
    assert sc.lever_mapping == "daf" and sc.bremsomatic_engine_brake is False and sc.r13 is None


def test_direct_engine_brake_request_moves_the_engine_brake():
    doc = {"name": "eb", "duration_s": 10.0, "vehicle": {"mass_kg": 40000.0}, "initial": {"speed_kmh": 50.0},
           "road": {"grade_vs_time": {"type": "constant", "grade_pct": -3.0}},
           "commands": [{"t_s": 0.0, "driver_speed_kmh": 50.0}, {"t_s": 2.0, "engine_brake_pct": 100.0}]}
    res = run(scenario.parse(doc))[0]
    sig = res.signals
    assert sig["engine_brake_torque"][sig["t"] < 2.0].max() == 0.0
    assert sig["engine_brake_torque"][-1] > 500.0
    assert sig["mode"].max() == 0.0  # the retarder ECU stays off
