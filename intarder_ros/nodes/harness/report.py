"""What the test harness writes at the end of a run (its RunReport part): summary.json, signals.csv
and plots, the endurance and R13 verdicts, and the run's integrity (real time kept, stale inputs,
extra publishers, states out of range, hung nodes, the CAN record). An incomplete run writes what it
has, marked `complete: false` with the reason.
"""
from __future__ import annotations

import math
import time

import numpy as np

from ...sim.engine import LOG_COLUMNS
from ...sim.output import write_run
from ...sim.summary import check_expect, figures
from ..gateway import ecu_silence


class RunReport:
    """Mixed into TestHarness: the end of a run."""

    def _finish(self, complete: bool = True, reason: str = "") -> None:
        """Write summary.json, signals.csv and plots. An incomplete run (interrupted, a hung or stalled
        graph) writes what it has, marked `complete: false` with the reason and how far it got."""
        if self.done:
            return
        self.done = True
        # one more look for second publishers: a short sim-time run (2.5 s wall) gets only two of the
        # watchdog's once-a-second looks, and an intruder found in neither went unreported (CI)
        self._check_publishers()
        if not self.rows:
            self._write_incomplete_without_rows(reason)
            return
        wall = time.monotonic() - (self.t_start or self.t_created)
        names = [n for n, _ in LOG_COLUMNS]
        sig = {n: np.array([r.get(n, math.nan) for r in self.rows], dtype=float) for n in names}
        units = dict(LOG_COLUMNS)
        e_ret, e_cool, e_stored = self.rows[-1]["_energy"]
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
        summary["expect"] = check_expect(self.sc.expect, summary)
        if not complete:
            summary["incomplete"] = {"reason": reason, "reached_s": float(sig["t"][-1]),
                                     "scenario_duration_s": self.sc.duration_s}
        self._add_integrity(summary)
        out = self.get_parameter("output_dir").value
        ref_code = self._judge_reference(summary, sig, units, out) if complete else 0
        files = write_run(out, summary, sig, units, f"{self.sc.name} (node graph)",
                          plots=bool(self.get_parameter("plots").value))
        failed = [e for e in summary["expect"] if not e["passed"]]
        if complete:
            self.get_logger().info(
                f"{self.sc.name}: done, {summary['sim_time_s']:.1f} s in {wall:.1f} s wall; wrote "
                f"{[str(f) for f in files]}; " + ("all expect checks passed" if not failed else f"FAILED: {failed}"))
            self.exit_code = max(1 if failed else 0, ref_code)
            can = summary.get("can") or {}
            silent = can.get("ecu_silent_spans") if can.get("role") == "plant" else None
            if silent:  # an ECU in another process or on hardware was not there all the time: the verdict is void
                self.get_logger().warning(f"the ECU on the bus was silent during the run (retarder command zero) "
                                          f"at {silent} s: exit {ecu_silence.EXIT_CAN}")
                self.exit_code = ecu_silence.EXIT_CAN
        else:
            self.get_logger().error(f"{self.sc.name}: INCOMPLETE ({reason}) at t = {summary['sim_time_s']:.1f} s of "
                                    f"{self.sc.duration_s:.1f} s; wrote {[str(f) for f in files]} marked complete: false")
        self._stop()

    def _judge_reference(self, summary: dict, sig: dict, units: dict, out) -> int:
        """A scenario's `reference:`: the run judged by its signals against a reference run (compare/), like
        an expect check. summary["reference"] gets the verdict; returns its exit code (0; 1 outside the
        tolerances; 2 the two cannot be compared)."""
        if self.sc.reference is None:
            return 0
        from ...compare.judge import judge_reference

        summary["reference"], code = judge_reference(self.sc, summary, sig, units, out)
        (self.get_logger().warning if code else self.get_logger().info)(summary["reference"]["message"])
        return int(code)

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
            self.get_logger().warning(overspeed_message(self.sc.name, ov))
        if self.sc.r13 is not None:
            summary["r13"] = r = r13_type_2a(sig, self.sc.r13, engine_max_rpm)
            summary["r13_passed"] = r["passed"]

    def _add_integrity(self, summary: dict) -> None:
        """What the summary must say about the run's integrity: real time kept, stale inputs, publishers, ranges."""
        if not self.sim_time:
            summary["real_time"] = kept = self.real_time_kept()
            lost = {n: v["model_time_skipped_s"] for n, v in kept.items() if v.get("model_time_skipped_s", 0) > 0}
            if lost:
                self.get_logger().warning(
                    "real time not kept: " + ", ".join(f"{n} skipped {s:.3f} s of model time" for n, s in lost.items())
                    + " (stalls longer than the catch-up; the run's physics lost that time)")
            stale = {n: v["stale_input_s"] for n, v in kept.items() if v.get("stale_input_s", 0) > 0}
            if stale:
                self.get_logger().warning(
                    "stale inputs: " + ", ".join(f"{n} stepped {s:.3f} s with a stale input" for n, s in stale.items())
                    + " (a producer stopped or fell behind; the node was in its safe state)")
        summary["extra_publishers"] = dict(self.extra_publishers)
        if self.extra_publishers:
            self.get_logger().warning("more than one publisher on " + "; ".join(
                f"{t}: {', '.join(n)}" for t, n in self.extra_publishers.items()) + ": the results may mix them")
        summary["out_of_range"] = dict(self.out_of_range)
        if self.out_of_range:
            self.get_logger().warning("states outside their physical range: " + "; ".join(
                f"{t}: {e['first']} at {e['first_t_s']:.1f} s ({e['rows']} rows)" for t, e in self.out_of_range.items()))
        if self.hung:
            summary["hung_nodes"] = list(self.hung)
        can = self.can_record()
        if can is not None:
            summary["can"] = can

    def _write_incomplete_without_rows(self, reason: str) -> None:
        import json
        from pathlib import Path

        summary = {"scenario": self.sc.name,
                   "engine": "node graph, " + ("sim time (lockstep)" if self.sim_time else "real time"),
                   "complete": False, "sim_time_s": 0.0,
                   "incomplete": {"reason": reason, "reached_s": 0.0, "scenario_duration_s": self.sc.duration_s}}
        self._add_integrity(summary)
        out = Path(self.get_parameter("output_dir").value)
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        self.get_logger().error(f"{self.sc.name}: INCOMPLETE ({reason}) before the first row; wrote {out / 'summary.json'}")
        self._stop()
