"""What the test harness writes at the end of a run (RunReport, owned by the harness): summary.json,
signals.csv and plots, the endurance and R13 verdicts, and the run's integrity (real time kept, stale inputs,
extra publishers, states out of range, hung nodes, the CAN record). An incomplete run writes what it
has, marked `complete: false` with the reason.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...exit_codes import ExitCode
from ...sim.checks import check_expect, console_lines, run_duration
from ...sim.checks import failed as failed_checks
from ...sim.engine import LOG_COLUMNS
from ...sim.output import write_run
from ...sim.summary import figures
from ..gateway import ecu_silence

RATE_KEY = "achieved rate [Hz]"  # runtime.graph_node: every node's steps of the second before
TARGET_RATE_KEY = "target rate [Hz]"  # the can_gateway's rate (its rate_hz, or ecu_rate_hz in role ecu)


@dataclass
class Integrity:
    """What the harness found about the run's integrity, handed to the report at the end."""

    extra_publishers: dict[str, list[str]]  # topic -> the publishers seen when there were several
    out_of_range: dict[str, dict]  # state topic -> first field outside its physical range, count
    hung: list[str]  # the nodes found hung (or that did not come up)
    real_time: dict | None  # real time: per node, the model time it skipped and its catch-up ticks
    can: dict | None  # a --can run: the ECU's silent spans and a lost bus (None otherwise)
    gateway_rate: dict | None = None  # a --can run in real time: the gateway's achieved rate (GatewayRate)
    rt: dict | None = None  # summary `rt_settings` (GrantedRecord.record): what the processes got of --rt-priority etc.


class RunReport:
    """The end of a run: summary.json, signals.csv and plots in `output_dir`, warnings in `logger`,
    and the verdict of a complete run in `exit_code`."""

    def __init__(self, sc, sim_time: bool, output_dir: str, plots: bool, logger):
        self.sc = sc  # the scenario (sim.scenario.Scenario) the run replayed
        self.sim_time = sim_time
        self.output_dir = output_dir
        self.plots = plots  # write overview.png and retarder.png too
        self.logger = logger
        # a complete run's verdict: 0 every expect check passed, 1 one failed, CAN_LINK the ECU was silent
        self.exit_code = 0

    def write(self, rows: list[dict], complete: bool, reason: str, wall: float, integrity: Integrity) -> None:
        """Write summary.json, signals.csv and plots of the recorded `rows`. An incomplete run
        (interrupted, a hung or stalled graph) writes what it has, marked `complete: false` with the
        reason and how far it got. `wall`: the run's wall time [s]."""
        if not rows:
            self._write_incomplete_without_rows(reason, integrity)
            return
        names = [n for n, _ in LOG_COLUMNS]
        sig = {n: np.array([r.get(n, math.nan) for r in rows], dtype=float) for n in names}
        units = dict(LOG_COLUMNS)
        e_ret, e_cool, e_stored = rows[-1]["_energy"]
        nan = bool(np.isnan(sig["speed"]).any() or np.isnan(sig["retarder_outlet_temp"]).any())
        for k in ("mode", "derate"):
            sig[k] = np.nan_to_num(sig[k], nan=0.0 if k == "mode" else 1.0)
        summary = {
            "scenario": self.sc.name,
            "engine": "node graph, " + ("sim time (lockstep)" if self.sim_time else "real time"),
            "complete": complete,
            "sim_time_s": float(sig["t"][-1]),
            "wall_time_s": wall,
            "realtime_factor": float(sig["t"][-1]) / wall if wall > 0 else None,
        }
        summary.update(figures(sig, e_ret if math.isfinite(e_ret) else 0.0, e_cool if math.isfinite(e_cool) else 0.0,
                               e_stored if math.isfinite(e_stored) else 0.0, nan))
        self._add_endurance(summary, sig)
        end_s = self.sc.duration_s if complete else float(sig["t"][-1])  # a check the run did not cover: not judged
        summary["expect"] = check_expect(self.sc.expect, summary, self.sc, end_s)
        summary.update(run_duration(self.sc, summary["expect"]))
        if not complete:
            summary["incomplete"] = {"reason": reason, "reached_s": float(sig["t"][-1]),
                                     "scenario_duration_s": self.sc.duration_s}
        self._add_integrity(summary, integrity)
        ref_code = self._judge_reference(summary, sig, units) if complete else ExitCode.OK
        files = write_run(self.output_dir, summary, sig, units, self.sc.name, plots=self.plots)
        failed = failed_checks(summary["expect"])
        if complete:
            self.logger.info(
                f"{self.sc.name}: done, {summary['sim_time_s']:.1f} s in {wall:.1f} s wall; wrote "
                f"{[str(f) for f in files]}; " + "; ".join(console_lines(summary["expect"])))
            self.exit_code = max(ExitCode.CHECK_FAILED if failed else ExitCode.OK, ref_code)
            missing = can_missing(summary.get("can"))
            if missing:  # an ECU in another process or on hardware was not there all the time: the verdict is void
                self.logger.warning(f"{missing}: exit {ExitCode.CAN_LINK:d}")
                self.exit_code = ExitCode.CAN_LINK
        else:
            self.logger.error(f"{self.sc.name}: INCOMPLETE ({reason}) at t = {summary['sim_time_s']:.1f} s of "
                              f"{self.sc.duration_s:.1f} s; wrote {[str(f) for f in files]} marked complete: false")

    def _judge_reference(self, summary: dict, sig: dict, units: dict) -> ExitCode:
        """A scenario's `reference:`: the run judged by its signals against a reference run (compare/), like
        an expect check. summary["reference"] gets the verdict; returns its exit code (OK; CHECK_FAILED
        outside the tolerances; BAD_INPUT when the two cannot be compared)."""
        if self.sc.reference is None:
            return ExitCode.OK
        from ...compare.judge import judge_reference

        summary["reference"], code = judge_reference(self.sc, summary, sig, units, self.output_dir)
        (self.logger.warning if code else self.logger.info)(summary["reference"]["message"])
        return ExitCode(code)

    def _add_endurance(self, summary: dict, sig: dict) -> None:
        """The envelope (`overspeed`, with a warning) and the R13 Type II-A verdict, as `intarder sim` gives
        them (sim.summary). The engine's limit is the package's vehicle parameter (engine_max_rpm); the
        graph's signals carry no per-brake energies (the R13 entry has None for them), so it judges speed,
        distance and engine speed."""
        from ...models import parameter_set
        from ...sim.summary import overspeed, overspeed_message, r13_type_2a

        engine_max_rpm = float(parameter_set.section("vehicle").engine_max_rpm)
        ov = None if self.sc.dyno_rpm else overspeed(sig, engine_max_rpm, self.sc.max_speed_kmh)
        summary["overspeed"] = ov
        summary["overspeed_detected"] = ov is not None
        if ov:
            self.logger.warning(overspeed_message(self.sc.name, ov))
        if self.sc.r13 is not None:
            summary["r13"] = r = r13_type_2a(sig, self.sc.r13, engine_max_rpm)
            summary["r13_passed"] = r["passed"]

    def _add_integrity(self, summary: dict, integrity: Integrity) -> None:
        """What the summary must say about the run's integrity: real time kept, stale inputs, publishers, ranges."""
        if not self.sim_time:
            summary["real_time"] = kept = dict(integrity.real_time or {})
            if integrity.gateway_rate:
                kept["can_gateway"] = integrity.gateway_rate
                self._warn_gateway_rate(integrity.gateway_rate)
            lost = {n: v["model_time_skipped_s"] for n, v in kept.items() if v.get("model_time_skipped_s", 0) > 0}
            if lost:
                self.logger.warning(
                    "real time not kept: " + ", ".join(f"{n} skipped {s:.3f} s of model time" for n, s in lost.items())
                    + " (stalls longer than the catch-up; the run's physics lost that time)")
            stale = {n: v["stale_input_s"] for n, v in kept.items() if v.get("stale_input_s", 0) > 0}
            if stale:
                self.logger.warning(
                    "stale inputs: " + ", ".join(f"{n} stepped {s:.3f} s with a stale input" for n, s in stale.items())
                    + " (a producer stopped or fell behind; the node was in its safe state)")
        summary["extra_publishers"] = dict(integrity.extra_publishers)
        if integrity.extra_publishers:
            self.logger.warning("more than one publisher on " + "; ".join(
                f"{t}: {', '.join(n)}" for t, n in integrity.extra_publishers.items()) + ": the results may mix them")
        summary["out_of_range"] = dict(integrity.out_of_range)
        if integrity.out_of_range:
            self.logger.warning("states outside their physical range: " + "; ".join(
                f"{t}: {e['first']} at {e['first_t_s']:.1f} s ({e['rows']} rows)" for t, e in integrity.out_of_range.items()))
        if integrity.hung:
            summary["hung_nodes"] = list(integrity.hung)
        can = integrity.can
        if can is not None:
            summary["can"] = can
            for w in (can.get("ignition") or {}).get("warnings", []):  # the ECU did not start fresh: say so
                self.logger.warning(f"ECU power-on: {w}")
        self._add_rt(summary, integrity.rt)

    def _add_rt(self, summary: dict, rec: dict | None) -> None:
        """`rt_settings` (GrantedRecord): what each node's process was granted of --rt-priority, --cpus,
        --lock-memory, and each fallback (the OS refused, or granted in part), warned; absent when none
        was asked for."""
        if rec is None:
            return
        summary["rt_settings"] = rec
        for line in rec["fallbacks"]:
            self.logger.warning(line)

    def _warn_gateway_rate(self, g: dict) -> None:
        """The gateway's loop below RATE_KEPT of its rate: the bus's news reached the graph less often."""
        target, got = g.get("target_rate_hz"), g.get("achieved_rate_hz")
        if target and got is not None and got < RATE_KEPT * target:
            s = g.get("per_second_hz") or {}
            self.logger.warning(f"real time not kept: can_gateway stepped at {got:.0f} Hz of {target:.0f} Hz "
                                f"(per second {s.get('min')}-{s.get('max')} Hz, median {s.get('p50')}): "
                                "the ECU's command reached the plant less often")

    def _write_incomplete_without_rows(self, reason: str, integrity: Integrity) -> None:
        import json
        from pathlib import Path

        summary = {"scenario": self.sc.name,
                   "engine": "node graph, " + ("sim time (lockstep)" if self.sim_time else "real time"),
                   "complete": False, "sim_time_s": 0.0,
                   "incomplete": {"reason": reason, "reached_s": 0.0, "scenario_duration_s": self.sc.duration_s}}
        self._add_integrity(summary, integrity)
        out = Path(self.output_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        self.logger.error(f"{self.sc.name}: INCOMPLETE ({reason}) before the first row; wrote {out / 'summary.json'}")


RATE_KEPT = 0.95  # the gateway kept its rate when it achieved this share of it over the run


class GatewayRate:
    """The can_gateway's achieved step rate during the run (summary `real_time.can_gateway`), from its
    /diagnostics (1 Hz): `steps` (cumulative), `achieved rate [Hz]` (the second before) and
    `target rate [Hz]`. The harness adds each status that comes after the run's start."""

    def __init__(self):
        self.samples: list[tuple[float, int, float, float | None]] = []  # (wall s, steps, rate, target)

    def add(self, values: dict, now_s: float, during_run: bool = True) -> None:
        """A gateway status `values` received at now_s [s, monotonic]; kept only during_run."""
        if not during_run:
            return
        try:
            target = values.get(TARGET_RATE_KEY)
            self.samples.append((now_s, int(values["steps"]), float(values[RATE_KEY]),
                                 float(target) if target else None))
        except (KeyError, ValueError):
            pass  # a gateway without a bus steps nothing: no figure

    def figures(self) -> dict | None:
        """{achieved_rate_hz (steps over the time between the first and the last status), target_rate_hz,
        per_second_hz {min, p50, max}, steps, window_s}; None before two statuses."""
        if len(self.samples) < 2:
            return None
        (t0, n0, _, _), (t1, n1, _, target) = self.samples[0], self.samples[-1]
        per_s = np.array([r for _, _, r, _ in self.samples[1:]])
        return {"achieved_rate_hz": round((n1 - n0) / (t1 - t0), 1) if t1 > t0 else None,
                "target_rate_hz": target, "steps": n1 - n0, "window_s": round(t1 - t0, 3),
                "per_second_hz": {"min": round(float(per_s.min()), 1), "p50": round(float(np.median(per_s)), 1),
                                  "max": round(float(per_s.max()), 1)}}


class GrantedRecord:
    """What each node's process was granted of --rt-priority, --cpus, --lock-memory: the newest "rt ..."
    values of every node's /diagnostics (a node reports once a second: one that had not yet when the
    run ended is listed as not reported)."""

    def __init__(self, node, expected):
        from diagnostic_msgs.msg import DiagnosticArray

        self.per_node: dict[str, dict] = {}
        self.expected = sorted(expected)
        node.create_subscription(DiagnosticArray, "/diagnostics", self.note, 50)

    def note(self, msg) -> None:
        from ...runtime.graph_node import DIAG_PREFIX

        for st in msg.status:
            rt = {kv.key: kv.value for kv in st.values if kv.key.startswith("rt ")}
            if rt and st.name.startswith(DIAG_PREFIX):
                self.per_node[st.name[len(DIAG_PREFIX):]] = rt

    def record(self) -> dict | None:
        """summary.json `rt_settings` (runtime.realtime_settings.record); None when none was asked for."""
        from ...runtime.realtime_settings import record

        return record(self.per_node, self.expected)


def can_missing(can: dict | None) -> str | None:
    """Why a --can run's verdict is void (exit_codes.ExitCode.CAN_LINK), None when it stands: an ECU
    on its own side of the bus (role plant) that fell silent or whose command was not available during
    the run (the command was zero then)."""
    if not can or can.get("role") != "plant":
        return None
    silent, unavailable = can.get("ecu_silent_spans"), can.get("ecu_unavailable_spans")
    parts = ([f"the ECU on the bus was silent during the run (retarder command zero) at {silent} s"] if silent else [])
    if unavailable:
        parts.append(f"the ECU's valve current was not available during the run (retarder command zero, reason "
                     f"'not available') at {unavailable} s")
    return "; ".join(parts) or None


def _run_spans(values: dict, kind: str, now_s: float, t0: float) -> list[list[float]]:
    spans, since, _ = ecu_silence.parse_spans(values, kind)
    if since is not None:
        spans.append((since, now_s))
    return [[round(max(a - t0, 0.0), 3), round(b - t0, 3)] for a, b in spans if b > t0]


def can_record(values: dict | None, now_s: float, t0_s: float | None) -> dict | None:
    """summary `can`: the spans [run time s] in which the ECU's command was missing (forced to zero)
    after it had been heard, because it was silent or because its valve current was not available, their
    totals, a lost bus, terminal 15 (`ignition`: ecu_silence.parse_ignition, with its warnings), each
    role's receive counts (`rx`: per message, can.rx.RX_KINDS with the cycle figures of the accepted
    frames, can.cycles; `other`: can.status.SUMMARY_KEYS), the cycle figures of each message it sent
    (`tx`) and its frame totals (`frames`), from the gateway's newest /diagnostics `values`; None unless a
    plant-side gateway reported. now_s: ROS time [s] (the end of an ongoing span); t0_s: the run's start in ROS
    time [s] (None: now)."""
    from ...can.cycles import role_cycles
    from ...can.rx import role_counts

    if values is None or ecu_silence.HEARD_KEY not in values:
        return None
    t0 = t0_s if t0_s is not None else now_s
    silent = _run_spans(values, "silent", now_s, t0)
    unavailable = _run_spans(values, ecu_silence.NOT_AVAILABLE, now_s, t0)
    roles = {r: role_counts(values, f"{r}.") for r in ("plant", "ecu") if f"{r}.rx_frames" in values}
    cycles = {r: role_cycles(values, f"{r}.") for r in roles}
    return {"role": values.get("role"), "ecu_heard": values.get(ecu_silence.HEARD_KEY) == "True",
            "ecu_silent_spans": silent, "ecu_silent_s": round(sum(b - a for a, b in silent), 3),
            "ecu_unavailable_spans": unavailable, "ecu_unavailable_s": round(sum(b - a for a, b in unavailable), 3),
            "bus_lost": values.get(ecu_silence.BUS_LOST_KEY),
            "ignition": ecu_silence.parse_ignition(values, t0),
            "rx": {r: {m: {**k, **cycles[r]["rx"].get(m, {})} for m, k in c["rx"].items()} for r, c in roles.items()},
            "tx": {r: cycles[r]["tx"] for r in roles},
            "frames": {r: {k: _int(values.get(f"{r}.{k}")) for k in ("tx_frames", "rx_frames")} for r in roles},
            "other": {r: c["other"] for r, c in roles.items()}}


def _int(v) -> int | None:
    return int(v) if str(v).isdigit() else None
