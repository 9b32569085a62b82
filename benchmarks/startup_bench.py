"""Start-up benchmark: python benchmarks/startup_bench.py --out FILE.json [--repeat N]

What a graph run pays before and after its model time, and how soon a node started after its peer
is matched (issue 20: the suite starts some hundred node processes on two cores):
- graph: N sim-time runs of mountain_sine cut to 0.1 s, one process per node and composed: wall
  time and the CPU time of every process the run started (getrusage of the children);
- discovery: N times, a probe process that publishes on /vehicle/joint_states and retarder_plant beside
  it, the node started first (then the probe, as a test does) or the probe up 0.5 s first: seconds
  from the node's start until the probe's publisher is matched, with Fast DDS's defaults and with a
  profile that makes a participant's start-up announcements 30, 100 ms apart (Fast DDS: 5). Tried in
  issue 20 as "quick discovery" and dropped: it did not remove the 3 s that about half the starts wait.
Medians and ranges; every figure is in the JSON. Run it alone: on two cores anything else moves it.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from intarder_ros.benchjson import write_bench_json
from intarder_ros.graph.plan import GraphOptions
from intarder_ros.graph.processes import free_domain, node_command, ros_env
from intarder_ros.graph.supervisor import run_graph

PROBE = """
import subprocess, sys, time
import rclpy
from sensor_msgs.msg import JointState
from intarder_ros.runtime.qos import LOOP_QOS
first = sys.argv[1]
if first == "node":  # the node started, then the probe (a test's spawn, then its probe)
    t0 = time.monotonic()
    p = subprocess.Popen(sys.argv[2:], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
rclpy.init()
node = rclpy.create_node("startup_probe")
pub = node.create_publisher(JointState, "/vehicle/joint_states", LOOP_QOS)
if first == "probe":  # the probe up 0.5 s before the node starts (a running graph, a waiting recorder)
    time.sleep(0.5)
    t0 = time.monotonic()
    p = subprocess.Popen(sys.argv[2:], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
while pub.get_subscription_count() == 0 and time.monotonic() - t0 < 30:
    rclpy.spin_once(node, timeout_sec=0.01)
print(f"matched {time.monotonic() - t0:.3f}", flush=True)
p.terminate()
p.wait(timeout=10)
"""
EMPTY_PROFILE = '<?xml version="1.0" encoding="UTF-8" ?><dds xmlns="http://www.eprosima.com"><profiles/></dds>\n'
ANNOUNCE_30 = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com"><profiles>
  <participant profile_name="announce_30" is_default_profile="true"><rtps><builtin><discovery_config>
    <initialAnnouncements><count>30</count><period><nanosec>100000000</nanosec></period></initialAnnouncements>
  </discovery_config></builtin></rtps></participant>
</profiles></dds>
"""


def _stats(values: list[float]) -> dict:
    return {"median": round(statistics.median(values), 3), "min": round(min(values), 3),
            "max": round(max(values), 3), "runs": [round(v, 3) for v in values]}


def graph_startup(repeat: int) -> dict:
    out = {}
    with tempfile.TemporaryDirectory(prefix="intarder_startup_") as tmp:
        for mode in ("separate", "composed"):
            walls, cpus = [], []
            for i in range(repeat):
                r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                t0 = time.monotonic()
                run_graph("mountain_sine", Path(tmp) / f"{mode}{i}", GraphOptions(
                    sim_time=True, duration_s=0.1, quiet=True, plots=False, compose=mode == "composed",
                    domain_id=free_domain()))
                walls.append(time.monotonic() - t0)
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpus.append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
            out[mode] = {"wall_s": _stats(walls), "cpu_s": _stats(cpus)}
    return out


def discovery(repeat: int) -> dict:
    out = {}
    with tempfile.TemporaryDirectory(prefix="intarder_startup_") as tmp:
        profiles = {"fast_dds_defaults": Path(tmp) / "defaults.xml", "announce_30": Path(tmp) / "announce_30.xml"}
        profiles["fast_dds_defaults"].write_text(EMPTY_PROFILE)
        profiles["announce_30"].write_text(ANNOUNCE_30)
        node = node_command("retarder_plant", {"scenario": "mountain_sine"})
        for first in ("node", "probe"):
            for label, profile in profiles.items():
                times = []
                for _ in range(repeat):
                    env = {**ros_env(free_domain()), "FASTDDS_DEFAULT_PROFILES_FILE": str(profile)}
                    r = subprocess.run([sys.executable, "-c", PROBE, first, *node], env=env, capture_output=True,
                                       text=True, timeout=120)
                    line = [ln for ln in r.stdout.splitlines() if ln.startswith("matched ")]
                    if r.returncode != 0 or not line:
                        raise RuntimeError(f"the discovery probe failed: {r.stderr[-2000:]}")
                    times.append(float(line[-1].split()[1]))
                out[f"{first}_first_{label}"] = {"matched_after_start_s": _stats(times)}
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, metavar="FILE.json")
    parser.add_argument("--repeat", type=int, default=5, metavar="N", help="runs of each kind (default 5; 1..50)")
    args = parser.parse_args(argv)
    if not 1 <= args.repeat <= 50:
        parser.error(f"--repeat {args.repeat}: give 1..50")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    figures = {"benchmark": "startup", "repeat": args.repeat, "cpus": os.cpu_count(),
               "graph_0_1_s_sim_time": graph_startup(args.repeat), "discovery": discovery(args.repeat)}
    write_bench_json(figures, args.out)
    print(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
