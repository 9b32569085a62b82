"""Graph runs that several test files read: each runs once per suite (issue 20: one graph run shared
among the assertions that can read the same run), also under pytest-xdist: the workers share one folder,
and the first to need a run makes it while the others wait on its lock."""
import fcntl
import os

import pytest

from intarder_ros.nodes.graph import GraphOptions, run_graph

from .rosutil import MOUNTAIN_S, domain


class MountainRuns:
    """mountain_sine cut to MOUNTAIN_S in sim time, by label: 'separate_1', 'separate_2' (one process per
    node), 'composed_1', 'composed_2'; run on first use, then (exit code, output folder) for the session.
    Only separate_1 writes the plots (test_graph looks at them; `--no-plots` for the others)."""

    def __init__(self, factory):
        self.runs = {}
        base = factory.getbasetemp()
        self.root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # xdist: beside the workers'

    def get(self, label: str):
        if label not in self.runs:
            mode, _, n = label.partition("_")
            assert mode in ("separate", "composed") and n in ("1", "2"), label
            out, done = self.root / f"mountain_{label}", self.root / f"mountain_{label}.exit"
            with open(self.root / f"mountain_{label}.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)  # another worker making this run: wait for it
                if not done.exists():
                    code = run_graph("mountain_sine", out, GraphOptions(
                        sim_time=True, duration_s=MOUNTAIN_S, quiet=True, domain_id=domain(),
                        compose=mode == "composed", plots=label == "separate_1"))
                    done.write_text(str(code))
            self.runs[label] = (int(done.read_text()), out)
        return self.runs[label]


@pytest.fixture(scope="session")
def mountain_runs(tmp_path_factory):
    return MountainRuns(tmp_path_factory)
