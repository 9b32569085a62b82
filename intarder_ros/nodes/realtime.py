"""Process hygiene for a real-time bench: scheduling, CPU affinity, locked memory, the collector.

What a 1 kHz loop on a bench PC asks of the OS (README, "Bench PC set-up"):
- SCHED_FIFO at a priority (`--rt-priority N`, 1..99): the loop preempts
  ordinary processes; needs root or an rtprio limit (limits.conf);
- CPU affinity (`--cpus 1` or `1,3`): keep the loop on an isolated core;
- mlockall: no page faults in the loop; needs root or a memlock limit;
- the garbage collector: after start-up everything allocated so far is moved
  out of its reach (gc.freeze), so a collection in the loop only looks at
  what the loop itself allocated (little: the 1 kHz messages are raw CDR).
Each request falls back quietly when the OS refuses it; what was granted is
reported on /diagnostics (keys "rt ...") and in `intarder bench graph`.

The settings come from the container's flags or, for nodes started one per
process, from the environment (INTARDER_RT_PRIORITY, INTARDER_CPUS,
INTARDER_MLOCK=1), which `intarder graph --rt-priority` sets for every node.
"""
from __future__ import annotations

import ctypes
import gc
import os

ENV_PRIORITY = "INTARDER_RT_PRIORITY"
ENV_CPUS = "INTARDER_CPUS"
ENV_MLOCK = "INTARDER_MLOCK"
MCL_CURRENT, MCL_FUTURE = 1, 2

_granted: dict[str, str] = {}


def parse_cpus(text: str) -> set[int]:
    """'1' or '0,1' or '2-3' -> a set of CPU numbers; ValueError naming the bad text."""
    cpus: set[int] = set()
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        lo, _, hi = part.partition("-")
        if not lo.isdigit() or (hi and not hi.isdigit()):
            raise ValueError(f"cpus = {text!r}: give CPU numbers like 1 or 0,1 or 2-3")
        cpus.update(range(int(lo), int(hi or lo) + 1))
    if not cpus:
        raise ValueError(f"cpus = {text!r}: no CPU given")
    return cpus


def settings_from_env(env=None) -> dict:
    env = os.environ if env is None else env
    out = {}
    if env.get(ENV_PRIORITY):
        out["rt_priority"] = int(env[ENV_PRIORITY])
    if env.get(ENV_CPUS):
        out["cpus"] = env[ENV_CPUS]
    if env.get(ENV_MLOCK) == "1":
        out["lock_memory"] = True
    return out


def env_for(rt_priority: int | None = None, cpus: str | None = None, lock_memory: bool = False) -> dict:
    """Environment variables that make separately started nodes apply the same settings."""
    out = {}
    if rt_priority:
        out[ENV_PRIORITY] = str(int(rt_priority))
    if cpus:
        out[ENV_CPUS] = str(cpus)
    if lock_memory:
        out[ENV_MLOCK] = "1"
    return out


def apply(rt_priority: int | None = None, cpus: str | None = None, lock_memory: bool = False) -> dict:
    """Ask the OS for what was requested; returns (and remembers) what was granted, never raises for a refusal."""
    if rt_priority:
        if not 1 <= int(rt_priority) <= 99:
            raise ValueError(f"rt_priority = {rt_priority}: valid 1 .. 99 (SCHED_FIFO)")
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(rt_priority)))
            _granted["rt scheduling"] = f"SCHED_FIFO {int(rt_priority)}"
        except (OSError, AttributeError) as exc:
            _granted["rt scheduling"] = f"refused ({exc.__class__.__name__}: {exc}); SCHED_OTHER"
    if cpus:
        want = parse_cpus(cpus)
        try:
            os.sched_setaffinity(0, want)
            _granted["rt cpus"] = ",".join(str(c) for c in sorted(os.sched_getaffinity(0)))
        except (OSError, AttributeError) as exc:
            _granted["rt cpus"] = f"refused ({exc}); all"
    if lock_memory:
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
            _granted["rt memory"] = "locked (mlockall)"
        except (OSError, AttributeError) as exc:
            _granted["rt memory"] = f"not locked ({exc})"
    return dict(_granted)


def freeze_heap() -> None:
    """After start-up: collect once, then keep every object made so far out of the collector's work."""
    gc.collect()
    gc.freeze()
    _granted["rt gc"] = f"frozen {gc.get_freeze_count()} start-up objects"


def granted() -> dict:
    return dict(_granted)
