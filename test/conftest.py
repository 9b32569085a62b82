"""Test-wide settings: DDS stays on loopback, each run has its own domain."""
import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str((os.getpid() % 90) + 10))
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest  # noqa: E402

# Tests that judge wall-clock timing (real-time graph runs, bus cycle times, stop within a second):
# `bash scripts/test` runs them alone, one at a time, after the rest has run on every core
# (pytest-xdist). Whole folders here; files and single tests elsewhere carry the mark (pytestmark).
WALLCLOCK_DIRS = ("live",)


def pytest_collection_modifyitems(config, items):
    root = config.rootpath / "test"
    for item in items:
        rel = item.path.relative_to(root) if item.path.is_relative_to(root) else None
        if rel is not None and rel.parts[0] in WALLCLOCK_DIRS:
            item.add_marker(pytest.mark.wallclock)
