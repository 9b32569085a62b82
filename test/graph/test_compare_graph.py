"""`intarder compare` on node-graph runs (issue 35), on the shared sim-time runs (no run of its own):
a graph run passes against the in-process engine's run of the same scenario under the shipped
defaults, composed (test/conftest.graph_bags) and separate (conftest.mountain_runs); a bag against a
folder, a folder against a bag, a bag against a bag; the test harness's hook for a scenario's `reference:`
(on a shared run's data, and in one short graph run of its own)."""
import dataclasses
import json
from types import SimpleNamespace

import pytest
import yaml
from helpers.rosutil import MOUNTAIN_S, domain

from intarder_ros.cli import main
from intarder_ros.graph.supervisor import GraphOptions, run_graph
from intarder_ros.models import parameter_set
from intarder_ros.nodes.harness.report import RunReport
from intarder_ros.paths import scenario_path
from intarder_ros.sim import engine, scenario
from intarder_ros.sim.output import read_signals_csv, write_run
from intarder_ros.sim.scenario import Reference

BAG_RUN_S = 30.0  # conftest.GRAPH_BAG_RUNS["mountain"]


def _mountain(duration_s: float) -> scenario.Scenario:
    return dataclasses.replace(scenario.load("mountain_sine"), duration_s=duration_s)


def _engine(out, duration_s: float, params=None):
    res = engine.run(_mountain(duration_s), params=params, progress=False)
    write_run(out, res.summary, res.signals, res.units, "mountain_sine", plots=False)
    return out


@pytest.fixture(scope="module")
def engine_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("engine")
    ps = parameter_set.load()
    gain = dataclasses.replace(ps, ecu=dataclasses.replace(ps.ecu, ip_per_torque_A_per_Nm=ps.ecu.ip_per_torque_A_per_Nm * 1.1))
    return {"composed": _engine(root / "bag_span", BAG_RUN_S), "separate": _engine(root / "mountain", MOUNTAIN_S),
            "gain": _engine(root / "gain", MOUNTAIN_S, gain)}


def _compare(ref, run, out) -> tuple[int, dict]:
    code = main(["compare", str(ref), str(run), "--out", str(out)])
    return code, json.loads((out / "compare.json").read_text())


def test_a_graph_run_passes_against_the_engines_run_composed_and_separate(graph_bags, mountain_runs, engine_runs,
                                                                          tmp_path):
    _, separate = mountain_runs.get("separate_1")
    for name, graph in (("composed", graph_bags["mountain"].parent), ("separate", separate)):
        for ref, run in ((engine_runs[name], graph), (graph, engine_runs[name])):
            code, report = _compare(ref, run, tmp_path / f"{name}_{ref.name}")
            assert code == 0, (name, report["failed_signals"], report["failed_figures"], report["failed_events"])
            assert len(report["signals"]) == 31 and report["skipped_signals"] == [] and report["grid"]["dt_s"] == \
                pytest.approx(0.1)
            assert report["reference"]["engine"] != report["run"]["engine"]


def test_bags_against_folders_and_bags(graph_bags, engine_runs, tmp_path):
    """The bag of a graph run holds the signals its signals.csv holds (1 kHz where its topics are), in any pairing."""
    bag = graph_bags["mountain"]
    pairs = {"bag-folder": (bag, bag.parent), "folder-bag": (engine_runs["composed"], bag), "bag-bag": (bag, bag)}
    for name, (ref, run) in pairs.items():
        code, report = _compare(ref, run, tmp_path / name)
        assert code == 0, (name, report["failed_signals"], report["failed_figures"], report["failed_events"])
        assert "bag" in (report["reference"]["kind"], report["run"]["kind"]) and report["run"]["scenario"] == "mountain_sine"
    own = json.loads((tmp_path / "bag-folder" / "compare.json").read_text())["signals"]
    assert max(s["tube_use"] for s in own) < 0.05, own  # the same numbers (to signals.csv's 6 digits)
    grid = json.loads((tmp_path / "bag-bag" / "compare.json").read_text())["grid"]
    assert grid["dt_s"] == pytest.approx(1e-3) and grid["start_s"] == pytest.approx(0.1)


def test_the_harness_judges_a_scenario_reference(mountain_runs, engine_runs, tmp_path):
    """The test harness's end of a run (RunReport) with a scenario's `reference:`, on a graph run's data: pass
    against the engine's run; exit 1 against an engine run with the ECU's torque gain 10 % higher."""
    _, out = mountain_runs.get("separate_1")
    sig, units = read_signals_csv(out / "signals.csv")
    for ref, want in ((engine_runs["separate"], 0), (engine_runs["gain"], 1)):
        summary = json.loads((out / "summary.json").read_text())
        logged = []
        log = SimpleNamespace(info=logged.append, warning=logged.append)
        report = SimpleNamespace(sc=dataclasses.replace(_mountain(MOUNTAIN_S), reference=Reference(str(ref))),
                                 logger=log, output_dir=tmp_path / ref.name)
        assert RunReport._judge_reference(report, summary, sig, units) == want
        entry = summary["reference"]
        assert entry["passed"] is (want == 0) and logged == [entry["message"]]
        assert (tmp_path / ref.name / "compare" / "compare.md").is_file()
    assert "torque_ds" in entry["failed_signals"] and entry["warnings"] == []


def test_intarder_graph_judges_a_scenario_by_its_reference(tmp_path):
    """A graph run of a scenario that names a reference (the engine's run of it): compared at the end, the
    verdict in summary.json `reference` and the report in compare/; exit 0 as for passed expect checks."""
    sc = scenario.load("retarder_step_500rpm_20pct")  # 12 s on the dyno
    res = engine.run(sc, progress=False)
    write_run(tmp_path / "engine", res.summary, res.signals, res.units, sc.name, plots=False)
    doc = yaml.safe_load(scenario_path(sc.name).read_text())
    (tmp_path / "step.yaml").write_text(yaml.safe_dump({**doc, "reference": {"run": "engine"}}))
    code = run_graph(str(tmp_path / "step.yaml"), tmp_path / "graph",
                     GraphOptions(sim_time=True, quiet=True, plots=False, domain_id=domain()))
    entry = json.loads((tmp_path / "graph" / "summary.json").read_text())["reference"]
    assert code == 0 and entry["passed"], entry
    assert (tmp_path / "graph" / "compare" / "compare.md").read_text().startswith("# Comparison: PASS")
