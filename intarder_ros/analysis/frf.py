"""Summing-node open-loop frequency response of the Bremsomatic loop (thesis 6.2).

The experiment of thesis Fig. 6.6-6.8, on the in-process engine:

1. Run the scenario closed loop. Once the Bremsomatic has settled
   (`settle_s`), add an excitation w to the ECU's valve current at the
   summing node: u = v + w (u: Ip into the retarder, v: ECU output Ip). The
   engine clips u at 0 A (a valve current cannot be negative). w is a
   repeating linear sweep f0 -> f1 (thesis: 0.02 - 1 Hz, 4000 s per
   measurement, amplitudes 0.1, 0.05, 0.025, 0.0125 A).
2. Downsample u and v from 1 kHz in two steps with 8th-order Butterworth
   low-pass filters (50 Hz cut-off -> 200 Hz, then 10 Hz cut-off -> 50 Hz;
   thesis Fig. 6.7). Both signals pass the same filters, so their ratio is
   unaffected by the filters' phase.
3. Estimate the loop transfer function from Hann-windowed Welch cross and
   auto spectra (scipy.signal.csd / welch) and the coherence; drop the
   points whose coherence is below a threshold.

Sign convention (derivation in doc/analysis.md). In the loop, v = C(y) and
y = P(u); linearised, V = -L U, where L = C P is the loop transfer function
of the negative-feedback loop (thesis eq. 6.1: H_ol = -V_f / U_f = C P). From
u = v + w follows U = W / (1 + L): the loop is unstable when L encircles -1,
so margins are measured against -1 + 0j. This module returns L = -V/U
everywhere it says "H" (with our ECU's e = v_vehicle - v_set the raw V/U is
C P with P < 0 at DC; the minus sign moves the critical point to -1).

Two estimators:
- ``direct`` (the thesis: MATLAB tfe on u_f, v_f): H = -P_uv / P_uu. In closed
  loop it is biased towards -1 at frequencies where a signal not caused by
  w (the limit cycle!) dominates u and v, since there u = v;
- ``instrument`` (w as the instrument, w = u - v): H = -P_wv / P_wu. Unbiased
  by anything uncorrelated with w; it is the best linear approximation of
  the loop at the excitation's amplitude.

Code: signal processing in :mod:`.frf_signal`, the engine experiments in
:mod:`.frf_experiment`, the written measurement in :mod:`.frf_io`, figures in
:mod:`.plots`; this module re-exports their names (the old import path).
"""
from __future__ import annotations



