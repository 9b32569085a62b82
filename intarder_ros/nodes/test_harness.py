"""test_harness: replays a scenario into the graph, records it and judges the run.

Reads the same scenario YAML as `intarder sim`. Every 0.1 s slot n it
publishes /harness/inputs (grade from the road profile at the vehicle's
distance, the command time line), in sim time also /clock; it records the
10 Hz states of the other nodes, and at the end writes summary.json (same
keys as `intarder sim`), signals.csv and plots to `output_dir`, then exits 0
when every expect check passes, 1 otherwise (3 on a stalled graph).

Sim time: slot n is published once the vehicle's state of time n*0.1 s is
there (the grade may depend on distance); row n is recorded once every
expected state of time n*0.1 s is there. Real time: a wall-clock timer, the
newest states, and the run starts when every expected publisher is up.
In real time the summary also says whether the run kept real time:
`real_time` holds, per node, the model time it skipped during the run
(stalls longer than its catch-up) and its catch-up ticks, from the nodes'
/diagnostics (1 Hz, so the last second may be missing); a run whose nodes
skipped model time lost that much heat, travel and control time, and the
harness logs a warning naming them.
With `wait_for_recorder` (a bag): in sim time slot n also waits until the
bag recorder's /bag_recorder/recorded_until reaches n*0.1 s - RECORDER_LEAD:
a recorder that falls behind slows the lockstep instead of losing the
messages its publishers' 200-message history no longer holds. In real time
slot 0 waits until the recorder's /bag_recorder/matched counts, on every topic
it records, the publishers the harness sees there (the topics are volatile:
what goes out before the match is not in the bag); after RECORDER_MATCH_WAIT_S
the run starts anyway and says so.
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import ParameterDescriptor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, Joy

from .. import bounds, topics
from ..exit_codes import ExitCode, for_signal
from ..runtime import harness_inputs
from ..runtime.graph_node import DIAG_PREFIX, OK, WARN, Condition, GraphNode
from ..runtime.messages import named_vector
from ..runtime.qos import SLOW_NS
from ..runtime.runner import run
from ..runtime.wall_timer import wall_timer
from ..sim import scenario as scenario_mod
from ..units import KMH_PER_MPS
from ..units import RPM_PER_RAD_S as RPM
from .gateway import ecu_silence
from .harness.report import GatewayRate, GrantedRecord, Integrity, RunReport, can_record
from .harness.watchdog import (
    ALL_NODES,
    MATCHED_TOPIC,
    OPTIONAL_TIMING,
    RECORDER_LEAD_NS,
    RECORDER_MATCH_WAIT_S,
    RECORDER_TOPIC,
    STATE_TOPICS,
    TIMING,
    RunProgress,
    Watchdog,
)


class TestHarness(GraphNode):
    """See the module docstring; the end of a run is its `report`'s, the watch over the graph its `watchdog`'s."""

    def __init__(self, **node_kwargs):
        super().__init__("test_harness", **node_kwargs)
        self._declare_own_parameters()
        self._setup()

    def _declare_own_parameters(self) -> None:
        self.declare_parameter("output_dir", "out/harness", ParameterDescriptor(
            description="folder for summary.json, signals.csv and plots", read_only=True))
        self.declare_parameter("plots", True, ParameterDescriptor(
            description="write overview.png and retarder.png at the end (false: summary and signals only)",
            read_only=True))
        self.declare_parameter("expected_nodes", list(ALL_NODES), ParameterDescriptor(
            description="nodes whose 10 Hz state the harness waits for and records", read_only=True))
        self.declare_parameter("stall_timeout_s", 30.0, ParameterDescriptor(
            description="[s] wall time without progress before the run is declared stalled", read_only=True))
        self.declare_parameter("start_delay_s", 0.0, ParameterDescriptor(
            description="[s] wall time to wait before the first slot (lets a bag recorder match every publisher)",
            read_only=True))
        self.declare_parameter("start_timeout_s", 60.0, ParameterDescriptor(
            description="[s] wall time to wait for the expected nodes (real time)", read_only=True))
        self.declare_parameter("wait_for_recorder", False, ParameterDescriptor(
            description=f"sim time: pace the slots by the bag recorder's {RECORDER_TOPIC}; real time: slot 0 "
                        f"waits until it has matched every publisher ({MATCHED_TOPIC}) (intarder graph --bag)",
            read_only=True))
        self.declare_parameter("duration_s", 0.0, ParameterDescriptor(
            description="[s] run only this long (0: the scenario's duration)", read_only=True))
        self.declare_parameter("hung_timeout_s", 5.0, ParameterDescriptor(
            description="[s] real time: a node whose /diagnostics or outputs stop this long is hung: "
                        "the run ends with exit 4 naming it (warned from 2 s)", read_only=True))

    def _setup(self) -> None:
        self.sc = self.load_scenario()
        if self.sc is None:
            raise ValueError("test_harness needs the 'scenario' parameter (name or YAML path)")
        d = float(self.get_parameter("duration_s").value)
        if d < 0.0 or d > 1e6:
            raise ValueError(f"duration_s = {d}: valid 0 .. 1e6 [s]")
        if d > 0.0:  # its own duration is kept: a check the cut run does not cover is not judged (sim/checks.py)
            self.sc = scenario_mod.shortened(self.sc, d)
        expected = set(self.get_parameter("expected_nodes").value)
        unknown = expected - set(ALL_NODES)
        if unknown:
            raise ValueError(f"expected_nodes: unknown {sorted(unknown)}; valid {list(ALL_NODES)}")
        self.state_topics = [t for t, (node, _) in STATE_TOPICS.items() if node in expected]
        self.buffers: dict[str, dict[int, np.ndarray]] = {t: {} for t in self.state_topics}
        self.latest: dict[str, np.ndarray] = {}
        for t in self.state_topics:
            self.loop_subscription(JointState, t, lambda m, t=t: self._on_state(t, m), depth=10)
        self.pub_inputs = self.loop_publisher(Joy, "/harness/inputs")
        self.timing: dict[str, dict] = {}  # node -> newest cumulative timing counters
        self.out_of_range: dict[str, dict] = {}  # state topic -> first field outside its physical range, count
        self.can_values: dict | None = None  # the can_gateway's newest /diagnostics values (a --can run)
        self.gateway_rate = GatewayRate()  # its steps during the run
        self.t_start_ros_s: float | None = None  # ROS time [s] at the run's start (real time)
        self.timing_at_start: dict[str, dict] = {}
        if not self.sim_time:
            self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        self.rt_granted = GrantedRecord(self, expected)  # what the processes got of --rt-priority, --cpus, ...
        self._setup_recorder_wait()
        self.pub_clock = self.create_publisher(Clock, "/clock", 10) if self.sim_time else None
        self.n_slots = int(round(self.sc.duration_s / scenario_mod.SLOW_DT_S))
        self.next_slot = 0
        self.next_row = 0
        self.rows: list[dict] = []
        self.grade_pct = {}
        self.last_progress = time.monotonic()
        self.t_created = time.monotonic()
        self.t_start = None
        self.exit_code = ExitCode.OK
        self.done = False
        self.start_delay = float(self.get_parameter("start_delay_s").value)
        self.report = RunReport(self.sc, self.sim_time, str(self.get_parameter("output_dir").value),
                                bool(self.get_parameter("plots").value), self.get_logger())
        self.watchdog = Watchdog(self, self.health, sim_time=self.sim_time,
                                 stall_timeout_s=float(self.get_parameter("stall_timeout_s").value),
                                 hung_timeout_s=float(self.get_parameter("hung_timeout_s").value),
                                 start_timeout_s=float(self.get_parameter("start_timeout_s").value))
        if self.sim_time:
            self._advance_sim()
            wall_timer(self, 0.2, self._advance_sim)
        else:
            self._wait_t0 = time.monotonic()
            self._recorder_waited = False
            wall_timer(self, 0.1, self._tick_real)
        wall_timer(self, 1.0, self._watch)

    # --- inputs ---------------------------------------------------------
    def _on_state(self, topic: str, msg: JointState) -> None:
        try:
            v = named_vector(msg, STATE_TOPICS[topic][1])
        except ValueError as exc:
            self.health.reject(topic, str(exc))
            return
        self.latest[topic] = v
        t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.watchdog.saw_state(topic, t)
        self.buffers[topic][t] = v
        if self.sim_time:
            self._advance_sim()

    def _on_recorded(self, msg: Time) -> None:
        self.recorded_until_ns = max(self.recorded_until_ns, msg.sec * 1_000_000_000 + msg.nanosec)
        self._advance_sim()

    def _setup_recorder_wait(self) -> None:
        """wait_for_recorder: sim time paces by the recorder's progress, real time gates slot 0 on its matches."""
        self.wait_for_recorder = bool(self.get_parameter("wait_for_recorder").value)
        self.recorded_until_ns = -1
        self.recorder_matched: dict[str, int] | None = None  # real time: the recorder's ~/matched
        if self.wait_for_recorder:
            from .bag_recorder import PROGRESS_QOS

            if self.sim_time:
                self.create_subscription(Time, RECORDER_TOPIC, self._on_recorded, PROGRESS_QOS)
            else:
                self.create_subscription(DiagnosticStatus, MATCHED_TOPIC, self._on_matched, PROGRESS_QOS)

    def _on_matched(self, msg: DiagnosticStatus) -> None:
        try:
            self.recorder_matched = {kv.key: int(kv.value) for kv in msg.values}
        except ValueError as exc:
            self.health.reject(MATCHED_TOPIC, str(exc))

    def _recorder_unmatched(self) -> list[str]:
        """Real time with a bag: the recorded topics whose publishers (as this node sees them) the recorder
        has not all matched yet ([] once it has, or after RECORDER_MATCH_WAIT_S, said once)."""
        if not self.wait_for_recorder or self.sim_time or self._recorder_waited:
            return []
        m = self.recorder_matched
        behind = ["the recorder's " + MATCHED_TOPIC] if m is None else [
            t for t, n in m.items() if t not in ("/diagnostics", "/clock") and n < self.count_publishers(t)]
        if behind and time.monotonic() - self._wait_t0 > RECORDER_MATCH_WAIT_S:
            self.get_logger().warning(f"the bag recorder has not matched every publisher after {RECORDER_MATCH_WAIT_S:.0f} s "
                                      f"({', '.join(behind)}): starting anyway; the bag may miss the first messages")
            self._recorder_waited = True
            return []
        return behind

    def _recorder_behind(self, n: int) -> bool:
        if not self.wait_for_recorder:
            return False
        if n == 0:  # /clock is volatile: the recorder must hear it before the first slot (or the bag misses it)
            try:
                subs = self.get_subscriptions_info_by_topic("/clock")
            except Exception:  # a context shutting down
                return True
            return not any(i.node_name == "bag_recorder" for i in subs)
        return self.recorded_until_ns < n * SLOW_NS - RECORDER_LEAD_NS

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if not st.name.startswith(DIAG_PREFIX):
                continue
            name = st.name[len(DIAG_PREFIX):]
            if name != self.get_name():
                self.watchdog.saw_diagnostics(name)
            vals = {kv.key: kv.value for kv in st.values}
            if name == "can_gateway":
                self._on_gateway(vals)
            if not all(k in vals for k in TIMING):
                continue  # not a loop node, or no tick yet
            try:
                counters = {key: conv(vals[k]) for k, (key, conv) in TIMING.items()}
                counters.update({key: conv(vals[k]) for k, (key, conv) in OPTIONAL_TIMING.items() if k in vals})
            except ValueError as exc:
                self.health.reject("/diagnostics", f"{st.name}: {exc}")
                continue
            self.timing[st.name[len(DIAG_PREFIX):]] = counters

    def _on_gateway(self, vals: dict) -> None:
        """A --can run: keep the gateway's ECU-silence record; a lost bus ends the run (ExitCode.CAN_LINK, named)."""
        self.can_values = vals
        self.gateway_rate.add(vals, time.monotonic(), during_run=self.t_start is not None and not self.done)
        lost = vals.get(ecu_silence.BUS_LOST_KEY)
        if lost and not self.done:
            self.get_logger().error(f"CAN bus lost: {lost}; ending the run")
            self._finish(complete=False, reason=f"CAN bus lost: {lost}")
            self.exit_code = ExitCode.CAN_LINK

    def real_time_kept(self) -> dict:
        """Per node: what it skipped and caught up between the start and now (see the module docstring)."""
        out = {}
        for node, end in sorted(self.timing.items()):
            start = self.timing_at_start.get(node, {})
            out[node] = {k: end[k] - start.get(k, 0) for k in end}
            for k in ("model_time_skipped_s", "stale_input_s"):
                if k in out[node]:
                    out[node][k] = round(out[node][k], 3)
        return out

    def _slot_values(self, n: int, distance_m: float) -> dict:
        t_s = n * scenario_mod.SLOW_DT_S
        cmd = scenario_mod.command_state_at(self.sc, t_s)
        g_pct = self.sc.road.grade_pct_at(t_s, distance_m)
        self.grade_pct[n] = g_pct
        return {**cmd, "grade_rad": math.atan(g_pct / 100.0), "ambient_degC": self.sc.ambient_degC}

    def _publish_slot(self, n: int, t_ns: int, distance_m: float) -> None:
        if self.pub_clock is not None:
            c = Clock()
            c.clock.sec, c.clock.nanosec = int(t_ns // 1_000_000_000), int(t_ns % 1_000_000_000)
            self.pub_clock.publish(c)
        self.pub_inputs.publish(harness_inputs.build(self._slot_values(n, distance_m), t_ns))

    # --- sim time: lockstep on stamps -------------------------------------
    def _advance_sim(self) -> None:
        if self.done:
            return
        vs = self.buffers.get("/vehicle/state")
        if self.next_slot == 0 and time.monotonic() - self.t_created < self.start_delay:
            return
        while self.next_slot < self.n_slots:
            t = self.next_slot * SLOW_NS
            if vs is not None and t not in vs:
                break
            if self._recorder_behind(self.next_slot):
                break
            dist = float(vs[t][topics.VEHICLE_STATE.index("distance_m")]) if vs is not None else 0.0
            if self.t_start is None:
                self.t_start = time.monotonic()
            self._publish_slot(self.next_slot, t, dist)
            self.next_slot += 1
            self.last_progress = time.monotonic()
        while self.next_row <= self.n_slots:
            t = self.next_row * SLOW_NS
            if self.next_row >= self.next_slot and self.next_slot < self.n_slots:
                break  # slot n (held back for the recorder) still needs the vehicle state of row n
            if not all(t in self.buffers[tp] for tp in self.state_topics):
                break
            self._record(self.next_row, {tp: self.buffers[tp].pop(t) for tp in self.state_topics})
            self.next_row += 1
            self.last_progress = time.monotonic()
        if self.next_row > self.n_slots:
            self._finish()

    # --- real time ----------------------------------------------------------
    def _tick_real(self) -> None:
        if self.done:
            return
        if self.t_start is None:
            # the nodes' topics are volatile in real time: their initial outputs may have gone before we
            # matched, and they step (and publish) only once our inputs come. So: once every expected
            # state topic has a publisher, publish slot 0 (again each tick) until every state is here
            unmatched = [t for t in self.state_topics if self.count_publishers(t) == 0]
            missing = unmatched or [t for t in self.state_topics if t not in self.latest]
            if missing:
                self.health.set(Condition.WAITING_FOR_NODES, WARN, "waiting for " + ", ".join(missing))
                if self._end_stalled(self.watchdog.not_up(missing, time.monotonic() - self._wait_t0)):
                    return
            if time.monotonic() - self.t_created < self.start_delay or unmatched:
                return
            behind = self._recorder_unmatched()
            if behind:
                self.health.set(Condition.WAITING_FOR_NODES, WARN, "waiting for the bag recorder: " + ", ".join(behind))
                return
            if missing:
                self._publish_slot(0, self.ros_now_ns(), 0.0)
                return
            self.health.set(Condition.OK, OK, "running")
            self.t_start = time.monotonic()
            self.t_start_ros_s = self.get_clock().now().nanoseconds * 1e-9
            self.timing_at_start = {n: dict(c) for n, c in self.timing.items()}
            self.n_real = 0
        n = self.n_real
        vs = self.latest.get("/vehicle/state")
        dist = float(vs[topics.VEHICLE_STATE.index("distance_m")]) if vs is not None else 0.0
        if n < self.n_slots:
            self._publish_slot(n, self.ros_now_ns(), dist)
        self._record(n, dict(self.latest))
        self.n_real += 1
        self.last_progress = time.monotonic()
        if n >= self.n_slots:
            self._finish()

    # --- recording and the end ---------------------------------------------
    def _record(self, n: int, states: dict) -> None:
        if n > 0 and n % max(self.n_slots // 20, 1) == 0:
            wall = time.monotonic() - (self.t_start or self.t_created)
            self.get_logger().info(f"progress: t = {n * scenario_mod.SLOW_DT_S:.1f} / {self.sc.duration_s:.1f} s "
                                   f"({100.0 * n / self.n_slots:.0f} %, {n * scenario_mod.SLOW_DT_S / max(wall, 1e-9):.2f}x real time)")
        row = {"t": n * scenario_mod.SLOW_DT_S}
        cmd = scenario_mod.command_state_at(self.sc, max(n - 1, 0) * scenario_mod.SLOW_DT_S)
        row["grade"] = self.grade_pct.get(max(n - 1, 0), 0.0)
        row["lever"] = cmd["lever_pct"]
        row["set_speed"] = cmd["bremsomatic_set_mps"] * KMH_PER_MPS
        row["driver_speed"] = cmd["driver_speed_mps"] * KMH_PER_MPS

        def get(topic, name, scale=1.0):
            v = states.get(topic)
            if v is None:
                return math.nan
            return float(v[STATE_TOPICS[topic][1].index(name)]) * scale

        V, R, C, E = "/vehicle/state", "/retarder/state", "/cooling/state", "/controller/state"
        row.update(
            speed=get(V, "speed_mps", KMH_PER_MPS), distance=get(V, "distance_m"), gear=get(V, "gear"),
            engine_speed=get(V, "engine_rad_s", RPM), accelerator=get(V, "accelerator"),
            service_brake=get(V, "service_brake"), driveshaft_speed=get(V, "driveshaft_rad_s", RPM),
            ip_cmd=get(E, "ip_A"), ip=get(E, "ip_A"), ib=get(E, "ib"), torque_cmd=get(E, "torque_cmd_Nm"),
            torque_limit=get(E, "torque_limit_Nm"), derate=get(E, "derate"), mode=get(E, "mode"),
            torque_ds=get(R, "torque_ds_Nm"), steering_pressure=get(R, "steering_pressure_bar"),
            outlet_pressure=get(R, "outlet_pressure_bar"), fill=get(R, "fill"),
            retarder_power=get(R, "power_W", 1e-3),
            retarder_outlet_temp=get(C, "retarder_outlet_degC"), retarder_inlet_temp=get(C, "retarder_inlet_degC"),
            engine_outlet_temp=get(C, "engine_outlet_degC"), radiator_temp=get(C, "radiator_degC"),
            retarder_sensor_temp=get(C, "retarder_sensor_degC"), thermostat=get(C, "thermostat_opening"),
            fan_speed=get(C, "fan_speed_rad_s", RPM), heat_to_air=get(C, "heat_to_air_W", 1e-3),
        )
        row["_energy"] = (get(R, "energy_J"), get(C, "energy_into_coolant_J"), get(C, "hx_stored_J"))
        self.rows.append(row)
        for topic, v in states.items():
            if v is None or topic not in STATE_TOPICS:
                continue
            bad = bounds.out_of_range(STATE_TOPICS[topic][1], v)
            if bad:
                entry = self.out_of_range.setdefault(topic, {"first_t_s": row["t"], "first": bad[0], "rows": 0})
                entry["rows"] += 1

    # --- the watchdog and the end --------------------------------------------
    def _watch(self) -> None:
        """Once a second (a wall timer): the watchdog's look at the graph; a stalled or hung one ends the run."""
        if self.done:
            return
        at_ns, waiting = self.next_row * SLOW_NS, []
        if self.sim_time:  # what the lockstep waits for (the watchdog says it when the wait is long)
            waiting = [(STATE_TOPICS[tp][0], tp) for tp in self.state_topics if at_ns not in self.buffers[tp]]
            if self._recorder_behind(self.next_slot):
                waiting.append(("bag_recorder", f"{RECORDER_TOPIC} (recorded until {self.recorded_until_ns * 1e-9:.3f} s)"))
        self._end_stalled(self.watchdog.check(RunProgress(
            idle_s=time.monotonic() - self.last_progress, started=self.t_start is not None,
            has_rows=bool(self.rows), at_ns=at_ns, waiting_for=waiting)))

    def _end_stalled(self, reason: str | None) -> bool:
        """The watchdog's `reason` (a stalled or hung graph, nodes that did not come up) ends the run,
        incomplete, with ExitCode.STALLED; False when there is none."""
        if not reason:
            return False
        self._finish(complete=False, reason=reason)
        self.exit_code = ExitCode.STALLED
        return True

    def _finish(self, complete: bool = True, reason: str = "") -> None:
        """The end of the run, once: the report writes what there is (harness/report.py), a complete
        run's verdict becomes the exit code, and the node asks to stop."""
        if self.done:
            return
        self.done = True
        # one more look for second publishers: a short sim-time run (2.5 s wall) gets only two of the
        # watchdog's once-a-second looks, and an intruder found in neither went unreported (CI)
        self.watchdog.check_publishers()
        wall = time.monotonic() - (self.t_start or self.t_created)
        self.report.write(self.rows, complete, reason, wall, Integrity(
            extra_publishers=self.watchdog.extra_publishers, out_of_range=self.out_of_range,
            hung=self.watchdog.hung, real_time=None if self.sim_time else self.real_time_kept(),
            can=can_record(self.can_values, self.get_clock().now().nanoseconds * 1e-9, self.t_start_ros_s),
            gateway_rate=self.gateway_rate.figures(), rt=self.rt_granted.record()))
        if complete:
            self.exit_code = self.report.exit_code
        self._stop()

    def on_interrupted(self, signum: int) -> None:
        """SIGINT/SIGTERM before the end: never a pass. A partial summary, exit 128 + signal."""
        import signal as _signal

        if self.done:
            return
        self._finish(complete=False, reason=f"interrupted by {_signal.Signals(signum).name}")
        self.exit_code = for_signal(signum)

    def _stop(self) -> None:
        self.stop_requested = True

def main(args=None):
    return run(TestHarness, args)


if __name__ == "__main__":
    sys.exit(main())
