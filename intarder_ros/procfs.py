"""A process's state and CPU time from Linux /proc/<pid>/stat: one reader for the supervisor (is a node
stopped?) and the benchmarks (how much CPU did a process use?)."""
from __future__ import annotations

import os
from pathlib import Path

CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100  # clock ticks a second


def stat_fields(pid: int) -> list[str]:
    """The fields of /proc/<pid>/stat after the command name (field 3, the state, first); OSError when
    there is no such process (or no /proc)."""
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def cpu_s(pid: int) -> float:
    """User + system CPU [s] of a process (utime + stime)."""
    f = stat_fields(pid)
    return (int(f[11]) + int(f[12])) / CLK_TCK


def stopped(pid: int) -> bool:
    """The process is stopped by a signal (state T; False when there is no such process or no /proc)."""
    try:
        return stat_fields(pid)[0] == "T"
    except (OSError, IndexError):
        return False
