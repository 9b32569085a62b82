"""Issue 22 on the in-process engine: the gearbox and the engine brake as a truck has
them. The brake downshift looks over the shift gap and never ends above the engine's
maximum, the brake gear is one band (no hunting), the engine brake's cut-off has
hysteresis (no chatter), the lowest braking gear and the crawl at stage C follow their
stated rule, Bremsomatic's engine-brake stage pre-selects its gear only when it is about
to be used, and the road-terms energy balance closes."""
import dataclasses
import warnings

import numpy as np
import pytest

from intarder_ros.models import parameter_set
from intarder_ros.sim import engine, scenario
from intarder_ros.sim.summary import OverspeedWarning, r13_type_2a, road_energy

PS = parameter_set.load()
ENGINE_MAX = PS.vehicle.engine_max_rpm


def stage_c(mass_kg, grade_pct, duration_s=300.0, v0_kmh=55.0):
    """Held at DAF stage C (Intarder 100 % + engine brake) on a constant descent."""
    return scenario.parse({
        "name": f"stage_c_{mass_kg:.0f}kg_{grade_pct:+.0f}pct", "duration_s": duration_s,
        "vehicle": {"mass_kg": mass_kg}, "initial": {"speed_kmh": v0_kmh, "coolant_temperature_degC": 85.0},
        "road": {"grade_vs_time": {"type": "constant", "grade_pct": grade_pct}}, "brakes": {"lever_mapping": "daf"},
        "commands": [{"t_s": 0.0, "driver_speed_kmh": v0_kmh, "lever_pct": 100}]})


_RUNS: dict = {}


def run(sc):
    """One engine run per scenario for the whole module (runs are deterministic)."""
    key = repr(sc)
    if key not in _RUNS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OverspeedWarning)
            _RUNS[key] = engine.run(sc, progress=False)
    return _RUNS[key]


def shift_starts(sig):
    """Times [s] at which a shift began (the gear signal is 0 while shifting)."""
    g = sig["gear"]
    return sig["t"][np.flatnonzero((g[1:] == 0) & (g[:-1] != 0)) + 1]


def most_in_window(times, window_s):
    """The largest number of events in any window of window_s seconds."""
    times = np.sort(np.asarray(times))
    return max((int(np.searchsorted(times, t + window_s, "left") - i) for i, t in enumerate(times)), default=0)


def seconds_above(sig, limit_rpm):
    return float(np.count_nonzero(sig["engine_speed"] > limit_rpm)) / 100.0  # 100 Hz log


def test_steep_descent_at_stage_c_neither_overspeeds_nor_hunts():
    """40 t, -7 %, stage C from 55 km/h, 300 s (the issue's case: was 79 shifts, 53 % mid-shift,
    48.6 s above 2,500 rpm)."""
    sig = run(stage_c(40000.0, -7.0)).signals
    assert seconds_above(sig, ENGINE_MAX) == 0.0
    late = shift_starts(sig)
    late = late[late >= 60.0]
    assert most_in_window(late, 30.0) <= 1
    assert np.mean(sig["gear"] == 0.0) < 0.05


def test_descent_55t_lever_c_shifts_a_few_times_and_stays_below_the_maximum():
    res = run(scenario.load("descent_55t_lever_c"))
    assert len(shift_starts(res.signals)) <= 20  # was 132
    assert seconds_above(res.signals, ENGINE_MAX) == 0.0
    assert res.summary["overspeed"] is None


@pytest.mark.parametrize("mass_kg, grade_pct", [(40000.0, -4.0), (40000.0, -5.0), (40000.0, -6.0),
                                                (40000.0, -7.0), (55000.0, -4.0), (55000.0, -5.0),
                                                (55000.0, -6.0)])
def test_engine_brake_does_not_chatter_on_steady_descents_at_stage_c(mass_kg, grade_pct):
    """At most 2 switches of the active flag in any 10 s once the descent is steady (after 60 s;
    was about 2,800), and over the whole run no more at the cut-off (switches with a gear engaged
    on both sides; a shift opens the clutch, so it switches the flag too)."""
    sig = run(stage_c(mass_kg, grade_pct)).signals
    t, act, gear = sig["t"], sig["engine_brake_active"], sig["gear"]
    i = np.flatnonzero(np.diff(act) != 0)
    assert most_in_window(t[i + 1][t[i + 1] >= 60.0], 10.0) <= 2
    at_cut_off = i[(gear[i] >= 1.0) & (gear[i + 1] >= 1.0)]
    assert most_in_window(t[at_cut_off + 1], 10.0) <= 2


@pytest.mark.parametrize("mass_kg, grade_pct", [(40000.0, -5.0), (55000.0, -6.0)])
def test_held_at_stage_c_the_truck_crawls_in_the_lowest_braking_gear(mass_kg, grade_pct):
    """The stated rule (doc/r13.md): the gearbox shifts down for the engine brake no lower than
    lowest_brake_gear; there the truck slows until the engine brake (faded out by the engine ECU
    between cut-in and cut-off), its drag and the Intarder balance the grade: a steady crawl with
    the engine brake on, below the braking band, never an on/off governor at the cut-off."""
    sig = run(stage_c(mass_kg, grade_pct)).signals
    last = sig["t"] >= sig["t"][-1] - 60.0
    assert set(sig["gear"][last].tolist()) == {PS.driver.lowest_brake_gear}
    rpm = sig["engine_speed"][last]
    assert PS.engine_brake.min_engine_rpm < rpm.min() and rpm.max() < PS.driver.brake_gear_low_rpm
    assert sig["engine_brake_active"][last].min() == 1.0 and sig["engine_brake_torque"][last].min() > 0.0
    assert np.ptp(sig["speed"][last]) < 0.5  # km/h: steady
    assert 5.0 < sig["speed"][-1] < 20.0


def test_an_armed_bremsomatic_stage_that_is_never_used_changes_nothing():
    """bremsomatic_descent with the stage armed: it is never used, so gear sequence, energies
    and temperatures are those of the unarmed run (was: 9th instead of 10th, 1 MJ less
    retarder energy, no temperature cutback)."""
    sc = scenario.load("bremsomatic_descent")
    off = run(sc)
    armed = run(dataclasses.replace(sc, bremsomatic_engine_brake=True))
    assert armed.summary["energy_engine_brake_crank_J"] == 0.0
    for name in ("gear", "engine_speed", "retarder_outlet_temp", "engine_outlet_temp", "energy_retarder_wheel",
                 "speed", "engine_brake_request"):
        assert np.array_equal(armed.signals[name], off.signals[name]), name
    for key in ("energy_retarder_driveshaft_J", "energy_into_coolant_J", "max_retarder_outlet_temp_degC",
                "cutback_first_s", "energy_engine_drag_wheel_J"):
        assert armed.summary[key] == off.summary[key], key


def test_an_armed_stage_does_not_hold_a_brake_gear_on_a_climb():
    """3 % climb, Bremsomatic at 65 km/h, driver at 60 km/h: armed or not the truck holds the same
    speed (was 54.6 km/h in 8th armed against 60.0 km/h in 10th)."""
    doc = {"name": "climb_3pct", "duration_s": 200.0, "vehicle": {"mass_kg": 40000.0},
           "initial": {"speed_kmh": 65.0}, "road": {"grade_vs_time": {"type": "constant", "grade_pct": 3.0}},
           "commands": [{"t_s": 0.0, "driver_speed_kmh": 60.0, "bremsomatic_kmh": 65.0}]}
    off = run(scenario.parse(doc))
    armed = run(scenario.parse({**doc, "brakes": {"bremsomatic_engine_brake": True}}))
    assert off.summary["final_speed_kmh"] == pytest.approx(60.0, abs=0.5)
    assert armed.summary["final_speed_kmh"] == off.summary["final_speed_kmh"]
    assert np.array_equal(armed.signals["gear"], off.signals["gear"])


@pytest.mark.parametrize("name", ["r13_type_2a_30kmh", "r13_type_2a_60kmh", "descent_55t_lever_c"])
def test_road_terms_energy_balance_closes(name):
    """Grade against rolling, air, kinetic and the brakes' work at the wheels, within 1 %: over
    the run, and over the judged 6 km of the R13 runs."""
    s = run(scenario.load(name)).summary
    assert s["road_energy_balance_rel_error"] < 0.01
    spans = [s["road_energy"]] + ([s["r13"]["road_energy"]] if "r13" in s else [])
    for road in spans:
        assert road["rel_error"] < 0.01
        assert road["grade_J"] > 0.0 and road["rolling_J"] > 0.0 and road["air_J"] > 0.0
    if "r13" in s:  # the engine's own drag is a named share of the judged span's braking
        road = s["r13"]["road_energy"]
        assert road["engine_drag_wheel_J"] == s["r13"]["energy_engine_drag_wheel_J"] > 0.05 * road["grade_J"]


def test_the_road_balance_can_fail():
    """Leave out one brake's work, or take a wrong mass: the balance no longer closes."""
    res = run(scenario.load("r13_type_2a_30kmh"))
    sig, n = res.signals, len(res.signals["t"]) - 1
    assert road_energy(sig, res.vehicle_params, 0, n)["rel_error"] < 1e-3
    no_drag = {**sig, "energy_engine_drag_wheel": np.zeros_like(sig["t"])}
    assert road_energy(no_drag, res.vehicle_params, 0, n)["rel_error"] > 0.1
    heavier = dataclasses.replace(res.vehicle_params, mass_kg=1.05 * res.vehicle_params.mass_kg)
    assert road_energy(sig, heavier, 0, n)["rel_error"] > 0.03


def test_every_brake_energy_names_where_it_is_measured():
    s = run(scenario.load("r13_type_2a_60kmh")).summary
    r = s["r13"]
    for name in ("retarder", "engine_brake", "engine_drag", "service_brake"):
        assert f"energy_{name}_wheel_J" in s and f"energy_{name}_wheel_J" in r
    for name in ("engine_brake", "engine_drag"):  # the crankshaft: the driveline's losses lie between
        assert s[f"energy_{name}_crank_J"] < s[f"energy_{name}_wheel_J"]
        assert r[f"energy_{name}_crank_J"] < r[f"energy_{name}_wheel_J"]
    assert s["energy_retarder_driveshaft_J"] == pytest.approx(s["energy_retarder_wheel_J"], rel=1e-3)
    assert "energy_engine_brake_J" not in s and "energy_retarder_J" not in s


@pytest.mark.parametrize("name", ["r13_type_2a_30kmh", "r13_type_2a_60kmh"])
def test_r13_verdict_reports_the_engine_speed_and_the_lead_in(name):
    sc = scenario.load(name)
    r = run(sc).summary["r13"]
    assert r["passed"] is True
    assert r["max_engine_speed_rpm"] <= r["engine_max_rpm"] == ENGINE_MAX
    assert r["lead_in_max_speed_kmh"] >= sc.r13.target_speed_kmh
    assert r["lead_in_overshoot_kmh"] == pytest.approx(r["lead_in_max_speed_kmh"] - sc.r13.target_speed_kmh)


def test_r13_fails_when_the_engine_runs_above_its_maximum():
    test = scenario.R13Test(target_speed_kmh=30.0, tolerance_kmh=5.0, distance_m=1000.0, start_distance_m=100.0)
    t = np.arange(0.0, 200.0, 0.1)
    v = np.full_like(t, 30.0)
    sig = {"t": t, "speed": v, "distance": np.cumsum(v / 3.6 * 0.1), "retarder_outlet_temp": 0 * t,
           "engine_outlet_temp": 0 * t, "engine_speed": np.full_like(t, 2400.0)}
    assert r13_type_2a(sig, test, 2500.0)["passed"] is True
    sig["engine_speed"] = np.where(t > 50.0, 2600.0, 2400.0)
    out = r13_type_2a(sig, test, 2500.0)
    assert out["passed"] is False and "2500 rpm maximum" in out["reason"]
