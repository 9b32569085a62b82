"""Ctrl-C at any moment of an `intarder` command: one line "interrupted", exit code 130, never a traceback.

The child runs `intarder` as the console script does (main() with sys.argv) and announces
itself when main() starts building the parser, i.e. before the command modules are imported;
what comes before that (the interpreter's start-up, the console script's own import line) is
not ours. SIGINT then comes at several delays: during the imports, parsing and the run.
"""
import os
import signal
import subprocess
import sys
import time

import pytest

from intarder_ros.exit_codes import ExitCode

CHILD = """
import sys
from intarder_ros import cli
build = cli.build_parser
def announced():
    print("ready", flush=True)
    return build()
cli.build_parser = announced
sys.argv = ["intarder"] + sys.argv[1:]
sys.exit(cli.main())
"""

# the same, then a Ctrl-C of its own while the finished program exits
CHILD_AFTER = """
import os, signal, sys, time
from intarder_ros import cli
sys.argv = ["intarder"] + sys.argv[1:]
print("ready", flush=True)
code = cli.main()
os.kill(os.getpid(), signal.SIGINT)
time.sleep(5)
sys.exit(code)
"""


def _interrupt(argv, delay_s, cwd, child=CHILD):
    proc = subprocess.Popen([sys.executable, "-c", child, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            cwd=cwd, env=dict(os.environ, MPLBACKEND="Agg"))
    assert proc.stdout.readline() == b"ready\n"
    if delay_s is not None:  # None: the child signals itself
        time.sleep(delay_s)
        proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    return proc.returncode, err.decode(errors="replace")


@pytest.mark.parametrize("argv, delays", [
    (["sim", "mountain_sine", "--out", "run", "--quiet"], (0.0, 0.002, 0.01, 0.03, 0.1, 0.3, 0.6, 1.0)),
    (["params"], (0.0, 0.01, 0.05, 0.2)),
    (["bag", "info", "no_such_bag"], (0.0, 0.01, 0.05, 0.2)),
], ids=["sim", "params", "bag_info"])
def test_early_ctrl_c_is_one_line_and_exit_130(tmp_path, argv, delays):
    codes = []
    for d in delays:
        code, err = _interrupt(argv, d, tmp_path)
        assert "Traceback" not in err and "KeyboardInterrupt" not in err, f"SIGINT after {d} s:\n{err}"
        if code == ExitCode.INTERRUPTED:
            assert err.strip().splitlines()[-1] == "interrupted", err
        else:  # the command had finished (or refused its input) before the signal came
            assert code in (0, 2), f"SIGINT after {d} s: exit {code}\n{err}"
        codes.append(code)
    assert ExitCode.INTERRUPTED in codes  # the signal did land inside the command at least once


def test_ctrl_c_after_the_command_ends_exits_quietly(tmp_path):
    """A Ctrl-C while the finished program exits: exit 130 at once, no traceback from the shutdown."""
    code, err = _interrupt(["scenarios"], None, tmp_path, child=CHILD_AFTER)
    assert "Traceback" not in err and code == ExitCode.INTERRUPTED, err


def test_ctrl_c_inside_a_compiler_callback_comes_again_outside_it(monkeypatch):
    """numba loading a kernel calls back into Python from llvmlite; ctypes prints and drops an
    exception raised there (a traceback, and the Ctrl-C lost). The handler sends it again later."""
    from types import SimpleNamespace

    from intarder_ros import cli

    sent = []

    class Timer:  # records the re-delivery instead of waiting for it
        def __init__(self, delay, fn, args):
            sent.append((delay, fn, args))

        def start(self):
            pass

    monkeypatch.setattr("threading.Timer", Timer)
    monkeypatch.setattr(cli.signal, "signal", lambda *a: None)  # leave the test process's handler alone
    code = lambda name: SimpleNamespace(co_filename=name)  # noqa: E731
    main_frame = SimpleNamespace(f_code=code("intarder_ros/sim/engine.py"), f_back=None)
    callback = SimpleNamespace(f_code=code("site-packages/llvmlite/binding/executionengine.py"), f_back=main_frame)
    cli._interrupt_once(signal.SIGINT, callback)  # inside the callback: no exception, sent again
    assert sent == [(cli.REDELIVER_S, os.kill, (os.getpid(), signal.SIGINT))]
    with pytest.raises(KeyboardInterrupt):  # outside it: the KeyboardInterrupt, as before
        cli._interrupt_once(signal.SIGINT, main_frame)
    assert len(sent) == 1
