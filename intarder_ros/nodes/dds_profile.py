"""The Fast DDS participant profile of the package's processes: discovery that does not wait 3 s.

A Fast DDS participant announces itself 5 times, 100 ms apart, when it starts, and then every 3 s. A
participant that starts after a peer's first 0.5 s missed those announcements, and the peer is unknown
to it until the next: a probe matched a node 0.5-1.0 s after starting it, or 3.6 s when the node came
up late (measured here, 3 runs of each of 5 node and topic pairs; with this profile 0.6-1.2 s, every run).
config/fastdds_profile.xml makes the start-up announcements 30 (3 s) and changes nothing else: the
transport and the discovery range (ROS_AUTOMATIC_DISCOVERY_RANGE) stay as rmw sets them.

Used only when no profile of the user's own is set: `env_with_profile` for the processes a run starts
(processes.ros_env), `use` in a process of ours before rclpy.init (runner, the recorder, the live view).
The container's own profile (intra.py, in-process delivery) carries the same announcements.
"""
from __future__ import annotations

import os

from ..paths import config_dir

# the variables Fast DDS reads a profiles file from (either name; Jazzy's Fast DDS 2.14 reads both)
PROFILE_ENV = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def path() -> str:
    return str(config_dir() / "fastdds_profile.xml")


def is_ours(value: str | None) -> bool:
    return bool(value) and os.path.abspath(value) == os.path.abspath(path())


def env_with_profile(env: dict) -> dict:
    """env with the package's profile, unless it names a profile of its own (then env as it is)."""
    if not any(env.get(name) for name in PROFILE_ENV) and os.path.exists(path()):
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = path()
    return env


def use() -> None:
    """Before rclpy.init in this process: the package's profile, unless the user set one."""
    env_with_profile(os.environ)
