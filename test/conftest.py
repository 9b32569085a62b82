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
# runs them alone, one at a time, after the rest has run on every core (pytest-xdist).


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


# Two composed sim-time graph runs recorded in bags, side by side (different ROS domains), once for the
# suite: test_validate replays models from both, test_graph counts every message of the step run.
# retarder_step_1500rpm_100pct (the thesis Fig. 3.7 bench step) and mountain_sine cut to 30 s (lever
# braking from 10 s downhill: retarder at low speed, coolant heating, driver and gears).
# step_process: the step run again with the recorder in a process of its own (--bag-process; the others
# record composed, in the container): test_graph compares the two bags message by message.
GRAPH_BAG_RUNS = {"step": ("retarder_step_1500rpm_100pct", 10.0, False), "mountain": ("mountain_sine", 30.0, False),
                  "step_process": ("retarder_step_1500rpm_100pct", 10.0, True)}


def _record_graph_bags(root) -> dict:
    import threading

    from intarder_ros.graph.plan import GraphOptions
    from intarder_ros.graph.processes import free_domain
    from intarder_ros.graph.supervisor import run_graph

    root.mkdir()
    domains = [free_domain()]  # free: not used by another process on this host (another test's graph)
    while len(domains) < len(GRAPH_BAG_RUNS):
        if (d := free_domain()) not in domains:
            domains.append(d)
    codes = {}

    def record(key, domain):
        scenario, duration, bag_process = GRAPH_BAG_RUNS[key]
        codes[key] = run_graph(scenario, root / key, GraphOptions(plots=False, sim_time=True, bag=str(root / key / "bag"),
            duration_s=duration, domain_id=domain, quiet=True, compose=True, bag_process=bag_process))  # composed, the CLI's default

    threads = [threading.Thread(target=record, args=(k, d)) for k, d in zip(GRAPH_BAG_RUNS, domains)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return codes


@pytest.fixture(scope="session")
def graph_bags(run_once):
    """{"step": bag folder, "mountain": bag folder, "step_process": bag folder} of the recorded runs (each run's outputs beside
    its bag: summary.json, logs/). The step run passes its checks (exit 0); mountain_sine's need the
    whole 400 s (exit 1)."""
    root, codes = run_once("validate_runs", _record_graph_bags)
    for key in ("step", "step_process"):
        assert codes[key] == 0, f"graph run {key} ended with code {codes[key]}; logs in {root / key / 'logs'}"
    assert codes["mountain"] in (0, 1), f"graph run mountain ended with {codes['mountain']}; logs in {root / 'mountain'}"
    for key in GRAPH_BAG_RUNS:
        assert (root / key / "bag" / "metadata.yaml").exists()
    return {k: root / k / "bag" for k in GRAPH_BAG_RUNS}


@pytest.fixture(scope="module")
def ros_context():
    """An rclpy context of its own for the module's nodes (test/runtime, test/nodes, test/fmi)."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    ctx.try_shutdown()
