"""Test-wide settings: DDS stays on loopback, each run has its own domain."""
import os
import signal

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str((os.getpid() % 90) + 10))
# each pytest-xdist worker a domain of its own: the workers inherit one ROS_DOMAIN_ID, and two bag tests
# that publish on the suite's domain, one on each worker, recorded each other's messages (5,005 for 5,000)
if (_worker := os.environ.get("PYTEST_XDIST_WORKER", "")).startswith("gw"):
    os.environ["ROS_DOMAIN_ID"] = str((int(os.environ["ROS_DOMAIN_ID"]) - 10 + 1 + int(_worker[2:])) % 90 + 10)
os.environ.setdefault("MPLBACKEND", "Agg")

# A suite started in the background of a non-interactive shell (`bash scripts/test &`, some CI
# runners) inherits SIGINT ignored, and so would every process the tests start: the tests that
# press Ctrl-C on a command would see it ignored. Ctrl-C is restored to Python's default here.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# Tests that judge wall-clock timing (real-time graph runs, bus cycle times, stop within a second)
# carry the mark `wallclock` (pytestmark or @pytest.mark.wallclock, setup.cfg): `bash scripts/test`
# runs them after the rest has run on every core (pytest-xdist), on two workers: the heavy ones (a graph
# in real time, about a core each) one at a time, in one xdist group; beside them, on the other worker,
# the ones also marked `light` (the virtual bus's cycle times, one gateway node, a bus server: at most
# about half a core, measured per test), which leave a heavy one the core it needs.
WALLCLOCK_GROUP = "wallclock_heavy"

# Part 1's order. pytest-xdist (worksteal) gives each worker a contiguous half of the list, then an idle
# worker takes half of what the other has left. In file order both workers began with files that mostly
# wait (bag recording in real time, timers, Dask clusters): for 70 s, 1.0-1.3 cores of 2 were busy. So
# the files that keep a core busy (graph runs in sim time, fits, sweeps) open the first half, and the
# files that mostly wait (under 0.75 core, measured per file with resource.getrusage) open the second,
# each beside the other. test_compose comes first: it makes the shared mountain runs the next two need.
CPU_FIRST = ("nodes/test_compose.py", "nodes/test_faults.py", "nodes/test_graph.py", "bags/test_validate.py",
             "sweep/test_sweep_faults.py", "sweep/test_sweep_cli.py", "analysis/test_fit.py",
             "analysis/test_frf_engine.py", "sim/test_cli_interrupt.py")
MOSTLY_WAITING = ("bags/test_bag_ros.py", "nodes/test_timers.py", "nodes/test_intra.py", "nodes/test_rejoin.py",
                  "sweep/test_sweep_run.py", "nodes/test_can_gateway_graph.py", "nodes/test_can_processes.py",
                  "live/test_live_view.py", "nodes/test_harness_real_time.py", "nodes/test_bench_graph.py")


def _side_by_side(items: list) -> list:
    """items reordered by whole files (a file's own order kept): CPU_FIRST, the other files up to half
    the items, MOSTLY_WAITING, the rest."""
    files: dict[str, list] = {}
    for item in items:
        files.setdefault(item.nodeid.split("::")[0].removeprefix("test/"), []).append(item)
    first = [f for f in CPU_FIRST if f in files]
    waiting = [f for f in MOSTLY_WAITING if f in files]
    head = first + [f for f in files if f not in first and f not in waiting]
    out: list = []
    while head and len(out) + len(files[head[0]]) <= len(items) // 2:
        out += files[head.pop(0)]
    for f in waiting + head:
        out += files[f]
    return out


@pytest.hookimpl(trylast=True)  # after -m has deselected: the halves are of what runs
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("wallclock") and not item.get_closest_marker("light"):
            item.add_marker(pytest.mark.xdist_group(WALLCLOCK_GROUP))
    if os.environ.get("PYTEST_XDIST_WORKER"):  # a worker (its own --dist reads "no"); every worker the same
        items[:] = _side_by_side(items)


class RunOnce:
    """A costly run (a graph run, a pair of bag recordings) made once per suite, also under pytest-xdist
    (issue 20: one run shared among the assertions that can read it). A module- or session-scoped
    fixture runs once per worker, and worksteal puts one module's tests on both workers: so the runs
    live beside the workers' folders, and the first worker to need one makes it while the other waits
    on its lock. `run_once(name, make)`: make(folder) returns a JSON value; (folder, value).
    `scripts/test` names one folder for both its parts (INTARDER_TEST_RUNS): a run made in part 1 serves
    part 2's wall-clock tests too."""

    def __init__(self, factory):
        import os
        from pathlib import Path

        shared = os.environ.get("INTARDER_TEST_RUNS")
        base = factory.getbasetemp()
        self.root = Path(shared) if shared else base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
        self.root.mkdir(parents=True, exist_ok=True)

    def __call__(self, name: str, make):
        import fcntl
        import json

        out, done = self.root / name, self.root / f"{name}.result.json"
        with open(self.root / f"{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not done.exists():
                done.write_text(json.dumps(make(out)))
        return out, json.loads(done.read_text())


@pytest.fixture(scope="session")
def run_once(tmp_path_factory):
    return RunOnce(tmp_path_factory)
