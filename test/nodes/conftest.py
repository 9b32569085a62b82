"""Graph runs that several test files read: each runs once per suite, for both xdist workers
(test/conftest.RunOnce)."""
import pytest

from intarder_ros.nodes.graph import GraphOptions, run_graph

from .rosutil import MOUNTAIN_S, domain


class MountainRuns:
    """mountain_sine cut to MOUNTAIN_S in sim time, by label: 'separate_1', 'separate_2' (one process per
    node), 'composed_1', 'composed_2'; run on first use, then (exit code, output folder) for the session.
    Only separate_1 writes the plots (test_graph looks at them; `--no-plots` for the others)."""

    def __init__(self, run_once):
        self.run_once = run_once

    def get(self, label: str):
        mode, _, n = label.partition("_")
        assert mode in ("separate", "composed") and n in ("1", "2"), label

        def make(out):
            return run_graph("mountain_sine", out, GraphOptions(sim_time=True, duration_s=MOUNTAIN_S, quiet=True,
                                                                domain_id=domain(), compose=mode == "composed",
                                                                plots=label == "separate_1"))

        out, code = self.run_once(f"mountain_{label}", make)
        return code, out


@pytest.fixture(scope="session")
def mountain_runs(run_once):
    return MountainRuns(run_once)
