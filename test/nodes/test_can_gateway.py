"""can_gateway node in the test process: python-can's virtual bus is in-process, so the
gateway runs here (rclpy executor in a thread) next to a test-owned EcuSide/PlantSide
and a sniffer bus on the same channel. Each test has its own ROS domain and channel.
"""
from __future__ import annotations

import math
import random
import threading
import time
import uuid

import can
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt8MultiArray

from intarder_ros import topics
from intarder_ros.can import j1939
from intarder_ros.can.dbc import load as load_codec
from intarder_ros.can.roles import EcuSide, PlantSide
from intarder_ros.nodes.can_gateway import CanGateway
from intarder_ros.runtime.messages import make_named_vector
from intarder_ros.runtime.qos import LOOP_QOS, loop_qos

pytestmark = pytest.mark.wallclock  # bus cycle times


def wait_for(pred, timeout=3.0, step=0.02):
    end = time.monotonic() + timeout
    while True:
        v = pred()
        if v or time.monotonic() > end:
            return v
        time.sleep(step)


class Probe:
    """The test's own ROS node: records what the gateway publishes, publishes its inputs."""

    def __init__(self, subscribe=("retarder/command",)):
        self.node = rclpy.create_node(f"probe_{uuid.uuid4().hex[:6]}")
        self.last: dict[str, object] = {}
        self.count: dict[str, int] = {}
        self.diag: list = []
        self._pubs = {}
        for t in subscribe:
            # the gateway runs in real time: its publishers are volatile (base.loop_qos)
            self.node.create_subscription(JointState, t, lambda m, t=t: self._on(t, m), loop_qos(False, 100))
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on(self, topic, msg):
        self.last[topic] = msg
        self.count[topic] = self.count.get(topic, 0) + 1

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name.endswith("can_gateway"):
                self.diag.append((st.level, st.message, {kv.key: kv.value for kv in st.values}))

    def publish(self, topic, msg, msg_type=JointState):
        if topic not in self._pubs:
            self._pubs[topic] = self.node.create_publisher(msg_type, topic, LOOP_QOS)
        self._pubs[topic].publish(msg)

    def effort(self, topic="retarder/command"):
        m = self.last.get(topic)
        return None if m is None else list(m.effort)

    def new_diag(self, pred, timeout=4.0):
        """The first diagnostics status after now that satisfies pred(level, message, values)."""
        start = len(self.diag)

        def find():
            for d in self.diag[start:]:
                if pred(*d):
                    return d
            return None
        return wait_for(find, timeout)


class Harness:
    """rclpy context + gateway + probe spinning in a thread; a virtual channel of the test's own."""

    def __init__(self, tmp_path):
        self.tmp = tmp_path
        self.channel = f"gw-test-{uuid.uuid4().hex[:8]}"
        self.gw = None
        self.probe = None
        self._stop = threading.Event()
        self._thread = None
        self._buses = []
        self._roles = []

    def start(self, subscribe=("retarder/command",), **params) -> CanGateway:
        f = self.tmp / "can_gateway.param.yaml"
        f.write_text(yaml.safe_dump({"can_gateway": {"ros__parameters": params}}))
        rclpy.init(args=["--ros-args", "--params-file", str(f)])
        self.gw = CanGateway()
        self.probe = Probe(subscribe)
        ex = SingleThreadedExecutor()
        ex.add_node(self.gw)
        ex.add_node(self.probe.node)

        def spin():
            while not self._stop.is_set():
                ex.spin_once(timeout_sec=0.05)
        self._thread = threading.Thread(target=spin, daemon=True)
        self._thread.start()
        return self.gw

    def bus(self):
        b = can.Bus(interface="virtual", channel=self.channel)
        self._buses.append(b)
        return b

    def role(self, cls, **kw):
        r = cls(self.bus(), **kw)
        self._roles.append(r)
        return r

    def close(self):
        """Stop everything (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        for r in self._roles:
            r.stop()
        for b in self._buses:
            b.shutdown()
        self._roles, self._buses = [], []
        if self.gw is not None:
            self.gw.destroy_node()
            self.gw = None
        if self.probe is not None:
            self.probe.node.destroy_node()
            self.probe = None
        rclpy.try_shutdown()


@pytest.fixture
def h(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(random.randint(10, 99)))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    harness = Harness(tmp_path)
    yield harness
    harness.close()


def vehicle_state(speed=20.0, w_ds=100.0, **over):
    v = {n: 0.0 for n in topics.VEHICLE_STATE}
    v.update(speed_mps=speed, driveshaft_rad_s=w_ds, engine_rad_s=150.0, engine_load=0.3, gear=12.0)
    v.update(over)
    return make_named_vector(topics.VEHICLE_STATE, [v[n] for n in topics.VEHICLE_STATE], 0)


def cooling_state(ntc=5000.0, sensor=95.0):
    c = {n: 0.0 for n in topics.COOLING_STATE}
    c.update(ntc_ohm=ntc, engine_outlet_degC=90.0, retarder_sensor_degC=sensor)
    return make_named_vector(topics.COOLING_STATE, [c[n] for n in topics.COOLING_STATE], 0)


def level(d) -> int:
    return d[0][0] if isinstance(d[0], bytes) else int(d[0])


def test_no_bus_reports_no_bus_configured(h):
    gw = h.start(interface="")
    d = h.probe.new_diag(lambda lv, msg, v: True)
    assert d is not None, "no /diagnostics from the gateway"
    assert level(d) == 1 and d[1] == "no bus configured"
    assert d[2]["interface"] == "(none)"
    assert gw.roles == {} and gw.count_publishers("/retarder/command") == 0
    assert gw.count_subscribers("/vehicle/state") == 0


def test_ecu_silence_zeroes_the_command_with_error_and_recovers(h):
    h.start(interface="virtual", channel=h.channel, role="plant", ecu_timeout_s=0.3,
            subscribe=("retarder/command", "controller/state"))
    ecu = h.role(EcuSide)
    ecu.start()
    ecu.update(ip_A=0.5, ib=1, intended_braking_pct=60.0, max_available_pct=100.0, torque_mode=1)
    h.probe.publish("cooling/state", cooling_state(sensor=95.0))
    assert wait_for(lambda: h.probe.effort() == [0.5, 1.0]), h.probe.effort()
    assert h.probe.new_diag(lambda lv, msg, v: lv == b"\x00" and v.get("command valid") == "True"), h.probe.diag[-1:]
    # the gateway publishes the ECU's view as /controller/state (for the harness without the controller)
    ok = wait_for(lambda: h.probe.last.get("controller/state") is not None
                  and list(h.probe.last["controller/state"].position)[topics.CONTROLLER_STATE.index("mode")] == 1.0)
    assert ok
    cs = dict(zip(h.probe.last["controller/state"].name, h.probe.last["controller/state"].position))
    assert cs["ip_A"] == pytest.approx(0.5) and cs["torque_cmd_Nm"] == pytest.approx(2400.0)
    assert cs["derate"] == 1.0 and cs["coolant_ecu_degC"] == 95.0

    ecu.stop()  # the ECU falls silent
    t0 = time.monotonic()
    assert wait_for(lambda: h.probe.effort() == [0.0, 0.0], timeout=2.0)
    silent_to_zero = time.monotonic() - t0
    assert silent_to_zero < 0.3 + 0.25, f"command zeroed {silent_to_zero:.2f} s after the ECU stopped"
    d = h.probe.new_diag(lambda lv, msg, v: lv == b"\x02")
    assert d is not None and "forced to zero" in d[1], h.probe.diag[-1:]
    assert int(d[2]["plant.rx_timeouts"]) >= 1 and d[2]["command valid"] == "False"

    ecu.start()  # frames return
    assert wait_for(lambda: h.probe.effort() == [0.5, 1.0], timeout=2.0), h.probe.effort()
    assert h.probe.new_diag(lambda lv, msg, v: lv == b"\x00" and v.get("command valid") == "True"), h.probe.diag[-1:]


def test_nan_on_input_topics_is_rejected_and_counted(h):
    gw = h.start(interface="virtual", channel=h.channel, role="both")
    sniff = h.bus()
    h.probe.publish("vehicle/state", vehicle_state(speed=math.nan))
    bad_cmd = JointState(name=list(topics.COMMAND_JOINTS), effort=[math.nan, 0.0])
    h.probe.publish("ecu/retarder/command", bad_cmd)
    h.probe.publish("cooling/state", cooling_state(ntc=-5.0))
    d = h.probe.new_diag(lambda lv, msg, v: "rejected /ecu/retarder/command" in v
                         and "rejected /vehicle/state" in v and "rejected /cooling/state" in v)
    assert d is not None, h.probe.diag[-1:]
    v = d[2]
    assert v["rejected /vehicle/state"] == "1" and "speed_mps" in v["last rejection /vehicle/state"]
    assert v["rejected /ecu/retarder/command"] == "1" and "proportional_valve" in v["last rejection /ecu/retarder/command"]
    assert v["rejected /cooling/state"] == "1" and "ntc_ohm" in v["last rejection /cooling/state"]
    assert level(d) >= 1
    # rejected at the node: nothing reached the roles (their own NaN counters stay 0)
    assert v["plant.tx_rejected_nan"] == "0" and v["ecu.tx_rejected_nan"] == "0"
    # a good message afterwards goes on the bus: ETC1 output shaft speed from the driveshaft speed
    h.probe.publish("vehicle/state", vehicle_state(w_ds=100.0))
    codec = load_codec()
    etc1 = codec.frame_id("ETC1", sa=0x03)

    def shaft_rpm():
        m = sniff.recv(timeout=0.1)
        while m is not None:
            if m.arbitration_id == etc1:
                rpm = codec.decode_payload("ETC1", m.data).get("OutputShaftSpeed")
                if rpm is not None:
                    return rpm
            m = sniff.recv(timeout=0.05)
        return None
    assert wait_for(lambda: (shaft_rpm() or 0) > 900, timeout=3.0)
    assert gw.roles["plant"].stats["tx_rejected_nan"] == 0


def test_ecu_role_publishes_the_bus_values_for_the_controller(h):
    h.start(interface="virtual", channel=h.channel, role="ecu",
            subscribe=("ecu/vehicle/joint_states", "ecu/cooling/state"))
    plant = h.role(PlantSide)
    plant.start()
    plant.update(speed_mps=20.0, driveshaft_rad_s=100.0, engine_rad_s=150.0, ntc_ohm=4321.0, coolant_degC=90.0)

    def vjs():
        m = h.probe.last.get("ecu/vehicle/joint_states")
        return m is not None and abs(m.velocity[1] - 100.0) < 0.1 and m
    m = wait_for(vjs)
    assert m and list(m.name) == list(topics.VEHICLE_JOINTS)
    assert m.velocity[0] == pytest.approx(20.0, abs=1 / 256 / 3.6)  # SPN 84: 1/256 km/h
    assert m.velocity[1] == pytest.approx(100.0, abs=0.125 * math.pi / 30)  # SPN 191: 0.125 rpm
    def engine_coolant():  # ET1 comes once a second
        m = h.probe.last.get("ecu/cooling/state")
        return m is not None and m.position[topics.COOLING_STATE.index("engine_outlet_degC")] == 90.0
    assert wait_for(engine_coolant)
    cs = dict(zip(h.probe.last["ecu/cooling/state"].name, h.probe.last["ecu/cooling/state"].position))
    assert list(cs) == list(topics.COOLING_STATE)
    assert cs["ntc_ohm"] == pytest.approx(4321.0, abs=0.1) and cs["engine_outlet_degC"] == 90.0
    # the controller's command goes onto the bus (HILIO from the I/O box) and reaches a PlantSide
    h.probe.publish("ecu/retarder/command", JointState(name=list(topics.COMMAND_JOINTS), effort=[0.7, 1.0]))
    assert wait_for(lambda: abs(plant.command().ip_A - 0.7) < 1e-9 and plant.command().ib == 1)
    # another layout of the same message (joints swapped, a velocity array) takes the gateway's
    # deserializing path instead of its fixed-layout CDR read, and means the same
    other = JointState(name=list(reversed(topics.COMMAND_JOINTS)), velocity=[0.0, 0.0], effort=[0.0, 0.3])
    h.probe.publish("ecu/retarder/command", other)
    assert wait_for(lambda: abs(plant.command().ip_A - 0.3) < 1e-9 and plant.command().ib == 0)


def test_only_the_configured_tx_messages_at_their_rates(h):
    """Sniff the channel: the gateway (both roles) sends its TX plan, its claims and the RC exchange, nothing else."""
    sniff = h.bus()  # before the gateway starts: sees the address claims too
    frames = []
    notifier = can.Notifier(sniff, [frames.append], timeout=0.05)
    try:
        gw = h.start(interface="virtual", channel=h.channel, role="both")
        # feed every input once so that all messages carry values
        h.probe.publish("vehicle/state", vehicle_state())
        h.probe.publish("cooling/state", cooling_state())
        h.probe.publish("ecu/retarder/command", JointState(name=list(topics.COMMAND_JOINTS), effort=[0.4, 0.0]))
        time.sleep(3.0)
    finally:
        notifier.stop()
    plan = {}
    for r in gw.roles.values():
        plan.update(r.tx_plan())
    mine = {a for r in gw.roles.values() for a in r.addresses.values()}
    allowed_protocol = {j1939.PGN_ADDRESS_CLAIM, j1939.PGN_REQUEST} | {0xEC00, 0xEB00}  # claim, request, TP.CM/TP.DT
    by_id: dict[int, list[float]] = {}
    for m in frames:
        assert not m.is_error_frame
        by_id.setdefault(m.arbitration_id, []).append(m.timestamp)
    for fid in by_id:
        if fid in plan:
            continue
        f = j1939.unpack_id(fid)
        assert f.pgn in allowed_protocol and f.sa in mine, f"unexpected frame {fid:#x} (PGN {f.pgn:#x})"
    assert set(plan) <= set(by_id), f"missing: {[hex(i) for i in set(plan) - set(by_id)]}"
    for fid, period in plan.items():
        ts = sorted(by_id[fid])[1:]  # the first interval may include the start
        if len(ts) < 3:
            continue  # 1 s messages: 2-3 frames in 3 s
        mean = (ts[-1] - ts[0]) / (len(ts) - 1)
        assert mean == pytest.approx(period, rel=0.1), f"{fid:#x}: mean period {mean:.4f} s, configured {period} s"


def test_tx_frames_on_diagnostics_are_the_frames_on_the_bus(h):
    """/diagnostics `plant.tx_frames` read 6 where about 9,000 periodic frames went out: now each role's
    count is what a sniffer counts from its addresses (the roles stopped, so the counts hold still)."""
    sniff = h.bus()  # before the gateway starts: sees the address claims too
    frames = []
    notifier = can.Notifier(sniff, [frames.append], timeout=0.05)
    try:
        gw = h.start(interface="virtual", channel=h.channel, role="both")
        assert h.probe.new_diag(lambda lv, msg, v: int(v.get("ecu.rx_frames", "0")) > 200, timeout=10.0)
        for r in gw.roles.values():
            r.stop()
        time.sleep(0.3)  # the sniffer's notifier takes the last frames
        d = h.probe.new_diag(lambda lv, msg, v: True)
    finally:
        notifier.stop()
    assert d is not None
    for name, r in gw.roles.items():
        sas = set(r.addresses.values())
        on_bus = sum(1 for m in frames if not m.is_error_frame and m.arbitration_id & 0xFF in sas)
        assert int(d[2][f"{name}.tx_frames"]) == on_bus > 100, name
    assert d[2]["target rate [Hz]"] == "1000"


def test_raw_frames_only_with_allow_raw(h):
    gw = h.start(interface="virtual", channel=h.channel, role="plant", allow_raw=True)
    assert gw.count_subscribers("/can_gateway/raw_tx") == 1
    sniff = h.bus()
    msg = UInt8MultiArray(data=list((0x18FFAAE1).to_bytes(4, "big")) + [1, 2, 3])
    h.probe.publish("/can_gateway/raw_tx", msg, UInt8MultiArray)

    def got():
        m = sniff.recv(timeout=0.1)
        while m is not None:
            if m.arbitration_id == 0x18FFAAE1:
                return bytes(m.data)
            m = sniff.recv(timeout=0.02)
        return None
    assert wait_for(got) == b"\x01\x02\x03"
    h.probe.publish("/can_gateway/raw_tx", UInt8MultiArray(data=[1, 2]), UInt8MultiArray)
    assert h.probe.new_diag(lambda lv, msg, v: v.get("rejected /can_gateway/raw_tx") == "1")


def test_no_raw_topic_by_default(h):
    gw = h.start(interface="virtual", channel=h.channel, role="plant")
    time.sleep(0.3)
    assert gw.count_subscribers("/can_gateway/raw_tx") == 0
    assert not [n for n, _ in gw.get_topic_names_and_types() if "raw" in n]


def test_can_log_written_in_the_gateway_process(h, tmp_path):
    log = tmp_path / "frames.log"
    h.start(interface="virtual", channel=h.channel, role="both", can_log=str(log))
    d = h.probe.new_diag(lambda lv, msg, v: int(v.get("can_log frames", "0")) > 100)
    assert d is not None and d[2]["can_log"] == str(log)
    h.close()  # flushes and closes the file
    ids = {m.arbitration_id for m in can.LogReader(str(log))}
    codec = load_codec()
    assert codec.frame_id("ERC1") in ids and codec.frame_id("ETC1", sa=0x03) in ids
    assert any(j1939.unpack_id(i).pgn == j1939.PGN_ADDRESS_CLAIM for i in ids)  # recorded from the start


def test_bad_parameters_fail_fast(h):
    with pytest.raises(ValueError, match="role"):
        h.start(interface="virtual", channel=h.channel, role="truck")
    rclpy.try_shutdown()
    with pytest.raises(ValueError, match="udp_multicast"):
        h.start(interface="udp_multicast")


def test_engine_retarder_erc1_from_its_state_and_tsc1_to_0x0f_as_a_request(h):
    """Plant role: /engine_brake/state -> ERC1 from SA 0x0F; a TSC1 to 0x0F -> /engine_brake/request."""
    sniff = h.bus()
    frames = []
    notifier = can.Notifier(sniff, [frames.append], timeout=0.05)
    codec = load_codec()
    try:
        h.start(subscribe=("engine_brake/request",), interface="virtual", channel=h.channel, role="plant")
        ref = h.gw.plant.engine_brake_reference_torque_Nm
        state = {n: 0.0 for n in topics.ENGINE_BRAKE_STATE}
        state.update(torque_Nm=0.5 * ref, available_torque_Nm=0.8 * ref, request=1.0, active=1.0)
        erc1_0f = 0x18F0000F

        def actual_pct():
            got = [m for m in list(frames) if m.arbitration_id == erc1_0f]
            return got and codec.decode_payload("ERC1", got[-1].data)["ActualRetarderPercentTorque"]

        def published():
            h.probe.publish("engine_brake/state", make_named_vector(
                topics.ENGINE_BRAKE_STATE, [state[n] for n in topics.ENGINE_BRAKE_STATE], 0))
            return actual_pct() == -50
        assert wait_for(published, timeout=4.0)
        last = codec.decode_payload("ERC1", [m for m in frames if m.arbitration_id == erc1_0f][-1].data)
        assert last["IntendedRetarderPercentTorque"] == -80 and last["ActualMaxAvailableRetarderPercentTorque"] == -80
        # no TSC1: the request is 0
        assert wait_for(lambda: h.probe.last.get("engine_brake/request") is not None)
        assert list(h.probe.last["engine_brake/request"].position) == [0.0]
        fid = codec.frame_id("TSC1", sa=0x27, da=0x0F)
        data = codec.encode("TSC1", {"OverrideControlMode": 2, "OverrideControlModePriority": 1,
                                     "RequestedTorqueLimit": -60.0})

        def requested(counter=[0]):  # noqa: B006  a TSC1 every call, as a controller sends it
            sniff.send(can.Message(arbitration_id=fid, is_extended_id=True,
                                   data=j1939.tsc1_with_counter(data, counter[0] % 8, fid)))
            counter[0] += 1
            m = h.probe.last.get("engine_brake/request")
            return m is not None and list(m.position) == [pytest.approx(0.6)]
        assert wait_for(requested, timeout=4.0, step=0.05)
        assert list(h.probe.last["engine_brake/request"].name) == list(topics.ENGINE_BRAKE_REQUEST)
    finally:
        notifier.stop()


def test_bad_frames_between_good_ones_are_not_silence_and_not_available_is_said(h):
    """Issue 32 through the node: all-0xFF/0xFE frames on the ECU's IDs between its good ones change no
    command and no silence; the box reporting Ip not available for longer than 0.3 s zeroes the command
    with the reason "not available" (its own span, not a silence)."""
    h.start(interface="virtual", channel=h.channel, role="plant", ecu_timeout_s=0.3)
    ecu = h.role(EcuSide)
    ecu.start()
    ecu.update(ip_A=0.5, ib=1, intended_braking_pct=60.0, max_available_pct=100.0, torque_mode=1)
    assert wait_for(lambda: h.probe.effort() == [0.5, 1.0]), h.probe.effort()
    efforts = []
    h.probe.node.create_subscription(JointState, "retarder/command", lambda m: efforts.append(list(m.effort)),
                                     loop_qos(False, 1000))
    sniff = h.bus()
    sent = 0
    for i in range(100):  # 1 s: a bad frame every 10 ms, between the box's good ones
        for can_id in (0x18FF10E0, 0x18F00010):
            sniff.send(can.Message(arbitration_id=can_id, data=b"\xff" * 8 if i % 2 else b"\xfe" * 8))
        sniff.send(can.Message(arbitration_id=0x18FF10E0, data=bytes(3)))  # short
        sent += 1
        time.sleep(0.01)
    d = h.probe.new_diag(lambda lv, msg, v: "plant.rx HILIO" in v)
    assert d is not None
    counts = d[2]["plant.rx HILIO"]
    assert f"not_available={sent // 2}" in counts and f"error={sent // 2}" in counts
    assert f"wrong_dlc={sent}" in counts, counts
    assert efforts and all(e == [0.5, 1.0] for e in efforts), {tuple(e) for e in efforts}
    assert d[2]["ecu silent spans [s]"] == "" and d[2]["ecu silent since [s]"] == ""
    assert d[2]["ecu not available spans [s]"] == ""
    assert int(d[2]["plant.rx_timeouts"]) == 0

    with ecu._lock:  # the I/O box says: valve current not available
        ecu._tx["HILIO"].values["ProportionalValveCurrent"] = None
        ecu._tx["HILIO"].dirty = True
    assert wait_for(lambda: h.probe.effort() == [0.0, 0.0], timeout=2.0)
    d = h.probe.new_diag(lambda lv, msg, v: lv == b"\x02" and v.get("ecu not available since [s]"))
    assert d is not None and "not available" in d[1] and "silent" not in d[1], h.probe.diag[-1:]
    assert d[2]["ecu silent since [s]"] == ""
    ecu.update(ip_A=0.5)  # back
    assert wait_for(lambda: h.probe.effort() == [0.5, 1.0], timeout=2.0)
    d = h.probe.new_diag(lambda lv, msg, v: v.get("ecu not available spans [s]"))
    assert d is not None and d[2]["ecu silent spans [s]"] == "", d[2]


def test_role_both_never_switches_terminal_15_and_plant_reports_it(h):
    """--can virtual (role both): the ECU is the graph's own, so the plant never switches its ignition line;
    the diagnostics carry the ignition record for the harness's summary."""
    gw = h.start(interface="virtual", channel=h.channel, role="both")
    assert gw.roles["plant"].ignition_record()["state"] == "not switched"
    d = h.probe.new_diag(lambda lv, msg, v: "ignition" in v)
    assert d is not None and d[2]["ignition"] == "not switched" and d[2]["ignition warnings"] == ""
