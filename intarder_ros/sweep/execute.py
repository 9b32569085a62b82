"""Running a sweep's cases: in this process, on a local process pool, or on Dask.

The cases go out in chunks (one task = several cases) so the per-task cost
stays small next to the engine time; each finished chunk is written to the
table at once (store.Store.append), so a crash, a Ctrl-C or a dead worker
loses no finished case. Workers compile the models once (evaluate.warm).

- local (default): `concurrent.futures.ProcessPoolExecutor` (spawn). When a
  worker dies the pool breaks; the unfinished chunks go to a new pool, each
  case at most `max_retries` more times, then it is a failed row
  ("worker died").
- Dask (`--cluster tcp://HOST:8786`): `distributed.Client.map` with
  `retries`; the scheduler itself reschedules the tasks of a worker that
  died, and a task that killed workers too often (`KilledWorker`) becomes
  failed rows naming the error.

Ctrl-C: locally the workers ignore SIGINT and the running chunks finish and
are written; on Dask the chunks in flight are cancelled. Either way what
finished is in the table, and `--resume` runs the rest.
"""
from __future__ import annotations

import math
import multiprocessing
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from .. import __version__
from ..sim.output import RUN_OUTPUTS, set_aside_previous
from . import evaluate
from .cases import build_cases
from .cluster import connect
from .errors import SweepError
from .evaluate import STATUS_FAILED, STATUS_OK
from .store import Store, check_out, holds_sweep


def _eprint(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def chunk_size(n: int, workers: int) -> int:
    """About 8 chunks per worker, at most 16 cases each."""
    return max(1, min(16, math.ceil(n / max(1, workers * 8))))


def _chunks(cases: list, size: int) -> list[list]:
    return [cases[i:i + size] for i in range(0, len(cases), size)]


def _failed_rows(cases: list, error: str) -> list[dict]:
    return [{"case": c.key, "index": c.index, **c.inputs, **{o: None for o in c.outputs},
             "status": STATUS_FAILED, "error": error, "warning": None, "wall_s": None, "worker": None} for c in cases]


class _Sink:
    """Writes rows to the store, counts, and drives the progress bar."""

    def __init__(self, store: Store, total: int, progress: bool):
        self.store = store
        self.ok = 0
        self.failed = 0
        self.sim_s = 0.0
        self.worker_deaths = 0
        self.written: set[str] = set()
        self.t0 = time.perf_counter()
        self.first_rows: tuple | None = None  # (seconds after start, rows) of the first write
        self.last_rows_s: float | None = None  # seconds after start of the last write
        self.bar = None
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="case", file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
            self.bar.set_postfix_str("failed 0")

    def __call__(self, rows: list[dict], sim_s_per_case: dict) -> None:
        rows = [r for r in rows if r["case"] not in self.written]  # never the same case twice in one run
        self.store.append(rows)
        if rows:
            self.last_rows_s = time.perf_counter() - self.t0
            if self.first_rows is None:
                self.first_rows = (self.last_rows_s, len(rows))
        for r in rows:
            self.written.add(r["case"])
            if r["status"] == STATUS_OK:
                self.ok += 1
                self.sim_s += sim_s_per_case.get(r["case"], 0.0)
            else:
                self.failed += 1
        if self.bar is not None:
            self.bar.update(len(rows))
            self.bar.set_postfix_str(f"failed {self.failed}")

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _sim_seconds(case) -> float:
    sg = case.steepest_grade
    runs = 0
    if any(o != "steepest_grade_held_pct" for o in case.outputs):
        runs += 1
    n = runs * case.scenario.duration_s
    if sg is not None:
        n += sg.iterations * case.scenario.duration_s
    return n


def _serial(todo, sink, sim):
    evaluate.warm()
    for c in todo:
        sink([evaluate.run_case(c)], sim)


def _local(todo, workers, size, sink, sim, max_retries):
    attempts = {c.key: 0 for c in todo}
    pending = list(todo)
    ctx = multiprocessing.get_context("spawn")
    while pending:
        chunks = _chunks(pending, size)
        pending = []
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=evaluate.pool_initializer)
        futs = {pool.submit(evaluate.run_chunk, ch): ch for ch in chunks}
        broken = False
        try:
            not_done = set(futs)
            while not_done:
                done, not_done = wait(not_done, return_when=FIRST_COMPLETED)
                for fut in done:
                    ch = futs[fut]
                    try:
                        rows = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        for c in ch:
                            attempts[c.key] += 1
                        again = [c for c in ch if attempts[c.key] <= max_retries]
                        dead = [c for c in ch if attempts[c.key] > max_retries]
                        pending.extend(again)
                        if dead:
                            sink(_failed_rows(dead, f"worker died {attempts[dead[0].key]} times running this case"), sim)
                        continue
                    sink(rows, sim)
        except KeyboardInterrupt:
            pool.shutdown(wait=True, cancel_futures=True)  # workers ignore SIGINT: running chunks finish
            for fut in futs:  # chunks that finished meanwhile (the sink skips those already written)
                if fut.done() and not fut.cancelled() and fut.exception() is None:
                    sink(fut.result(), sim)
            raise
        pool.shutdown(wait=True)
        if broken:
            sink.worker_deaths += 1
            pending.sort(key=lambda c: c.index)
            _eprint(f"intarder sweep: a worker died; {len(pending)} unfinished case(s) go to a new pool")
            size = 1  # isolate a case that kills its worker


def _dask(todo, client, size, sink, sim, max_retries, fixed_size=False):
    from distributed import as_completed

    if not fixed_size:
        nthreads = sum(client.nthreads().values()) or 1
        size = chunk_size(len(todo), nthreads)
    sink.chunk = size
    chunks = _chunks(todo, size)
    futs = client.map(evaluate.dask_chunk, chunks, pure=False, retries=max_retries)
    by_key = {f.key: ch for f, ch in zip(futs, chunks)}
    try:
        for fut in as_completed(futs):
            ch = by_key[fut.key]
            try:
                rows = fut.result()
            except Exception as exc:  # KilledWorker, lost connection, ...
                if type(exc).__name__ == "KilledWorker":
                    sink.worker_deaths += 1
                rows = _failed_rows(ch, f"{type(exc).__name__}: {exc}")
            sink(rows, sim)
            fut.release()
    except KeyboardInterrupt:
        client.cancel(futs)  # the chunks in flight are dropped (their cases run again on --resume)
        raise


# what `intarder sim` and `intarder graph` leave in a folder, and what a sweep writes there: moved
# aside (as `intarder sim` does) when a sweep starts in a folder that holds no sweep
FOREIGN_OUTPUTS = RUN_OUTPUTS + ("logs", "checkpoints", "bag", "report.md", "results.csv", "results.parquet",
                                 "sensitivity.json", "lines.png", "scatter.png")
FOREIGN_GLOBS = ("map_*.png", "sensitivity_*.png")


def _set_aside(out: Path) -> None:
    if not out.is_dir():
        return
    names = list(FOREIGN_OUTPUTS) + sorted(p.name for g in FOREIGN_GLOBS for p in out.glob(g))
    moved = set_aside_previous(out, names)
    if moved is not None:
        _eprint(f"intarder sweep: earlier outputs in {out} moved to {moved}")


def _start_line(spec, cases, unique, todo, out, where) -> str:
    repeats = len(cases) - len(unique)
    line = f"intarder sweep {spec.name}: {len(cases)} case(s)"
    if repeats:
        line += f" ({repeats} repeat an earlier point of the {spec.design} design and run once)"
    if not todo:
        return line + f", all {len(unique)} already in {out}: nothing to run"
    done = len(unique) - len(todo)
    return line + f", {len(todo)} to run" + (f" ({done} already in {out})" if done else "") + f", on {where}"


def run_sweep(spec, out, workers: int | None = None, cluster: str | None = None, resume: bool = False,
              progress: bool | None = None, chunk: int | None = None, max_retries: int = 3) -> dict | None:
    """Run every case of `spec` not yet in DIR's table; returns the run's figures (None: nothing to run).

    Checks first, writes after: the cases, the folder (check_out) and the cluster (connect)
    are checked before anything is written; a SweepError from them leaves DIR as it was.
    """
    out = Path(out)
    cases = build_cases(spec)
    done = check_out(out, spec, resume)
    unique: dict = {}
    for c in cases:
        unique.setdefault(c.key, c)
    todo = [c for c in unique.values() if c.key not in done]
    workers = (os.cpu_count() or 1) if workers is None else workers
    client = connect(cluster) if cluster and todo else None
    try:
        where = f"Dask at {cluster}" if cluster else ("this process" if workers == 0 else f"{workers} local worker(s)")
        store = _open_store(out, spec)
        _eprint(_start_line(spec, cases, unique, todo, out, where))
        if not todo:
            store.finalize()
            return None
        return _execute(spec, store, cases=cases, unique=unique, todo=todo, workers=workers, client=client,
                        progress=progress, chunk=chunk, max_retries=max_retries)
    finally:
        if client is not None:
            client.close(timeout=10)


def _open_store(out: Path, spec) -> Store:
    """The folder's table, opened for writing (earlier outputs of another kind moved aside first)."""
    try:
        out.mkdir(parents=True, exist_ok=True)  # the first write: if it fails, nothing has changed
    except OSError as exc:
        raise SweepError(f"--out {out}: cannot create the folder: {exc.strerror or exc}") from None
    if not holds_sweep(out):
        _set_aside(out)
    try:
        return Store(out, spec)
    except OSError as exc:
        raise SweepError(f"--out {out}: cannot write: {exc.strerror or exc}") from None


def _execute(spec, store, *, cases, unique, todo, workers, client, progress, chunk, max_retries) -> dict:
    if progress is None:
        progress = sys.stderr.isatty()
    sim = {c.key: _sim_seconds(c) for c in todo}
    sink = _Sink(store, len(todo), progress)
    size = sink.chunk = chunk or chunk_size(len(todo), max(1, workers))
    t0 = sink.t0 = time.perf_counter()
    interrupted = False
    try:
        if client is not None:
            _dask(todo, client, size, sink, sim, max_retries, fixed_size=chunk is not None)
        elif workers == 0:
            _serial(todo, sink, sim)
        else:
            _local(todo, workers, size, sink, sim, max_retries)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        sink.close()
        rows = store.finalize()
    wall = time.perf_counter() - t0
    n_ok = sum(r["status"] == STATUS_OK for r in rows)
    figures = {
        "sweep": spec.name, "design": spec.design, "cases": len(cases), "unique_cases": len(unique),
        "in_table": len(rows), "ok": n_ok, "failed": len(rows) - n_ok, "ran": sink.ok + sink.failed,
        "skipped_done": len(unique) - len(todo), "worker_deaths": sink.worker_deaths,
        "interrupted": interrupted, "wall_s": wall, "simulated_s": sink.sim_s,
        "sim_s_per_wall_s": sink.sim_s / wall if wall > 0 else None,
        "executor": "dask" if client is not None else ("serial" if workers == 0 else "local"),
        "workers": None if client is not None else workers, "chunk": sink.chunk, "version": __version__,
        "first_rows_s": sink.first_rows[0] if sink.first_rows else None,
        "first_rows_n": sink.first_rows[1] if sink.first_rows else 0,
        "last_rows_s": sink.last_rows_s,
    }
    if interrupted:
        _eprint(f"interrupted: {n_ok} of {len(unique)} case(s) done and kept in {store.dir}; "
                "run the same command with --resume to finish")
        raise KeyboardInterrupt
    return figures
