"""Issue 33 items 1 and 9 on the node graph: a run cut by `--duration` (sim time) is judged by the checks
it covered (the rules of sim/checks.py, the engine's); the console's last lines name each check not judged
and each failed one with its value and limit; `--cpus` and `--rt-priority` fallbacks are said on the
console (before and after the run) and recorded in summary.json `rt_settings`."""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from helpers.rosutil import domain

from intarder_ros.cli import main
from intarder_ros.paths import scenario_path
from intarder_ros.runtime import realtime_settings


@pytest.fixture
def own_domain(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain()))


def _graph(capsys, *args) -> tuple[int, list[str], list[str]]:
    code = main(["graph", *args, "--no-plots"])
    cap = capsys.readouterr()
    return code, [ln.strip() for ln in cap.out.strip().splitlines()], [ln.strip() for ln in cap.err.strip().splitlines()]


@pytest.fixture(scope="module")
def demo_cut(tmp_path_factory):
    """`scripts/demo`'s run cut to 40 s (`intarder graph mountain_sine --out OUT --bag OUT/bag --duration 40`),
    twice into the same folder (the second moves the first's outputs to previous_run/): (exit code,
    console lines of the second run, OUT)."""
    out = tmp_path_factory.mktemp("demo") / "demo"
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain())}
    for _ in range(2):
        r = subprocess.run([sys.executable, "-m", "intarder_ros.cli", "graph", "mountain_sine", "--sim-time", "--out",
                            str(out), "--bag", str(out / "bag"), "--duration", "40"],
                           capture_output=True, text=True, env=env, timeout=300)
    return r.returncode, [ln.strip() for ln in r.stdout.strip().splitlines()], out


def test_a_cut_graph_run_is_judged_by_the_checks_it_covered(demo_cut):
    """`intarder graph mountain_sine --duration 40` (sim time): exit 0, braking_count not judged (the run
    ended at 40 s, the second braking starts at 210 s), the other checks judged; the console says so last."""
    code, stdout, out = demo_cut
    assert code == 0, (out / "logs" / "test_harness.log").read_text()[-2000:]
    s = json.loads((out / "summary.json").read_text())
    exp = {e["key"]: e for e in s["expect"]}
    assert exp["braking_count"]["passed"] is None and exp["braking_count"]["value"] == 1
    assert exp["braking_count"]["not_judged"].startswith("the run ended at 40.0 s, the check needs 210.1 s")
    assert {k for k, e in exp.items() if e["passed"] is True} == {"cutback_first_s", "nan_detected",
                                                                  "energy_balance_rel_error"}
    assert s["run_duration"] == {"run_s": 40.0, "scenario_s": 400.0, "not_judged": ["braking_count"]}
    assert stdout[-2].startswith("check not judged: braking_count = 1 so far, expected 2; the run ended at 40.0 s")
    assert stdout[-1] == "checks: 3 passed, 0 failed, 1 not judged (summary.json `expect`)"


def test_the_readme_output_table_names_everything_a_run_writes(demo_cut):
    """Issue 33 item 9: every file and folder the demo run writes (a rerun's previous_run/ too) is a row of
    the README's output table, and every row is something a run writes (compare/: a scenario with a
    `reference:`, in the code's own list of outputs)."""
    from intarder_ros.sim.output import PREVIOUS_DIR, RUN_OUTPUTS

    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    table = text[text.index("`scripts/demo [OUT]` runs"):text.index("## Commands")]
    rows = set(re.findall(r"^\| `([^`]+)` \|", table, re.M))
    _, _, out = demo_cut
    written = {p.name + ("/" if p.is_dir() else "") for p in out.iterdir()}
    assert {"checkpoints/", "logs/", "bag/", "previous_run/", "summary.json", "overview.png"} <= written, written
    assert written <= rows, written - rows
    known = {n if "." in n else f"{n}/" for n in (*RUN_OUTPUTS, "logs", "checkpoints", "bag", PREVIOUS_DIR)}
    assert rows <= written | known and known <= rows, (rows, known)


def test_a_failed_graph_check_is_named_with_value_and_limit_last(tmp_path, capsys, own_domain):
    """A copy of mountain_sine with an impossible limit: exit 1, and the console's last lines name the
    check, its value (the summary's) and its limit, not only logs/test_harness.log."""
    doc = yaml.safe_load(scenario_path("mountain_sine").read_text())
    doc["expect"].append({"key": "max_retarder_outlet_temp_degC", "max": 50.0})
    path = tmp_path / "impossible.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp_path / "run"
    code, _, stderr = _graph(capsys, str(path), "--duration", "12", "--out", str(out))
    assert code == 1
    e = json.loads((out / "summary.json").read_text())["expect"][-1]
    assert e["passed"] is False and e["value"] > 50.0
    assert stderr[-1] == "checks: 2 passed, 1 failed, 2 not judged (summary.json `expect`)", stderr[-6:]
    assert stderr[-2] == f"check FAILED: max_retarder_outlet_temp_degC = {e['value']:.6g}, limit max 50", stderr[-6:]


def test_cpus_and_rt_priority_fallbacks_are_said_and_recorded(tmp_path, capsys, own_domain):
    """`--cpus 7,9` on a machine without CPUs 7 and 9: said before the run and after it, and in
    summary.json `rt_settings` (every model node: refused, not pinned). `--rt-priority 1`: as root it
    is granted (SCHED_FIFO 1 recorded, no fallback line); without the right, the same as --cpus."""
    have = os.sched_getaffinity(0)
    if {7, 9} & have:
        pytest.skip("this machine has CPU 7 or 9")
    fifo_refused = realtime_settings._fifo_refused(1)
    out = tmp_path / "rt"
    code, stdout, stderr = _graph(capsys, "mountain_sine", "--duration", "60", "--cpus", "7,9", "--rt-priority", "1",
                                  "--out", str(out))
    assert code == 0
    assert any(ln.startswith("[graph] --cpus 7,9: none of them is available here") for ln in stderr), stderr
    rt = json.loads((out / "summary.json").read_text())["rt_settings"]
    models = {"retarder_plant", "vehicle_dynamics", "bremsomatic_controller", "cooling_system"}
    # a node reports once a second: one that had not when the run ended (a few s of wall time) is named
    assert rt["granted"] and set(rt["granted"]) | set(rt["not_reported"]) == models, rt
    assert all(g["rt cpus"].startswith("refused (asked 7,9") for g in rt["granted"].values()), rt
    cpus_line = [ln for ln in rt["fallbacks"] if ln.startswith("--cpus fell back: refused")]
    assert len(cpus_line) == 1 and f"WARNING: {cpus_line[0]}" in stdout, (rt, stdout)
    fifo = {g["rt scheduling"] for g in rt["granted"].values()}
    if fifo_refused is None:
        assert fifo == {"SCHED_FIFO 1"} and not any(ln.startswith("--rt-priority") for ln in rt["fallbacks"])
    else:
        assert all(v.startswith("refused") for v in fifo) and any("--rt-priority 1: refused" in ln for ln in stderr)
        assert any(ln.startswith("--rt-priority fell back: refused") for ln in rt["fallbacks"])


def test_a_refused_request_is_a_fallback_in_the_record(monkeypatch):
    """The refusal path without a machine that refuses: the OS calls raise as for a user without the right."""
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "sched_setaffinity", refuse)
    monkeypatch.setattr(realtime_settings, "threads_report", lambda: "")
    granted = realtime_settings.apply(rt_priority=50, cpus="0")
    assert granted["rt scheduling"].startswith("refused (PermissionError") and granted["rt cpus"].startswith("refused")
    rec = realtime_settings.record({"a": {**granted, "rt gc": "frozen"}, "b": {"rt scheduling": "SCHED_FIFO 50"}})
    assert rec["granted"]["b"] == {"rt scheduling": "SCHED_FIFO 50"} and "rt gc" not in rec["granted"]["a"]
    assert rec["fallbacks"] == [f"--rt-priority fell back: {granted['rt scheduling']} (a)",
                                f"--cpus fell back: {granted['rt cpus']} (a)"]
    assert realtime_settings.record({"a": granted}, expected=("a", "c"))["not_reported"] == ["c"]
    assert realtime_settings.preflight(rt_priority=50)[0].startswith("--rt-priority 50: refused (PermissionError")
    assert realtime_settings.record({"a": {"rt gc": "frozen"}}) is None  # nothing asked: no record
