"""Test-wide settings: DDS stays on loopback, each run has its own domain."""
import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str((os.getpid() % 90) + 10))
os.environ.setdefault("MPLBACKEND", "Agg")

# Tests that judge wall-clock timing (real-time graph runs, bus cycle times, stop within a second)
# carry the mark `wallclock` (pytestmark or @pytest.mark.wallclock, setup.cfg): `bash scripts/test`
# runs them alone, one at a time, after the rest has run on every core (pytest-xdist).
