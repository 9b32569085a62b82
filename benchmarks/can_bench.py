"""CAN gateway benchmark: `python benchmarks/can_bench.py --out FILE.json [--duration 10]`.

The same as `intarder bench can`: the code lives in intarder_ros/can/bench.py (installed with the
package), where `run(out_path, duration_s)` is.
"""
import sys

from intarder_ros.can.bench import main

if __name__ == "__main__":
    sys.exit(main())
