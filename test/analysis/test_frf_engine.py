"""The thesis 6.2 findings on short engine runs (the full 4000 s runs: benchmarks/frf_bench.py).

Nonlinear EST42 controller: the phase margin shrinks and the crossover
moves up as the excitation shrinks (thesis Fig. 6.8), and the plain
scenario has a limit cycle. Linear PI: the margins do not depend on the
amplitude and there is no limit cycle.
"""
import json

import numpy as np
import pytest

from intarder_ros.analysis import frf_experiment
from intarder_ros.cli import main

AMPS = (0.1, 0.05, 0.025, 0.0125)
SHORT = dict(amplitudes_A=AMPS, duration_s=600.0, sweep_s=100.0, f0_hz=0.02, f1_hz=0.5, settle_s=120.0)


@pytest.fixture(scope="module")
def nonlinear():
    return frf_experiment.margins_table(frf_experiment.run_frf(frf_experiment.FrfConfig(controller="nonlinear", **SHORT), workers=2))


@pytest.fixture(scope="module")
def linear():
    return frf_experiment.margins_table(frf_experiment.run_frf(frf_experiment.FrfConfig(controller="linear", **SHORT), workers=2))


def _col(rows, key):
    return [r[key] for r in rows]


def test_rows_come_back_in_amplitude_order(nonlinear, linear):
    assert _col(nonlinear, "amplitude_A") == list(AMPS)
    assert _col(linear, "amplitude_A") == list(AMPS)
    assert set(_col(nonlinear, "controller")) == {"nonlinear"}
    assert set(_col(linear, "controller")) == {"linear"}


def test_nonlinear_phase_margin_shrinks_with_the_amplitude(nonlinear):
    pm = _col(nonlinear, "phase_margin_deg")
    fc = _col(nonlinear, "crossover_hz")
    assert None not in pm and None not in fc
    # ordered from the largest to the smallest excitation (0.5 deg tolerance per step)
    assert all(a > b - 0.5 for a, b in zip(pm, pm[1:])), pm
    assert pm[0] - pm[-1] > 2.0, pm
    # the loop gain grows as |w| shrinks: the crossover moves up
    assert fc[-1] > 1.3 * fc[0], fc
    # small margins throughout: the loop sits near -1 (limit cycle)
    assert max(pm) < 20.0


def test_linear_phase_margin_does_not_depend_on_the_amplitude(linear):
    pm = np.array(_col(linear, "phase_margin_deg"))
    fc = np.array(_col(linear, "crossover_hz"))
    assert np.all((pm > 55.0) & (pm < 80.0)), pm
    assert np.ptp(pm) < 1.0, pm
    assert np.ptp(fc) / fc.mean() < 0.05, fc
    # a linear loop: coherence near 1 and every in-band point kept
    assert min(_col(linear, "coherence_mean")) > 0.95
    assert all(r["points_kept"] == r["points_in_range"] for r in linear)


def test_low_frequency_gain_grows_as_the_amplitude_shrinks_nonlinear_only(nonlinear, linear):
    """Thesis 6.2: "an integral gain is increasing with decreasing input amplitude".

    Seen at 1.5 f0 (0.03 Hz) in the instrument estimate; the linear loop's gain is fixed.
    """
    g_nl = [r["instrument"]["low_freq_gain_db"] for r in nonlinear]
    g_lin = [r["instrument"]["low_freq_gain_db"] for r in linear]
    assert nonlinear[0]["low_freq_hz"] == pytest.approx(0.03)
    assert g_nl[-1] > g_nl[0] + 5.0, g_nl
    assert np.ptp(g_lin) < 0.3, g_lin


def test_linear_margins_exceed_the_nonlinear_ones(nonlinear, linear):
    for n, lin in zip(nonlinear, linear):
        assert lin["phase_margin_deg"] > n["phase_margin_deg"] + 40.0


def test_instrument_estimator_agrees_for_the_linear_loop(linear):
    for r in linear:
        assert r["instrument"]["phase_margin_deg"] == pytest.approx(r["phase_margin_deg"], abs=2.0)


def test_limit_cycle_with_nonlinear_controller_only():
    runs = frf_experiment.phase_plane_runs("bremsomatic_descent", initial_offsets_kmh=(0.0,), duration_s=300.0)
    lc = {x["controller"]: x for x in frf_experiment.limit_cycle(runs)}
    nl, li = lc["nonlinear"], lc["linear"]
    assert nl["limit_cycle"] is True
    assert 0.5 < nl["speed_pp_kmh"] < 2.5  # thesis Fig. 6.3: about a km/h
    assert 6.0 < nl["period_s"] < 20.0
    assert nl["ip_pp_A"] > 0.1  # the triangular Ip of Fig. 6.10
    assert li["limit_cycle"] is False
    assert li["speed_pp_kmh"] < 0.05
    assert li["period_s"] is None
    # the speed settles on the set speed with the linear PI
    r_lin = [r for r in runs if r.controller == "linear"][0]
    assert abs(r_lin.error_mps[-1]) < 0.01


def test_frf_command_writes_margins_and_plots(tmp_path, capsys):
    out = tmp_path / "frf"
    rc = main(["frf", "bremsomatic_descent", "--amplitudes", "0.1", "0.025", "--f-range", "0.02", "0.5",
               "--duration", "300", "--sweep", "100", "--settle", "100", "--workers", "2",
               "--phase-duration", "200", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "PM [deg]" in text and "limit cycle (nonlinear)" in text
    for name in ("margins.json", "frf.json", "frf.csv", "nyquist.png", "bode.png", "margins.png",
                 "phase_plane.png", "limit_cycle.png", "limit_cycle.json"):
        assert (out / name).stat().st_size > 0, name
    rows = json.loads((out / "margins.json").read_text())
    assert [r["amplitude_A"] for r in rows] == [0.1, 0.025]
    for r in rows:
        for key in ("amplitude_A", "phase_margin_deg", "gain_margin_db", "crossover_hz",
                    "coherence_mean", "points_kept"):
            assert key in r
        assert r["phase_margin_deg"] is None or isinstance(r["phase_margin_deg"], float)
    info = json.loads((out / "frf.json").read_text())
    assert info["config"]["duration_s"] == 300.0
    assert "L = -V/U" in info["sign_convention"]


def test_frf_command_rejects_bad_settings(tmp_path, capsys):
    rc = main(["frf", "bremsomatic_descent", "--sweep", "30", "--out", str(tmp_path / "x")])
    assert rc == 2
    assert "does not resolve" in capsys.readouterr().err
    rc = main(["frf", "no_such_scenario", "--out", str(tmp_path / "y")])
    assert rc == 2
