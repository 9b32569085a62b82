"""Process hygiene for a real-time bench: scheduling, CPU affinity, locked memory, the collector.

What a 1 kHz loop on a bench PC asks of the OS (README, "Bench PC set-up"):
- SCHED_FIFO at a priority (`--rt-priority N`, 1..99): the loop preempts
  ordinary processes; needs root or an rtprio limit (limits.conf);
- CPU affinity (`--cpus 1` or `1,3`): keep the loop on an isolated core;
- mlockall: no page faults in the loop; needs root or a memlock limit;
- the garbage collector: after start-up everything allocated so far is moved
  out of its reach (gc.freeze), so a collection in the loop only looks at
  what the loop itself allocated (little: the 1 kHz messages are raw CDR).
A request the OS refuses (or grants in part: CPUs this machine lacks) does not stop the process: it
falls back (SCHED_OTHER, every CPU or those of the list it has, memory not locked) and says so. What
was granted is kept by the process (process.NodeProcess.granted), reported on /diagnostics (keys
"rt ...": a fallback's value starts with "refused", "partly" or "not locked", is_fallback), in
`intarder bench graph`, and by `intarder graph`: on the console before the run (preflight) and after it,
and in summary.json `rt_settings` (the harness's record of every node's /diagnostics, record()).

One way in each: the container takes them from its flags (--rt-priority,
--cpus, --lock-memory) and nothing else; a node started alone (one process a
node) from the environment (INTARDER_RT_PRIORITY, INTARDER_CPUS,
INTARDER_MLOCK=1), which `intarder graph --separate --rt-priority` sets for it.
"""
from __future__ import annotations

import ctypes
import gc
import os
import re
from pathlib import Path

ENV_PRIORITY = "INTARDER_RT_PRIORITY"
ENV_CPUS = "INTARDER_CPUS"
ENV_MLOCK = "INTARDER_MLOCK"
MCL_CURRENT, MCL_FUTURE = 1, 2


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


def thread_ids() -> list[int]:
    """Every thread of this process (Linux /proc/self/task; elsewhere the calling one)."""
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:
        return [0]


def thread_kind(tid: int) -> str:
    """A thread's kind for the report: 'main', or its name without numbers (dds.udp, dds.ev, python)."""
    if tid in (0, os.getpid()):
        return "main"
    try:
        name = Path(f"/proc/self/task/{tid}/comm").read_text().strip()
    except OSError:
        return "?"
    return re.sub(r"(\.\d+)+$", "", name) or name


def apply(rt_priority: int | None = None, cpus: str | None = None, lock_memory: bool = False) -> dict:
    """Ask the OS for what was requested, for every thread of the process (the DDS threads that
    rclpy.init started, the executor's): a thread started later inherits it from its creator. Returns
    what was granted, per kind of thread ("rt ..." keys; the caller keeps it); never raises for a refusal."""
    if rt_priority and not 1 <= int(rt_priority) <= 99:
        raise ValueError(f"rt_priority = {rt_priority}: valid 1 .. 99 (SCHED_FIFO)")
    want = parse_cpus(cpus) if cpus else None
    refused: dict[str, str] = {}
    granted: dict[str, str] = {}
    for tid in thread_ids():
        if rt_priority:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(rt_priority)))
            except (OSError, AttributeError) as exc:
                refused.setdefault("rt scheduling", f"refused ({exc.__class__.__name__}: {exc}); SCHED_OTHER")
        if want:
            try:
                os.sched_setaffinity(tid, want)
            except (OSError, AttributeError) as exc:
                refused.setdefault("rt cpus", f"refused (asked {_cpu_list(want)}: {exc}); not pinned, "
                                              f"{_cpus(os.sched_getaffinity(0))}")
    if rt_priority:
        granted["rt scheduling"] = refused.get("rt scheduling", f"SCHED_FIFO {int(rt_priority)}")
    if want:
        got = os.sched_getaffinity(0)
        granted["rt cpus"] = refused.get("rt cpus") or (_cpu_list(got) if got == want else
                                                        f"partly: {_cpus(got)} of {_cpu_list(want)}")
    if lock_memory:
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
            granted["rt memory"] = "locked (mlockall)"
        except (OSError, AttributeError) as exc:
            granted["rt memory"] = f"not locked ({exc})"
    if rt_priority or want:
        granted["rt threads"] = threads_report()
    return granted


def _cpu_list(cpus) -> str:
    return ",".join(str(c) for c in sorted(cpus))


def _cpus(cpus) -> str:
    return ("CPU " if len(cpus) == 1 else "CPUs ") + _cpu_list(cpus)


FLAGS = {"rt scheduling": "--rt-priority", "rt cpus": "--cpus", "rt memory": "--lock-memory"}  # key -> its flag


def is_fallback(value: str) -> bool:
    """A granted value (apply) that says the OS refused the request, or granted it in part."""
    return str(value).startswith(("refused", "partly", "not locked"))


def record(per_node: dict[str, dict], expected=()) -> dict | None:
    """summary.json `rt_settings` from what each node's process reported it was granted (its /diagnostics
    "rt ..." values): `granted` per node, `fallbacks`, one line per refused or partial request with the
    nodes it concerns, and `not_reported`: the `expected` nodes that said nothing before the run ended;
    None when no node was asked for any (no --rt-priority, --cpus, --lock-memory)."""
    granted = {n: {k: v for k, v in vals.items() if k in FLAGS} for n, vals in sorted(per_node.items())}
    granted = {n: g for n, g in granted.items() if g}
    if not granted:
        return None
    missing = sorted(set(expected) - set(per_node))
    fell: dict[tuple[str, str], list[str]] = {}
    for node, g in granted.items():
        for key, value in g.items():
            if is_fallback(value):
                fell.setdefault((key, value), []).append(node)
    return {"granted": granted, "fallbacks": [f"{FLAGS[k]} fell back: {v} ({', '.join(nodes)})"
                                              for (k, v), nodes in fell.items()], "not_reported": missing}


def _fifo_refused(rt_priority: int) -> str | None:
    """Try SCHED_FIFO at rt_priority on a thread of its own that then ends: the OS's refusal, or None."""
    import threading

    out: list = []

    def probe():
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(rt_priority)))  # 0: this thread (Linux)
        except (OSError, AttributeError) as exc:
            out.append(f"{exc.__class__.__name__}: {exc}")

    t = threading.Thread(target=probe, name="rt-probe")
    t.start()
    t.join()
    return out[0] if out else None


def preflight(rt_priority: int | None = None, cpus: str | None = None, **_) -> list[str]:
    """Before a run: what the OS will refuse of the request (SCHED_FIFO, CPUs; locked memory is only
    reported after), one line each (empty: nothing), from this process, whose CPUs and limits the nodes
    inherit. The nodes ask again and report what they got."""
    lines = []
    if rt_priority:
        why = _fifo_refused(rt_priority)
        if why:
            lines.append(f"--rt-priority {int(rt_priority)}: refused ({why}); the model nodes run SCHED_OTHER")
    if cpus:
        want, have = parse_cpus(cpus), os.sched_getaffinity(0)
        if not want & have:
            lines.append(f"--cpus {cpus}: none of them is available here ({_cpus(have)}); "
                         "the model nodes run unpinned")
        elif want - have:
            lines.append(f"--cpus {cpus}: {_cpus(want - have)} not available here ({_cpus(have)}); "
                         f"the model nodes run on {_cpus(want & have)}")
    return lines


def threads_report() -> str:
    """What each kind of thread has: 'main: SCHED_FIFO 50, cpus 1; dds.udp x3: SCHED_FIFO 50, cpus 1; ...'."""
    kinds: dict[str, dict[str, int]] = {}
    for tid in thread_ids():
        try:
            policy = os.sched_getscheduler(tid)
            prio = os.sched_getparam(tid).sched_priority
            cpus = ",".join(str(c) for c in sorted(os.sched_getaffinity(tid)))
        except OSError:  # the thread ended meanwhile
            continue
        what = (f"SCHED_FIFO {prio}" if policy == os.SCHED_FIFO else
                f"policy {policy}" if policy != os.SCHED_OTHER else "SCHED_OTHER") + f", cpus {cpus}"
        d = kinds.setdefault(thread_kind(tid), {})
        d[what] = d.get(what, 0) + 1
    parts = []
    for kind, whats in sorted(kinds.items(), key=lambda kv: (kv[0] != "main", kv[0])):
        for what, n in whats.items():
            parts.append(f"{kind}{f' x{n}' if n > 1 else ''}: {what}")
    return "; ".join(parts)


def freeze_heap() -> dict:
    """After start-up: collect once, then keep every object made so far out of the collector's work.
    Returns what it did ("rt gc"), for the process's granted settings."""
    gc.collect()
    gc.freeze()
    return {"rt gc": f"frozen {gc.get_freeze_count()} start-up objects"}
