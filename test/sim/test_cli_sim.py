"""`intarder sim` writes summary.json, signals.csv with units, plots; exit codes."""
import json

import pytest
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


def test_failed_rerun_leaves_no_old_summary_looking_current(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    assert main(["sim", "retarder_step_500rpm_20pct", "--out", str(out), "--quiet"]) == 0
    first = (out / "summary.json").read_text()
    (out / "notes.txt").write_text("mine")  # not an output of the run: stays where it is

    from intarder_ros.sim import engine

    def broken(*args, **kwargs):
        raise KeyboardInterrupt  # the rerun dies mid-way (Ctrl-C, a crash)

    monkeypatch.setattr(engine, "run", broken)
    assert main(["sim", "retarder_step_500rpm_20pct", "--out", str(out), "--quiet"]) == 130
    assert not any((out / n).exists() for n in ("summary.json", "signals.csv", "overview.png", "retarder.png"))
    prev = out / "previous_run"
    assert (prev / "summary.json").read_text() == first  # the earlier run, clearly marked as such
    assert {p.name for p in prev.iterdir()} >= {"summary.json", "signals.csv", "overview.png", "retarder.png",
                                                "MOVED_ASIDE.txt"}
    assert "earlier run" in (prev / "MOVED_ASIDE.txt").read_text()
    assert (out / "notes.txt").read_text() == "mine"


def test_set_aside_previous_keeps_the_last_real_outputs(tmp_path):
    from intarder_ros.sim.output import set_aside_previous

    out = tmp_path / "graph_run"
    assert set_aside_previous(out, ("summary.json", "bag")) is None  # nothing there yet: nothing done
    out.mkdir()
    (out / "summary.json").write_text("run 1")
    (out / "bag").mkdir()
    (out / "bag" / "metadata.yaml").write_text("x")
    prev = set_aside_previous(out, ("summary.json", "bag", "logs"))
    assert prev == out / "previous_run"
    assert (prev / "summary.json").read_text() == "run 1" and (prev / "bag" / "metadata.yaml").exists()
    assert not (out / "summary.json").exists() and not (out / "bag").exists()
    # a run that failed before writing anything: the next call keeps run 1 aside
    assert set_aside_previous(out, ("summary.json", "bag")) is None
    assert (prev / "summary.json").read_text() == "run 1"
    (out / "summary.json").write_text("run 3")
    set_aside_previous(out, ("summary.json", "bag"))
    assert (prev / "summary.json").read_text() == "run 3" and not (prev / "bag").exists()


def test_out_is_a_file_exits_2(tmp_path, capsys):
    out = tmp_path / "file"
    out.write_text("x")
    assert main(["sim", "retarder_step_500rpm_20pct", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "--out" in err and "is a file" in err


@pytest.mark.parametrize("hz", ["0", "-1", "nan", "inf", "3", "1e9"])
def test_bad_log_hz_exits_2_before_the_run(tmp_path, capsys, hz):
    assert main(["sim", "retarder_step_500rpm_20pct", "--out", str(tmp_path / "o"), "--quiet", "--log-hz", hz]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--log-hz" in err and "divide 1000" in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("content, words", [
    (b"retarder_plant:\n  ros__parameters: [\n", ["line 3, column 1", "not valid YAML"]),
    (b"\xff\xfe", ["not UTF-8"]),
], ids=["yaml_error", "not_utf8"])
def test_bad_config_file_is_one_line(tmp_path, capsys, content, words):
    from intarder_ros.paths import config_dir

    cfg = tmp_path / "cfg"
    cfg.mkdir()
    for f in config_dir().glob("*.param.yaml"):
        (cfg / f.name).write_text(f.read_text())
    (cfg / "retarder_plant.param.yaml").write_bytes(content)
    assert main(["sim", "retarder_step_500rpm_20pct", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "retarder_plant.param.yaml" in err, err
    for w in words:
        assert w in err, err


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


def test_12_a_value_out_of_range_names_file_line_and_key(tmp_path, capsys):
    """Issue 23 item 12: not only YAML syntax errors, every bad key gives its line."""
    text = scenario_path("mountain_sine").read_text()
    path = tmp_path / "heavy.yaml"
    path.write_text(text.replace("vehicle: {mass_kg: 40000.0}", "vehicle: {mass_kg: 500000.0}")
                    .replace("  - {t_s: 210.0, lever_pct: 100}", "  - {t_s: 210.0, lever_pct: 50}"))
    line = next(i for i, ln in enumerate(path.read_text().splitlines(), 1) if "500000" in ln)
    assert main(["sim", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"intarder: error: {path}: line {line}: vehicle.mass_kg = 500000.0 is out of range: " \
                  "valid 1000.0 .. 80000.0 [kg]", err
    path.write_text(path.read_text().replace("500000.0", "40000.0"))
    line = next(i for i, ln in enumerate(path.read_text().splitlines(), 1) if "lever_pct: 50" in ln)
    assert main(["sim", str(path), "--out", str(tmp_path / "o")]) == 2
    assert f"{path}: line {line}: commands[3].lever_pct = 50" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_13_params_lists_ranges_under_the_names_a_sweep_takes(capsys):
    """Issue 23 item 13: each line of `intarder params` has the valid range, and its name is a sweep axis key."""
    from intarder_ros.models import parameter_set
    from intarder_ros.models.params import describe
    from intarder_ros.sweep.cases import resolve_param

    assert main(["params"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if not ln.startswith("#")]
    n = sum(len(describe(cls)) for _node, _key, cls in parameter_set.SECTIONS.values())
    assert len(lines) == n
    for ln in lines:
        name, rest = ln.split(" = ", 1)
        section, param = name.split(".")[1:]
        d = next(x for x in describe(parameter_set.SECTIONS[section][2]) if x["name"] == param)
        assert f"[{d['unit']}], valid {d['lo']:g} .. {d['hi']:g}" in rest, ln
        if "a table: not sweepable" not in rest:
            assert resolve_param(name, name) == (section, param)  # copy it into a sweep as it stands


def test_17_a_run_without_cutback_says_so(tmp_path, capsys):
    """Issue 23 item 17: no `cutback at None s`."""
    assert main(["sim", "retarder_step_1500rpm_100pct", "--out", str(tmp_path / "r"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "None" not in out and "no temperature cutback" in out
