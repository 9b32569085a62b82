"""The in-process engine's speed in two checkouts, side by side in one sitting.

    python benchmarks/sim_compare.py --checkout old=../wt-old --checkout new=. --out FILE.json

Each checkout runs in its own process with its own venv (`<checkout>/.venv/bin/python`,
as `scripts/env.sh` makes it); the two take turns, run by run, so a host whose load
changes (a shared machine) weighs on both alike. Figures per checkout:

- mountain_sine (400 s): real-time factor by the loop's wall time (what `intarder bench
  sim` reports) and by the process's CPU time spent in the loop (steadier on a shared
  host: a run that waits for the CPU does not count the wait), best, mean of the best 5
  and median over the rounds;
- the batch of `intarder bench sim` on 1 worker (8 variants of 2,000 s): simulated
  seconds per wall second and per CPU second.

Run it under `flock /tmp/intarder-bench.lock` on a shared host.
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
from pathlib import Path

from intarder_ros.benchjson import write_bench_json

# runs inside each checkout's venv: one line in (a command), one line out (seconds)
WORKER = r"""
import sys, time, warnings
warnings.simplefilter("ignore")
from intarder_ros.sim import bench, engine, scenario
sc = scenario.load("mountain_sine")
engine.run(sc, progress=False, summary=False)
wall_clock = time.perf_counter
for line in sys.stdin:
    cmd = line.strip()
    if cmd == "wall":  # the loop's wall time, as engine.run measures it
        engine.time.perf_counter = wall_clock
        out = engine.run(sc, progress=False, summary=False).wall_time_s
    elif cmd == "cpu":  # the same loop timed by the process's CPU clock
        engine.time.perf_counter = time.process_time
        out = engine.run(sc, progress=False, summary=False).wall_time_s
        engine.time.perf_counter = wall_clock
    else:  # "batch": the 1-worker batch of intarder bench sim: wall and CPU seconds
        c0, t0 = time.process_time(), wall_clock()
        for i in range(8):
            bench._run_variant(i)
        out = f"{wall_clock() - t0} {time.process_time() - c0}"
    print(out, flush=True)
"""


def _stats(rtfs: list[float]) -> dict:
    best = sorted(rtfs, reverse=True)
    return {"best": best[0], "best5_mean": statistics.mean(best[:5]), "median": statistics.median(rtfs),
            "n": len(rtfs)}


def _commit(path: Path) -> str:
    out = subprocess.run(["git", "-C", str(path), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    dirty = subprocess.run(["git", "-C", str(path), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    return out.stdout.strip() + (" (with uncommitted changes)" if dirty else "")


def compare(checkouts: dict[str, Path], rounds: int = 30, batch_rounds: int = 3) -> dict:
    procs = {name: subprocess.Popen([str(path / ".venv" / "bin" / "python"), "-c", WORKER], cwd=path,
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
             for name, path in checkouts.items()}

    def ask(name: str, cmd: str) -> str:
        procs[name].stdin.write(cmd + "\n")
        procs[name].stdin.flush()
        return procs[name].stdout.readline().strip()

    wall = {n: [] for n in procs}
    cpu = {n: [] for n in procs}
    batch = {n: [] for n in procs}
    try:
        for _ in range(rounds):
            for n in procs:
                wall[n].append(400.0 / float(ask(n, "wall")))
                cpu[n].append(400.0 / float(ask(n, "cpu")))
        for _ in range(batch_rounds):
            for n in procs:
                w, c = (float(v) for v in ask(n, "batch").split())
                batch[n].append((16000.0 / w, 16000.0 / c))
    finally:
        for p in procs.values():
            p.stdin.close()
            p.wait()
    return {n: {"checkout": _commit(checkouts[n]),
                "mountain_sine_realtime_factor_wall": _stats(wall[n]),
                "mountain_sine_realtime_factor_cpu": _stats(cpu[n]),
                "batch_1_worker_sim_s_per_wall_s_best": max(b[0] for b in batch[n]),
                "batch_1_worker_sim_s_per_cpu_s_best": max(b[1] for b in batch[n]),
                "batch_1_worker_sim_s_per_wall_s_all": [b[0] for b in batch[n]]}
            for n in procs}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkout", action="append", required=True, metavar="NAME=PATH",
                    help="a checkout with its own .venv (give two)")
    ap.add_argument("--out", required=True, help="JSON file for the figures")
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--batch-rounds", type=int, default=3)
    args = ap.parse_args(argv)
    checkouts = {}
    for item in args.checkout:
        name, sep, path = item.partition("=")
        if not sep or not (Path(path) / ".venv" / "bin" / "python").exists():
            ap.error(f"--checkout {item!r}: expected NAME=PATH of a checkout with .venv/bin/python")
        checkouts[name] = Path(path).resolve()
    figures = {"benchmark": "benchmarks/sim_compare.py", "rounds": args.rounds, "batch_rounds": args.batch_rounds,
               "results": compare(checkouts, args.rounds, args.batch_rounds),
               "machine": {"python": platform.python_version(), "platform": platform.platform()}}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    write_bench_json(figures, args.out)
    print(json.dumps(figures["results"], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
