"""The `intarder` entry (issue 23): the package's error types are one line and exit 2; a
closed stdout ends every subcommand quietly (exit 141), in this process and as a real pipe."""
import argparse
import json
import subprocess
import sys

import pytest

from intarder_ros.cli import build_parser, main
from intarder_ros.exit_codes import ExitCode


def leaf_commands(parser=None, prefix=()):
    """Every runnable `intarder` subcommand, as its words: ("sim",), ("bag", "info"), ("bench", "sweep"), ..."""
    parser = parser or build_parser()
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [prefix]
    return [leaf for name, p in subs[0].choices.items() for leaf in leaf_commands(p, prefix + (name,))]


LEAVES = leaf_commands()


def test_the_subcommand_list_is_complete():
    words = {" ".join(w) for w in LEAVES}
    assert {"sim", "params", "scenarios", "sweep", "sweeps", "report", "graph", "bag info", "bag record",
            "validate", "can info", "bench sweep", "bench graph", "frf", "fit"} <= words
    assert set(RUNS) <= words  # every real invocation below names a subcommand that exists


class ClosedStdout:
    """A stdout whose reader has gone (as `| head`): the first write is buffered, as a pipe's is;
    the next write, or the flush, raises EPIPE."""

    def __init__(self):
        self.buffered = ""

    def write(self, text):
        if self.buffered:
            raise BrokenPipeError(32, "Broken pipe")
        self.buffered = text
        return len(text)

    def flush(self):
        if self.buffered:
            raise BrokenPipeError(32, "Broken pipe")

    def isatty(self):
        return False


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """A sim run folder, a sweep folder and a small bag, made once for the real invocations."""
    from intarder_ros.bags.writer import joint_state, record_messages
    from intarder_ros.topics import VEHICLE_JOINTS

    root = tmp_path_factory.mktemp("cli")
    assert main(["sim", "bench_descent_60s", "--out", str(root / "sim"), "--quiet"]) == 0
    spec = root / "spec.yaml"
    spec.write_text("base: mountain_sine\noverrides: {duration_s: 2.0}\naxes: {vehicle.mass_kg: [30000, 40000]}\n"
                    "outputs: [max_speed_kmh]\n")
    assert main(["sweep", str(spec), "--out", str(root / "sweep"), "--workers", "0", "--quiet"]) == 0
    msgs = (("/vehicle/joint_states", "sensor_msgs/msg/JointState", k * 1_000_000,
             joint_state(k * 1_000_000, VEHICLE_JOINTS, [0, 0, 0], [20, 70, 150], [0, 1000, 500])) for k in range(50))
    record_messages(root / "bag", msgs)
    return root


# real invocations (the cheap ones); {root} is the folders fixture; every other subcommand runs --help
RUNS = {
    "sim": ["sim", "bench_descent_60s", "--out", "{root}/sim2", "--quiet"],
    "params": ["params"],
    "scenarios": ["scenarios"],
    "sweeps": ["sweeps"],
    "sweep": ["sweep", "{root}/spec.yaml", "--out", "{root}/sweep2", "--workers", "0", "--quiet"],
    "report": ["report", "{root}/sim"],
    "can info": ["can", "info"],
    "bag info": ["bag", "info", "{root}/bag"],
    "bag export": ["bag", "export", "{root}/bag", "--csv", "{root}/csv"],
    "bag plot": ["bag", "plot", "{root}/bag", "--out", "{root}/plots"],
    "fit": ["fit", "{root}/sim/signals.csv", "--model", "cooling", "--max-iter", "2", "--out", "{root}/fit"],
}


@pytest.mark.parametrize("words", LEAVES, ids=[" ".join(w) for w in LEAVES])
def test_every_subcommand_ends_quietly_when_stdout_is_closed(words, folders, monkeypatch, capsys):
    """`intarder ... | head`: no traceback, nothing on stderr, exit 141; for a run, its files are written."""
    name = " ".join(words)
    argv = [a.format(root=folders) for a in RUNS.get(name, [*words, "--help"])]
    monkeypatch.setattr(sys, "stdout", ClosedStdout())
    code = main(argv)
    monkeypatch.undo()
    err = capsys.readouterr().err
    assert code == ExitCode.STDOUT_CLOSED, (argv, code, err)
    assert "Traceback" not in err and "Broken pipe" not in err and "error" not in err, err
    if name == "sweep":  # the work is done before the summary is printed
        assert (folders / "sweep2" / "summary.json").is_file()


@pytest.mark.parametrize("argv", [["params"], ["sweep", "report", "{root}/sweep"], ["scenarios"]])
def test_a_real_closed_pipe_ends_quietly(argv, folders):
    """The console script with its stdout's reader gone before it writes: nothing at exit either."""
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from intarder_ros.cli import main; sys.exit(main())",
                             *[a.format(root=folders) for a in argv]], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == ExitCode.STDOUT_CLOSED and err == "", err


def test_head_keeps_the_first_lines(folders):
    """`intarder params | head -2`: two lines, then a quiet end (141 as a shell reports SIGPIPE, or 0 when
    the whole output was in the pipe before head closed it)."""
    out = subprocess.run(["bash", "-c", "set -o pipefail; intarder params 2>err.txt | head -2; echo rc=$?"],
                         capture_output=True, text=True, cwd=folders, timeout=120).stdout.splitlines()
    assert len(out) == 3 and out[0].startswith("# NAME") and out[2] in ("rc=0", "rc=141"), out
    assert (folders / "err.txt").read_text() == ""


@pytest.mark.parametrize("make", [
    lambda: __import__("intarder_ros.sim.scenario", fromlist=["x"]).ScenarioError("a.yaml: line 3: duration_s = -1"),
    lambda: __import__("intarder_ros.models.params", fromlist=["x"]).ParameterError("retarder.x = 9: valid 0 .. 1"),
    lambda: __import__("intarder_ros.sweep.spec", fromlist=["x"]).SweepError("s.yaml: line 2: samples: only ..."),
    lambda: __import__("intarder_ros.bags.errors", fromlist=["x"]).BagError("b: not a bag\n(second line)"),
    lambda: __import__("intarder_ros.can.config", fromlist=["x"]).ConfigError("can.yaml: rate_ms = 0"),
], ids=["scenario", "parameter", "sweep", "bag", "can"])
def test_the_package_errors_are_one_line_and_exit_2(make, monkeypatch, capsys):
    """One error path: whatever command raises one of the package's error types, the user sees one line."""
    exc = make()

    def raise_it(args):
        raise exc

    monkeypatch.setattr(sys.modules["intarder_ros.sim.cli"], "cmd_scenarios", raise_it)
    code = main(["scenarios"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("intarder: error: ") and err.count("\n") == 1, err
    assert " ".join(str(exc).split()) in err


def test_other_errors_are_not_hidden(monkeypatch):
    """A bug is a bug: an exception of another type still shows its traceback (exit 1 from Python)."""
    def boom(args):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(sys.modules["intarder_ros.sim.cli"], "cmd_scenarios", boom)
    with pytest.raises(ZeroDivisionError):
        main(["scenarios"])


@pytest.mark.parametrize("flag, plots", [((), True), (("--no-plots",), False)])
def test_graph_no_plots_reaches_the_harness(monkeypatch, tmp_path, flag, plots):
    """`intarder graph --no-plots`: the run's options say so, and the harness gets plots:=false."""
    from intarder_ros.graph import plan as plan_mod
    from intarder_ros.graph import processes, supervisor

    seen = {}

    def fake_run_graph(scenario, out, options):
        seen["options"] = options
        plan = plan_mod.plan_run(scenario, out, options)
        plan.out_dir.mkdir(parents=True, exist_ok=True)  # as run_graph does before it starts anything
        started = []

        class G:  # stands in for GraphRun: records what would be started
            def start(self, name, cmd, **kw):
                started.append((name, cmd))

        processes.start_processes(plan, G(), ())
        seen["harness"] = next(cmd for name, cmd in started if name == "test_harness")
        return 0

    monkeypatch.setattr(supervisor, "run_graph", fake_run_graph)
    assert main(["graph", "mountain_sine", "--out", str(tmp_path / "o"), "--duration", "1", *flag]) == 0
    assert seen["options"].plots is plots
    assert f"plots:={'true' if plots else 'false'}" in seen["harness"]


@pytest.mark.parametrize("cutback, words", [(19.200000000000003, "first cutback at 19.2 s"),
                                            (None, "no temperature cutback")])
def test_graph_result_line_rounds_the_cutback_and_says_when_there_is_none(tmp_path, monkeypatch, capsys,
                                                                          cutback, words):
    """`intarder graph` printed `cutback at 19.200000000000003 s`, and `cutback at None s` without one."""
    from intarder_ros.graph import supervisor

    def fake_run_graph(scenario, out, options):
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps({
            "scenario": scenario, "engine": "node graph, sim time", "sim_time_s": 1.0, "wall_time_s": 0.5,
            "realtime_factor": 2.0, "max_speed_kmh": 60.04, "max_retarder_outlet_temp_degC": 110.04,
            "cutback_first_s": cutback}))
        return 0

    monkeypatch.setattr(supervisor, "run_graph", fake_run_graph)
    assert main(["graph", "mountain_sine", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert words in out and "None" not in out and "0000" not in out, out
