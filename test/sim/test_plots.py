"""overview.png and retarder.png explain themselves (issue 33, item 7), read from the matplotlib Figure
objects the plots are saved from: one quantity with its unit on every axis, legends in words, the driver
panel and the gear, every trace in a style of its own, the line under the title naming the run kind, the
date and the commit, and the cutback, the gear shifts and the R13 window marked when the run has them."""
import dataclasses
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from intarder_ros.sim import engine, plots, scenario
from intarder_ros.sim.output import write_run

UNITS = {"km/h", "%", "-", "A", "Nm", "degC", "bar", "s"}
SYMBOLS = {"Ip", "Ib", "Mr", "ds", "T", "u", "p"}  # the symbol-only legends of the issue: `Ip to valve (u)`, `Mr,ds`


@pytest.fixture(scope="module")
def hill():
    """The first 130 s of mountain_sine: lever on at 10 s, cutback, shifts, lever off and accelerator at 95 s."""
    sc = dataclasses.replace(scenario.load("mountain_sine"), duration_s=130.0)
    return engine.run(sc, progress=False)


@pytest.fixture(scope="module")
def r13():
    return engine.run(scenario.load("r13_type_2a_30kmh"), progress=False)


def figures(res):
    info = plots.run_info(res.summary, res.scenario.name)
    return plots.overview_figure(res.signals, info), plots.retarder_figure(res.signals, info)


def legend(ax) -> list[str]:
    lg = ax.get_legend()
    return [t.get_text() for t in lg.get_texts()] if lg else []


def by_ylabel(fig, start: str):
    found = [a for a in fig.axes if a.get_ylabel().startswith(start)]
    assert len(found) == 1, [a.get_ylabel() for a in fig.axes]
    return found[0]


def all_legends(fig) -> list[str]:
    return [t for a in fig.axes for t in legend(a)]


def test_every_axis_holds_one_quantity_with_its_unit(hill):
    for fig in figures(hill):
        for ax in fig.axes:
            y = ax.get_ylabel()
            units = re.findall(r"\[([^\]]*)\]", y)
            assert len(units) == 1 and y.endswith("]") and units[0] in UNITS, y
            assert y.count("[") == 1, y
        assert fig.axes[-1].get_xlabel() == "time [s]"


def test_legends_are_words_not_symbols(hill):
    for fig in figures(hill):
        texts = all_legends(fig)
        assert texts
        for text in texts:
            tokens = re.findall(r"[A-Za-z]+", text)
            assert any(len(w) >= 4 for w in tokens), text
            assert not SYMBOLS & set(tokens) and "_" not in text and not re.search(r"\w,\w", text), text


def test_the_old_symbol_legends_fail_the_check():
    """The check of the test above sees the issue's labels."""
    for text in ("Ip to valve (u)", "Mr,ds", "p_st", "p_ro", "T retarder in"):
        tokens = set(re.findall(r"[A-Za-z]+", text))
        assert SYMBOLS & tokens or "_" in text or re.search(r"\w,\w", text)


def test_overview_has_the_driver_panel_the_gear_and_the_signed_grade(hill):
    fig, _ = figures(hill)
    driver = legend(by_ylabel(fig, "driver input"))
    assert any("lever stage" in t for t in driver) and "accelerator pedal" in driver
    assert "service brake pedal" in driver
    gear = by_ylabel(fig, "gear")
    assert gear.get_ylabel() == "gear [-]"
    assert "+ uphill" in by_ylabel(fig, "grade").get_ylabel()
    lever = next(ln for ln in by_ylabel(fig, "driver input").get_lines() if "lever" in ln.get_label())
    assert np.array_equal(lever.get_ydata(), hill.signals["lever"])  # the signal, not a copy of the scenario


def test_every_trace_has_a_style_of_its_own(hill):
    """Two traces on one axis never share color, line style and width (T retarder in was hidden under
    T engine out): on the temperature axis those two differ."""
    for fig in figures(hill):
        for ax in fig.axes:
            styles = [(ln.get_color(), ln.get_linestyle(), ln.get_linewidth(), ln.get_marker())
                      for ln in ax.get_lines() if not ln.get_label().startswith("_")]
            assert len(styles) == len(set(styles)), (ax.get_ylabel(), styles)
    temps = {ln.get_label(): ln for ln in by_ylabel(figures(hill)[0], "temperature").get_lines()}
    inlet, engine_out = temps["coolant into the retarder"], temps["coolant out of the engine"]
    assert (inlet.get_linestyle(), inlet.get_linewidth()) != (engine_out.get_linestyle(), engine_out.get_linewidth())


def _commit() -> str:
    root = Path(plots.__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=7", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head


def test_the_subtitle_names_the_run_kind_date_and_commit(hill):
    for fig in figures(hill):
        sub = [t.get_text() for t in fig.texts if t.get_gid() == "subtitle"]
        assert len(sub) == 1
        assert sub[0].startswith("in-process engine  |  ")
        assert re.search(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", sub[0])
        assert f"commit {_commit()}" in sub[0]


@pytest.mark.parametrize("summary, kind", [
    ({"engine": "in-process"}, "in-process engine"),
    ({"engine": "node graph, sim time (lockstep)"}, "node graph in sim time"),  # nodes/harness/report.py
    ({"engine": "node graph, real time"}, "node graph in real time"),
    ({"engine": "node graph, real time", "can": {"role": "both"}}, "node graph in real time, the emulated ECU over CAN"),
    ({"engine": "node graph, real time", "can": {"role": "plant"}},
     "node graph in real time, the ECU over CAN (its own process or hardware)"),
])
def test_run_kind_from_what_the_summary_records(summary, kind):
    assert plots.run_kind(summary) == kind


def test_write_run_passes_the_summarys_run_kind_to_the_plots(tmp_path, hill, monkeypatch):
    seen = []
    monkeypatch.setattr(plots, "plot_run", lambda sig, out, info: seen.append(info) or [])
    summary = {**hill.summary, "engine": "node graph, real time", "can": {"role": "plant"}}
    write_run(tmp_path, summary, hill.signals, hill.units, "mountain_sine")
    assert seen[0].title == "mountain_sine" and seen[0].kind.startswith("node graph in real time, the ECU over CAN")


def _span_starts(ax, label: str) -> list[float]:
    """Left edges [s] of the shaded spans of the legend entry `label` (and its unlabelled siblings)."""
    patches = [p for p in ax.patches]
    first = [p for p in patches if p.get_label() == label]
    assert first, (label, [p.get_label() for p in patches])
    color = first[0].get_facecolor()
    return sorted(float(p.get_x()) for p in patches if p.get_facecolor() == color)  # axvspan: a Rectangle


def test_cutback_and_shifts_are_marked_where_the_run_has_them(hill):
    overview, retarder = figures(hill)
    sig, s = hill.signals, hill.summary
    torque = by_ylabel(overview, "torque")
    assert plots.CUTBACK_LABEL in legend(torque) and plots.CUTBACK_LABEL in legend(by_ylabel(retarder, "torque"))
    assert _span_starts(torque, plots.CUTBACK_LABEL)[0] == pytest.approx(s["cutback_first_s"])
    gear = by_ylabel(overview, "gear")
    marks = {ln.get_label(): ln for ln in gear.get_lines() if ln.get_label() in ("downshift", "upshift")}
    g, t = sig["gear"], sig["t"]
    starts = t[1:][(g[:-1] > 0) & (g[1:] == 0)]  # the gear is 0 while shifting
    assert len(starts) >= 2 and "downshift" in marks and "upshift" in marks
    shown = np.sort(np.concatenate([ln.get_xdata() for ln in marks.values()]))
    assert np.allclose(shown, starts)
    assert not any("R13" in t for t in all_legends(overview))  # mountain_sine has no R13 test


def test_a_run_without_cutback_or_shifts_has_no_such_marks():
    res = engine.run(scenario.load("retarder_step_500rpm_20pct"), progress=False)  # the dyno: 12 s, 20 %
    assert res.summary["cutback_first_s"] is None
    overview, retarder = figures(res)
    for fig in (overview, retarder):
        assert plots.CUTBACK_LABEL not in all_legends(fig)
    assert not {"downshift", "upshift"} & set(all_legends(overview))
    gear = by_ylabel(overview, "gear")  # one gear all along: still whole gears on its axis
    assert len(gear.get_yticks()) >= 1 and all(float(v).is_integer() for v in gear.get_yticks())
    assert "speed the driver wants (accelerator)" not in legend(by_ylabel(overview, "speed"))  # no driver on the dyno


def test_the_r13_window_is_marked(r13):
    overview, _ = figures(r13)
    speed = by_ylabel(overview, "speed")
    assert plots.R13_LABEL in legend(speed) and "R13 target speed +- tolerance" in legend(speed)
    r = r13.summary["r13"]
    t, dist = r13.signals["t"], r13.signals["distance"]
    t0 = t[np.argmax(dist >= r["start_distance_m"])]
    assert _span_starts(speed, plots.R13_LABEL)[0] == pytest.approx(t0)
    band = [ln for ln in speed.get_lines() if ln.get_label() == "R13 target speed +- tolerance"][0]
    assert np.nanmax(band.get_ydata()) == pytest.approx(r["target_speed_kmh"] + r["tolerance_kmh"])


def test_the_pngs_are_written(tmp_path, hill):
    files = plots.plot_run(hill.signals, tmp_path, plots.run_info(hill.summary, "mountain_sine"))
    assert [f.name for f in files] == ["overview.png", "retarder.png"]
    assert all(f.stat().st_size > 50_000 for f in files)


class _Log:
    def __getattr__(self, name):
        return lambda msg: None


@pytest.mark.parametrize("sim_time, can, kind", [
    (True, None, "node graph in sim time"),
    (False, None, "node graph in real time"),
    (False, {"role": "plant", "ecu_silent_spans": [], "ecu_unavailable_spans": []},
     "node graph in real time, the ECU over CAN (its own process or hardware)"),
])
def test_the_graph_harness_names_its_run_kind_on_the_plots(tmp_path, hill, monkeypatch, sim_time, can, kind):
    """The node graph's harness (nodes/harness/report.py) writes its plots through the same code, with the
    run kind its summary.json records; its rows here are the engine run's signals."""
    from intarder_ros.nodes.harness.report import Integrity, RunReport

    seen = []
    monkeypatch.setattr(plots, "plot_run", lambda sig, out, info: seen.append(info) or [])
    sig = hill.signals
    rows = [{n: float(v[i]) for n, v in sig.items()} for i in range(0, len(sig["t"]), 10)]
    rows[-1]["_energy"] = (0.0, 0.0, 0.0)
    sc = dataclasses.replace(hill.scenario, expect=())
    report = RunReport(sc, sim_time, str(tmp_path), True, _Log())
    report.write(rows, True, "", 10.0, Integrity({}, {}, [], None if sim_time else {}, can))
    assert len(seen) == 1 and seen[0].title == "mountain_sine" and seen[0].kind == kind
