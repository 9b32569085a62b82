"""The test harness's watch over the graph (Watchdog, owned by the harness): a stalled lockstep (sim
time), a hung node (real time: its /diagnostics or its state stop), nodes that do not come up, a second
publisher on a graph topic. Each ends the run or is noted in the summary, named. Also the harness's
shared names: the state topics it records.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from rclpy.node import Node

from ... import topics
from ...runtime.graph_node import ERROR, OK, WARN, Condition, Health
from ...runtime.loop_node import CATCHUP_KEY, SKIPPED_KEY, STALE_KEY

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
# sim time: the lockstep waiting longer than this [s wall] for a node is said on the harness's /diagnostics
# (WARN, naming the node), until it moves again
SIM_WAIT_WARN_S = 5.0


@dataclass
class RunProgress:
    """The run as the watchdog sees it at one look (the harness fills it in)."""

    idle_s: float  # wall time since the last slot or row [s]
    started: bool  # the first slot has gone out
    has_rows: bool  # a row has been recorded
    at_ns: int  # sim time: the model time of the row the lockstep waits for [ns]
    waiting_for: list[tuple[str, str]]  # sim time: (node, what of it) the lockstep waits for


class Watchdog:
    """What the harness watches the graph with. The harness tells it what comes in (saw_diagnostics,
    saw_state) and asks it once a second (check, a wall timer) and before the start (not_up); a stalled
    or hung graph makes those return the reason the harness ends the run with. Its findings (hung,
    extra_publishers) go into the summary. `graph` is the node it looks at the ROS graph through and
    logs with; `health` the node's /diagnostics state, which it sets while it waits or warns."""

    def __init__(self, graph: Node, health: Health, *, sim_time: bool, stall_timeout_s: float,
                 hung_timeout_s: float, start_timeout_s: float):
        self.graph = graph
        self.logger = graph.get_logger()
        self.health = health
        self.sim_time = sim_time
        self.stall_timeout_s = stall_timeout_s  # [s] wall time without progress: stalled
        self.hung_timeout_s = hung_timeout_s  # [s] real time: a node silent this long is hung
        self.start_timeout_s = start_timeout_s  # [s] real time: the expected nodes must be up by then
        self.diag_seen: dict[str, float] = {}  # node -> wall time [monotonic s] of its newest /diagnostics
        self.state_seen: dict[str, tuple[int, float]] = {}  # state topic -> (newest stamp, when it came)
        self.extra_publishers: dict[str, list[str]] = {}  # topic -> the publishers seen when there were several
        self.hung: list[str] = []  # the nodes found hung (or that did not come up)

    def saw_diagnostics(self, node: str) -> None:
        self.diag_seen[node] = time.monotonic()

    def saw_state(self, topic: str, stamp_ns: int) -> None:
        if stamp_ns > self.state_seen.get(topic, (-1, 0.0))[0]:
            self.state_seen[topic] = (stamp_ns, time.monotonic())

    def check(self, p: RunProgress) -> str | None:
        """The once-a-second look: second publishers, a hung node (real time, once started), a waiting
        lockstep (sim time, said on /diagnostics), a stall. The reason to end the run, or None."""
        self.check_publishers()
        if not self.sim_time and p.started:
            hung = self._check_hung()
            if hung:
                return hung
        idle = p.idle_s
        if self.sim_time:
            self._say_sim_wait(p)
        limit = self.stall_timeout_s
        if self.sim_time and not p.has_rows:  # start-up: the nodes may still be importing and compiling
            limit = max(limit, STARTUP_STALL_S)
        if idle > limit and (self.sim_time or p.started):
            self.health.set(Condition.STALLED, ERROR, self.health.message)
            self.logger.error(f"graph stalled: {self.health.message}")
            return f"stalled: {self.health.message}"
        return None

    def _say_sim_wait(self, p: RunProgress) -> None:
        """Sim time: WARN naming what the lockstep waits for while it has waited more than SIM_WAIT_WARN_S;
        back to OK once it moves again (the status follows the run: a slow start is no WARN for the
        whole run after it)."""
        if p.idle_s > SIM_WAIT_WARN_S:
            nodes = [n for n, _ in p.waiting_for]
            missing = [what for _, what in p.waiting_for]
            what = f"for {', '.join(nodes)} ({', '.join(missing)})" if nodes else "(no input missing)"
            self.health.set(Condition.WAITING_FOR_NODES, WARN, f"waiting {p.idle_s:.0f} s {what} "
                            f"at t = {p.at_ns * 1e-9:.1f} s")
        elif self.health.condition is Condition.WAITING_FOR_NODES:
            self.health.set(Condition.OK, OK, "running" if p.started else "starting")

    def not_up(self, missing: list[str], waited_s: float) -> str | None:
        """Real time, before the start: the expected state topics still `missing` (no publisher or no
        message) after start_timeout_s name their nodes, logged and noted as hung. The reason to end
        the run, or None."""
        if waited_s <= self.start_timeout_s:
            return None
        nodes = sorted({STATE_TOPICS[t][0] for t in missing})
        self.logger.error(f"nodes did not come up: {', '.join(nodes)} (no {', '.join(missing)})")
        self.hung = nodes
        return f"did not come up: {', '.join(nodes)}"

    def _check_hung(self) -> str | None:
        """Real time: a node whose /diagnostics stop, or whose state stops advancing, is hung (not dead:
        the supervisor sees a dead one). Warn from 2 s; past hung_timeout_s the reason to end the run."""
        now = time.monotonic()
        limit = self.hung_timeout_s
        silent = {n: now - t for n, t in self.diag_seen.items()}
        for topic, (_, seen) in self.state_seen.items():
            node = STATE_TOPICS[topic][0]
            silent[node] = max(silent.get(node, 0.0), now - seen)
        late = {n: s for n, s in silent.items() if s > 2.0}
        if not late:
            if self.health.condition is Condition.HUNG_SUSPECT:
                self.health.set(Condition.OK, OK, "running")
            return None
        text = ", ".join(f"{n} silent for {s:.1f} s" for n, s in sorted(late.items()))
        self.health.set(Condition.HUNG_SUSPECT, WARN, f"hung? {text}")
        hung = sorted(n for n, s in late.items() if s > limit)
        if not hung:
            return None
        self.hung = hung
        self.health.set(Condition.STALLED, ERROR, self.health.message)
        self.logger.error(f"node(s) hung: {', '.join(hung)} (no /diagnostics or output for more than "
                          f"{limit:.0f} s); ending the run")
        return f"hung: {', '.join(hung)}"

    def check_publishers(self) -> None:
        """Every graph topic should have one publisher: a second one (another graph on this domain, a stray
        node) would mix its values into ours. Noted in the summary (`extra_publishers`) with a warning."""
        for t in topics.TOPICS:
            if t.name in ("/diagnostics", "/clock"):
                continue
            try:
                pubs = self.graph.get_publishers_info_by_topic(t.name)
            except Exception:  # a context shutting down
                return
            if len(pubs) > 1:
                names = sorted(f"{p.node_namespace.rstrip('/')}/{p.node_name}" for p in pubs)
                if self.extra_publishers.get(t.name) != names:
                    self.logger.warning(f"{len(pubs)} publishers on {t.name}: {', '.join(names)}")
                self.extra_publishers[t.name] = names
