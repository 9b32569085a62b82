"""Sweep benchmark: python benchmarks/sweep_bench.py --out FILE.json [--repeats 3] [--min-wall 20] [--quick]

The same as `intarder bench sweep` (the code lives in intarder_ros/sweep/bench.py,
installed with the package): 1 and 2 local workers and Dask with 2 worker processes
on loopback (started and stopped here), every run at least --min-wall seconds,
--repeats rounds, median and range. Run it alone on the machine:
    flock /tmp/intarder-bench.lock python benchmarks/sweep_bench.py --out FILE.json
"""
from __future__ import annotations

import sys

from intarder_ros.cli import main as intarder


def main(argv=None) -> int:
    return intarder(["bench", "sweep", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
