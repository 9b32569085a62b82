"""The live view against a client of our own (fgclient.py: websockets, the protocol by hand).

One short composed real-time run serves the tests below: channels, decoding,
stamps, the decimated rate, values against the run's bag, a client that drops
out mid-run. The layout, the bind address, a port in use and `bag play --live`
have tests of their own.
"""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from helpers.rosutil import domain, early_braking

from intarder_ros import topics
from intarder_ros.bags.reader import open_bag
from intarder_ros.bags.writer import header_stamp_ns
from intarder_ros.graph.plan import GraphOptions
from intarder_ros.graph.processes import ros_env
from intarder_ros.graph.supervisor import run_graph
from intarder_ros.live import layout
from intarder_ros.live.server import LiveServer, ecu_cutback_degC
from intarder_ros.nodes import live_view

from .fgclient import Background, connect_and_listen

RUN_S = 9.0  # bench_descent_60s braking from 1 s (rosutil.early_braking): 15 s of mountain_sine braked from 10 s
DECIMATE_HZ = 100.0
SUBSCRIBED = ["/vehicle/state", "/signals/vehicle/state", "/retarder/command", "/signals/retarder/command",
              "/diagnostics"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """A composed real-time run with --live and a bag; a client subscribed from the start, and a
    second client that subscribes to everything and drops its connection mid-run."""
    out = tmp_path_factory.mktemp("live") / "run"
    port = free_port()
    url = f"ws://127.0.0.1:{port}"
    clients = {}

    def started(g):
        clients["main"] = Background(url, SUBSCRIBED)
        clients["dropper"] = threading.Thread(target=_drop_mid_run, args=(url, clients), daemon=True)
        clients["dropper"].start()

    code = run_graph(str(early_braking(out.parent, RUN_S)), out, GraphOptions(plots=False, sim_time=False, duration_s=RUN_S, quiet=True,
        domain_id=domain(), compose=True, bag=str(out / "bag"), live_port=port, on_started=started))
    session = clients["main"].stop()
    clients["dropper"].join(timeout=5.0)
    import json

    skipped = json.loads((out / "summary.json").read_text()).get("real_time", {})
    return {"code": code, "out": out, "session": session, "dropped": clients.get("dropped_at"),
            "skipped_s": sum(v.get("model_time_skipped_s") or 0.0 for v in skipped.values())}


def _drop_mid_run(url: str, clients: dict) -> None:
    """Subscribe to every channel, then cut the TCP connection without a close frame."""
    import asyncio
    import json

    import websockets

    async def go():
        for _ in range(150):  # until the live view serves
            try:
                ws = await websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None)
                break
            except OSError:
                await asyncio.sleep(0.2)
        chans = []
        while len(chans) < len(topics.TOPICS):
            msg = json.loads(await ws.recv())
            chans += msg.get("channels", [])
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": c["id"]} for i, c in enumerate(chans)]}))
        await asyncio.sleep(RUN_S / 2)
        ws.transport.abort()  # a client that vanishes (cable, crash): no closing handshake
        clients["dropped_at"] = time.monotonic()

    asyncio.run(go())


def _bag_by_stamp(bag_dir: Path, topic: str) -> dict[int, object]:
    with open_bag(bag_dir) as bag:
        return {header_stamp_ns(m.data): bag.decode(m) for m in bag.messages([topic])}


@pytest.mark.wallclock  # the real-time run's live view
def test_run_completes_with_a_client_dropping_out(live_run):
    assert live_run["code"] in (0, 1), live_run["code"]  # 1: a check of the 60 s scenario missed in 9 s
    assert live_run["dropped"] is not None, "the second client never dropped its connection"
    log = (live_run["out"] / "logs" / "live_view.log").read_text()
    assert "Traceback" not in log
    s = live_run["session"]
    after = [m for m in s.messages["/signals/retarder/command"] if m.wall_s > live_run["dropped"] + 0.5]
    assert len(after) > 100, "the other client got nothing after one dropped out"
    import json

    summary = json.loads((live_run["out"] / "summary.json").read_text())
    assert summary["complete"] is True


@pytest.mark.wallclock  # the real-time run's live view
def test_advertised_channels_match_the_graph(live_run):
    s = live_run["session"]
    assert s.subprotocol == "foxglove.sdk.v1"
    for t in topics.TOPICS:
        c = s.channels[t.name]
        assert (c["schemaName"], c["encoding"], c["schemaEncoding"]) == (t.type, "cdr", "ros2msg"), t.name
        assert c["schema"].startswith("std_msgs/Header header") or t.name == "/clock"
    for name in ("/vehicle/state", "/retarder/command", "/harness/inputs", "/cooling/state"):
        c = s.channels["/signals" + name]
        assert (c["encoding"], c["schemaEncoding"]) == ("json", "jsonschema")
    assert s.channels["/retarder/command"]["metadata"]["decimated_to_hz"] == "100"


@pytest.mark.wallclock  # the real-time run's live view
def test_messages_decode_and_stamps_rise(live_run):
    s = live_run["session"]
    for topic in SUBSCRIBED:
        decoded = s.decode(topic)
        assert len(decoded) > 5, topic
        stamps = [t for t, _ in decoded]
        if topic != "/diagnostics":  # several nodes publish /diagnostics, each with its own stamps
            assert all(b > a for a, b in zip(stamps, stamps[1:])), topic
    for t_ns, msg in s.decode("/vehicle/state"):
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == t_ns  # log time = ROS stamp
    names = {st.name for _, m in s.decode("/diagnostics") for st in m.status}
    assert {"intarder_ros: vehicle_dynamics", "intarder_ros: retarder_plant"} <= names


@pytest.mark.wallclock  # the real-time run's live view
def test_fast_topic_at_the_decimated_rate(live_run):
    s = live_run["session"]
    period = round(1e9 / DECIMATE_HZ)
    published = _bag_by_stamp(live_run["out"] / "bag", "/retarder/command")
    for topic in ("/retarder/command", "/signals/retarder/command"):
        stamps = np.array([m.log_time_ns for m in s.messages[topic]])
        stamps = stamps[(stamps >= min(published)) & (stamps <= max(published))]
        buckets = stamps // period
        assert len(set(buckets.tolist())) == len(buckets), topic  # at most one message per 10 ms
        # one message per 10 ms of the loop's stamps that hold a message (on a loaded machine the
        # real-time loop skips model time: no stamps there, nothing to serve)
        occupied = {t // period for t in published if stamps[0] <= t <= stamps[-1]}
        assert abs(len(buckets) - len(occupied)) <= 0.1 * len(occupied), (topic, len(buckets), len(occupied))
        span_s = (stamps[-1] - stamps[0]) * 1e-9
        # the bag's own coverage of the span (a loaded host: its recorder, a process of its own, kept
        # 89 % of the 10 ms buckets once): that the loop ran, not what the live view served
        assert len(occupied) >= 0.85 * DECIMATE_HZ * span_s or live_run["skipped_s"] > 0.0, (topic, span_s)
    # 10 Hz as it is: every message of the bag within the served span (best effort: a rare loss allowed)
    served = [m.log_time_ns for m in s.messages["/vehicle/state"]]
    in_bag = [t for t in _bag_by_stamp(live_run["out"] / "bag", "/vehicle/state") if served[0] <= t <= served[-1]]
    # (the span: from the live view's first message; the run no longer waits for a recorder process to
    # match, so the view, a process of its own, joins up to 2 s into the 9 s run: 72 of 90 rows once)
    assert len(in_bag) > RUN_S * 5 and len(set(in_bag) & set(served)) >= 0.95 * len(in_bag)


@pytest.mark.wallclock  # the real-time run's live view
def test_values_equal_the_bag_at_the_same_stamps(live_run):
    s, bag = live_run["session"], live_run["out"] / "bag"
    cmd = _bag_by_stamp(bag, "/retarder/command")
    state = _bag_by_stamp(bag, "/vehicle/state")
    speed = topics.VEHICLE_STATE.index("speed_mps")
    # the recorder matches the publishers a moment after the live view (its client connects first),
    # and on a loaded machine it can lose messages in real time: compare at the stamps both have,
    # which within the bag's span must be nearly all
    lo, hi = min(cmd), max(cmd)
    in_span = [t for t, _ in s.decode("/retarder/command") if lo <= t <= hi]
    assert len(set(in_span) & set(cmd)) >= 0.9 * len(in_span)
    checked = 0
    for t_ns, msg in s.decode("/retarder/command"):
        if t_ns in cmd:
            assert np.array_equal(msg.effort, cmd[t_ns].effort)
            checked += 1
    for t_ns, sig in s.decode("/signals/retarder/command"):
        if t_ns not in cmd:
            continue
        assert sig["proportional_valve_effort_A"] == cmd[t_ns].effort[0]
        assert sig["booster_valve_effort"] == cmd[t_ns].effort[1]
        assert sig["stamp_s"] == pytest.approx(t_ns * 1e-9, abs=1e-6)  # a double: 0.2 us at wall-clock seconds
    for t_ns, sig in s.decode("/signals/vehicle/state"):
        if t_ns not in state:
            continue
        assert sig["speed_mps"] == state[t_ns].position[speed]
        assert sig["speed_kmh"] == pytest.approx(state[t_ns].position[speed] * 3.6, rel=1e-12)
        checked += 1
    for t_ns, msg in s.decode("/vehicle/state"):
        if t_ns not in state:
            continue
        assert np.array_equal(msg.position, state[t_ns].position)
    assert checked > RUN_S * 0.7 * (DECIMATE_HZ + 10)


def test_layout_names_only_advertised_topics_and_fields():
    doc = layout.load()  # valid JSON, or this fails
    port = free_port()
    server = LiveServer(port=port, cutback_degC=ecu_cutback_degC()).start()
    try:
        server.add_topics((t.name, t.type) for t in topics.TOPICS)
        s = connect_and_listen(f"ws://127.0.0.1:{port}", topics=[], duration_s=0.0)
    finally:
        server.stop()
    import json

    panels = layout.plot_panels(doc)
    assert len(panels) == 5
    for _, title, paths in panels:
        for topic, fieldname, _ in paths:
            assert topic in s.channels, (title, topic)
            schema = json.loads(s.channels[topic]["schema"])
            assert fieldname in schema["properties"], (title, topic, fieldname)
    diag = [c for k, c in doc["configById"].items() if k.startswith("DiagnosticSummary!")]
    assert diag and s.channels[diag[0]["topicToRender"]]["schemaName"] == "diagnostic_msgs/msg/DiagnosticArray"
    assert set(layout.panel_order(doc)) == set(doc["configById"])


def _listening(pid: int) -> set[tuple[str, int]]:
    """(address, port) of the TCP sockets process pid listens on (Linux /proc)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            link = os.readlink(fd)
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    found = set()
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:  # 0A: LISTEN
                addr, port = cols[1].split(":")
                ip = socket.inet_ntoa(bytes.fromhex(addr)[::-1]) if len(addr) == 8 else addr
                found.add((ip, int(port, 16)))
    return found


def _start_live_view(tmp_path: Path, *args) -> tuple[subprocess.Popen, Path]:
    log = tmp_path / "live_view.log"
    with open(log, "w") as fh:
        p = subprocess.Popen([sys.executable, "-m", "intarder_ros.nodes.live_view", *args], stdout=fh,
                             stderr=subprocess.STDOUT, env=ros_env(domain()), start_new_session=True)
    return p, log


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False


def test_binds_loopback_by_default(tmp_path):
    default = _port_free(8765)  # the default port, when no one else on this host uses it
    args = () if default else ("--ros-args", "-p", f"port:={free_port()}")
    p, log = _start_live_view(tmp_path, *args)
    try:
        live_view.wait_ready(p, log)
        listening = _listening(p.pid)
    finally:
        p.send_signal(2)
        p.wait(timeout=10)
    assert len(listening) == 1 and next(iter(listening))[0] == "127.0.0.1", listening
    if default:
        assert listening == {("127.0.0.1", 8765)}
    assert p.returncode == 0


def test_port_in_use_exits_2_with_one_line(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        p, log = _start_live_view(tmp_path, "--ros-args", "-p", f"port:={port}")
        assert p.wait(timeout=30) == 2
        lines = [ln for ln in log.read_text().splitlines() if ln.strip()]
        assert len(lines) == 1 and f"port {port}" in lines[0] and "in use" in lines[0], lines
        for cmd in (["graph", "mountain_sine", "--out", str(tmp_path / "g"), "--duration", "1",
                     "--live-port", str(port)],
                    ["bag", "play", str(tmp_path / "no_bag_needed"), "--live-port", str(port)]):
            r = subprocess.run([sys.executable, "-m", "intarder_ros.cli", *cmd], capture_output=True, text=True,
                               env=ros_env(domain()), timeout=120)
            err = [ln for ln in r.stderr.splitlines() if ln.strip()]
            assert r.returncode == 2 and len(err) == 1 and f"port {port}" in err[0], (cmd, r.stderr)


@pytest.mark.wallclock  # the real-time run's live view
def test_bag_play_live_serves_every_topic(live_run, tmp_path):
    bag = live_run["out"] / "bag"
    with open_bag(bag) as b:
        counts = {t: n for t, (_, n) in b.topics().items()}
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "intarder_ros.cli", "bag", "play", str(bag), "--live",
                          "--live-port", str(port), "--rate", "4", "--wait-for-subscribers", "60"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ros_env(domain()))
    try:
        s = None
        for _ in range(100):
            try:
                s = connect_and_listen(f"ws://127.0.0.1:{port}", None, duration_s=60.0)
                break
            except OSError:
                time.sleep(0.2)
        out, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, out
    assert s is not None and s.closed_by_server
    for topic, n in counts.items():
        got = len(s.messages.get(topic, []))
        if topic in {t.name for t in topics.TOPICS if t.rate_hz >= topics.FAST}:
            assert abs(got - n / 10) <= 0.02 * n / 10 + 2, (topic, got, n)  # decimated, 1 in 10
        else:
            assert got == n, (topic, got, n)  # the client subscribed before the first message
        if "/signals" + topic in s.channels:
            assert len(s.messages.get("/signals" + topic, [])) == got, topic
