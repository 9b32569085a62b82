"""Sweep maps mark censored values and explain empty cells (issue 33, item 8).

In `smoke` (60 s of mountain_sine, the lever on from 10 s) the 30 t truck never reaches its cutback:
its full_torque_first_s (about 50 s) only says that the run ended first. The row says so
(`full_torque_first_s_censored`), the map hatches the cell, writes it as a lower bound and leaves it out
of the colour scale, and the legend says what a hatched and what a blank cell means."""
import csv
import dataclasses
import json

import numpy as np
import pytest
from sweep_helpers import write_spec

from intarder_ros.cli import main
from intarder_ros.sim import engine, scenario
from intarder_ros.sweep import report


def _sweep(spec_arg: str, out, monkeypatch) -> dict:
    """Run a sweep serially; the Figure of each plot it saves, by file name (report._save closes them)."""
    figs = {}
    save = report._save
    monkeypatch.setattr(report, "_save", lambda fig, path: figs.setdefault(path.name, fig) and save(fig, path))
    assert main(["sweep", spec_arg, "--out", str(out), "--workers", "0", "--quiet"]) == 0
    return figs


@pytest.fixture(scope="module")
def smoke(tmp_path_factory, request):
    mp = pytest.MonkeyPatch()
    request.addfinalizer(mp.undo)
    out = tmp_path_factory.mktemp("smoke") / "s"
    figs = _sweep("smoke", out, mp)
    with open(out / "results.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return out, rows, figs


def test_the_row_says_a_value_is_censored(smoke):
    _, rows, _ = smoke
    for r in rows:
        value, cut = float(r["full_torque_first_s"]), r["cutback_first_s"]
        if float(r["vehicle.mass_kg"]) == 30000.0:  # no cutback in the run: full torque from 10 s to the end
            assert cut == "" and value == pytest.approx(60.0 - 10.0, abs=0.05)
            assert r["full_torque_first_s_censored"] == "run ended"
        else:  # the cutback ends the full-torque time: lever at 10 s + the value
            assert float(cut) == pytest.approx(10.0 + value, abs=0.05)
            assert r["full_torque_first_s_censored"] == ""


def _cell_texts(fig) -> dict[str, str]:
    ax = fig.axes[0]
    return {t.get_text(): t.get_gid() for t in ax.texts}


def test_the_map_hatches_a_censored_cell_writes_a_lower_bound_and_says_so(smoke):
    _, rows, figs = smoke
    fig = figs["map_full_torque_first_s.png"]
    ax = fig.axes[0]
    censored = [t for t in ax.texts if t.get_gid() == "censored"]
    assert len(censored) == 2 and all(t.get_text().startswith("\u2265 ") for t in censored)
    assert {round(t.get_position()[0]) for t in censored} == {0}  # the 30 t column
    assert sum(1 for p in ax.patches if p.get_hatch() == "///") == 2
    mesh = ax.collections[0]
    assert mesh.get_clim()[1] < 40.0  # the 50 s lower bounds are no colour of the scale
    assert not np.ma.getdata(mesh.get_array())[~np.ma.getmaskarray(mesh.get_array())].max() > 40.0
    legend = " ".join(t.get_text() for t in ax.get_legend().get_texts())
    assert "censored" in legend and "the run ended" in legend and "lower bound" in legend


def test_a_blank_cell_is_explained(smoke):
    _, _, figs = smoke
    ax = figs["map_cutback_first_s.png"].axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend == ["blank: the case has no value (no cutback before the run ended)"]
    assert not [t for t in ax.texts if t.get_gid() == "censored"]
    assert figs["map_max_speed_kmh.png"].axes[0].get_legend() is None  # every cell a value: no legend


def test_summary_and_text_count_the_censored_values(smoke, capsys):
    out, _, _ = smoke
    s = json.loads((out / "summary.json").read_text())
    assert s["outputs"]["full_torque_first_s"]["censored"] == 2
    assert "censored" not in s["outputs"]["max_speed_kmh"]
    assert main(["sweep", "report", str(out)]) == 0
    text = capsys.readouterr().out
    assert "full_torque_first_s: 9.1 .. 49.99 (mean 29.54, n 4, 2 censored: lower bounds)" in text
    assert "cutback_first_s: 19.11 .. 19.11 (mean 19.11, n 2, 2 ok case(s) without a value)" in text


def test_failed_and_missing_cases_are_named_in_their_cells():
    rows = [{"status": "ok", "v": 1.0}, {"status": "ok", "v": 2.0, "v_censored": "run ended"},
            {"status": "ok", "v": None}, {"status": "failed", "v": None}]
    pos = [(0, 0, 0), (0, 0, 1), (0, 1, 0), (0, 1, 1), ]
    grid, state = report._cells(rows, "v", pos, (1, 2, 3))
    assert state[0].tolist() == [[report.VALUE, report.CENSORED, report.NOT_RUN],
                                 [report.NO_VALUE, report.FAILED, report.NOT_RUN]]
    assert grid[0, 0, 1] == 2.0 and np.isnan(grid[0, 1, 0])


@pytest.mark.parametrize("duration_s, lever_off_s, ended_by", [
    (60.0, None, "run ended"),  # 30 t: no cutback in 60 s
    (40.0, 15.0, "braking ended"),  # the lever released 5 s after it was set, before any cutback
])
def test_what_ended_the_full_torque_period(duration_s, lever_off_s, ended_by):
    sc = scenario.load("mountain_sine")
    commands = [c for c in sc.commands if c.t_s <= 10.0]
    if lever_off_s is not None:
        commands.append(scenario.Command(t_s=lever_off_s, changes={"lever_pct": 0.0}))
    sc = dataclasses.replace(sc, duration_s=duration_s, mass_kg=30000.0, commands=tuple(commands))
    s = engine.run(sc, progress=False).summary
    assert s["cutback_first_s"] is None and s["full_torque_ended_by"] == [ended_by]
    s = engine.run(dataclasses.replace(scenario.load("mountain_sine"), duration_s=60.0), progress=False).summary
    assert s["full_torque_ended_by"] == ["cutback"] and s["cutback_first_s"] is not None


def test_a_lines_plot_draws_a_censored_point_apart(tmp_path, monkeypatch):
    doc = {"name": "one_axis", "base": "mountain_sine", "design": "grid", "overrides": {"duration_s": 60.0},
           "axes": {"vehicle.mass_kg": [30000, 50000]}, "outputs": ["full_torque_first_s"]}
    figs = _sweep(str(write_spec(tmp_path, doc)), tmp_path / "o", monkeypatch)
    ax = figs["lines.png"].axes[0]
    cens = [ln for ln in ax.get_lines() if "censored" in ln.get_label()]
    assert len(cens) == 1 and list(cens[0].get_xdata()) == [30000.0] and cens[0].get_markerfacecolor() == "none"
    assert "censored (the run or the braking ended first): a lower bound" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_sensitivity_says_how_many_values_were_censored(tmp_path, capsys):
    """Sobol indices of full_torque_first_s over 60 s runs: the light trucks reach no cutback (censored)."""
    doc = {"name": "sobol_censored", "base": "mountain_sine", "design": "sobol", "samples": 8, "seed": 1,
           "overrides": {"duration_s": 60.0},
           "axes": {"vehicle.mass_kg": {"min": 20000, "max": 60000}, "params.fan_on_degC": {"min": 85, "max": 95}},
           "outputs": ["full_torque_first_s"]}
    out = tmp_path / "s"
    assert main(["sweep", str(write_spec(tmp_path, doc)), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    with open(out / "results.csv", encoding="utf-8") as fh:
        n = sum(1 for r in csv.DictReader(fh) if r["full_torque_first_s_censored"])
    sens = json.loads((out / "sensitivity.json").read_text())["full_torque_first_s"]
    assert 0 < n < 8 * 4 and sens["censored_cases"] == n
    assert f"({n} censored values, lower bounds, analysed as values)" in capsys.readouterr().out
