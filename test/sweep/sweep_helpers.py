"""Small sweep specs, table helpers and a sweep subprocess, shared by the sweep tests."""
import os
import signal
import subprocess
import sys
import time

import pyarrow.parquet as pq
import yaml

from intarder_ros.sweep.store import read_rows

SMALL = {
    "name": "small",
    "base": "mountain_sine",
    "design": "grid",
    "overrides": {"duration_s": 40.0},
    "axes": {"vehicle.mass_kg": [30000, 45000, 60000], "ambient.temperature_degC": [0.0, 35.0]},
    "outputs": ["max_speed_kmh", "max_retarder_outlet_temp_degC", "full_torque_first_s", "energy_retarder_driveshaft_J"],
}

# long enough (24 x 300 s) that a worker can be killed, or the sweep interrupted, mid-run
LONG = {
    "name": "long",
    "base": "mountain_sine",
    "design": "grid",
    "overrides": {"duration_s": 300.0},
    "axes": {"vehicle.mass_kg": [20000, 30000, 40000, 50000, 60000, 70000],
             "params.fan_on_degC": [85.0, 88.0, 91.0, 94.0]},
    "outputs": ["max_speed_kmh", "cutback_first_s", "full_torque_first_s", "max_retarder_outlet_temp_degC"],
}


def write_spec(folder, doc, name="spec.yaml"):
    path = folder / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def outputs_by_case(folder, sp):
    """{case key: (inputs..., outputs...)} of the finished table; status must be ok everywhere."""
    rows = read_rows(folder)
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows if r["status"] != "ok"]
    return {r["case"]: tuple(r[a.key] for a in sp.axes) + tuple(r[o] for o in sp.outputs) for r in rows}


def start_sweep(path, out, *extra):
    """`intarder sweep PATH --out OUT --quiet EXTRA` in its own process, logging to OUT.log."""
    log = open(out.parent / f"{out.name}.log", "w")  # noqa: SIM115 (closed by the caller)
    proc = subprocess.Popen([sys.executable, "-m", "intarder_ros.cli", "sweep", str(path), "--out", str(out),
                             "--quiet", *extra], stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    return proc, log


def wait_rows(out, n, proc, timeout_s=180.0):
    """Rows of the finished parts once at least n cases are written (the sweep still running)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        parts = sorted((out / "parts").glob("part-*.parquet")) if (out / "parts").is_dir() else []
        if len(parts) >= n:
            return [r for p in parts for r in pq.read_table(p).to_pylist()]
        assert proc.poll() is None, "the sweep ended before it could be interrupted"
        time.sleep(0.02)
    raise AssertionError(f"no {n} finished case(s) within {timeout_s} s")


def act_after_rows(path, out, n, act, *extra, timeout_s=300):
    """Start the sweep; once n cases are written call act(proc, rows) (a signal to it or a worker);
    wait for its end: (exit code, what it printed). The process never outlives this call."""
    proc, log = start_sweep(path, out, *extra)
    try:
        act(proc, wait_rows(out, n, proc))
        rc = proc.wait(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        log.close()
    return rc, (out.parent / f"{out.name}.log").read_text()


def interrupt_after_rows(path, out, n, *extra):
    """Ctrl-C (SIGINT) to the sweep once n cases are written."""
    return act_after_rows(path, out, n, lambda proc, rows: os.kill(proc.pid, signal.SIGINT), *extra, timeout_s=120)


def worker_pid(row) -> int:
    return int(row["worker"].rsplit(":", 1)[1])
