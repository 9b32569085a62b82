"""The in-process engine's fast path (issue 20 item 6) computes exactly what it did: the
command table is command_state_at on the 100 ms grid, the compiled grade is the scenario's,
and a run that cannot request the engine brake (its step and the blending skipped) gives
the same figures and signals as with them stepped."""
import math

import numpy as np
import pytest

from intarder_ros.models import parameter_set
from intarder_ros.models.params import vector
from intarder_ros.paths import config_dir
from intarder_ros.sim import engine, scenario

SHIPPED = sorted(p.stem for p in (config_dir() / "scenarios").glob("*.yaml"))
BLENDING = vector(parameter_set.load().blending)


def _with(doc_changes: dict, base: str = "mountain_sine"):
    import yaml

    doc = yaml.safe_load((config_dir() / "scenarios" / f"{base}.yaml").read_text())
    doc.update(doc_changes)
    return scenario.parse(doc)


@pytest.mark.parametrize("name", SHIPPED)
def test_command_table_is_command_state_at_on_the_grid(name):
    sc = scenario.load(name)
    n = int(round(sc.duration_s / scenario.SLOW_DT_S))
    table = engine.command_table(sc, BLENDING, n)
    for k in range(n):
        state = scenario.command_state_at(sc, k * scenario.SLOW_DT_S)
        row = [state[key] for key in engine.COMMAND_INDEX]
        assert table[k, list(engine.COMMAND_INDEX.values())].tolist() == row, (name, k)


def test_commands_between_grid_points_and_out_of_order_entries():
    sc = _with({"duration_s": 5.0, "commands": [
        {"t_s": 0.0, "driver_speed_kmh": 60.0}, {"t_s": 2.05, "lever_pct": 66},
        {"t_s": 1.0, "lever_pct": 33, "demand_pct": 10.0}, {"t_s": 3.0000000001, "lever_pct": 0}]})
    table = engine.command_table(sc, BLENDING, 50)
    for k in range(50):
        state = scenario.command_state_at(sc, k * scenario.SLOW_DT_S)
        assert table[k, engine.C_LEVER] == state["lever_pct"] and table[k, engine.C_DEMAND] == state["demand_pct"]


@pytest.mark.parametrize("road", [
    {"grade_vs_time": {"type": "sine", "amplitude_pct": 6.0, "period_s": 200.0, "phase_deg": 180.0}},
    {"grade_vs_time": {"type": "constant", "grade_pct": -4.0}},
    {"grade_vs_time": {"type": "table", "time_s": [0.0, 30.0, 70.0], "grade_pct": [0.0, -6.0, 1.0]}},
    {"grade_vs_distance": {"type": "table", "distance_m": [0.0, 500.0, 1500.0], "grade_pct": [0.0, -5.0, 2.0]}},
])
def test_compiled_grade_is_the_scenarios(road):
    r = _with({"road": road}).road
    vec, x, g = engine.road_inputs(r)
    rng = np.random.default_rng(1)
    for t, s in zip(np.arange(0.0, 400.0, 0.1), rng.uniform(-100.0, 2000.0, 4000)):
        assert engine.road_grade_pct(vec, x, g, t, s) == r.grade_pct_at(t, s)


@pytest.mark.parametrize("changes, used", [
    ({}, False),  # thesis lever
    ({"brakes": {"lever_mapping": "daf"}}, True),  # DAF stage C includes the engine brake
    ({"brakes": {"lever_mapping": "daf"}, "commands": [{"t_s": 0.0, "driver_speed_kmh": 60.0, "lever_pct": 66}]},
     False),  # stage B: the Intarder alone
    ({"commands": [{"t_s": 0.0, "driver_speed_kmh": 60.0}, {"t_s": 5.0, "engine_brake_pct": 30.0}]}, True),
    ({"brakes": {"lever_mapping": "thesis", "bremsomatic_engine_brake": True}}, False),  # armed, never a set speed
    ({"brakes": {"lever_mapping": "thesis", "bremsomatic_engine_brake": True},
      "commands": [{"t_s": 0.0, "driver_speed_kmh": 60.0, "bremsomatic_kmh": 60.0}]}, True),
])
def test_which_runs_can_request_the_engine_brake(changes, used):
    assert engine.engine_brake_used(_with(changes), BLENDING) is used


@pytest.mark.parametrize("name", ["mountain_sine", "bremsomatic_descent", "retarder_step_1500rpm_100pct"])
def test_skipping_the_engine_brake_changes_nothing(name):
    sc = scenario.load(name)
    sc = type(sc)(**{**sc.__dict__, "duration_s": min(sc.duration_s, 60.0)})
    fast = engine.run(sc, progress=False)
    full = engine.run(sc, progress=False, engine_brake_path=True)
    assert not engine.engine_brake_used(sc, BLENDING)
    for key, signal in fast.signals.items():
        assert np.array_equal(signal, full.signals[key]), key
    same = {k for k in fast.summary if k not in ("wall_time_s", "realtime_factor")}
    assert {k: fast.summary[k] for k in same} == {k: full.summary[k] for k in same}


def test_the_log_is_one_contiguous_row_per_signal():
    res = engine.run(_with({"duration_s": 20.0, "expect": [], "commands": [{"t_s": 0.0, "lever_pct": 100}]}), progress=False)
    assert all(s.flags["C_CONTIGUOUS"] and len(s) == 2000 for s in res.signals.values())
    assert res.signals["t"][-1] == pytest.approx(20.0) and math.isclose(res.signals["t"][0], 0.01)
