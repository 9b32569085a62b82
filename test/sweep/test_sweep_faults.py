"""Nothing lost, nothing twice: a worker killed mid-sweep, and Ctrl-C followed by --resume."""
import json
import os
import signal
import subprocess
import sys
import time

import psutil
import pyarrow.parquet as pq
from sweep_helpers import LONG, outputs_by_case, write_spec

from intarder_ros.cli import main
from intarder_ros.sweep.store import read_rows


def _start(path, out, *extra):
    log = open(out.parent / f"{out.name}.log", "w")  # noqa: SIM115
    proc = subprocess.Popen([sys.executable, "-m", "intarder_ros.cli", "sweep", str(path), "--out", str(out),
                             "--quiet", *extra], stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    return proc, log


def _wait_rows(out, n, proc, timeout_s=180.0):
    """Rows of the finished parts once at least n cases are written (the sweep still running)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        parts = sorted((out / "parts").glob("part-*.parquet")) if (out / "parts").is_dir() else []
        if len(parts) >= n:
            return [r for p in parts for r in pq.read_table(p).to_pylist()]
        assert proc.poll() is None, "the sweep ended before it could be interrupted"
        time.sleep(0.02)
    raise AssertionError(f"no {n} finished case(s) within {timeout_s} s")


def _all_part_rows(out):
    return [r for p in sorted((out / "parts").glob("part-*.parquet")) for r in pq.read_table(p).to_pylist()]


def test_killed_worker_loses_no_case_and_duplicates_none(tmp_path, reference):
    sp, ref = reference["long"]
    out = tmp_path / "kill"
    proc, log = _start(write_spec(tmp_path, LONG), out, "--workers", "2", "--chunk", "1")
    try:
        first = _wait_rows(out, 1, proc)
        pid = int(first[0]["worker"].rsplit(":", 1)[1])
        children = {c.pid for c in psutil.Process(proc.pid).children(recursive=True)}
        assert pid in children and pid != proc.pid  # a worker of this sweep, nothing else
        os.kill(pid, signal.SIGKILL)
        rc = proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        log.close()
    text = (tmp_path / "kill.log").read_text()
    assert rc == 0, text
    assert "a worker died" in text
    keys = [r["case"] for r in _all_part_rows(out)]
    assert len(keys) == len(set(keys)) == 24  # every case written exactly once, none lost
    assert outputs_by_case(out, sp) == ref  # and the same figures as the serial run
    assert json.loads((out / "summary.json").read_text())["run"]["worker_deaths"] == 1


def test_sigint_then_resume_equals_an_uninterrupted_run(tmp_path, reference):
    sp, ref = reference["long"]
    path = write_spec(tmp_path, LONG)
    out = tmp_path / "int"
    proc, log = _start(path, out, "--workers", "1", "--chunk", "1")
    try:
        _wait_rows(out, 2, proc)
        os.kill(proc.pid, signal.SIGINT)
        rc = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        log.close()
    text = (tmp_path / "int.log").read_text()
    assert rc == 130, text
    assert "--resume" in text
    done = read_rows(out)
    assert 2 <= len(done) < 24 and all(r["status"] == "ok" for r in done)
    assert main(["sweep", str(path), "--out", str(out), "--resume", "--workers", "2", "--quiet"]) == 0
    run = json.loads((out / "summary.json").read_text())["run"]
    assert run["ran"] == 24 - len(done) and run["skipped_done"] == len(done)
    keys = [r["case"] for r in _all_part_rows(out)]
    assert len(keys) == len(set(keys)) == 24
    assert outputs_by_case(out, sp) == ref


def test_dask_worker_killed_mid_sweep_loses_and_duplicates_nothing(tmp_path, reference):
    """SIGKILL to a Dask worker process: the scheduler reruns its task elsewhere; every case once, same figures."""
    from intarder_ros.sweep.cluster import LoopbackCluster

    sp, ref = reference["long"]
    out = tmp_path / "dkill"
    with LoopbackCluster(n_workers=2) as cluster:
        before = set(cluster.worker_pids())
        proc, log = _start(write_spec(tmp_path, LONG), out, "--cluster", cluster.address, "--chunk", "1")
        try:
            first = _wait_rows(out, 1, proc)
            pid = int(first[0]["worker"].rsplit(":", 1)[1])
            assert pid in before  # one of this cluster's worker processes
            os.kill(pid, signal.SIGKILL)
            rc = proc.wait(timeout=300)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=30)
            log.close()
        assert pid not in cluster.worker_pids()  # it died (its nanny started a new one)
    assert rc == 0, (tmp_path / "dkill.log").read_text()
    keys = [r["case"] for r in _all_part_rows(out)]
    assert len(keys) == len(set(keys)) == 24
    assert outputs_by_case(out, sp) == ref
