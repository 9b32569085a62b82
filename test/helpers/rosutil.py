"""Helpers for tests that start ROS processes: loopback DDS, a domain per test."""
from __future__ import annotations

import os
import random
import subprocess
import time
from pathlib import Path

from intarder_ros.graph.processes import node_command, ros_env


def domain() -> int:
    """A ROS_DOMAIN_ID for one test that no process on the host uses (parallel runs and other tests do not meet)."""
    from intarder_ros.graph.processes import domains_in_use

    free = sorted(set(range(10, 100)) - domains_in_use()) or list(range(10, 100))
    return random.Random(os.getpid() * 1000 + time.monotonic_ns()).choice(free)


def domains(n: int) -> list[int]:
    """n different ROS_DOMAIN_IDs that no process on the host uses, for runs side by side."""
    out: list[int] = []
    while len(out) < n:
        d = domain()
        out += [] if d in out else [d]
    return out


def spawn(name: str, params: dict, log: Path, dom: int) -> subprocess.Popen:
    fh = open(log, "w")
    p = subprocess.Popen(node_command(name, params), stdout=fh, stderr=subprocess.STDOUT,
                         env=ros_env(dom), start_new_session=True)
    fh.close()
    return p


def stop(*procs: subprocess.Popen) -> None:
    import signal

    for sig, wait in ((signal.SIGINT, 5.0), (signal.SIGKILL, 2.0)):
        alive = [p for p in procs if p.poll() is None]
        for p in alive:
            try:
                os.killpg(p.pid, sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + wait
        while time.monotonic() < end and any(p.poll() is None for p in alive):
            time.sleep(0.05)


def log_lines(log: Path, word: str) -> list[str]:
    return [ln for ln in log.read_text(errors="replace").splitlines() if word in ln]


def node_pids(dom: int) -> list[int]:
    """Our node processes (Linux /proc) running on ROS_DOMAIN_ID dom."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes()
            env = (d / "environ").read_bytes().split(b"\0")
        except OSError:
            continue
        if (b"intarder_ros.nodes." in cmd or b"intarder_ros.runtime.container" in cmd) and f"ROS_DOMAIN_ID={dom}".encode() in env:
            pids.append(int(d.name))
    return pids


def summary(folder: Path) -> dict:
    """A run's summary.json."""
    import json

    return json.loads((folder / "summary.json").read_text())


def numbers(d, prefix=""):
    """Every numeric leaf of a summary, by dotted key."""
    out = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(numbers(v, f"{prefix}{k}."))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out.update(numbers(v, f"{prefix}{i}."))
    elif isinstance(d, (int, float)) and not isinstance(d, bool):
        out[prefix[:-1]] = d
    return out


#: the only summary keys that depend on the machine
WALL_KEYS = {"wall_time_s", "realtime_factor"}


def physics(s: dict) -> dict:
    """The summary's numbers that must not depend on scheduling."""
    return {k: v for k, v in numbers(s).items() if k not in WALL_KEYS}

MOUNTAIN_S = 25.0  # the shared sim-time runs (conftest.mountain_runs): mountain_sine cut past its first cutback (about 19 s)


def early_braking(folder: Path, duration_s: float = 40.0) -> Path:
    """bench_descent_60s with the lever at 1 s, not 10 s: full braking torque from about 2 s, the first
    cutback near 10 s (85 degC coolant), so a real-time fault test need not wait 14 s for it."""
    import yaml

    from intarder_ros.paths import config_dir

    doc = yaml.safe_load((config_dir() / "scenarios" / "bench_descent_60s.yaml").read_text())
    doc.update(name="early_braking", duration_s=duration_s)
    doc["commands"] = [{**c, "t_s": 1.0} if c.get("lever_pct") == 100 else c for c in doc["commands"]]
    doc["expect"] = [e for e in doc["expect"] if e["key"] == "nan_detected"]
    path = folder / "early_braking.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def mountain_early(folder: Path, duration_s: float) -> Path:
    """mountain_sine cut to duration_s with the lever at 1 s, not 10 s: the same braking downhill and the
    first cutback about 9 s earlier (10.5 s in the engine), so a test need not run 19 s to reach it.
    Only the expects that a short run can meet are kept (cutback_first_s, nan_detected)."""
    import yaml

    from intarder_ros.paths import config_dir

    doc = yaml.safe_load((config_dir() / "scenarios" / "mountain_sine.yaml").read_text())
    doc.update(name="mountain_sine_early", duration_s=duration_s)
    doc["commands"] = [{**c, "t_s": 1.0} if c["t_s"] == 10.0 else c for c in doc["commands"] if c["t_s"] <= duration_s]
    doc["expect"] = [e for e in doc["expect"] if e["key"] in ("cutback_first_s", "nan_detected")]
    path = folder / "mountain_sine_early.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def progress_s(log: Path) -> float:
    """The newest model time [s] on a harness log's progress lines (0 before the first)."""
    lines = [ln for ln in log.read_text(errors="replace").splitlines() if "progress: t = " in ln] if log.exists() else []
    return float(lines[-1].split("progress: t = ")[1].split()[0]) if lines else 0.0
