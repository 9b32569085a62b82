"""`intarder bench graph`'s figures over its rounds, and its targets (issue 31) judged on them.

Every configuration runs once a round (plan.py); a figure of a configuration is the median of its
rounds with their [min, max] and the N values in round order (spread). Each run's misses and period
p99 are also given as a ratio to the rclpy-timer floor of its own round (floor_ratios); a target on
a ratio is judged on the ratio of the two medians. TARGETS is the issue's table: the target and
`before`, the issue's figure from before the work (for the report; not judged).
"""
from __future__ import annotations

import statistics
from dataclasses import dataclass

SKIPPED = frozenset({"exit_code", "duration_s", "steady_span", "round"})  # numbers that are no figure
FLOOR = "floor-timer"  # the reference floor: the bare rclpy 1 kHz timer


@dataclass(frozen=True)
class Target:
    name: str
    what: str  # the words for the figure
    config: str | None  # the configuration (plan.CONFIGS key) it is judged on; None: not measured here
    path: str  # the figure in that configuration's runs (dotted)
    bound: str  # "<=", "<" or ">="
    target: float
    before: float | None = None  # the "today"
    over: tuple | None = None  # (configuration, path): the figure is the ratio of the two medians
    note: str = ""


TARGETS = (
    Target("container_cpu_cores", "composed real time, container CPU [cores]", "composed",
           "container_cpu_cores", "<=", 0.15, 0.33),
    Target("miss_fraction", "composed misses > 2 ms", "composed", "worst_fast_miss_fraction", "<", 0.002, 0.0087),
    Target("miss_ratio_to_floor", "composed misses / the rclpy-timer floor's, same sitting", "composed",
           "worst_fast_miss_fraction", "<=", 2.0, over=(FLOOR, "deadline_miss_fraction")),
    Target("period_p99_ms", "composed period p99 [ms]", "composed", "worst_fast_period_p99_ms", "<=", 1.2, 1.90),
    Target("hog_rt80_miss_fraction", "composed with a CPU hog, with --rt-priority 80: misses > 2 ms",
           "composed-hog-rt", "worst_fast_miss_fraction", "<", 0.003, 0.0144, note="before: without --rt-priority"),
    Target("bag_miss_fraction", "composed with the bag: misses > 2 ms", "bag", "worst_fast_miss_fraction", "<",
           0.003, 0.0141),
    Target("bag_all_processes_cpu_cores", "composed with the bag: all processes' CPU [cores]", "bag",
           "total_cpu_cores", "<=", 0.5, 0.60, note="before: the container alone"),
    Target("live_view_one_client_cpu_cores", "live view, one client: its CPU [cores]", "live-client",
           "live_view_cpu_cores", "<=", 0.06, 0.12),
    Target("live_view_one_client_miss_ratio", "live view, one client: misses / composed without it",
           "live-client", "worst_fast_miss_fraction", "<=", 1.3, 1.9, over=("composed", "worst_fast_miss_fraction")),
    Target("latency_p99_ms", "command -> torque p99 [ms]", "composed", "latency.command_to_torque_p99_ms", "<=",
           1.5, 1.90),
    Target("latency_p50_ms", "command -> torque p50 [ms]", "composed", "latency.command_to_torque_p50_ms", ">=", 0.0),
    Target("simtime_steady_realtime_factor", "composed sim time, steady state [x real time]", "sim-composed",
           "steady_realtime_factor", ">=", 30.0, 12.0),
    Target("simtime_whole_realtime_factor", "composed sim time, whole run [x real time]", "sim-composed",
           "realtime_factor", ">=", 15.0, 6.8),
    Target("demo_model_run_s", "scripts/demo (400 s with the bag), model run only [s]", None, "", "<=", 40.0, 150.0,
           note="not measured by bench graph: time scripts/demo"),
    Target("can_etc1_cycle_p99_over_dbc", "the gateway composed: ETC1 cycle p99 / DBC cycle - 1", "can",
           "can_cycles.ETC1.p99_over_dbc", "<=", 0.20, 0.24, note="before: 12.4 ms of 10 ms, two-process run"),
    Target("can_eec1_cycle_p99_over_dbc", "the gateway composed: EEC1 cycle p99 / DBC cycle - 1", "can",
           "can_cycles.EEC1.p99_over_dbc", "<=", 0.20),
)


def spread(values: list) -> dict:
    """median, min and max of the values that exist, and every value in round order (None: not measured)."""
    v = [x for x in values if x is not None]
    if not v:
        return {"median": None, "min": None, "max": None, "values": list(values)}
    return {"median": statistics.median(v), "min": min(v), "max": max(v), "values": list(values)}


def leaves(d: dict, prefix: str = "") -> dict:
    """Every number in a run's figures (nested dicts), by dotted path; flags and SKIPPED keys left out."""
    out = {}
    for k, v in d.items():
        if k in SKIPPED or isinstance(v, bool):
            continue
        if isinstance(v, dict):
            out.update(leaves(v, f"{prefix}{k}."))
        elif isinstance(v, (int, float)):
            out[f"{prefix}{k}"] = v
    return out


def gather(runs: list[dict]) -> dict:
    """One configuration's runs (round order) -> {figure path: spread}; a figure missing from a run is None there."""
    per_run = [leaves(r) for r in runs]
    paths = sorted({p for lv in per_run for p in lv})
    return {p: spread([lv.get(p) for lv in per_run]) for p in paths}


def ratio(a, b):
    """a / b for figures that may be 0 or missing: 0 / 0 is 1 (as good as the reference), x / 0 has none."""
    if a is None or b is None:
        return None
    if b == 0:
        return 1.0 if a == 0 else None
    return a / b


def floor_ratios(runs: list[dict]) -> None:
    """Each run's misses and p99 as a ratio to the rclpy-timer floor of its round (set on the run)."""
    floors = {r["round"]: r for r in runs if r.get("config") == FLOOR}
    for r in runs:
        f = floors.get(r.get("round"))
        if f is None or r.get("config") == FLOOR or r["time"] not in ("real", "live", "floor"):
            continue
        misses = r.get("deadline_miss_fraction", r.get("worst_fast_miss_fraction"))
        p99 = r.get("period_p99_ms", r.get("worst_fast_period_p99_ms"))
        r["miss_ratio_to_floor"] = ratio(misses, f.get("deadline_miss_fraction"))
        r["p99_ratio_to_floor"] = ratio(p99, f.get("period_p99_ms"))


def _median(figures: dict, config: str, path: str):
    return figures.get(config, {}).get(path, {}).get("median")


def _met(value, bound: str, target: float):
    if value is None:
        return None  # not measured
    return {"<=": value <= target, "<": value < target, ">=": value >= target}[bound]


def judge(figures: dict) -> dict:
    """Each target of TARGETS on the medians of `figures` ({configuration: gather(...)}): the figure,
    the bound, met (None: not measured in this sitting) and `before`."""
    out = {}
    for t in TARGETS:
        value = _median(figures, t.config, t.path) if t.config else None
        if t.over is not None:
            value = ratio(value, _median(figures, *t.over))
        out[t.name] = {"what": t.what, "configuration": t.config, "figure": value, "bound": t.bound,
                       "target": t.target, "met": _met(value, t.bound, t.target), "before": t.before,
                       **({"note": t.note} if t.note else {})}
    return out
