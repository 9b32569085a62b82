"""`intarder sim` writes summary.json, signals.csv with units, plots; exit codes."""
import json

import yaml

from intarder_ros.cli import main
from intarder_ros.paths import scenario_path
from intarder_ros.sim.output import read_signals_csv


def test_sim_writes_outputs(tmp_path):
    out = tmp_path / "run"
    assert main(["sim", "retarder_step_500rpm_20pct", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["scenario"] == "retarder_step_500rpm_20pct" and s["sim_time_s"] > 11.9
    sig, units = read_signals_csv(out / "signals.csv")
    assert units["speed"] == "km/h" and units["torque_ds"] == "Nm" and units["t"] == "s"
    assert abs(sig["t"][1] - sig["t"][0] - 0.01) < 1e-9  # 100 Hz default
    for png in ("overview.png", "retarder.png"):
        assert (out / png).stat().st_size > 10_000


def test_failed_expect_exits_1(tmp_path):
    doc = yaml.safe_load(scenario_path("retarder_step_500rpm_20pct").read_text())
    doc["expect"] = [{"key": "max_torque_ds_Nm", "max": 10.0}]
    path = tmp_path / "strict.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert main(["sim", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 1
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["expect"][0]["passed"] is False and s["expect"][0]["value"] > 10.0


def test_bad_scenario_exits_2(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nduration_s: 10\nroad: {grade_vs_time: {type: constant, grade_pct: 99}}\ncommands: [{t_s: 0}]\n")
    assert main(["sim", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "grade_pct" in capsys.readouterr().err


def test_params_table_lists_every_parameter(capsys):
    assert main(["params", "--markdown"]) == 0
    text = capsys.readouterr().out
    assert "`shape_factor`" in text and "`cutback_start_degC`" in text and "`gear_ratios`" in text


def test_sim_warns_on_overspeed_and_prints_the_r13_verdict(tmp_path, capsys):
    doc = yaml.safe_load(scenario_path("r13_type_2a_60kmh").read_text())
    doc.update(name="r13_retarder_alone", brakes={"lever_mapping": "daf", "bremsomatic_engine_brake": False},
               expect=[])
    path = tmp_path / "alone.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert main(["sim", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert "R13 Type II-A: FAIL" in out
    assert err.count("left the envelope") == 1 and "WARNING" in err
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["overspeed_detected"] is True and s["r13"]["passed"] is False
    assert main(["sim", "r13_type_2a_60kmh", "--out", str(tmp_path / "p"), "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert "R13 Type II-A: PASS" in out and "left the envelope" not in err
