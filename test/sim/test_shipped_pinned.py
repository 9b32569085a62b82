"""The shipped scenarios' summary figures stay exactly what they were before
the engine brake, lever blending and overspeed checks were added (issue 13).

`data/shipped_summaries.json` was recorded from main before any of that code
existed; every key it holds must still come out identical to the last digit
(new keys may be added to a summary; wall time and real-time factor vary).
A key renamed since (scenario.RENAMED_KEYS: every energy names where it is
measured, issue 22) is compared under its new name.
"""
import json
from pathlib import Path

import pytest

from intarder_ros.sim import engine, scenario

PINNED = json.loads((Path(__file__).parent / "data" / "shipped_summaries.json").read_text())


@pytest.mark.parametrize("name", sorted(PINNED))
def test_shipped_scenario_summary_unchanged(name):
    res = engine.run(scenario.load(name), progress=False)
    pinned = {scenario.RENAMED_KEYS.get(k, k): v for k, v in PINNED[name].items()}
    assert set(pinned) <= set(res.summary), set(pinned) - set(res.summary)
    changed = {k: (v, res.summary.get(k)) for k, v in pinned.items() if res.summary.get(k) != v}
    assert not changed, changed
