"""One case on a worker: the engine run (or the bisection), the outputs, one row.

These functions run in the worker processes (local pool or Dask); they take
and return plain picklable objects. A case that raises becomes a row with
status "failed" and the error; it never stops the sweep.
"""
from __future__ import annotations

import dataclasses
import math
import os
import signal
import socket
import time
import traceback
import warnings

from ..sim import engine
from ..sim.scenario import Road
from ..sim.summary import FULL_TORQUE_CUTBACK, OverspeedWarning, overspeed_message
from ..units import KMH_PER_MPS

STATUS_OK = "ok"
STATUS_FAILED = "failed"
# outputs a run can cut off: name -> its full-torque period (summary `full_torque_ended_by`); a row says in
# `<output>_censored` what ended the period when it was not the cutback (the value is then a lower bound)
CENSORABLE_OUTPUTS = {"full_torque_first_s": 0, "full_torque_second_s": 1}
CENSORED_SUFFIX = "_censored"


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _number(v):
    if v is None:
        return None
    if isinstance(v, bool):
        return 1.0 if v else 0.0
    v = float(v)
    return v if math.isfinite(v) else None


def _held(case, grade_pct: float, limit_kmh: float) -> bool:
    """Speed <= limit from settle_s to the end of the run (no NaN) on a constant descent of grade_pct."""
    sc = dataclasses.replace(case.scenario, road=Road("constant", offset_pct=-grade_pct))
    res = engine.run(sc, params=case.params, progress=False, summary=False)
    if res.nan_detected:
        return False
    t, v = res.signals["t"], res.signals["speed"]
    judged = v[t >= case.steepest_grade.settle_s]
    return bool(judged.size) and float(judged.max()) <= limit_kmh


def steepest_grade_held_pct(case) -> float:
    """Steepest constant descent [%] on which the speed stays <= set + tolerance for the run.

    The speed is judged from `settle_s` on: the run starts at the set speed
    with an empty retarder, and its first seconds say nothing about how long
    the cooling holds.

    Bisection on [0, max_pct]: returns the steepest grade found to hold (its
    resolution is max_pct / 2**iterations); 0.0 if none of the tries held.
    """
    sg = case.steepest_grade
    v_set = max(c.changes.get("bremsomatic_set_mps", 0.0) * KMH_PER_MPS for c in case.scenario.commands)
    limit = v_set + sg.tolerance_kmh
    lo, hi = 0.0, sg.max_pct
    for _ in range(sg.iterations):
        mid = 0.5 * (lo + hi)
        if _held(case, mid, limit):
            lo = mid
        else:
            hi = mid
    return lo


def censored(summary: dict, outputs) -> dict:
    """`<output>_censored` of each censorable output: what ended its full-torque period ("run ended", "braking
    ended") when it was not the cutback, so its value is only a lower bound; None when the cutback ended it
    (or there is no value)."""
    ends = summary.get("full_torque_ended_by") or []
    out = {}
    for o in outputs:
        if o in CENSORABLE_OUTPUTS:
            i = CENSORABLE_OUTPUTS[o]
            end = ends[i] if i < len(ends) else None
            out[o + CENSORED_SUFFIX] = None if end in (None, FULL_TORQUE_CUTBACK) else end
    return out


def _outputs(case) -> tuple[dict, str | None]:
    """The case's outputs and its warning (the run left the speed envelope), or None.

    The engine's OverspeedWarning is not printed by the worker (a raw Python warning with its
    source line); it goes into the row, and the sweep's summary lists the cases that had one.
    """
    outputs, warning = {}, None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OverspeedWarning)
        want_summary = [o for o in case.outputs if o != "steepest_grade_held_pct"]
        if want_summary:
            s = engine.run(case.scenario, params=case.params, progress=False).summary
            for o in want_summary:
                outputs[o] = _number(s.get(o))
            outputs.update(censored(s, want_summary))
            if s.get("overspeed"):
                warning = overspeed_message(case.scenario.name, s["overspeed"])
        if "steepest_grade_held_pct" in case.outputs:
            outputs["steepest_grade_held_pct"] = steepest_grade_held_pct(case)
    return outputs, warning


def run_case(case) -> dict:
    """The table row of one case."""
    t0 = time.perf_counter()
    row = {"case": case.key, "index": case.index, **case.inputs, "warning": None}
    try:
        outputs, warning = _outputs(case)
        row.update({o: v for o, v in outputs.items() if o in case.outputs or o.endswith(CENSORED_SUFFIX)})
        row.update(status=STATUS_OK, error=None, warning=warning)
    except Exception as exc:  # a failed case is a row, not a crash
        row.update({o: None for o in case.outputs})
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" at {os.path.basename(tb[-1].filename)}:{tb[-1].lineno}" if tb else ""
        row.update(status=STATUS_FAILED, error=f"{type(exc).__name__}: {exc}{where}")
    row["wall_s"] = time.perf_counter() - t0
    row["worker"] = worker_name()
    return row


def run_chunk(cases: list) -> list[dict]:
    """Rows of a chunk of cases (one task on a pool or Dask worker)."""
    return [run_case(c) for c in cases]


_WARM = False


def warm() -> None:
    """Compile (or load the numba cache of) the models once per worker process."""
    global _WARM
    if _WARM:
        return
    from ..sim import scenario

    sc = scenario.parse({"name": "warm", "duration_s": 0.2, "road": {"grade_vs_time": {"type": "constant",
                                                                                    "grade_pct": 0.0}},
                         "commands": [{"t_s": 0.0, "lever_pct": 100}]})
    engine.run(sc, progress=False)
    _WARM = True


def pool_initializer() -> None:
    """Local pool workers: Ctrl-C goes to the parent, which stops the pool; then warm up."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    warm()


def dask_chunk(cases: list) -> list[dict]:
    warm()
    return run_chunk(cases)
