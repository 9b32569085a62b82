"""Dask clusters: the address of `--cluster` checked and connected (connect), and a cluster on
loopback for the tests and `intarder bench sweep` (LoopbackCluster).

`connect` checks the address, that something listens there, that the scheduler has workers
and that they run this package version, before the sweep writes anything.

LoopbackCluster starts the real command-line processes a user starts by hand
(`dask scheduler`, `dask worker`), every listening socket bound to 127.0.0.1 (the
comms and the HTTP endpoints; no dashboard), with the settings of QUIET_DASK, and
stops exactly those processes (by their process group) within a bounded time.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .. import __version__
from .errors import SweepError

# Dask's own background work, for CPU-bound tasks on few cores (doc/sweeps.md). Measured on the
# 2-core host (issue 20): an idle scheduler, 2 nannies and 2 workers took 13-17 % of one core with
# Dask's defaults (a 10 ms stack profiler and a 20 ms event-loop tick in every worker, a 100 ms memory
# poll in every nanny, a 500 ms system monitor, work stealing), 2-3 % with these: the difference is
# the engine's, which holds the GIL and shares the two cores with them.
QUIET_DASK = {
    "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False",
    "DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL": "200ms",
    "DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL": "2s",
    "DASK_DISTRIBUTED__WORKER__MEMORY__MONITOR_INTERVAL": "1s",
    "DASK_DISTRIBUTED__SCHEDULER__WORK_STEALING": "False",  # the chunks are alike: nothing to balance
    # Dask's nanny starts each worker with MALLOC_TRIM_THRESHOLD_=65536: glibc then hands every freed
    # array back to the kernel and maps it anew for the next case. Measured (engine alone, 60 s cases,
    # 15 s): 534,000-553,000 page faults and 1.6-1.7 s of system time against 29,000 and 0.2 s without
    # it, 10-19 % slower a case: most of Dask's 0.86x of the local pool (0.93x without it, RESULTS.md).
    # None unsets it: the workers keep glibc's own (adaptive) thresholds, as the local pool's do.
    "DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON": "{'MALLOC_TRIM_THRESHOLD_':None}",
}


def _dask_command() -> list[str]:
    exe = Path(sys.executable).parent / "dask"
    if exe.exists():
        return [str(exe)]
    found = shutil.which("dask")
    if found:
        return [found]
    return [sys.executable, "-m", "dask"]


class LoopbackCluster:
    """`with LoopbackCluster(2) as c: ... c.address ...` (tcp://127.0.0.1:PORT)."""

    def __init__(self, n_workers: int = 2, start_timeout_s: float = 90.0, settings: dict | None = None):
        self.n_workers = n_workers
        self.env = dict(os.environ, **(QUIET_DASK if settings is None else settings))
        self.start_timeout_s = start_timeout_s
        self.tmp = Path(tempfile.mkdtemp(prefix="intarder-dask-"))
        self.scheduler_file = self.tmp / "scheduler.json"
        self.procs: list[subprocess.Popen] = []
        self.address: str | None = None

    def _spawn(self, args: list[str], log: str) -> subprocess.Popen:
        fh = open(self.tmp / log, "wb")  # noqa: SIM115 (closed with the process)
        p = subprocess.Popen(_dask_command() + args, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             cwd=self.tmp, start_new_session=True, env=self.env)
        p._log = fh  # type: ignore[attr-defined]
        self.procs.append(p)
        return p

    def start(self) -> LoopbackCluster:
        deadline = time.monotonic() + self.start_timeout_s
        # --no-dashboard still serves the HTTP endpoints (health, metrics) on --dashboard-address,
        # which defaults to all interfaces: bind it to loopback too
        sched = self._spawn(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                             "--dashboard-address", "127.0.0.1:0",
                             "--scheduler-file", str(self.scheduler_file)], "scheduler.log")
        while not self.scheduler_file.exists():
            if sched.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"dask scheduler did not start: {self.log('scheduler.log')}")
            time.sleep(0.1)
        time.sleep(0.2)
        self.address = json.loads(self.scheduler_file.read_text())["address"]
        for i in range(self.n_workers):
            self._spawn(["worker", "--host", "127.0.0.1", "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
                         "--dashboard-address", "127.0.0.1:0",
                         "--name", f"w{i}", "--local-directory", str(self.tmp / f"w{i}"),
                         "--death-timeout", "60", "--scheduler-file", str(self.scheduler_file)], f"worker{i}.log")
        from distributed import Client

        with Client(self.address, timeout="30s") as client:
            while len(client.scheduler_info().get("workers", {})) < self.n_workers:
                if time.monotonic() > deadline or any(p.poll() is not None for p in self.procs):
                    self.stop()
                    raise RuntimeError(f"dask workers did not start: {self.log('worker0.log')}")
                time.sleep(0.2)
        return self

    def worker_pids(self) -> list[int]:
        """PIDs of the worker processes (the nannies' children) that run the tasks."""
        from distributed import Client

        with Client(self.address, timeout="30s") as client:
            return sorted(client.run(os.getpid).values())

    def log(self, name: str) -> str:
        p = self.tmp / name
        return p.read_text(errors="replace")[-2000:] if p.exists() else "(no log)"

    def stop(self, timeout_s: float = 15.0) -> None:
        """SIGTERM, then SIGKILL after timeout_s, to the process group of each process started here."""
        for p in reversed(self.procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout_s
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(timeout=5)
            p._log.close()  # type: ignore[attr-defined]
        for p in self.procs:  # the nannies' worker children are in the same group
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        self.procs = []
        shutil.rmtree(self.tmp, ignore_errors=True)

    def __enter__(self) -> LoopbackCluster:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


CLUSTER_SCHEMES = ("tcp", "tls", "ws", "wss")


def check_cluster_address(address: str) -> tuple[str, int]:
    """(host, port) of a Dask scheduler address `tcp://HOST:PORT` (or tls://, ws://, wss://, or HOST:PORT).

    SweepError naming the address and what a valid one looks like otherwise. Contacts nothing.
    """
    from urllib.parse import urlsplit

    hint = "give the scheduler's address, tcp://HOST:PORT (`dask scheduler` prints it; port 8786 by default)"
    if not isinstance(address, str) or not address.strip():
        raise SweepError(f"--cluster {address!r}: empty; {hint}")
    try:
        u = urlsplit(address if "://" in address else f"tcp://{address}")
        port = u.port
    except ValueError as exc:
        raise SweepError(f"--cluster {address}: {exc}; {hint}") from None
    if u.scheme in ("http", "https"):
        raise SweepError(f"--cluster {address}: an HTTP address (the dashboard's?); {hint}")
    if u.scheme not in CLUSTER_SCHEMES:
        raise SweepError(f"--cluster {address}: unknown scheme {u.scheme!r} (valid: {', '.join(CLUSTER_SCHEMES)}); {hint}")
    if not u.hostname:
        raise SweepError(f"--cluster {address}: no host; {hint}")
    if port is None or not 1 <= port <= 65535:
        raise SweepError(f"--cluster {address}: no port (1 .. 65535); {hint}")
    if u.path not in ("", "/") or u.query or u.fragment or u.username:
        raise SweepError(f"--cluster {address}: a scheduler address has no path, query or user; {hint}")
    return u.hostname, port


def connect(address: str, timeout_s: float = 20.0):
    """A distributed.Client on a scheduler that has workers running this package version; SweepError otherwise.

    Writes nothing: the sweep folder is only touched once this has succeeded."""
    import socket

    host, port = check_cluster_address(address)
    try:  # nothing listening: say so at once (Dask would retry for the whole timeout)
        socket.create_connection((host, port), timeout=min(5.0, timeout_s)).close()
    except OSError as exc:
        raise SweepError(f"--cluster {address}: cannot connect: {exc.strerror or exc} "
                         "(is `dask scheduler` running there, on that port?)") from None
    from distributed import Client

    try:
        client = Client(address, timeout=f"{timeout_s:g}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f"--cluster {address}: cannot connect: {exc}") from None
    try:
        versions = client.run(_package_version)
        if not versions:
            raise SweepError(f"--cluster {address}: the scheduler has no workers (start `dask worker {address}`)")
        wrong = {w: v for w, v in versions.items() if v != __version__}
        if wrong:
            raise SweepError(f"--cluster {address}: workers run intarder_ros {sorted(set(wrong.values()))}, "
                             f"this client {__version__}: install the same version on every worker")
    except BaseException:
        client.close(timeout=10)
        raise
    return client


def _package_version() -> str:
    from intarder_ros import __version__ as v

    return v
