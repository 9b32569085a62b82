"""What an FMU step costs (`intarder bench fmu`, the part without a graph): each of our FMUs stepped
through fmpy at its model step, against the same plant stepped in this process without FMI.

Per model: fmi2DoStep alone, and set inputs + fmi2DoStep + get outputs (what the fmu_node does a step),
as p50, p99 and mean [us] over `steps` calls after a warm-up, and what that is in cores at the model's
rate (1 kHz; the cooling circuit 10 Hz) and at 1 kHz; the plant's own step the same way (the numba
kernels and the plant's Python around them): the rest is FMI, fmpy (ctypes) and pythonfmu's library.
"""
from __future__ import annotations

import time

import numpy as np

from .importer import Fmu
from .plants import PLANTS


def _stats(ns: list) -> dict:
    a = np.asarray(ns, dtype=float) * 1e-3
    return {"p50_us": round(float(np.percentile(a, 50)), 2), "p99_us": round(float(np.percentile(a, 99)), 2),
            "mean_us": round(float(a.mean()), 2)}


def _plant(model: str):
    """The plant with the package's parameters and its settings' starts, as the FMU has them by default."""
    from ..models import parameter_set
    from ..models.params import vector
    from .variables import table

    ps = parameter_set.load()
    plant = PLANTS[model]
    starts = {d["name"]: d["start"] for d in table(model, ps) if "start" in d}
    p = {section: vector(getattr(ps, section)) for section, _ in plant.SECTIONS}
    return plant(p, {st.name: starts[st.name] for st in plant.SETTINGS}), np.array([starts[n] for n in plant.INPUTS])


def dostep_cost(path, model: str, steps: int = 5000) -> dict:
    """The cost figures of one of our FMUs (see the module doc)."""
    plant = PLANTS[model]
    h = plant.STEP_S
    f = Fmu(path, f"bench_{model}")
    try:
        f.initialize({})
        ins, outs = f.refs(list(plant.INPUTS)), f.refs(list(plant.OUTPUTS))
        u = list(f.get_real(ins))
        buf = f.get_real(outs)
        f.step(0.0, h)  # warm-up: numba loads or compiles the kernels
        alone, whole = [], []
        for k in range(1, steps + 1):
            t0 = time.perf_counter_ns()
            f.set_real(ins, u)
            t1 = time.perf_counter_ns()
            f.step(k * h, h)
            t2 = time.perf_counter_ns()
            f.get_real(outs, buf)
            t3 = time.perf_counter_ns()
            alone.append(t2 - t1)
            whole.append(t3 - t0)
    finally:
        f.close()
    direct, u0 = _plant(model)
    direct.step(u0)
    native = []
    for _ in range(steps):
        t0 = time.perf_counter_ns()
        direct.step(u0)
        direct.outputs()
        native.append(time.perf_counter_ns() - t0)
    rate = 1.0 / h
    mean_s = float(np.mean(whole)) * 1e-9
    return {"model": model, "step_s": h, "steps": steps, "do_step": _stats(alone), "set_step_get": _stats(whole),
            "plant_in_process": _stats(native), "cores_at_model_rate": round(mean_s * rate, 4),
            "cores_at_1kHz": round(mean_s * 1000.0, 4)}
