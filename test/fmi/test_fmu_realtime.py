"""The fmu_node in real time: the composed graph with the cooling FMU in place of cooling_system runs to
the end, the node paces itself (composed: on the container's cycle) at its mapping's step and shows its doStep cost on
/diagnostics (the figures themselves are `intarder bench fmu`'s, not asserted here)."""
from __future__ import annotations

import pytest
from helpers.rosutil import summary

from intarder_ros.exit_codes import ExitCode
from intarder_ros.graph.bench.runs import realtime_run

pytestmark = pytest.mark.wallclock  # a real-time graph run


def test_the_fmu_node_paces_itself_in_real_time_and_shows_its_step_cost(fmus, tmp_path):
    r = realtime_run(4.0, tmp_path / "rt", compose=True, scenario="bench_descent_60s",
                     fmu={"cooling_system": str(fmus["cooling"])})
    assert r["exit_code"] in (ExitCode.OK, ExitCode.CHECK_FAILED)  # 1: the 60 s scenario's checks, cut at 4 s
    assert summary(tmp_path / "rt")["complete"] is True
    cooling = r["nodes"]["cooling_system"]
    assert cooling["pacing"] == "cycle thread" and cooling["steps"] >= 1  # composed: the container's cycle
    assert all(isinstance(v, float) and v >= 0.0 for v in cooling["fmu_dostep_ms"].values()), cooling["fmu_dostep_ms"]
    assert r["nodes"]["retarder_plant"]["fmu_dostep_ms"] is None  # the native nodes have no FMU
