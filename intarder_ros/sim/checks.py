"""A scenario's expect checks against a run's summary, and which of them the run covered.

A run cut short (`intarder sim|graph --duration S`, or a graph run that stopped early) is judged
only by the checks whose window it covered; every other check is "not judged": `passed: null` and
`not_judged` saying why (the run ended at S s, the check needs M s, and what happens then), and it
neither passes nor fails the run. One rule per kind of figure (what it measures), the same for the
in-process engine and the graph's test harness:

- judged over whatever ran: a figure that holds or not for every part of a run (the energy
  balances, the scenario's name), and a bound a running maximum (minimum) must stay under
  (above): `nan_detected: false`, `overspeed_detected: false`, `max_...` with `max:`;
- a bound a running maximum must reach (`max_...` with `min:`, `nan_detected: true`): judged
  once reached (a maximum never falls back), else at the scenario's end;
- the first cutback (`cutback_first_s`): judged once it happened (the first stays the first),
  else when the run reached the check's `max:` (it came too late), else at the scenario's end;
- the braking episodes (`braking_count`): at the last start of a braking (lever or demand above
  zero) in the scenario's command time line; `full_torque_first_s`, `..._second_s`: at the end of
  that episode in the time line;
- the Bremsomatic limit cycle (`speed_oscillation_...`): at the end of the time line's longest
  Bremsomatic span (judged on its second half);
- the R13 Type II-A verdict (`r13_passed`): once the test distance was covered;
- anything else (mean and final speeds, energies, `sim_time_s`): at the scenario's end.

Braking episodes and Bremsomatic spans are read from the commands: the ECU's mode changes only when
the lever, the demand or the set speed does (models/ecu.py), at the 0.1 s slot after the command.
"""
from __future__ import annotations

from .scenario import SLOW_DT_S, command_state_at, slow_index

RUNNING_MAX = {"max_speed_kmh", "max_retarder_outlet_temp_degC", "max_torque_ds_Nm", "max_engine_speed_rpm",
               "nan_detected", "overspeed_detected"}
RUNNING_MIN = {"min_speed_kmh"}
ANY_SPAN = {"scenario", "energy_balance_rel_error", "energy_engine_brake_balance_rel_error",
            "road_energy_balance_rel_error"}
EPISODE_N = {"full_torque_first_s": 1, "full_torque_second_s": 2}
OSCILLATION = {"speed_oscillation_pp_kmh", "speed_oscillation_period_s"}
EPS_S = 1e-6


def own_duration_s(sc) -> float:
    """The scenario's own duration [s] (a run cut or stretched by --duration keeps it)."""
    return sc.scenario_duration_s or sc.duration_s


def _slot_s(t_s: float) -> float:
    """When a command at t_s shows in the logged mode: its 0.1 s slot plus one (the ECU's cycle)."""
    return (slow_index(t_s) + 1) * SLOW_DT_S


def _spans(sc, on) -> list[tuple[float, float | None]]:
    """(start, end) [s] of the command time line's spans where on(state) holds; end None: to the end."""
    spans: list[list] = []
    for t in sorted({c.t_s for c in sc.commands}):
        now = bool(on(command_state_at(sc, t)))
        if now and (not spans or spans[-1][1] is not None):
            spans.append([t, None])
        elif not now and spans and spans[-1][1] is None:
            spans[-1][1] = t
    return [(a, b) for a, b in spans]


def braking_spans(sc) -> list[tuple[float, float | None]]:
    """The braking episodes of the time line: the lever or the demand above zero."""
    return _spans(sc, lambda s: max(s["lever_pct"], s["demand_pct"]) > 0.0)


def bremsomatic_spans(sc) -> list[tuple[float, float | None]]:
    """The Bremsomatic spans of the time line: a set speed, no lever or demand."""
    return _spans(sc, lambda s: s["bremsomatic_set_mps"] > 0.0 and max(s["lever_pct"], s["demand_pct"]) <= 0.0)


def _end_of(span, sc) -> float:
    return own_duration_s(sc) if span[1] is None else _slot_s(span[1])


def _bound_needs(e, value, kind: str, sc) -> tuple[float, str] | None:
    """A running maximum (kind "max"; "min": a running minimum) only grows (falls) as a run goes on: a
    bound it must stay under (above) is judged on any span, one it must reach once it is reached, else
    at the scenario's end; a number it must equal once it went past it (a definite miss)."""
    grows = kind == "max"
    if e.equals is not None and not isinstance(e.equals, bool):
        past = value is not None and (value > e.equals if grows else value < e.equals)
        return None if past else (own_duration_s(sc), "the scenario's end: the figure may still move")
    target = (True if e.equals is True else e.min) if grows else e.max
    if target is None or (value is not None and (value >= target if grows else value <= target)):
        return None
    return own_duration_s(sc), "the scenario's end: not reached so far"


def _cutback_needs(e, value, sc) -> tuple[float, str] | None:
    if value is not None:
        return None  # the first cutback stays the first
    if e.max is not None:
        return min(e.max, own_duration_s(sc)), f"its max: {e.max:g} s, to see whether the first cutback comes in time"
    return own_duration_s(sc), "the scenario's end: no cutback so far"


def _episode_needs(key: str, sc) -> tuple[float, str] | None:
    spans = braking_spans(sc)
    if key == "braking_count":
        starts = [a for a, _ in spans if a > 0.0]
        return (_slot_s(starts[-1]), f"the scenario's last braking start, at {starts[-1]:g} s") if starts else None
    n = EPISODE_N[key]
    if len(spans) < n:
        return None  # the time line has no such episode: its figure is what it is
    what = "first" if n == 1 else "second"
    span = spans[n - 1]
    end = "the scenario's end" if span[1] is None else f"{span[1]:g} s"
    return _end_of(span, sc), f"the end of the {what} braking, at {end}"


def _oscillation_needs(sc) -> tuple[float, str] | None:
    spans = bremsomatic_spans(sc)
    if not spans:
        return None
    span = max(spans, key=lambda s: _end_of(s, sc) - s[0])
    end = "the scenario's end" if span[1] is None else f"{span[1]:g} s"
    return _end_of(span, sc), f"the end of the longest Bremsomatic span, at {end}"


def _r13_needs(summary: dict, sc) -> tuple[float, str] | None:
    r = summary.get("r13") or {}
    if r.get("distance_covered_m", 0.0) >= r.get("distance_m", float("inf")) - 1.0:
        return None
    return own_duration_s(sc), (f"the scenario's end: {r.get('distance_covered_m', 0.0):.0f} m of the "
                                f"{r.get('distance_m', 0.0):.0f} m test distance covered so far")


def needs(e, summary: dict, sc) -> tuple[float, str] | None:
    """The sim time [s] a run must reach to judge check `e` (scenario.Expect), and what it waits for;
    None: judged on whatever ran."""
    value = summary.get(e.key)
    if e.key in ANY_SPAN:
        return None
    if e.key in RUNNING_MAX or e.key in RUNNING_MIN:
        return _bound_needs(e, value, "max" if e.key in RUNNING_MAX else "min", sc)
    if e.key == "cutback_first_s":
        return _cutback_needs(e, value, sc)
    if e.key == "braking_count" or e.key in EPISODE_N:
        return _episode_needs(e.key, sc)
    if e.key in OSCILLATION:
        return _oscillation_needs(sc)
    if e.key == "r13_passed":
        return _r13_needs(summary, sc)
    return own_duration_s(sc), "the scenario's end: a figure of the whole scenario"


def not_judged(e, summary: dict, sc, end_s: float) -> str | None:
    """Why check `e` is not judged on a run that ended at end_s [s]; None: it is judged."""
    need = needs(e, summary, sc)
    if need is None:
        return None
    at, what = min(need[0], own_duration_s(sc)), need[1]
    if end_s >= at - EPS_S:
        return None
    return f"the run ended at {end_s:.1f} s, the check needs {at:.1f} s ({what})"


def _verdict(e, value) -> bool:
    ok = True
    if e.equals is not None:
        ok = value == e.equals
    if e.min is not None:
        ok = ok and value is not None and value >= e.min
    if e.max is not None:
        ok = ok and value is not None and value <= e.max
    return bool(ok)


def check_expect(expect, summary: dict, sc=None, end_s: float | None = None) -> list[dict]:
    """Evaluate a scenario's expect list against summary figures. With the scenario `sc` and the run's
    end `end_s` [s], a check the run did not cover is not judged: `passed` None, `not_judged` why."""
    results = []
    for e in expect:
        value = summary.get(e.key)
        why = None if sc is None or end_s is None else not_judged(e, summary, sc, end_s)
        item = {"key": e.key, "passed": None if why else _verdict(e, value), "value": value}
        for bound in ("min", "max", "equals"):
            if getattr(e, bound) is not None:
                item[bound] = getattr(e, bound)
        if why:
            item["not_judged"] = why
        results.append(item)
    return results


def run_duration(sc, expect: list[dict]) -> dict:
    """summary.json `run_duration` of a run cut (or stretched) by --duration: how long it ran, the
    scenario's own duration, the checks not judged; {} for a run of the scenario as it is."""
    if sc.scenario_duration_s is None:
        return {}
    return {"run_duration": {"run_s": sc.duration_s, "scenario_s": sc.scenario_duration_s,
                             "not_judged": [e["key"] for e in expect if e.get("not_judged")]}}


def limit_text(item: dict) -> str:
    """A check's limit in words: 'expected 2', 'limit max 100', 'limits 90 .. 125'."""
    if "equals" in item:
        return f"expected {item['equals']}"
    if "min" in item and "max" in item:
        return f"limits {item['min']:g} .. {item['max']:g}"
    return f"limit min {item['min']:g}" if "min" in item else f"limit max {item['max']:g}"


def _value_text(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return "none" if value is None else str(value)


def console_lines(expect: list[dict]) -> list[str]:
    """The last lines of a run's console: each check not judged (and why), each failed one with its
    value and limit, then the count."""
    lines = [f"check not judged: {e['key']} = {_value_text(e['value'])} so far, {limit_text(e)}; {e['not_judged']}"
             for e in expect if e.get("not_judged")]
    failed = [e for e in expect if e["passed"] is False]
    lines += [f"check FAILED: {e['key']} = {_value_text(e['value'])}, {limit_text(e)}" for e in failed]
    n_skip = sum(1 for e in expect if e.get("not_judged"))
    n_ok = sum(1 for e in expect if e["passed"] is True)
    lines.append(f"checks: {n_ok} passed, {len(failed)} failed" + (f", {n_skip} not judged" if n_skip else "")
                 + (" (summary.json `expect`)" if failed or n_skip else ""))
    return lines


def failed(expect: list[dict]) -> list[dict]:
    """The checks that were judged and failed (a check not judged fails nothing)."""
    return [e for e in expect if e["passed"] is False]
