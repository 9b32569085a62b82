"""FRF benchmark: python benchmarks/frf_bench.py --out FILE.json [--workers 2] [--no-linear]

The thesis 6.2 measurement: four 4000 s summing-node experiments at 1 kHz
(amplitudes 0.1, 0.05, 0.025, 0.0125 A, sweep 0.02-1 Hz) on the in-process
engine, with the nonlinear EST42 controller (timed against the 60 s target)
and the linear PI, plus the limit cycle of the plain scenario. Writes wall
times and margins as JSON. Same as `intarder bench frf`. The code lives in
intarder_ros/analysis/bench.py (installed with the package).
"""
from __future__ import annotations

import argparse
import json
import sys

from intarder_ros.analysis.bench import run_bench
from intarder_ros.benchjson import write_bench_json

__all__ = ["run", "main"]


def run(out_path, workers: int = 2, duration_s: float = 4000.0, with_linear: bool = True) -> dict:
    """Run the benchmark, write its figures to out_path (JSON) and return them."""
    figures = run_bench(workers=workers, duration_s=duration_s, with_linear=with_linear)
    if out_path is not None:
        write_bench_json(figures, out_path)
    return figures


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, metavar="FILE.json")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--duration", type=float, default=4000.0, metavar="S", help="measurement per amplitude [s]")
    parser.add_argument("--no-linear", action="store_true", help="skip the linear-PI series")
    args = parser.parse_args(argv)
    figures = run(args.out, workers=args.workers, duration_s=args.duration, with_linear=not args.no_linear)
    print(json.dumps(figures, indent=2))
    return 0 if figures["target_met"] else 1


if __name__ == "__main__":
    sys.exit(main())
