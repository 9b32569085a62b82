"""FMUs in the node graph (the fmu_node, `intarder graph --fmu`):
- mountain_sine with the cooling FMU in place of cooling_system gives the native graph's summary (every
  numeric key to 1e-9 relative; in fact to the last digit) in sim time, composed and separate;
- bad input before the run (a file that is not an FMU, a model-exchange-only FMU, an FMI version other
  than 2.0, a mapping naming a variable the FMU lacks): exit 2, one line naming the file and the variable;
- an FMU that returns fmi2Fatal during a run: the node is named, the run exits 3, `complete: false`.
The supplier-style FMU (a first-order lag with names of its own, built here with pythonfmu) is
third_party.py's; test_fmu_node.py drives it through a mapping.
"""
from __future__ import annotations

import shutil
import zipfile

import pytest
import yaml
from helpers.rosutil import MOUNTAIN_S, WALL_KEYS, domain, numbers, summary
from third_party import lag_fmu, lag_mapping

from intarder_ros import cli
from intarder_ros.exit_codes import ExitCode
from intarder_ros.graph.plan import GraphOptions
from intarder_ros.graph.supervisor import run_graph
from intarder_ros.paths import config_dir


def _fmu_run(out, fmu, compose: bool, commands: list):
    def seen(g):  # what was started: the fmu_node in cooling_system's place
        commands.extend(" ".join(p.popen.args) for p in g.procs)

    return run_graph("mountain_sine", out, GraphOptions(sim_time=True, duration_s=MOUNTAIN_S, quiet=True,
                                                        domain_id=domain(), compose=compose, plots=False,
                                                        fmu={"cooling_system": str(fmu)}, on_started=seen))


@pytest.mark.parametrize("mode", ["composed", "separate"])
def test_the_cooling_fmu_in_place_of_cooling_system_gives_the_native_summary(mode, mountain_runs, fmus, tmp_path):
    code_native, native = mountain_runs.get("composed_1")
    commands: list = []
    code = _fmu_run(tmp_path / "fmu", fmus["cooling"], mode == "composed", commands)
    assert code == code_native and code in (ExitCode.OK, ExitCode.CHECK_FAILED)  # 1: the 400 s checks, cut at 25 s
    started = "fmu_node:cooling_system" if mode == "composed" else "intarder_ros.nodes.fmu_node"
    assert any(started in c and "__node:=cooling_system" * (mode == "separate") in c for c in commands)
    assert not any("intarder_ros.nodes.cooling_system" in c for c in commands)
    a = {k: v for k, v in numbers(summary(native)).items() if k not in WALL_KEYS}
    b = {k: v for k, v in numbers(summary(tmp_path / "fmu")).items() if k not in WALL_KEYS}
    assert len(a) > 20 and a.keys() == b.keys()
    assert summary(native)["cutback_first_s"] is not None  # the run reached the interesting part
    assert {k: (a[k], b[k]) for k in a if abs(a[k] - b[k]) > 1e-9 * max(abs(a[k]), abs(b[k]))} == {}


def _one_line_error(capsys, argv) -> str:
    assert cli.main(argv) == ExitCode.BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("intarder: error: "), err
    return err[0]


def _rewritten(src, dst, old: str, new: str):
    """A copy of the FMU src with one change in its modelDescription.xml."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                assert old.encode() in data
                data = data.replace(old.encode(), new.encode(), 1)
            zout.writestr(item, data)
    return dst


def test_bad_fmus_and_mappings_are_one_line_errors_naming_the_file_and_the_variable(fmus, tmp_path, capsys):
    graph = ["graph", "mountain_sine", "--out", str(tmp_path / "out"), "--fmu"]
    text = tmp_path / "notes.fmu"
    text.write_text("not a zip")
    line = _one_line_error(capsys, graph + [f"cooling_system={text}"])
    assert f"{text}: not an FMU" in line
    me = _rewritten(fmus["cooling"], tmp_path / "me_only.fmu", "<CoSimulation ", "<ModelExchange ")
    line = _one_line_error(capsys, graph + [f"cooling_system={me}"])
    assert f"{me}: a model-exchange-only FMU" in line
    v3 = _rewritten(fmus["cooling"], tmp_path / "fmi3.fmu", 'fmiVersion="2.0"', 'fmiVersion="3.0"')
    line = _one_line_error(capsys, graph + [f"cooling_system={v3}"])
    assert f"{v3}: FMI version 3.0" in line
    doc = yaml.safe_load((config_dir() / "fmu" / "cooling_system.yaml").read_text())
    doc["fmu"] = str(fmus["cooling"])
    doc["inputs"]["/vehicle/state"]["fields"]["engine_rad_s"] = "vehicle.state.engine_rpm"
    bad = tmp_path / "bad_mapping.yaml"
    bad.write_text(yaml.safe_dump(doc))
    line = _one_line_error(capsys, graph + [f"cooling_system={bad}"])
    assert f"{bad}: inputs./vehicle/state.fields.engine_rad_s: the FMU cooling.fmu has no variable " \
           "'vehicle.state.engine_rpm'" in line
    line = _one_line_error(capsys, ["fmu", "info", str(me)])
    assert "model-exchange-only" in line
    assert not (tmp_path / "out").exists()  # refused before anything ran or moved


def test_an_fmu_that_fails_during_the_run_is_named_and_the_run_exits_3_incomplete(tmp_path, capsys):
    fmu = lag_fmu(tmp_path / "supplier")
    mapping = lag_mapping(tmp_path / "lag_failing.yaml", fmu, fail_after_s=1.0)
    code = run_graph("mountain_sine", tmp_path / "run", GraphOptions(
        sim_time=True, duration_s=3.0, domain_id=domain(), plots=False, compose=True, fmu={"supplier_lag": str(mapping)}))
    assert code == ExitCode.NODE_DIED
    err = capsys.readouterr().err
    assert "composed process container" in err and "died (exit code 3)" in err
    assert "supplier_lag: the FMU failed: lag.fmu: fmi2DoStep returned fmi2Fatal at t = 1 s" in err
    assert "the supplier model diverged" in err  # the FMU's own message
    assert summary(tmp_path / "run")["complete"] is False
    shutil.rmtree(tmp_path / "supplier", ignore_errors=True)
