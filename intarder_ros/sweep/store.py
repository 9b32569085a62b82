"""The results table of a sweep folder: one row per case, written as it goes.

Layout of DIR:
- `sweep.json`: the spec as given (and its source), so `--resume` and
  `intarder sweep report DIR` know what the table is;
- `parts/part-*.parquet`: each finished chunk's rows, written to a temporary
  name and renamed, so a crash never leaves half a part; the source of truth;
- `results.csv`: appended row by row as chunks finish, rewritten whole
  (one row per case, design order) at the end, as is `results.parquet`.

A case is identified by its key (a hash of the resolved case). On resume the
keys with status ok are skipped; a failed case runs again and its new row
supersedes the old one (the last row of a key wins), so the final table has
each case exactly once.
"""
from __future__ import annotations

import csv
import json
import os
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .errors import SweepError
from .evaluate import CENSORABLE_OUTPUTS, CENSORED_SUFFIX, STATUS_OK

META = "sweep.json"
PARTS = "parts"


def schema(spec) -> pa.Schema:
    fields = [pa.field("case", pa.string()), pa.field("index", pa.int64())]
    for a in spec.axes:
        numeric = spec.design not in ("grid", "zip") or all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in a.values)
        fields.append(pa.field(a.key, pa.float64() if numeric else pa.string()))
    fields += [pa.field(o, pa.float64()) for o in spec.outputs]
    fields += [pa.field(o + CENSORED_SUFFIX, pa.string()) for o in spec.outputs if o in CENSORABLE_OUTPUTS]
    fields += [pa.field("status", pa.string()), pa.field("error", pa.string()), pa.field("warning", pa.string()),
               pa.field("wall_s", pa.float64()), pa.field("worker", pa.string())]
    return pa.schema(fields)


def cell_text(v) -> str | None:
    """How a text column holds a value: strings as they are, anything else (true, null, 1.5) as JSON."""
    if v is None:
        return None
    return v if isinstance(v, str) else json.dumps(v)


def _cell(v, typ):
    if v is None:
        return None
    if pa.types.is_string(typ):
        return cell_text(v)
    if pa.types.is_int64(typ):
        return int(v)
    return float(v)


def holds_sweep(folder: Path) -> bool:
    folder = Path(folder)
    parts = folder / PARTS
    return (folder / META).exists() or (parts.is_dir() and any(parts.iterdir()))


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_writable(folder: Path, what: str) -> None:
    """SweepError (one line) unless `folder` is, or can be made, a folder this process writes in. Writes nothing."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise SweepError(f"{what} {folder}: is a file, not a folder; give a folder for the sweep's table and plots")
    anc = _nearest_existing(folder)
    if not anc.is_dir():
        raise SweepError(f"{what} {folder}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        try:
            read_only = bool(os.statvfs(anc).f_flag & os.ST_RDONLY)
        except OSError:
            read_only = False
        why = "a read-only file system" if read_only else "no write permission"
        raise SweepError(f"{what} {folder}: cannot write in {anc} ({why})")


def check_out(folder: Path, spec, resume: bool) -> set[str]:
    """Before anything is written: is `folder` fit for this sweep? Returns the keys already done there.

    Refused (SweepError): a file; a folder this process cannot write in; a folder holding a
    sweep without --resume; with --resume, a folder holding another sweep.
    """
    folder = Path(folder)
    check_writable(folder, "--out")
    if not holds_sweep(folder):
        return set()
    if not resume:
        raise SweepError(f"--out {folder}: already holds a sweep; add --resume to finish it, or give another folder")
    meta = folder / META
    try:
        old = json.loads(meta.read_text()) if meta.exists() else {}
    except (OSError, ValueError) as exc:
        raise SweepError(f"--resume: {meta}: cannot read it ({exc}); give another --out") from None
    if not isinstance(old, dict) or old.get("spec") != spec.raw:
        name = old.get("name") if isinstance(old, dict) else None
        raise SweepError(f"--resume: {folder} holds a different sweep ({name!r}, its spec differs); give another --out")
    return {r["case"] for r in read_rows(folder) if r["status"] == STATUS_OK}


class Store:
    """The table of one sweep folder (checked first with check_out)."""

    def __init__(self, folder: Path, spec):
        self.dir = Path(folder)
        self.spec = spec
        self.schema = schema(spec)
        self.names = self.schema.names
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / PARTS).mkdir(exist_ok=True)
        (self.dir / META).write_text(json.dumps({"name": spec.name, "source": Path(spec.source).name,
                                                 "base": spec.base, "spec": spec.raw},
                                                indent=2, default=str) + "\n")
        self._seq = 0
        self._rewrite_csv(self.rows())  # a crash may have left a half line
        pq.write_table(pa.table({n: [] for n in self.names}, schema=self.schema), pa.BufferOutputStream())
        # (the first Parquet write costs tens of ms of set-up: paid here, not while chunks come in)

    # -- reading
    def part_files(self) -> list[Path]:
        return sorted((self.dir / PARTS).glob("part-*.parquet"))

    def rows(self) -> list[dict]:
        """Every case's last row, in design order."""
        return read_rows(self.dir)

    def done_keys(self) -> set[str]:
        return {r["case"] for r in self.rows() if r["status"] == STATUS_OK}

    # -- writing
    def append(self, rows: list[dict]) -> None:
        if not rows:
            return
        cols = {n: [_cell(r.get(n), self.schema.field(n).type) for r in rows] for n in self.names}
        table = pa.table(cols, schema=self.schema)
        self._seq += 1
        name = f"part-{time.time_ns():020d}-{os.getpid()}-{self._seq:06d}.parquet"
        tmp = self.dir / PARTS / (name + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.dir / PARTS / name)
        with open(self.dir / "results.csv", "a", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=self.names, extrasaction="ignore")
            for r in rows:
                w.writerow({n: r.get(n) for n in self.names})

    def _rewrite_csv(self, rows: list[dict]) -> None:
        tmp = self.dir / "results.csv.tmp"
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=self.names, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({n: r.get(n) for n in self.names})
        os.replace(tmp, self.dir / "results.csv")

    def finalize(self) -> list[dict]:
        """Write results.parquet and results.csv: one row per case, design order."""
        rows = self.rows()
        cols = {n: [_cell(r.get(n), self.schema.field(n).type) for r in rows] for n in self.names}
        tmp = self.dir / "results.parquet.tmp"
        pq.write_table(pa.table(cols, schema=self.schema), tmp)
        os.replace(tmp, self.dir / "results.parquet")
        self._rewrite_csv(rows)
        return rows


def read_rows(folder: Path) -> list[dict]:
    """A sweep folder's rows: the last row of each case key, sorted by design index."""
    parts = sorted((Path(folder) / PARTS).glob("part-*.parquet"))
    last: dict = {}
    for p in parts:
        for r in pq.read_table(p).to_pylist():
            last[r["case"]] = r
    return sorted(last.values(), key=lambda r: (r["index"], r["case"]))
