"""CAN across processes on python-can-remote: specs, the bus server (loopback by default, browsers
refused), the roles through it, garbage from a third process, a lost bus. No ROS here; the
programs (`intarder ecu`, the plant graph) are in test/graph/test_can_processes.py."""
from __future__ import annotations

import socket
import subprocess
import sys
import textwrap
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from conftest import wait_for

from intarder_ros.can.bus import open_bus, parse_can_spec
from intarder_ros.can.dbc import load as load_codec
from intarder_ros.can.listener import analyse, in_plan, tx_plan
from intarder_ros.can.roles import EcuSide, PlantSide
from intarder_ros.can.status import Level

pytestmark = pytest.mark.wallclock  # frames across processes


def serve(tmp: Path, *args) -> tuple[subprocess.Popen, str]:
    log = tmp / "serve.log"
    fh = open(log, "w")
    p = subprocess.Popen([sys.executable, "-m", "intarder_ros.can.serve", "--port", "0", *args],
                         stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
    fh.close()
    line = wait_for(lambda: next((ln for ln in log.read_text().splitlines() if " at ws://" in ln), None), 20.0)
    assert line, log.read_text()
    return p, line.split(" at ", 1)[1].split()[0]


@pytest.fixture
def server(tmp_path):
    p, url = serve(tmp_path)
    yield p, url
    p.terminate()
    p.wait(10)


def listening_addresses(port: int) -> set[str]:
    """Local addresses of the TCP sockets listening on `port` (Linux /proc/net/tcp, tcp6)."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, _, p = local.partition(":")
            if state == "0A" and int(p, 16) == port:
                out.add(socket.inet_ntop(socket.AF_INET, bytes.fromhex(addr)[::-1]) if len(addr) == 8 else addr)
    return out


def test_remote_specs():
    assert parse_can_spec("remote:ws://127.0.0.1:54701/") == ("remote", "ws://127.0.0.1:54701/")
    assert parse_can_spec("remote:127.0.0.1:54701") == ("remote", "ws://127.0.0.1:54701/")
    for bad in ("remote", "remote:ws://127.0.0.1/", "remote:http://127.0.0.1:5/", "remote:ws://:80/"):
        with pytest.raises(ValueError, match="remote"):
            parse_can_spec(bad)
    with pytest.raises(ValueError, match="leaves the machine"):
        parse_can_spec("udp_multicast:239.0.0.1")


def test_server_listens_on_loopback_only_by_default(server):
    p, url = server
    port = int(url.rsplit(":", 1)[1].strip("/"))
    assert listening_addresses(port) == {"127.0.0.1"}
    # a browser (it always sends Origin) is refused; so is a plain page request
    req = urllib.request.Request(f"http://127.0.0.1:{port}/", headers={"Origin": "http://example.invalid"})
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(req, timeout=5)
    assert err.value.code == 403
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5)
    assert err.value.code == 404


def test_serve_on_a_port_in_use_is_one_line_and_exit_2():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "intarder_ros.cli", "can", "serve", "--port", str(port)],
                           capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and f"127.0.0.1:{port}" in r.stderr, r.stderr
    r = subprocess.run([sys.executable, "-m", "intarder_ros.can.serve", "--port", "70000"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "0 .. 65535" in r.stderr


def test_no_server_is_an_oserror_not_a_hang():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # bound, not listening: refused
    with pytest.raises(OSError):
        open_bus(f"remote:ws://127.0.0.1:{port}/")


GARBAGE = textwrap.dedent("""
    import sys, time, can
    from intarder_ros.can import j1939, load_codec
    bus = can.Bus(interface="remote", channel=sys.argv[1])   # the library's own client: another program
    codec = load_codec()
    send = lambda i, d, **kw: bus.send(can.Message(arbitration_id=i, data=d, is_extended_id=kw.get("ext", True)))
    send(0x18F00010, bytes([0xFF, 0x00, 0xFF, 0xFF, 0xFF]))          # ERC1 with 5 bytes (DLC)
    send(0x18FFAA55, bytes(8))                                       # unknown PGN
    send(0x123, b"\\x01", ext=False)                                  # 11-bit ID
    send(0x18F00010, bytes([0xFF, 0xFB] + [0xFF] * 6))               # ERC1 actual torque reserved 0xFB
    bad = bytearray(codec.encode("HILIO", {"ProportionalValveCurrent": 1.0, "BoosterValve": 1}))
    bad[0:2] = (6000).to_bytes(2, "little")                          # 6 A: above HILIO's 5 A
    send(0x18FF10E0, bytes(bad))
    # a second TSC1 sender on the brakes' address: a bad checksum, then one frame twice (counter repeated)
    tsc1 = codec.encode("TSC1", {"OverrideControlMode": 3, "OverrideControlModePriority": 3,
                                 "RequestedTorqueLimit": -10.0})
    fid = codec.frame_id("TSC1", sa=0x0B, da=0x10)
    frame = bytearray(j1939.tsc1_with_counter(tsc1, 5, fid)); frame[7] ^= 0x30
    send(fid, bytes(frame))
    time.sleep(0.3)
    bus.shutdown()
""")


def test_roles_across_the_server_and_garbage_from_a_third_process(server, roles_remote):
    p, url = server
    plant, ecu = roles_remote(url)
    ecu.update(ip_A=0.6, ib=1, actual_braking_pct=40)
    plant.update(speed_mps=15.0, lever_pct=66, set_speed_mps=80 / 3.6)
    assert wait_for(lambda: plant.command().valid and plant.command().actual_braking_pct == 40, 3.0)
    assert wait_for(lambda: ecu.inputs().lever_pct == 66 and ecu.inputs().set_speed_mps is not None, 3.0)
    assert ecu.inputs().set_speed_mps == pytest.approx(80 / 3.6)
    r = subprocess.run([sys.executable, "-c", GARBAGE, url], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert wait_for(lambda: plant.stats["rx_dlc"] == 1 and plant.stats["rx_unknown_id"] == 2
                    and plant.stats["rx_reserved"] == 1 and plant.stats["rx_range"] == 1, 3.0), plant.stats
    assert wait_for(lambda: ecu.stats["rx_checksum"] == 1 and ecu.stats["rx_unknown_id"] == 2, 3.0), ecu.stats
    cmd = plant.command()
    assert (cmd.valid, cmd.ip_A, cmd.actual_braking_pct) == (True, pytest.approx(0.6), 40.0)  # nothing taken
    assert ecu.inputs().retarder_limit_pct is None  # the rejected TSC1 set no limit
    assert plant.status().level == Level.WARN and "rx_dlc=1" in plant.status().message


@pytest.fixture
def roles_remote():
    opened, started = [], []

    def make(url):
        pb, eb = open_bus(f"remote:{url}"), open_bus(f"remote:{url}")
        opened.extend([pb, eb])
        plant, ecu = PlantSide(pb), EcuSide(eb)
        started.extend([ecu.start(), plant.start()])
        return plant, ecu

    yield make
    for r in started:
        r.stop()
    for b in opened:
        b.shutdown()


def test_server_killed_both_roles_name_the_lost_bus(tmp_path, roles_remote):
    p, url = serve(tmp_path)
    plant, ecu = roles_remote(url)
    ecu.update(ip_A=0.6, ib=1)
    assert wait_for(lambda: plant.command().valid, 3.0)
    p.kill()
    p.wait(10)
    assert wait_for(lambda: plant.bus_lost and ecu.bus_lost, 3.0)
    for role in (plant, ecu):
        st = role.status()
        assert st.level == Level.ERROR and st.message.startswith("bus lost:") and url in st.message
        assert role.stats["bus_lost"] == 1 and st.values["bus lost"] == role.bus_lost
    assert (plant.command().valid, plant.command().ip_A) == (False, 0.0)  # the safe state at once
    t0 = time.monotonic()
    plant.stop()
    ecu.stop()
    assert time.monotonic() - t0 < 10.0  # stopping does not wait for the dead server


def test_listener_plan_and_log_read_back(tmp_path, server):
    """The outside listener records with python-can's writer, reads back with can.LogReader, and
    finds every frame of both roles in the plan; a foreign frame is outside it."""
    p, url = server
    plan = tx_plan()
    assert {v["message"] for v in plan["periodic"].values()} >= {"ERC1", "HILIO", "TSC1", "CCVS1", "ETC1"}
    assert in_plan(0x18EEFF10, True, plan) and not in_plan(0x18FFAA55, True, plan) and not in_plan(0x123, False, plan)
    log = tmp_path / "bus.blf"
    lst = subprocess.Popen([sys.executable, "-m", "intarder_ros.can.listener", "--can", f"remote:{url}",
                            "--log", str(log), "--duration", "4"], stdout=subprocess.PIPE, text=True)
    assert "recording" in lst.stdout.readline()
    pb, eb = open_bus(f"remote:{url}"), open_bus(f"remote:{url}")
    plant, ecu = PlantSide(pb).start(), EcuSide(eb).start()
    ecu.update(ip_A=0.5, ib=0)
    time.sleep(0.5)
    ecu.update(ip_A=0.7)
    time.sleep(1.0)
    pb.send(__import__("can").Message(arbitration_id=0x18FFAA55, data=bytes(8)))
    assert lst.wait(30) == 0
    plant.stop(), ecu.stop(), pb.shutdown(), eb.shutdown()
    r = analyse(log)
    assert r["frames_outside_plan"] == 1 and r["outside_plan_ids"] == {"0x18ffaa55": 1}
    assert r["per_id"]["HILIO@0xe0"]["frames"] > 100 and r["per_id"]["TSC1@0x0b"]["frames"] > 20
    assert r["per_id"]["HILIO@0xe0"]["cycle_ms"]["p50"] == pytest.approx(10.0, abs=2.0)
    assert [(round(ip, 3), round(prev, 3)) for _, ip, prev in r["hilio_ip_steps"]] == [(0.7, 0.5)]
    assert load_codec().message("HILIO").cycle_time == r["per_id"]["HILIO@0xe1"]["dbc_cycle_ms"] == 10
    assert r["per_id"]["HILIO@0xe1"]["planned_ms"] == 100.0


@pytest.mark.parametrize("module", ["listener", "flood"])
def test_listener_is_independent_of_the_roles_code(module):
    """The outside listener judges the gateway, the flood tests it: neither may decode or plan through the
    gateway's code (the exit codes and the config folder are not the roles')."""
    import ast
    import importlib

    mod = importlib.import_module(f"intarder_ros.can.{module}")
    tree = ast.parse(Path(mod.__file__).read_text())
    names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {("." * n.level) + (n.module or "") for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert names <= {"argparse", "json", "random", "signal", "sys", "time", "pathlib", "can", "cantools", "numpy",
                     "yaml", "__future__", "..paths", "..exit_codes"}, names


def test_a_flood_at_half_the_bus_is_counted_and_changes_nothing(tmp_path, server, roles_remote):
    """Issue 32 on the remote bus: a third program sends every kind of bad frame at 50 % of 250 kbit/s for
    4 s. The command and the ECU's inputs never move, every frame is counted where it belongs, and
    nothing of ours leaves the TX plan (NACKs within answers_per_s)."""
    import json
    import os
    import signal

    p, url = server
    plant, ecu = roles_remote(url)
    ecu.update(ip_A=0.6, ib=1, intended_braking_pct=40, torque_mode=1, overheat=False)
    plant.update(speed_mps=15.0, driveshaft_rad_s=80.0, engine_rad_s=150.0, gear=8, brake_pedal=0.0,
                 coolant_degC=85.0, ntc_ohm=2500.0, lever_pct=66, set_speed_mps=20.0)
    i = ecu.inputs
    assert wait_for(lambda: plant.command().valid and i().all_fresh and i().speed_mps == 15.0 and i().gear == 8
                    and i().lever_pct == 66 and i().coolant_degC == 85.0 and i().brake_pedal == 0.0, 3.0)
    lst = subprocess.Popen([sys.executable, "-m", "intarder_ros.can.listener", "--can", f"remote:{url}",
                            "--log", str(tmp_path / "bus.blf")], stdout=subprocess.PIPE, text=True,
                           start_new_session=True)
    assert "recording" in lst.stdout.readline()
    out = tmp_path / "flood.json"
    flood = subprocess.Popen([sys.executable, "-m", "intarder_ros.can.flood", "--can", f"remote:{url}",
                              "--load", "0.5", "--duration", "4", "--out", str(out)])
    samples = []
    while flood.poll() is None:
        c = plant.command()
        samples.append((c.valid, c.ip_A, c.ib, c.reason, ecu.inputs().speed_mps, ecu.inputs().lever_pct))
        time.sleep(0.01)
    assert flood.wait() == 0
    time.sleep(0.5)  # the last frames through the server
    os.killpg(lst.pid, signal.SIGINT)
    lst.wait(20)
    sent = json.loads(out.read_text())
    assert sent["bits_per_s"] > 0.45 * 250_000, sent
    assert set(samples) == {(True, 0.6, 1, "", 15.0, 66)}  # (0.6 A is exact at 0.001 A/bit)
    roles = {"plant": plant, "ecu": ecu}
    for target, expected in sent["expected"].items():  # per message read: wrong_dlc, not_available, error, foreign
        role, message = target.split(".")
        got = roles[role].rx_counts()[message]
        assert {k: got[k] for k in expected} == expected, target
    for r in roles.values():
        assert r.stats["rx_unknown_id"] == sum(sent["sent"]["unknown"].values())
        assert r.stats["tp_refused"] == sum(sent["sent"]["bam"].values()) and not r._tp_rx.sessions
        assert r.stats["requests_ignored"] == sum(sent["sent"]["request_global"].values())
        asked = sent["sent"]["request_specific"][r.ROLE]
        assert r.stats["requests_nacked"] + r.stats["requests_dropped"] == asked
        assert r.stats["requests_nacked"] <= 20 * (4 + 1)  # answers_per_s over the flood
        assert r.stats["rx_timeouts"] == 0
    bus = analyse(tmp_path / "bus.blf")
    ours = {int(i, 16) for i in bus["outside_plan_ids"]} & {a for r in roles.values() for a in r._nodes}
    assert not ours, bus["outside_plan_ids"]


def test_can_log_names_the_remote_channel(tmp_path, server, roles_remote):
    """--can-log on remote: the frames come without a channel, and the .log lines named python-can's
    default `vcan0`; now the bus's spec, and the log still reads back."""
    from intarder_ros.can.log import CanLogRecorder

    p, url = server
    path = tmp_path / "frames.log"
    rec = CanLogRecorder(path, interface="remote", channel=url)
    try:
        roles_remote(url)
        assert wait_for(lambda: rec.frames >= 50, 5.0)
    finally:
        rec.stop()
    lines = path.read_text().splitlines()
    assert len(lines) == rec.frames and {ln.split()[1] for ln in lines} == {f"remote:{url}"}, lines[:3]
    back = list(__import__("can").LogReader(str(path)))
    assert len(back) == rec.frames and {m.channel for m in back} == {f"remote:{url}"}
