"""Same inputs, same outputs: serial, 2 local workers and Dask give identical tables; resume; failures."""
import copy
import json
import os
import re
from pathlib import Path

from sweep_helpers import SMALL, outputs_by_case, write_spec

from intarder_ros.cli import main
from intarder_ros.sim import engine
from intarder_ros.sweep import cases, evaluate, execute, spec
from intarder_ros.sweep.cluster import QUIET_DASK
from intarder_ros.sweep.store import read_rows


def test_a_case_is_the_engine_run(reference):
    """The sweep's outputs are exactly `intarder sim`'s summary figures of the resolved case."""
    sp, ref = reference["small"]
    case = cases.build_cases(sp)[4]
    s = engine.run(case.scenario, params=case.params, progress=False).summary
    got = ref[case.key]
    assert got[:2] == (case.inputs["vehicle.mass_kg"], case.inputs["ambient.temperature_degC"])
    assert got[2:] == tuple(float(s[o]) for o in sp.outputs)
    assert len(set(ref.values())) == len(ref) == 6  # the axes change the outputs


def test_two_local_workers_equal_serial(tmp_path, reference):
    sp, ref = reference["small"]
    out = tmp_path / "local"
    fig = execute.run_sweep(sp, out, workers=2, progress=False)
    assert fig["executor"] == "local" and fig["ok"] == 6 and fig["failed"] == 0
    assert outputs_by_case(out, sp) == ref  # bit-identical
    pids = {int(r["worker"].rsplit(":", 1)[1]) for r in read_rows(out)}
    assert os.getpid() not in pids and 1 <= len(pids) <= 2  # run in the pool's worker processes


def test_dask_equals_serial(tmp_path, reference, dask_cluster):
    sp, ref = reference["small"]
    assert dask_cluster.address.startswith("tcp://127.0.0.1:")
    out = tmp_path / "dask"
    assert main(["sweep", str(write_spec(tmp_path, SMALL)), "--out", str(out), "--cluster", dask_cluster.address,
                 "--quiet"]) == 0
    assert outputs_by_case(out, sp) == ref
    pids = {int(r["worker"].rsplit(":", 1)[1]) for r in read_rows(out)}
    assert pids <= set(dask_cluster.worker_pids()) and pids  # run on the cluster's worker processes
    assert json.loads((out / "summary.json").read_text())["run"]["executor"] == "dask"


def test_resume_skips_what_is_done(tmp_path, capsys, reference):
    sp, ref = reference["small"]
    path = write_spec(tmp_path, SMALL)
    out = tmp_path / "r"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    first = json.loads((out / "summary.json").read_text())["run"]
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0", "--quiet"]) == 2  # no silent overwrite
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0", "--resume", "--quiet"]) == 0
    run = json.loads((out / "summary.json").read_text())["run"]
    assert run == first  # issue 23 item 8: nothing left to run keeps the figures of the run that ran
    assert run["ran"] == 6 and run["wall_s"] > 0 and run["sim_s_per_wall_s"] > 0
    assert "nothing to run" in capsys.readouterr().err
    assert outputs_by_case(out, sp) == ref
    other = copy.deepcopy(SMALL)
    other["axes"]["vehicle.mass_kg"] = [31000]
    assert main(["sweep", str(write_spec(tmp_path, other, "o.yaml")), "--out", str(out), "--resume",
                 "--workers", "0", "--quiet"]) == 2  # a different sweep in the same folder


def test_a_failing_case_is_a_row_and_reruns_on_resume(tmp_path, monkeypatch, capsys, reference):
    sp, ref = reference["small"]
    path = write_spec(tmp_path, SMALL)
    out = tmp_path / "f"
    real_run = engine.run

    def flaky(scenario, params=None, **kw):
        if scenario.mass_kg == 45000.0 and scenario.ambient_degC == 35.0:
            raise FloatingPointError("coolant boiled")
        return real_run(scenario, params=params, **kw)

    monkeypatch.setattr(evaluate.engine, "run", flaky)
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0", "--quiet"]) == 1
    rows = read_rows(out)
    bad = [r for r in rows if r["status"] != "ok"]
    assert len(rows) == 6 and len(bad) == 1
    assert bad[0]["vehicle.mass_kg"] == 45000.0 and "FloatingPointError: coolant boiled" in bad[0]["error"]
    assert bad[0]["max_speed_kmh"] is None
    text = capsys.readouterr().out
    assert "1 failed" in text and "coolant boiled" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed"] == 1 and "coolant boiled" in summary["failures"][0]["error"]
    monkeypatch.setattr(evaluate.engine, "run", real_run)
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0", "--resume", "--quiet"]) == 0
    assert json.loads((out / "summary.json").read_text())["run"]["ran"] == 1
    assert outputs_by_case(out, sp) == ref  # the failed row is superseded: each case once, all ok
    csv_lines = (out / "results.csv").read_text().strip().splitlines()
    assert len(csv_lines) == 1 + 6


def test_smoke_study_runs(tmp_path, capsys):
    out = tmp_path / "smoke"
    assert main(["sweep", "smoke", "--out", str(out), "--workers", "1", "--quiet"]) == 0
    rows = read_rows(out)
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    assert (out / "results.parquet").stat().st_size > 0 and list(out.glob("map_*.png"))
    heavy = max(rows, key=lambda r: r["vehicle.mass_kg"])
    light = min(rows, key=lambda r: r["vehicle.mass_kg"])
    assert heavy["full_torque_first_s"] < light["full_torque_first_s"]  # more mass, earlier cutback
    assert spec.load("smoke").name == "smoke"


def test_the_dask_cluster_stays_on_loopback(dask_cluster):
    """Every socket of the scheduler, nannies and workers (listening or connected) is on 127.0.0.1."""
    import psutil

    procs = []
    for p in dask_cluster.procs:
        top = psutil.Process(p.pid)
        procs += [top, *top.children(recursive=True)]
    socks = [c for pr in procs for c in pr.net_connections("inet")]
    assert any(c.status == psutil.CONN_LISTEN for c in socks)
    for c in socks:
        assert c.laddr.ip == "127.0.0.1", c
        assert not c.raddr or c.raddr.ip == "127.0.0.1", c


def test_the_docs_dask_settings_are_the_clusters():
    """doc/sweeps.md's export line sets exactly what LoopbackCluster gives its scheduler and workers."""
    doc = (Path(__file__).resolve().parents[2] / "doc" / "sweeps.md").read_text()
    block = re.search(r"```bash\nexport (DASK_.*?)```", doc, re.S).group(1).replace("\\\n", " ")
    assert {k: v.strip('"') for k, v in (kv.split("=", 1) for kv in block.split())} == QUIET_DASK


def test_the_cluster_workers_run_with_the_quiet_settings(dask_cluster):
    import dask
    from distributed import Client

    with Client(dask_cluster.address, timeout="30s") as client:
        profile = client.run(dask.config.get, "distributed.worker.profile.enabled")
        tick = client.run(dask.config.get, "distributed.admin.tick.interval")
        trim = client.run(os.environ.get, "MALLOC_TRIM_THRESHOLD_")  # the nanny's 65536 costs 10-19 % a case
    assert len(profile) == 2 and set(profile.values()) == {False} and set(tick.values()) == {"200ms"}, (profile, tick)
    assert list(trim.values()) == [None, None], trim
