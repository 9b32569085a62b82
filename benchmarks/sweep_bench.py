"""Sweep benchmark: python benchmarks/sweep_bench.py --out FILE.json [--cases 64] [--case-s 60] [--quick]

Simulated seconds per wall second of the same sweep (mountain_sine cut to
60 s, one case per vehicle mass) on 1 and 2 local workers and on Dask with 2
worker processes on loopback (started and stopped here), and the per-case
overhead against the engine alone. Same as `intarder bench sweep`; the code
lives in intarder_ros/sweep/bench.py (installed with the package).
"""
from __future__ import annotations

import argparse
import json
import sys

from intarder_ros.benchjson import write_bench_json
from intarder_ros.sweep.bench import run_bench

__all__ = ["run", "main"]


def run(out_path, cases: int = 64, case_s: float = 60.0, quick: bool = False) -> dict:
    """Run the benchmark, write its figures to out_path (JSON) and return them."""
    figures = run_bench(quick=quick, cases=cases, case_s=case_s)
    if out_path is not None:
        write_bench_json(figures, out_path)
    return figures


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, metavar="FILE.json")
    parser.add_argument("--cases", type=int, default=64)
    parser.add_argument("--case-s", type=float, default=60.0)
    parser.add_argument("--quick", action="store_true", help="8 cases of 10 s: does it work")
    args = parser.parse_args(argv)
    print(json.dumps(run(args.out, cases=args.cases, case_s=args.case_s, quick=args.quick), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
