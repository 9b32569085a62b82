"""Recorder benchmark: 3 x 1 kHz JointState topics (like the graph) into a bag.

This process publishes; the recorder runs as its own process
(`python -m intarder_ros.nodes.bag_recorder`), as under `intarder graph
--bag`. Reported: published and recorded counts per topic, loss, the
recorder's CPU (process CPU time / wall time while the publisher runs), the
bag size. DDS stays on loopback: ROS_AUTOMATIC_DISCOVERY_RANGE defaults to
LOCALHOST and ROS_DOMAIN_ID to one derived from the process id.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from intarder_ros.bags.recording import recorder_command
from intarder_ros.benchjson import write_bench_json
from intarder_ros.procfs import cpu_s

BENCH_TOPICS = {  # topic -> joint names, as in intarder_ros.topics
    "/vehicle/joint_states": ("vehicle", "driveshaft", "engine"),
    "/retarder/joint_states": ("retarder_rotor", "driveshaft"),
    "/retarder/command": ("proportional_valve", "booster_valve"),
}
RATE_HZ = 1000.0


def run(out_path: str | os.PathLike | None, duration_s: float = 60.0, bag_dir: str | os.PathLike | None = None) -> dict:
    """Run the benchmark; writes the figures as JSON to out_path (if given) and returns them."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 90 + 10))  # inherited by the recorder
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    from intarder_ros.bags.reader import open_bag

    tmp = tempfile.TemporaryDirectory() if bag_dir is None else None
    bag = Path(bag_dir or tmp.name) / "bench_bag"
    bag.parent.mkdir(parents=True, exist_ok=True)
    log = open(bag.with_name("recorder.log"), "w+")  # a file, not a pipe: a long run never blocks on it
    recorder = subprocess.Popen(recorder_command(bag, list(BENCH_TOPICS)), stderr=log, text=True)
    rclpy.init()
    try:
        node = rclpy.create_node("bag_bench_publisher")
        pubs, msgs = {}, {}
        for topic, joints in BENCH_TOPICS.items():
            pubs[topic] = node.create_publisher(JointState, topic, QoSProfile(depth=1000))
            msg = JointState()
            msg.name = list(joints)
            msg.position = msg.velocity = msg.effort = [0.0] * len(joints)
            msgs[topic] = msg
        deadline = time.monotonic() + 20.0
        while any(p.get_subscription_count() == 0 for p in pubs.values()):
            if recorder.poll() is not None or time.monotonic() > deadline:
                log.seek(0)
                raise RuntimeError(f"recorder did not subscribe: {log.read()[-2000:]}")
            time.sleep(0.05)
        time.sleep(0.5)  # both sides matched

        published = {t: 0 for t in BENCH_TOPICS}
        late_ticks = 0
        n_ticks = int(duration_s * RATE_HZ)
        clock = node.get_clock()
        cpu0, wall0 = cpu_s(recorder.pid), time.monotonic()
        t0 = time.perf_counter()
        for k in range(n_ticks):
            wait = t0 + k / RATE_HZ - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            elif wait < -0.002:
                late_ticks += 1
            stamp = clock.now().to_msg()
            for topic, msg in msgs.items():
                msg.header.stamp = stamp
                msg.velocity = [k * 1e-3] * len(msg.name)
                pubs[topic].publish(msg)
                published[topic] += 1
        publish_wall = time.perf_counter() - t0
        time.sleep(1.0)  # let the last messages arrive
        cpu1, wall1 = cpu_s(recorder.pid), time.monotonic()
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        if recorder.poll() is None:
            recorder.send_signal(signal.SIGTERM)
        try:
            recorder.wait(timeout=60)
        except subprocess.TimeoutExpired:
            recorder.kill()
            recorder.wait()
        log.close()

    backlog = re.search(r"at most (\d+) messages waited", bag.with_name("recorder.log").read_text())
    with open_bag(bag) as reader:
        recorded = {t: n for t, (_, n) in reader.topics().items()}
    size = sum(p.stat().st_size for p in bag.iterdir())
    figures = {
        "duration_s": duration_s,
        "rate_hz_per_topic": RATE_HZ,
        "published": published,
        "recorded": {t: recorded.get(t, 0) for t in BENCH_TOPICS},
        "lost": sum(published.values()) - sum(recorded.get(t, 0) for t in BENCH_TOPICS),
        "publisher_wall_s": round(publish_wall, 3),
        "publisher_late_ticks": late_ticks,
        "recorder_cpu_fraction_of_one_core": round((cpu1 - cpu0) / (wall1 - wall0), 4),
        "recorder_exit_code": recorder.returncode,
        "recorder_max_backlog_messages": int(backlog.group(1)) if backlog else None,
        "bag_bytes": size,
        "bag_bytes_per_message": round(size / max(1, sum(recorded.values())), 1),
    }
    if out_path:
        write_bench_json(figures, out_path)
    if tmp is not None:
        tmp.cleanup()
    return figures
