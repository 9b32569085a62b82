"""FRF signal processing on synthetic loops with a known answer (no engine)."""
import math

import numpy as np
import pytest
from scipy import optimize, signal

from intarder_ros.analysis import frf_experiment, frf_signal

FS = 50.0


def _loop(K=0.5, tau=1.0, fs=FS):
    """Discrete L(z) of K / (s (tau s + 1)) (bilinear) as (b, a) in z^-1."""
    return signal.bilinear([K], [tau, 1.0, 0.0], fs=fs)


def _closed_loop(w, b, a, n=None):
    """u = v + w, v = -L u (+ n inside the loop at v): u = (w + n) / (1 + L)."""
    b = np.pad(b, (0, len(a) - len(b)))
    d = a + b  # 1 + L = (A + B) / A
    src = w if n is None else w + n
    u = signal.lfilter(a, d, src)
    v = u - w
    return u, v


def _true(b, a, f):
    with np.errstate(divide="ignore", invalid="ignore"):  # the integrator's pole at f = 0
        _, h = signal.freqz(b, a, worN=f, fs=FS)
    return h


def test_decimation_rates_and_attenuation():
    t = np.arange(200_000) / 1000.0
    slow = np.sin(2 * np.pi * 0.5 * t)
    y, fs = frf_signal.decimate_two_stage(slow)
    assert fs == 50.0
    assert y.size == 10_000
    # passband: amplitude kept (after the start-up of the causal filters)
    assert np.max(np.abs(y[500:])) == pytest.approx(1.0, abs=2e-3)
    # 30 Hz is above the 10 Hz stage: removed before it could alias to 20 Hz
    fast, _ = frf_signal.decimate_two_stage(np.sin(2 * np.pi * 30.0 * t))
    assert np.max(np.abs(fast[500:])) < 1e-4
    # 180 Hz would alias at 200 Hz without the first stage
    fast, _ = frf_signal.decimate_two_stage(np.sin(2 * np.pi * 180.0 * t))
    assert np.max(np.abs(fast[500:])) < 1e-6


def test_decimation_keeps_the_ratio_of_two_signals():
    """Same filters on u and v: V/U at a passband frequency is unchanged."""
    t = np.arange(400_000) / 1000.0
    f = 0.3
    u = np.sin(2 * np.pi * f * t)
    v = 0.7 * np.sin(2 * np.pi * f * t - 0.9)
    uf, fs = frf_signal.decimate_two_stage(u)
    vf, _ = frf_signal.decimate_two_stage(v)
    tt = np.arange(uf.size) / fs
    e = np.exp(-2j * np.pi * f * tt[2000:])
    ratio = np.sum(vf[2000:] * e) / np.sum(uf[2000:] * e)
    assert abs(ratio) == pytest.approx(0.7, rel=1e-3)
    assert np.angle(ratio) == pytest.approx(-0.9, abs=2e-3)


def test_decimation_rejects_aliasing_stage():
    with pytest.raises(ValueError):
        frf_signal.decimate_two_stage(np.zeros(1000), stages=((100.0, 5),))


@pytest.mark.parametrize("estimator", frf_signal.ESTIMATORS)
def test_estimator_returns_the_loop_with_the_sign_convention(estimator):
    """L = -V/U: for a known stable loop the estimate is L itself (critical point -1)."""
    rng = np.random.default_rng(0)
    b, a = _loop()
    w = rng.normal(0.0, 0.1, 400_000)
    u, v = _closed_loop(w, b, a)
    est = frf_signal.estimate_loop_frf(u, v, FS, 5000, (0.05, 2.0), 0.95, estimator)
    f, H = est.kept()
    assert f.size > 50
    Ht = _true(b, a, f)
    assert np.max(np.abs(H / Ht - 1.0)) < 0.03
    # the low-frequency phase of K / (s (tau s + 1)) is near -90 deg, not +90
    assert np.degrees(np.angle(H[0])) == pytest.approx(np.degrees(np.angle(Ht[0])), abs=1.0)
    assert -180.0 < np.degrees(np.angle(H[0])) < -90.0


def test_direct_estimator_is_pulled_to_minus_one_by_an_oscillation_inside_the_loop():
    """An oscillation not caused by w (a limit cycle) makes u = v at its frequency.

    The direct estimate -P_uv/P_uu there is -1 with coherence near 1: a
    confident artefact (thesis 6.2: "Nyquist plot through -1"). The
    instrument estimate -P_wv/P_wu shows a low coherence there instead (so
    the threshold drops the point) and stays right away from it.
    """
    rng = np.random.default_rng(1)
    b, a = _loop()
    n = 400_000
    w = rng.normal(0.0, 0.1, n)
    t = np.arange(n) / FS
    f_lc = 0.3
    u, v = _closed_loop(w, b, a, n=0.3 * np.sin(2 * np.pi * f_lc * t))
    kd = frf_signal.estimate_loop_frf(u, v, FS, 5000, (0.05, 2.0), 0.0, "direct")
    ki = frf_signal.estimate_loop_frf(u, v, FS, 5000, (0.05, 2.0), 0.5, "instrument")
    i = np.argmin(np.abs(kd.f_hz - f_lc))
    Ht = _true(b, a, kd.f_hz)
    assert abs(kd.H[i] - (-1.0)) < 0.01
    assert kd.coherence[i] > 0.99
    assert abs(Ht[i] - (-1.0)) > 0.8  # the loop itself is far from -1 there
    assert ki.coherence[i] < 0.1 and not ki.keep[i]
    far = ki.keep & (np.abs(ki.f_hz - f_lc) > 0.05)
    assert far.sum() > 100
    assert np.median(np.abs(ki.H[far] / Ht[far] - 1.0)) < 0.02


def test_margins_of_an_analytic_loop():
    """L = K e^{-sT} / (s (tau s + 1)): PM and GM against closed-form values."""
    K, tau, T = 0.8, 0.5, 0.3
    f = np.logspace(-2, 1, 4000)
    s = 2j * np.pi * f
    H = K * np.exp(-s * T) / (s * (tau * s + 1))
    m = frf_signal.margins(f, H)
    wc = optimize.brentq(lambda w: K - w * math.sqrt(1 + (tau * w) ** 2), 1e-3, 100.0)
    pm = 180.0 - 90.0 - math.degrees(math.atan(tau * wc)) - math.degrees(wc * T)
    assert m["crossover_hz"] == pytest.approx(wc / (2 * math.pi), rel=1e-3)
    assert m["phase_margin_deg"] == pytest.approx(pm, abs=0.05)
    wp = optimize.brentq(lambda w: math.pi / 2 - math.atan(tau * w) - w * T, 1e-3, 100.0)
    gm = -20 * math.log10(K / (wp * math.sqrt(1 + (tau * wp) ** 2)))
    assert m["phase_crossover_hz"] == pytest.approx(wp / (2 * math.pi), rel=1e-3)
    assert m["gain_margin_db"] == pytest.approx(gm, abs=0.02)


def test_margins_report_none_when_not_found():
    f = np.logspace(-1, 0, 50)
    H = 0.1 / (2j * np.pi * f)  # |L| < 1 everywhere, phase -90
    m = frf_signal.margins(f, H)
    assert m["crossover_hz"] is None and m["phase_margin_deg"] is None
    assert m["gain_margin_db"] is None
    assert frf_signal.margins(f[:1], H[:1])["phase_margin_deg"] is None


def test_negative_phase_margin_for_an_unstable_loop():
    f = np.logspace(-2, 1, 2000)
    s = 2j * np.pi * f
    H = 4.0 / (s * (s + 1) * (0.5 * s + 1))  # closed loop unstable
    m = frf_signal.margins(f, H)
    assert m["phase_margin_deg"] < 0.0
    assert m["gain_margin_db"] < 0.0


def test_smoothing_keeps_a_power_law_and_averages_noise():
    f = np.logspace(-2, 0, 300)
    H = 1.0 / (2j * np.pi * f) ** 2 * np.exp(-2j * np.pi * f * 0.2)
    c = np.full(f.size, 0.9)
    assert np.allclose(frf_signal.smooth_frf(f, H, c, 0.05), H, rtol=1e-2)  # phase curved in log f
    rng = np.random.default_rng(3)
    noisy = H * (1 + 0.2 * rng.normal(size=f.size)) * np.exp(0.2j * rng.normal(size=f.size))
    sm = frf_signal.smooth_frf(f, noisy, c, 0.05)
    assert np.median(np.abs(sm / H - 1)) < 0.5 * np.median(np.abs(noisy / H - 1))
    assert np.array_equal(frf_signal.smooth_frf(f, noisy, c, 0.0), noisy)


def test_phase_unwrap_starts_in_minus_360_to_0():
    H = np.exp(1j * np.radians([170.0, -175.0, -160.0]))
    ph = frf_signal.phase_deg(H)
    assert ph[0] == pytest.approx(-190.0)
    assert ph[1] == pytest.approx(-175.0)


@pytest.mark.parametrize("changes, word", [
    ({"segment_s": 150.0}, "divide"),
    ({"f0_hz": 1.0, "f1_hz": 0.5}, "f-range"),
    ({"segment_s": 20.0, "sweep_s": 200.0}, "resolve"),
    ({"amplitudes_A": (0.1, -0.1)}, "amplitudes"),
    ({"controller": "fuzzy"}, "controller"),
    ({"duration_s": 100.0}, "shorter"),
])
def test_config_validation_names_the_problem(changes, word):
    import dataclasses

    cfg = dataclasses.replace(frf_experiment.FrfConfig(), **changes)
    with pytest.raises(ValueError, match=word):
        cfg.validate()
