"""The test harness's watch over the graph (its Watchdog part): a stalled lockstep (sim time), a hung
node (real time: its /diagnostics or its state stop), a second publisher on a graph topic. Each ends
the run or is noted in the summary, named. Also the harness's shared names: the state topics it
records.
"""
from __future__ import annotations

import time

from ... import topics
from ...exit_codes import ExitCode
from ...runtime.graph_node import ERROR, OK, WARN
from ...runtime.loop_node import CATCHUP_KEY, SKIPPED_KEY, STALE_KEY
from ...runtime.qos import SLOW_NS

STATE_TOPICS = {
    "/vehicle/state": ("vehicle_dynamics", topics.VEHICLE_STATE),
    "/retarder/state": ("retarder_plant", topics.RETARDER_STATE),
    "/cooling/state": ("cooling_system", topics.COOLING_STATE),
    "/controller/state": ("bremsomatic_controller", topics.CONTROLLER_STATE),
}
ALL_NODES = ("vehicle_dynamics", "retarder_plant", "cooling_system", "bremsomatic_controller")
# /diagnostics values of a LoopNode (base.LoopNode.timing_values) -> summary keys (cumulative counters)
TIMING = {SKIPPED_KEY: ("model_time_skipped_s", float), CATCHUP_KEY: ("catchup_ticks", int)}
OPTIONAL_TIMING = {STALE_KEY: ("stale_input_s", float)}  # real time only, and only loop nodes
# slot n waits for the recorder to hold the 1 kHz topics up to n*0.1 s minus this: the lockstep then
# runs at most 150 ms (slot n lets the nodes step to (n+1)*0.1 s) ahead of it, inside the 200 ms
# (200 messages at 1 kHz) of history the publishers keep (base.LOOP_QOS)
RECORDER_LEAD_NS = 50_000_000
RECORDER_TOPIC = "/bag_recorder/recorded_until"
# real time with a bag: slot 0 waits until the recorder has matched every publisher, on this topic [s
# wall at most, then the run starts and warns]: the recorder is up before the nodes start (graph.py), so
# this only covers a discovery slowed by a loaded host
MATCHED_TOPIC = "/bag_recorder/matched"
RECORDER_MATCH_WAIT_S = 20.0
# sim time, before the first row: how long the lockstep may wait for a node to start before the run is
# ended as stalled [s wall]. Liveness only (no value depends on it). A fresh machine compiles the numba
# kernels on the first start (each node process at once); on a loaded 2-core host that outlasted the
# 30 s stall limit (a graph test's nodes had not logged a line when the harness gave up).
STARTUP_STALL_S = 120.0


class Watchdog:
    """Mixed into TestHarness: checked once a second (a wall timer)."""

    def _watchdog(self) -> None:
        if self.done:
            return
        self._check_publishers()
        if not self.sim_time and self.t_start is not None and self._check_hung():
            return
        idle = time.monotonic() - self.last_progress
        if self.sim_time and idle > 5.0:
            t = self.next_row * SLOW_NS
            missing = [tp for tp in self.state_topics if t not in self.buffers[tp]]
            nodes = [STATE_TOPICS[tp][0] for tp in missing]
            if self._recorder_behind(self.next_slot):
                missing.append(f"{RECORDER_TOPIC} (recorded until {self.recorded_until_ns * 1e-9:.3f} s)")
                nodes.append("bag_recorder")
            self.health.level = WARN
            self.health.message = (f"waiting {idle:.0f} s for {', '.join(nodes)} ({', '.join(missing)}) "
                                   f"at t = {t * 1e-9:.1f} s")
        limit = float(self.get_parameter("stall_timeout_s").value)
        if self.sim_time and not self.rows:  # start-up: the nodes may still be importing and compiling
            limit = max(limit, STARTUP_STALL_S)
        if idle > limit and (self.sim_time or self.t_start):
            self.health.level = ERROR
            self.get_logger().error(f"graph stalled: {self.health.message}")
            self._finish(complete=False, reason=f"stalled: {self.health.message}")
            self.exit_code = ExitCode.STALLED

    def _check_hung(self) -> bool:
        """Real time: a node whose /diagnostics stop, or whose state stops advancing, is hung (not dead:
        the supervisor sees a dead one). Warn from 2 s; past hung_timeout_s end the run (exit 4, named)."""
        now = time.monotonic()
        limit = float(self.get_parameter("hung_timeout_s").value)
        silent = {n: now - t for n, t in self.diag_seen.items()}
        for topic, (_, seen) in self.state_seen.items():
            node = STATE_TOPICS[topic][0]
            silent[node] = max(silent.get(node, 0.0), now - seen)
        late = {n: s for n, s in silent.items() if s > 2.0}
        if not late:
            if self.health.message.startswith("hung?"):
                self.health.level, self.health.message = OK, "running"
            return False
        text = ", ".join(f"{n} silent for {s:.1f} s" for n, s in sorted(late.items()))
        self.health.level, self.health.message = WARN, f"hung? {text}"
        hung = sorted(n for n, s in late.items() if s > limit)
        if not hung:
            return False
        self.hung = hung
        self.health.level = ERROR
        self.get_logger().error(f"node(s) hung: {', '.join(hung)} (no /diagnostics or output for more than "
                                f"{limit:.0f} s); ending the run")
        self._finish(complete=False, reason=f"hung: {', '.join(hung)}")
        self.exit_code = ExitCode.STALLED
        return True

    def _check_publishers(self) -> None:
        """Every graph topic should have one publisher: a second one (another graph on this domain, a stray
        node) would mix its values into ours. Noted in the summary (`extra_publishers`) with a warning."""
        for t in topics.TOPICS:
            if t.name in ("/diagnostics", "/clock"):
                continue
            try:
                pubs = self.get_publishers_info_by_topic(t.name)
            except Exception:  # a context shutting down
                return
            if len(pubs) > 1:
                names = sorted(f"{p.node_namespace.rstrip('/')}/{p.node_name}" for p in pubs)
                if self.extra_publishers.get(t.name) != names:
                    self.get_logger().warning(f"{len(pubs)} publishers on {t.name}: {', '.join(names)}")
                self.extra_publishers[t.name] = names
