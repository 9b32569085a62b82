"""Test-wide settings: DDS stays on loopback, each run has its own domain."""
import os
import signal

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str((os.getpid() % 90) + 10))
os.environ.setdefault("MPLBACKEND", "Agg")

# A suite started in the background of a non-interactive shell (`bash scripts/test &`, some CI
# runners) inherits SIGINT ignored, and so would every process the tests start: the tests that
# press Ctrl-C on a command would see it ignored. Ctrl-C is restored to Python's default here.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# Tests that judge wall-clock timing (real-time graph runs, bus cycle times, stop within a second)
# carry the mark `wallclock` (pytestmark or @pytest.mark.wallclock, setup.cfg): `bash scripts/test`
# runs them alone, one at a time, after the rest has run on every core (pytest-xdist).
