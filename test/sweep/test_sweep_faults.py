"""Nothing lost, nothing twice: a worker killed mid-sweep, and Ctrl-C followed by --resume."""
import json
import os
import signal

import psutil
import pyarrow.parquet as pq
from sweep_helpers import LONG, act_after_rows, interrupt_after_rows, outputs_by_case, worker_pid, write_spec

from intarder_ros.cli import main
from intarder_ros.sweep.store import read_rows


def _all_part_rows(out):
    return [r for p in sorted((out / "parts").glob("part-*.parquet")) for r in pq.read_table(p).to_pylist()]


def test_killed_worker_loses_no_case_and_duplicates_none(tmp_path, reference):
    sp, ref = reference["long"]
    out = tmp_path / "kill"
    def kill_a_worker(proc, rows):
        pid = worker_pid(rows[0])
        children = {c.pid for c in psutil.Process(proc.pid).children(recursive=True)}
        assert pid in children and pid != proc.pid  # a worker of this sweep, nothing else
        os.kill(pid, signal.SIGKILL)

    rc, text = act_after_rows(write_spec(tmp_path, LONG), out, 1, kill_a_worker, "--workers", "2", "--chunk", "1")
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
    rc, text = interrupt_after_rows(path, out, 2, "--workers", "1", "--chunk", "1")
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
        killed = []

        def kill_a_worker(proc, rows):
            killed.append(worker_pid(rows[0]))
            assert killed[0] in before  # one of this cluster's worker processes
            os.kill(killed[0], signal.SIGKILL)

        rc, text = act_after_rows(write_spec(tmp_path, LONG), out, 1, kill_a_worker, "--cluster", cluster.address,
                                  "--chunk", "1")
        pid = killed[0]
        assert pid not in cluster.worker_pids()  # it died (its nanny started a new one)
    assert rc == 0, text
    keys = [r["case"] for r in _all_part_rows(out)]
    assert len(keys) == len(set(keys)) == 24
    assert outputs_by_case(out, sp) == ref
