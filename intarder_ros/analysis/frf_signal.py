"""Signal processing of the summing-node FRF (thesis 6.2), pure functions on arrays: two-stage
decimation, Welch loop-FRF estimates (direct and instrument), smoothing, phase and margins.
Sign convention and estimators: :mod:`intarder_ros.analysis.frf`."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

THESIS_AMPLITUDES_A = (0.1, 0.05, 0.025, 0.0125)
FAST_HZ = 1000.0
# (Butterworth cut-off [Hz], decimation factor) per stage (thesis Fig. 6.7)
STAGES = ((50.0, 5), (10.0, 4))
FILTER_ORDER = 8
ESTIMATORS = ("direct", "instrument")
LOW_FREQ_REF = 1.5  # the low-frequency gain is reported at 1.5 f0 (0.03 Hz for the thesis sweep)
CONTROLLERS = ("nonlinear", "linear")


# --------------------------------------------------------------------------
# signal processing (pure functions on arrays)
# --------------------------------------------------------------------------

def decimate_two_stage(x: np.ndarray, fs_hz: float = FAST_HZ, stages=STAGES,
                       order: int = FILTER_ORDER) -> tuple[np.ndarray, float]:
    """Low-pass and downsample `x` in stages (thesis Fig. 6.7).

    Parameters
    ----------
    x : 1-D array sampled at `fs_hz` [any unit].
    fs_hz : sampling rate of x [Hz] (1 kHz: the engine's plant rate).
    stages : sequence of (cut-off [Hz], integer decimation factor); default
        8th-order Butterworth 50 Hz -> 200 Hz, then 10 Hz -> 50 Hz.
    order : Butterworth order of every stage.

    Returns
    -------
    (y, fs_out_hz): the filtered, downsampled signal and its rate [Hz].

    Each stage is a causal ``sosfilt`` started in steady state at x[0] (no
    start-up step), then every q-th sample is kept.
    """
    y = np.asarray(x, dtype=float)
    fs = float(fs_hz)
    for fc, q in stages:
        if not 0.0 < fc < 0.5 * fs:
            raise ValueError(f"cut-off {fc} Hz must be below Nyquist {0.5 * fs} Hz")
        if fc >= 0.5 * fs / q:
            raise ValueError(f"cut-off {fc} Hz aliases after decimating {fs} Hz by {q}")
        sos = signal.butter(order, fc, btype="low", fs=fs, output="sos")
        zi = signal.sosfilt_zi(sos) * (y[0] if y.size else 0.0)
        y, _ = signal.sosfilt(sos, y, zi=zi)
        y = y[::q]
        fs /= q
    return y, fs


@dataclass
class FrfEstimate:
    """A loop frequency response L(j 2 pi f) = -V/U with its coherence."""
    f_hz: np.ndarray
    H: np.ndarray  # complex loop transfer function L = -V/U [-] (critical point -1)
    coherence: np.ndarray  # [0..1], estimator-specific (see estimate_loop_frf)
    keep: np.ndarray  # bool: inside f_range and coherence >= coherence_min
    estimator: str
    fs_hz: float
    nperseg: int
    n_segments: int
    coherence_min: float

    def kept(self) -> tuple[np.ndarray, np.ndarray]:
        return self.f_hz[self.keep], self.H[self.keep]


def estimate_loop_frf(u: np.ndarray, v: np.ndarray, fs_hz: float, nperseg: int,
                      f_range: tuple[float, float], coherence_min: float = 0.6,
                      estimator: str = "direct", *, w: np.ndarray | None = None,
                      noverlap: int | None = None) -> FrfEstimate:
    """Summing-node loop FRF L = -V/U from u (retarder input) and v (ECU output).

    Parameters
    ----------
    u, v : equally long arrays [A] at `fs_hz` (u = v + w, thesis Fig. 6.6).
    fs_hz : sampling rate [Hz] (50 Hz after :func:`decimate_two_stage`).
    nperseg : Welch segment length [samples]; one sweep period is a good choice.
    f_range : (f_lo, f_hi) [Hz] of the excitation; points outside are dropped.
    coherence_min : points with coherence below this are dropped [0..1].
    estimator : ``"direct"``: H = -P_uv / P_uu, coherence of (u, v) (thesis
        6.2); ``"instrument"``: H = -P_wv / P_wu with w = u - v (or `w`),
        coherence min(coh(w, u), coh(w, v)).
    w : the excitation [A]; default u - v (the excitation that reached the
        valve, after the engine's clip of u at 0 A).
    noverlap : segment overlap [samples], default nperseg // 2.

    Returns
    -------
    FrfEstimate (all frequencies; `keep` marks the usable ones).
    """
    if estimator not in ESTIMATORS:
        raise ValueError(f"estimator = {estimator!r}: valid {ESTIMATORS}")
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    if u.shape != v.shape or u.ndim != 1:
        raise ValueError("u and v must be 1-D arrays of equal length")
    nperseg = int(min(nperseg, u.size))
    kw = dict(fs=fs_hz, window="hann", nperseg=nperseg, noverlap=noverlap, detrend="constant")
    if estimator == "direct":
        f, p_uv = signal.csd(u, v, **kw)  # conj(U) V
        _, p_uu = signal.welch(u, **kw)
        _, coh = signal.coherence(u, v, **kw)
        H = -p_uv / p_uu
    else:
        w = (u - v) if w is None else np.asarray(w, dtype=float)
        f, p_wv = signal.csd(w, v, **kw)
        _, p_wu = signal.csd(w, u, **kw)
        _, c_wu = signal.coherence(w, u, **kw)
        _, c_wv = signal.coherence(w, v, **kw)
        H = -p_wv / p_wu
        coh = np.minimum(c_wu, c_wv)
    step = nperseg - (nperseg // 2 if noverlap is None else noverlap)
    n_seg = 1 + max(u.size - nperseg, 0) // step
    coh = np.nan_to_num(coh, nan=0.0)
    lo, hi = f_range
    keep = (f >= lo) & (f <= hi) & (coh >= coherence_min) & np.isfinite(H)
    return FrfEstimate(f_hz=f, H=H, coherence=coh, keep=keep, estimator=estimator, fs_hz=fs_hz,
                       nperseg=nperseg, n_segments=n_seg, coherence_min=coherence_min)


def smooth_frf(f_hz: np.ndarray, H: np.ndarray, coherence: np.ndarray,
               decades: float) -> np.ndarray:
    """Coherence-weighted local-linear smoothing of a measured FRF over log frequency.

    Parameters
    ----------
    f_hz : increasing frequencies [Hz] (the kept points).
    H : complex FRF at f_hz [-].
    coherence : coherence at f_hz [0..1]; weight gamma^2 / (1 - gamma^2),
        the inverse of the relative variance of a Welch FRF estimate.
    decades : standard deviation of the Gaussian kernel in log10(f); 0 = no
        smoothing.

    Returns
    -------
    Smoothed H at f_hz. log|H| and the phase are each fitted by a weighted
    straight line in log10(f) around every point (exact for power laws and
    for phases linear in log f, also at the ends of the range); the phase
    is taken relative to the local mean phasor, so no unwrapping is needed.
    """
    H = np.asarray(H, dtype=complex)
    if decades <= 0.0 or H.size < 3:
        return H.copy()
    lf = np.log10(np.asarray(f_hz, dtype=float))
    c = np.clip(np.asarray(coherence, dtype=float), 1e-6, 0.999)
    wts = c / (1.0 - c)
    mag = np.maximum(np.abs(H), 1e-300)
    lm = np.log(mag)
    ph = H / mag
    d = lf[None, :] - lf[:, None]  # row i: offsets from point i
    k = np.exp(-0.5 * (d / decades) ** 2) * wts[None, :]

    def local_linear(y):  # y: (n, n) values per row, or (n,) shared
        y = np.broadcast_to(y, k.shape)
        s0 = k.sum(1)
        s1 = (k * d).sum(1)
        s2 = (k * d * d).sum(1)
        t0 = (k * y).sum(1)
        t1 = (k * d * y).sum(1)
        det = s0 * s2 - s1 * s1
        ok = det > 1e-12 * np.maximum(s0 * s2, 1e-300)
        return np.where(ok, (s2 * t0 - s1 * t1) / np.where(ok, det, 1.0), t0 / s0)

    ref = np.angle(k @ ph)  # local mean phase
    dev = np.angle(ph[None, :] * np.exp(-1j * ref)[:, None])  # (n, n) in (-pi, pi]
    return np.exp(local_linear(lm[None, :])) * np.exp(1j * (ref + local_linear(dev)))


def phase_deg(H: np.ndarray) -> np.ndarray:
    """Unwrapped phase [deg], shifted so the first point lies in (-360, 0]."""
    if H.size == 0:
        return np.zeros(0)
    ph = np.degrees(np.unwrap(np.angle(H)))
    k = math.ceil(ph[0] / 360.0)  # smallest k with ph[0] - 360 k <= 0
    return ph - 360.0 * k


def _wrap180(a_deg: float) -> float:
    return (a_deg + 180.0) % 360.0 - 180.0


def margins(f_hz: np.ndarray, H: np.ndarray) -> dict:
    """Stability margins of a measured loop L(j w) against -1 (no model fit).

    Parameters
    ----------
    f_hz : increasing frequencies [Hz] of the usable points.
    H : loop transfer function L at f_hz (complex) [-].

    Returns
    -------
    dict with
    - crossover_hz: gain crossover (|L| = 1; log-log interpolation) with the
      smallest phase margin, or None if |L| never crosses 1;
    - phase_margin_deg: angle(L) + 180 deg at that crossover, wrapped to
      (-180, 180]; negative means the linearised loop is unstable;
    - gain_margin_db: -20 log10 |L| where L crosses the negative real axis,
      at the first such crossing above the gain crossover (how much the gain
      may grow), else at the highest one below it; None if none;
    - phase_crossover_hz: the frequency of that crossing;
    - gain_crossings / phase_crossings: every crossing found, as lists of
      {f_hz, phase_margin_deg} and {f_hz, gain_margin_db}.
    """
    f = np.asarray(f_hz, dtype=float)
    H = np.asarray(H, dtype=complex)
    out = {"crossover_hz": None, "phase_margin_deg": None, "gain_margin_db": None,
           "phase_crossover_hz": None, "gain_crossings": [], "phase_crossings": []}
    if f.size < 2:
        return out
    mag = np.abs(H)
    lm = np.log(np.maximum(mag, 1e-300))
    lf = np.log(f)
    gains = []
    for i in range(f.size - 1):
        a, b = lm[i], lm[i + 1]
        if a == 0.0 or (a > 0.0) != (b > 0.0):
            t = a / (a - b) if a != b else 0.0
            fc = math.exp(lf[i] + t * (lf[i + 1] - lf[i]))
            hc = H[i] + t * (H[i + 1] - H[i])
            gains.append({"f_hz": fc, "phase_margin_deg": _wrap180(math.degrees(np.angle(hc)) + 180.0)})
    phases = []
    for i in range(f.size - 1):
        a, b = H[i].imag, H[i + 1].imag
        if (a > 0.0) != (b > 0.0) or a == 0.0:
            t = a / (a - b) if a != b else 0.0
            re = H[i].real + t * (H[i + 1].real - H[i].real)
            if re < 0.0:
                fp = math.exp(lf[i] + t * (lf[i + 1] - lf[i]))
                phases.append({"f_hz": fp, "gain_margin_db": -20.0 * math.log10(-re)})
    out["gain_crossings"] = gains
    out["phase_crossings"] = phases
    if gains:
        worst = min(gains, key=lambda g: g["phase_margin_deg"])
        out["crossover_hz"] = worst["f_hz"]
        out["phase_margin_deg"] = worst["phase_margin_deg"]
    if phases:
        fc = out["crossover_hz"]
        above = [p for p in phases if fc is not None and p["f_hz"] >= fc]
        below = [p for p in phases if fc is None or p["f_hz"] < fc]
        pick = above[0] if above else below[-1]
        out["gain_margin_db"] = pick["gain_margin_db"]
        out["phase_crossover_hz"] = pick["f_hz"]
    return out


