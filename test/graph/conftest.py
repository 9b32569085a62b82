"""Graph runs that several test files read: each runs once per suite, for both xdist workers
(test/conftest.RunOnce)."""
import pytest
from helpers.flood import flooded_run
from helpers.rosutil import MOUNTAIN_S, domain

from intarder_ros.graph.plan import GraphOptions
from intarder_ros.graph.supervisor import run_graph


class MountainRuns:
    """mountain_sine cut to MOUNTAIN_S in sim time, run on first use and kept for the session:
    - get(label), label 'separate_1' (one process per node) or 'composed_1': a clean run, (exit code,
      output folder); only separate_1 writes the plots (test_graph looks at them; `--no-plots` for the rest);
    - flooded(mode), mode 'separate' or 'composed': the same run under a 10 kHz garbage flood with a core
      busy (flood.py), (exit code, output folder, messages sent). test_faults compares it with the clean
      run; test_graph and test_compose read it as their second run (reproducible, and under load): one
      graph run fewer each than a clean second run and a flooded third."""

    def __init__(self, run_once):
        self.run_once = run_once

    def get(self, label: str):
        mode, _, n = label.partition("_")
        assert mode in ("separate", "composed") and n == "1", label

        def make(out):
            return run_graph("mountain_sine", out, GraphOptions(sim_time=True, duration_s=MOUNTAIN_S, quiet=True,
                                                                domain_id=domain(), compose=mode == "composed",
                                                                plots=label == "separate_1"))

        out, code = self.run_once(f"mountain_{label}", make)
        return code, out

    def flooded(self, mode: str):
        assert mode in ("separate", "composed"), mode

        def make(out):
            return flooded_run(out, mode == "composed", MOUNTAIN_S, domain())

        out, (code, sent) = self.run_once(f"mountain_{mode}_flooded", make)
        return code, out, sent


@pytest.fixture(scope="session")
def mountain_runs(run_once):
    return MountainRuns(run_once)
