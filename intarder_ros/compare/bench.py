"""`intarder bench compare`: the comparison of two 400 s runs at 1 kHz with 30 signals (issue 35 targets:
at most 2 s and 1 GiB).

The two runs are the in-process engine's mountain_sine at a 1 kHz log (400,000 rows, 46 columns in
signals.csv) and the same with the ECU's torque-to-current gain 10 % higher, compared under the first
30 signals of config/compare/default.yaml. Each comparison runs in a fresh process (the interpreter's
start and imports are its own figure, apart from the comparison), `repeats` times, in turn:
- `self`: the reference against itself (every signal inside: no plots);
- `gain`: the reference against the changed run (signals outside: one plot each, timed apart).
Per process: reading both folders, the comparison, writing compare.json and compare.md (together:
`comparison_s`, the target), the plots, the process's wall time and its peak resident memory.
"""
from __future__ import annotations

import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 2.0
TARGET_MIB = 1024.0
SIGNALS = 30
LOG_HZ = 1000.0
# runs in the child process: argv = reference, run, tolerances, out; prints the phases' seconds as JSON
CHILD = """
import json, resource, sys, time
t0 = time.perf_counter()
from intarder_ros.compare.comparison import compare_runs, needed_signals
from intarder_ros.compare.plots import plot_failures
from intarder_ros.compare.report import write
from intarder_ros.compare.runs import load_run
from intarder_ros.compare.tolerances import load
import pandas, scipy.ndimage  # noqa: F401 (their import is not the comparison's)
t1 = time.perf_counter()
ref_path, run_path, tol_path, out = sys.argv[1:5]
tol = load(tol_path)
ref, run = load_run(ref_path, needed_signals(tol)), load_run(run_path, needed_signals(tol))
t2 = time.perf_counter()
c = compare_runs(ref, run, tol)
t3 = time.perf_counter()
write(c, out)
t4 = time.perf_counter()
plots = plot_failures(c, out) if not c.passed else []
t5 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "read_s": t2 - t1, "compare_s": t3 - t2, "write_s": t4 - t3,
                  "comparison_s": t4 - t1, "plots_s": t5 - t4, "plots": len(plots), "passed": c.passed,
                  "failed_signals": c.failed_signals, "rows": int(ref.signals["t"].size),
                  "grid_samples": int(c.grid.t.size),
                  "max_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))
"""


def _make_runs(root: Path, duration_s: float) -> dict:
    from ..models import parameter_set
    from ..sim import engine, scenario
    from ..sim.output import write_run

    sc = dataclasses.replace(scenario.load("mountain_sine"), duration_s=duration_s)
    ps = parameter_set.load()
    gain = dataclasses.replace(ps, ecu=dataclasses.replace(ps.ecu, ip_per_torque_A_per_Nm=ps.ecu.ip_per_torque_A_per_Nm * 1.1))
    out = {}
    for name, params in (("reference", ps), ("gain", gain)):
        res = engine.run(sc, params=params, log_hz=LOG_HZ, progress=False)
        write_run(root / name, res.summary, res.signals, res.units, name, plots=False)
        out[name] = root / name
    return out


def _tolerances(root: Path) -> Path:
    """The shipped default, cut to its first SIGNALS signals (and all its figures and events)."""
    import yaml

    from .tolerances import tolerances_path

    doc = yaml.safe_load(tolerances_path(None).read_text(encoding="utf-8"))
    doc["signals"] = dict(list(doc["signals"].items())[:SIGNALS])
    path = root / "tolerances.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


def _child(ref: Path, run: Path, tol: Path, out: Path) -> dict:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", CHILD, str(ref), str(run), str(tol), str(out)],
                          capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0 or not proc.stdout.strip():
        raise RuntimeError(f"the comparison failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
    fig = json.loads(proc.stdout.strip().splitlines()[-1])
    fig["process_wall_s"] = wall
    return fig


def _stats(values: list) -> dict:
    values = [v for v in values if v is not None]
    return {"best": round(min(values), 4), "median": round(statistics.median(values), 4),
            "worst": round(max(values), 4)} if values else {}


def run_bench(duration_s: float = 400.0, repeats: int = 3) -> dict:
    """Run the benchmark; returns its figures (module docstring)."""
    load_at_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench_compare_") as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        runs = _make_runs(root, duration_s)
        setup_s = time.perf_counter() - t0
        tol = _tolerances(root)
        cases = {"self": (runs["reference"], runs["reference"]), "gain": (runs["reference"], runs["gain"])}
        results = {name: [] for name in cases}
        for k in range(repeats):
            for name, (ref, run) in cases.items():
                results[name].append(_child(ref, run, tol, root / f"out_{name}_{k}"))
        csv_mib = (runs["reference"] / "signals.csv").stat().st_size / 2 ** 20
    per_case = {name: {key: _stats([r[key] for r in rs]) for key in
                       ("comparison_s", "read_s", "compare_s", "write_s", "plots_s", "import_s", "process_wall_s",
                        "max_rss_mib")} | {"plots": rs[0]["plots"], "passed": rs[0]["passed"],
                                           "failed_signals": rs[0]["failed_signals"]}
                for name, rs in results.items()}
    worst_s = max(per_case[n]["comparison_s"]["median"] for n in per_case)
    worst_mib = max(per_case[n]["max_rss_mib"]["worst"] for n in per_case)
    return {
        "benchmark": "intarder bench compare", "host": platform.node(), "python": platform.python_version(),
        "cpus": os.cpu_count(), "load_1min_at_start": load_at_start, "load_1min_at_end": os.getloadavg()[0],
        "runs": {"scenario": "mountain_sine", "duration_s": duration_s, "log_hz": LOG_HZ,
                 "rows": results["self"][0]["rows"], "signals_csv_mib": round(csv_mib, 1), "signals_compared": SIGNALS,
                 "grid_samples": results["self"][0]["grid_samples"], "made_in_s": round(setup_s, 1)},
        "repeats": repeats, "cases": per_case,
        "targets": {
            "comparison_s": {"figure": worst_s, "target_max": TARGET_S, "met": worst_s <= TARGET_S,
                             "what": "median over the repeats of the slower case: reading both runs, comparing, "
                                     "compare.json and compare.md (no interpreter start, imports or plots)"},
            "max_rss_mib": {"figure": round(worst_mib, 1), "target_max": TARGET_MIB, "met": worst_mib <= TARGET_MIB,
                            "what": "the largest peak resident memory of a comparison's process, plots included"},
        },
    }
