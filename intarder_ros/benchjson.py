"""The one writer of every benchmark's figures: `intarder bench ...` and benchmarks/*.py.

JSON, indented, UTF-8, a newline at the end; the folder is made if needed. No package
imports, so any layer's benchmark can use it.
"""
from __future__ import annotations

import json
from pathlib import Path


def write_bench_json(result: dict, out_path: str | Path, echo: bool = False) -> Path:
    """Write `result` to `out_path`; echo: also print it and `wrote PATH` (the CLI's benchmarks)."""
    path = Path(out_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(result, indent=2) + "\n"
    path.write_text(text, encoding="utf-8")
    if echo:
        print(text, end="")
        print(f"wrote {path}")
    return path
