"""`intarder sweep` under a user's hands (issue 23, items 1-17 as numbered there): runs that must
work, and bad input that must be one line naming the file and line, the key or the address,
exit 2, with nothing written or changed."""
import copy
import hashlib
import json
import os
import re
import socket
from pathlib import Path

import pytest
from sweep_helpers import LONG, interrupt_after_rows, outputs_by_case, write_spec

from intarder_ros.cli import main
from intarder_ros.sweep.store import read_rows

ROOT = Path(__file__).resolve().parents[2]
TINY = {"name": "tiny", "base": "mountain_sine", "overrides": {"duration_s": 3.0},
        "axes": {"vehicle.mass_kg": [30000, 40000]}, "outputs": ["max_speed_kmh"]}


def sweep(capsys, *argv):
    code = main(["sweep", *map(str, argv)])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def one_line_error(err: str) -> str:
    err = err.strip()
    assert err.startswith("intarder: error: ") and "\n" not in err and "Traceback" not in err, err
    return err


def snapshot(folder: Path):
    """Every file and folder below `folder` with its content's hash (None: it does not exist)."""
    if not folder.exists():
        return None
    return {str(p.relative_to(folder)): (hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir")
            for p in sorted(folder.rglob("*"))}


def with_(doc=TINY, **changes):
    d = copy.deepcopy(doc)
    d.update(changes)
    return d


# --- 1, 2: text and boolean axes, outputs empty everywhere, an unfinished table: the run works ------------------

def test_1_text_and_boolean_axes_plot_and_report(tmp_path, capsys):
    two = with_(axes={"commands[0].controller": ["nonlinear", "linear"], "vehicle.mass_kg": [30000, 40000]},
                outputs=["max_speed_kmh", "cutback_first_s"])
    one = with_(axes={"brakes.bremsomatic_engine_brake": [False, True]})
    for name, doc, plots in (("text", two, ["map_max_speed_kmh.png", "map_cutback_first_s.png"]),
                             ("bool", one, ["lines.png"])):
        out = tmp_path / name
        code, text, err = sweep(capsys, write_spec(tmp_path, doc, f"{name}.yaml"), "--out", out, "--workers", "0",
                                "--quiet")
        assert code == 0, err
        assert (out / "summary.json").is_file() and all((out / p).stat().st_size > 10_000 for p in plots), text
        for p in plots:
            (out / p).unlink()
        code, text, err = sweep(capsys, "report", out)
        assert code == 0 and all((out / p).is_file() for p in plots), err
    rows = read_rows(tmp_path / "bool")
    assert sorted(r["brakes.bremsomatic_engine_brake"] for r in rows) == ["false", "true"]


def test_2_an_output_empty_everywhere_and_an_unfinished_sweep_report(tmp_path, capsys):
    doc = with_(axes={"vehicle.mass_kg": [30000, 40000], "params.fan_on_degC": [85, 95]},
                outputs=["max_speed_kmh", "cutback_first_s"])  # no cutback in 3 s
    out = tmp_path / "o"
    code, text, err = sweep(capsys, write_spec(tmp_path, doc), "--out", out, "--workers", "0", "--quiet")
    assert code == 0, err
    assert "cutback_first_s: no value in any of the 4 ok case(s)" in text
    assert (out / "map_cutback_first_s.png").is_file()
    os.unlink(sorted((out / "parts").glob("part-*.parquet"))[0])  # as if the sweep had stopped after 3 cases
    code, text, err = sweep(capsys, "report", out)
    assert code == 0, err
    assert "tiny: 3 of 4 case(s) in the table, 3 ok, 0 failed" in text, text


# --- 3, 4: bad --out and --cluster values: one line, exit 2, nothing written or changed ---------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _deny_writes(monkeypatch, folder: Path):
    """A folder this user cannot write in: chmod for a user; as root (who writes anyway) os.access says no."""
    if os.geteuid() != 0:
        folder.chmod(0o555)
        return
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if Path(p).resolve() == folder.resolve()
                        and mode & os.W_OK else real(p, mode, **kw))


def _finished_sweep(tmp_path, capsys):
    spec = write_spec(tmp_path, TINY)
    out = tmp_path / "done"
    assert sweep(capsys, spec, "--out", out, "--workers", "0", "--quiet")[0] == 0
    return spec, out


BAD = {  # id: (how to make it: (tmp_path, capsys, monkeypatch) -> (argv, folder that must not change), words)
    "out_is_a_file": (lambda t, c, m: (["--out", _touch(t / "f")], t / "f"), ["--out", "is a file"]),
    "out_below_a_file": (lambda t, c, m: (["--out", _touch(t / "f") / "sub"], t / "f"), ["--out", "is a file"]),
    "out_in_proc": (lambda t, c, m: (["--out", "/proc/intarder_sweep"], None), ["/proc/intarder_sweep"]),
    "out_proc_itself": (lambda t, c, m: (["--out", "/proc"], None), ["--out /proc", "cannot write"]),
    "out_read_only": (lambda t, c, m: _read_only(t, m), ["--out", "cannot write in"]),
    "resume_read_only": (lambda t, c, m: _resume_read_only(t, c, m), ["--out", "cannot write in"]),
    "cluster_dashboard": (lambda t, c, m: (["--cluster", "http://127.0.0.1:8787/status"], None),
                          ["http://127.0.0.1:8787/status", "HTTP", "tcp://HOST:PORT"]),
    "cluster_no_port": (lambda t, c, m: (["--cluster", "tcp://127.0.0.1"], None), ["tcp://127.0.0.1:", "no port"]),
    "cluster_port_range": (lambda t, c, m: (["--cluster", "tcp://127.0.0.1:99999"], None), ["99999", "range"]),
    "cluster_no_host": (lambda t, c, m: (["--cluster", "tcp://:8786"], None), ["tcp://:8786", "no host"]),
    "cluster_bad_port": (lambda t, c, m: (["--cluster", "127.0.0.1:abc"], None), ["127.0.0.1:abc"]),
    "cluster_scheme": (lambda t, c, m: (["--cluster", "udp://127.0.0.1:8786"], None), ["'udp'", "tcp, tls"]),
    "cluster_path": (lambda t, c, m: (["--cluster", "tcp://127.0.0.1:8786/x"], None), ["no path"]),
    "cluster_nothing_there": (lambda t, c, m: (["--cluster", f"tcp://127.0.0.1:{_free_port()}"], None),
                              ["cannot connect", "dask scheduler"]),
}


def _touch(p: Path) -> Path:
    p.write_text("a file of the user's\n")
    return p


def _read_only(t, m):
    folder = t / "ro"
    folder.mkdir()
    _touch(folder / "notes.txt")
    _deny_writes(m, folder)
    return ["--out", folder], folder


def _resume_read_only(t, c, m):
    spec, out = _finished_sweep(t, c)
    (out / "parts" / sorted(os.listdir(out / "parts"))[0]).unlink()  # one case left to run
    _deny_writes(m, out)
    return ["--out", out, "--resume"], out


@pytest.mark.parametrize("name", sorted(BAD))
def test_3_4_bad_out_and_cluster_are_one_line_and_change_nothing(name, tmp_path, capsys, monkeypatch):
    make, words = BAD[name]
    argv, keep = make(tmp_path, capsys, monkeypatch)
    spec = write_spec(tmp_path, TINY, "bad_arg.yaml")
    if "--out" not in argv:
        argv += ["--out", tmp_path / "new"]
    before = snapshot(keep) if keep else None
    code, _, err = sweep(capsys, spec, *argv, *([] if "--cluster" in argv else ["--workers", "0"]), "--quiet")
    err = one_line_error(err)
    assert code == 2
    for w in words:
        assert w in err, (w, err)
    assert not (tmp_path / "new").exists()
    if keep:
        assert snapshot(keep) == before


def test_3_report_on_a_read_only_folder(tmp_path, capsys, monkeypatch):
    _, out = _finished_sweep(tmp_path, capsys)
    before = snapshot(out)
    _deny_writes(monkeypatch, out)
    code, _, err = sweep(capsys, "report", out)
    assert code == 2 and "sweep report" in one_line_error(err) and str(out) in err
    assert snapshot(out) == before


# --- 6, 7: --out as `intarder sim` treats it; nothing written before the cluster is checked ----------------------

def test_6_a_sim_folder_is_set_aside_not_mixed_in(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sim", "bench_descent_60s", "--out", str(out), "--quiet"]) == 0
    (out / "results.csv").write_text("the user's own table\n")
    capsys.readouterr()
    code, _, err = sweep(capsys, write_spec(tmp_path, TINY), "--out", out, "--workers", "0", "--quiet")
    assert code == 0 and "moved to" in err, err
    prev = out / "previous_run"
    assert json.loads((prev / "summary.json").read_text())["scenario"] == "bench_descent_60s"
    assert (prev / "results.csv").read_text() == "the user's own table\n"
    assert all((prev / f).is_file() for f in ("signals.csv", "overview.png", "retarder.png", "MOVED_ASIDE.txt"))
    assert not any((out / f).exists() for f in ("signals.csv", "overview.png", "retarder.png"))
    assert json.loads((out / "summary.json").read_text())["sweep"] == "tiny"
    assert len(read_rows(out)) == 2


def test_7_a_cluster_without_workers_changes_nothing_and_the_corrected_command_runs(tmp_path, capsys):
    from intarder_ros.sweep.cluster import LoopbackCluster

    spec = write_spec(tmp_path, TINY)
    out = tmp_path / "o"
    out.mkdir()
    _touch(out / "notes.txt")
    before = snapshot(out)
    with LoopbackCluster(n_workers=0) as cluster:
        assert cluster.address.startswith("tcp://127.0.0.1:")
        code, _, err = sweep(capsys, spec, "--out", out, "--cluster", cluster.address, "--quiet")
    assert code == 2 and "no workers" in one_line_error(err)
    assert snapshot(out) == before
    code, _, err = sweep(capsys, spec, "--out", out, "--workers", "0", "--quiet")  # no --resume needed
    assert code == 0, err


# --- 9, 10: zip points are rows; keys a design does not read are refused; the doc's example is valid -------------

def test_9_a_zip_column_may_repeat_a_value(tmp_path, capsys):
    doc = with_(design="zip", axes={"vehicle.mass_kg": [30000, 30000, 50000], "params.fan_on_degC": [85, 95, 85]})
    out = tmp_path / "z"
    code, _, err = sweep(capsys, write_spec(tmp_path, doc), "--out", out, "--workers", "0", "--quiet")
    assert code == 0, err
    assert sorted((r["vehicle.mass_kg"], r["params.fan_on_degC"]) for r in read_rows(out)) == [
        (30000.0, 85.0), (30000.0, 95.0), (50000.0, 85.0)]
    same = with_(design="zip", axes={"vehicle.mass_kg": [30000, 30000], "params.fan_on_degC": [85, 85]})
    code, _, err = sweep(capsys, write_spec(tmp_path, same, "same.yaml"), "--out", tmp_path / "s", "--quiet")
    assert code == 2 and "same case" in one_line_error(err) and not (tmp_path / "s").exists()


def doc_examples() -> list[str]:
    text = (ROOT / "doc" / "sweeps.md").read_text()
    return [b for b in re.findall(r"```yaml\n(.*?)```", text, re.S) if "\nbase:" in "\n" + b]


def test_10_the_docs_example_specs_are_valid_as_they_stand(tmp_path):
    from intarder_ros.sweep import spec

    examples = doc_examples()
    assert len(examples) >= 2
    for i, text in enumerate(examples):
        path = tmp_path / f"example{i}.yaml"
        path.write_text(text)
        spec.load(path)  # raises SweepError if the doc's own example is refused


@pytest.mark.parametrize("key, value, design", [("samples", 8, "grid"), ("seed", 3, "grid"), ("levels", 4, "grid"),
                                                ("second_order", True, "grid"), ("fill_missing", {}, "grid"),
                                                ("levels", 4, "lhs"), ("second_order", False, "morris"),
                                                ("fill_missing", {"max_speed_kmh": 60.0}, "lhs")])
def test_10_a_key_the_design_does_not_read_is_refused(key, value, design, tmp_path, capsys):
    doc = with_(design=design, **{key: value})
    if design != "grid":
        doc.update(samples=4, axes={"vehicle.mass_kg": {"min": 30000, "max": 40000},
                                    "params.fan_on_degC": {"min": 85, "max": 95}})
    path = write_spec(tmp_path, doc)
    line = next(i for i, ln in enumerate(path.read_text().splitlines(), 1) if ln.startswith(f"{key}:"))
    code, _, err = sweep(capsys, path, "--out", tmp_path / "o", "--quiet")
    err = one_line_error(err)
    assert code == 2 and f"{path}: line {line}: {key}: only for design" in err and f"not {design}" in err, err
    assert not (tmp_path / "o").exists()


# --- 11: Ctrl-C on Dask does what the doc says ----------------------------------------------------------------

def test_11_ctrl_c_on_dask_keeps_what_finished_and_resume_completes(tmp_path, reference, dask_cluster):
    text = " ".join((ROOT / "doc" / "sweeps.md").read_text().split())
    assert "on Dask the client cancels the chunks in flight at once" in text
    sp, ref = reference["long"]
    path = write_spec(tmp_path, LONG)
    out = tmp_path / "int"
    rc, said = interrupt_after_rows(path, out, 2, "--cluster", dask_cluster.address, "--chunk", "1")
    assert rc == 130 and "--resume" in said and "Traceback" not in said, said
    done = read_rows(out)
    assert 2 <= len(done) < 24 and all(r["status"] == "ok" for r in done)
    assert main(["sweep", str(path), "--out", str(out), "--resume", "--cluster", dask_cluster.address,
                 "--quiet"]) == 0
    assert outputs_by_case(out, sp) == ref


# --- 12: messages name the file and the line ------------------------------------------------------------------

def test_12_a_yaml_syntax_error_is_one_line_with_the_file_and_line(tmp_path, capsys):
    path = tmp_path / "broken.yaml"
    path.write_text("base: mountain_sine\naxes:\n  vehicle.mass_kg: [30000, 50000\noutputs: [max_speed_kmh]\n")
    code, _, err = sweep(capsys, path, "--out", tmp_path / "o", "--quiet")
    err = one_line_error(err)
    assert code == 2 and "broken.yaml: line 4, column 8" in err and "(from line 3)" in err, err
    assert "<unicode string>" not in err and not (tmp_path / "o").exists()


MUTATIONS = (("params.fan_on_degC: [85, 90, 95]", "params.fan_switch_on_temperature_degC: [85, 90, 95]"),
             ("params.fan_on_degC: [85, 90, 95]", "params.fan_on_degC: [85, 90, 200]"),
             ("vehicle.mass_kg: [20000, 40000, 60000]", "vehicle.mass_kg: [20000, 40000, 500000]"),
             ("design: grid ", "samples: 16\ndesign: grid "),
             ("[20000, 40000, 60000]", "[20000, 40000, 60000"))


def test_12_the_docs_error_messages_are_what_its_example_gives(tmp_path, capsys, monkeypatch):
    """doc/sweeps.md shows the errors of its first example changed five ways: they are the real ones."""
    monkeypatch.chdir(tmp_path)
    doc = (ROOT / "doc" / "sweeps.md").read_text()
    shown = [ln for ln in doc.splitlines() if ln.startswith("intarder: error: my_sweep.yaml")]
    example = doc_examples()[0]
    got = []
    for old, new in MUTATIONS:
        assert old in example
        Path("my_sweep.yaml").write_text(example.replace(old, new))
        code, _, err = sweep(capsys, "my_sweep.yaml", "--out", tmp_path / "o", "--quiet")
        assert code == 2
        got.append(one_line_error(err))
    assert got == shown


# --- 14-17: what the user reads ------------------------------------------------------------------------------

def test_14_the_start_line_stands_apart_from_the_progress_bar(tmp_path, capsys):
    from intarder_ros.sweep import execute, spec

    execute.run_sweep(spec.parse(copy.deepcopy(TINY)), tmp_path / "p", workers=0, progress=True)
    err = capsys.readouterr().err
    first = err.splitlines()[0]
    assert first.startswith("intarder sweep tiny: 2 case(s)") and "|" not in first and "\r" not in first, first
    assert "2/2" in err


def test_15_intarder_report_on_a_sweep_folder_points_to_sweep_report(tmp_path, capsys):
    _, out = _finished_sweep(tmp_path, capsys)
    before = snapshot(out)
    code = main(["report", str(out)])
    err = one_line_error(capsys.readouterr().err)
    assert code == 2 and f"intarder sweep report {out}" in err
    assert snapshot(out) == before  # no report.md


def test_16_repeated_design_points_and_a_partial_table_are_counted(tmp_path, capsys):
    doc = with_(design="morris", samples=6, seed=3, axes={"vehicle.mass_kg": {"min": 30000, "max": 50000},
                                                         "params.fan_on_degC": {"min": 85, "max": 95}})
    out = tmp_path / "m"
    code, text, err = sweep(capsys, write_spec(tmp_path, doc), "--out", out, "--workers", "0", "--quiet")
    assert code == 0, err
    n_rows = len(read_rows(out))
    assert n_rows < 18
    assert f"18 case(s) ({18 - n_rows} repeat an earlier point of the morris design and run once), {n_rows} to run" in err
    os.unlink(sorted((out / "parts").glob("part-*.parquet"))[0])
    code, text, _ = sweep(capsys, "report", out)
    assert f"{n_rows - 1} of {n_rows} case(s) in the table, {n_rows - 1} ok" in text


def test_17_overspeed_is_one_summary_line_not_a_python_warning_per_case(tmp_path, capfd):
    doc = {"name": "ov", "base": "descent_55t_lever_c", "overrides": {"duration_s": 70.0},
           "axes": {"brakes.lever_mapping": ["daf", "thesis"]}, "outputs": ["max_speed_kmh", "overspeed_detected"]}
    out = tmp_path / "ov"
    code = main(["sweep", str(write_spec(tmp_path, doc)), "--out", str(out), "--workers", "1", "--quiet"])
    cap = capfd.readouterr()  # the worker process's stderr too
    assert code == 0, cap.err
    assert "Warning" not in cap.err and "warnings.warn" not in cap.err, cap.err
    assert "WARNING: 1 case(s) left the speed envelope" in cap.out and "thesis" in cap.out
    s = json.loads((out / "summary.json").read_text())
    assert s["warned"] == 1 and "above the 100 km/h limit" in s["warnings"][0]["warning"]
    assert [r["warning"] is None for r in read_rows(out)] == [True, False]


def test_17_a_one_axis_summary_names_an_output_empty_everywhere(tmp_path, capsys):
    doc = with_(outputs=["max_speed_kmh", "cutback_first_s"])
    code, text, err = sweep(capsys, write_spec(tmp_path, doc), "--out", tmp_path / "e", "--workers", "0", "--quiet")
    assert code == 0, err
    assert "cutback_first_s: no value in any of the 2 ok case(s)" in text
