"""What a comparison writes: compare.json (every figure), compare.md (the tables, worst signal first),
and the entry a scenario-judged run puts into its summary.json as `reference`."""
from __future__ import annotations

import json
import math
from pathlib import Path

from .comparison import Comparison

WORST_IN_SUMMARY = 5  # signals named in summary.json's `reference` entry


def _use(entry: dict) -> float:
    u = entry.get("tube_use")
    return math.inf if u is None else u


def worst_first(signals: list[dict]) -> list[dict]:
    """Signals outside their tube first (most time outside first), then by tube use."""
    return sorted(signals, key=lambda e: (e["passed"], -e["time_outside_s"], -_use(e)))


def _side(run) -> dict:
    prov = run.provenance or {}
    return {"path": run.label, "kind": run.kind, "scenario": run.scenario, "engine": run.summary.get("engine"),
            "commit": prov.get("commit"), "recorded_utc": prov.get("recorded_utc"),
            "parameters_from": prov.get("parameters_from")}


def as_json(c: Comparison, plots: list[Path] = ()) -> dict:
    return {
        "passed": c.passed,
        "reference": _side(c.reference), "run": _side(c.run), "tolerances": str(c.tolerances.path),
        "grid": {"start_s": c.grid.start_s, "end_s": c.grid.end_s, "dt_s": c.grid.dt_s, "samples": int(c.grid.t.size)},
        "warnings": list(c.warnings),
        "failed_signals": [e["signal"] for e in worst_first(c.signals) if not e["passed"]],
        "failed_figures": [e["figure"] for e in c.figures if not e["passed"]],
        "failed_events": [e["event"] for e in c.events if not e["passed"]],
        "skipped_signals": list(c.skipped),
        "signals": worst_first(c.signals), "figures": c.figures, "events": c.events,
        "plots": [Path(p).name for p in plots],
    }


def _g(x, unit: str = "") -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, (int, float)):
        return f"{x:.4g}{' ' + unit if unit not in ('', '-') else ''}"
    if isinstance(x, list):
        return ", ".join(f"{v:.4g}" for v in x[:8]) + (f" ... ({len(x)})" if len(x) > 8 else "") if x else "none"
    return str(x)


def band_text(tol: dict, unit: str) -> str:
    """`0.5 km/h or 2 %, +-0.1 s`: the band, the larger of the absolute and the relative one, and the shift."""
    parts = [f"{tol['abs']:g}{'' if unit == '-' else ' ' + unit}"] if tol["abs"] > 0 or tol["rel"] == 0 else []
    parts += [f"{100.0 * tol['rel']:g} %"] if tol["rel"] > 0 else []
    return " or ".join(parts) + f", +-{tol['dt_s']:g} s"


def _signal_rows(signals: list[dict]) -> list[str]:
    rows = ["| signal | verdict | max deviation | at | RMS | time outside | first outside | tube use | tolerance |",
            "|---|---|---|---|---|---|---|---|---|"]
    for e in worst_first(signals):
        tol, u = e["tolerance"], e["unit"]
        rows.append(f"| `{e['signal']}` | {'pass' if e['passed'] else '**FAIL**'} | {_g(e['max_deviation'], u)} | "
                    f"{e['max_deviation_t_s']:.2f} s | {_g(e['rms'], u)} | {e['time_outside_s']:.2f} s | "
                    f"{_g(e['first_outside_s'], 's')} | {_g(e['tube_use'])} | {band_text(tol, u)} |")
    return rows


def as_markdown(c: Comparison, plots: list[Path] = ()) -> str:
    fails = [e["signal"] for e in worst_first(c.signals) if not e["passed"]]
    lines = [f"# Comparison: {'PASS' if c.passed else 'FAIL'}", "",
             f"- reference: `{c.reference.label}` ({c.reference.kind}, scenario {c.reference.scenario})",
             f"- run: `{c.run.label}` ({c.run.kind}, scenario {c.run.scenario})",
             f"- tolerances: `{c.tolerances.path.name}`; grid {c.grid.t.size} samples every {c.grid.dt_s:g} s "
             f"from {c.grid.start_s:g} to {c.grid.end_s:g} s",
             f"- signals outside their tube: {', '.join(f'`{n}`' for n in fails) or 'none'} "
             f"({len(fails)} of {len(c.signals)})"]
    lines += [f"- skipped (not in the reference): {', '.join(c.skipped)}"] if c.skipped else []
    lines += [f"- WARNING: {w}" for w in c.warnings]
    lines += ["", "## Signals (worst first)", "", *_signal_rows(c.signals)]
    if c.figures:
        lines += ["", "## Summary figures", "", "| figure | verdict | reference | run | difference | allowed |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| `{e['figure']}` | {'pass' if e['passed'] else '**FAIL**'} | {_g(e.get('reference'))} | "
                  f"{_g(e.get('run'))} | {_g(e.get('difference'))} | {_g(e.get('allowed')) if 'allowed' in e else e.get('note', '-')} |"
                  for e in c.figures]
    if c.events:
        lines += ["", "## Events", "", "| event | verdict | reference [s] | run [s] | worst shift | allowed |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| `{e['event']}` | {'pass' if e['passed'] else '**FAIL**'} | {_g(e['reference'])} | {_g(e['run'])} "
                  f"| {_g(e.get('worst_shift_s'), 's') if 'worst_shift_s' in e else e.get('note', '-')} | +-{e['dt_s']:g} s |"
                  for e in c.events]
    if plots:
        lines += ["", "## Plots", ""] + [f"![{Path(p).stem}]({Path(p).name})" for p in plots]
    return "\n".join(lines) + "\n"


def write(c: Comparison, out: Path, plots: list[Path] = ()) -> list[Path]:
    """compare.json and compare.md in `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    js, md = out / "compare.json", out / "compare.md"
    js.write_text(json.dumps(as_json(c, plots), indent=2) + "\n", encoding="utf-8")
    md.write_text(as_markdown(c, plots), encoding="utf-8")
    return [js, md]


def summary_entry(c: Comparison, out: Path) -> dict:
    """summary.json's `reference`: the verdict, the worst signals, what else failed, where the report is."""
    worst = worst_first(c.signals)[:WORST_IN_SUMMARY]
    return {
        "passed": c.passed, "reference": c.reference.label, "tolerances": str(c.tolerances.path),
        "failed_signals": [e["signal"] for e in worst_first(c.signals) if not e["passed"]],
        "worst": [{k: e[k] for k in ("signal", "passed", "time_outside_s", "first_outside_s", "max_deviation",
                                     "tube_use")} for e in worst],
        "failed_figures": [e["figure"] for e in c.figures if not e["passed"]],
        "failed_events": [e["event"] for e in c.events if not e["passed"]],
        "warnings": list(c.warnings), "report": str(Path(out) / "compare.md"),
    }


def verdict_line(c: Comparison) -> str:
    """One line for the console: PASS, or what failed (the worst signals first)."""
    if c.passed:
        return f"PASS: {len(c.signals)} signals, {len(c.figures)} figures, {len(c.events)} events within tolerance"
    fails = [e["signal"] for e in worst_first(c.signals) if not e["passed"]]
    parts = [f"{len(fails)} of {len(c.signals)} signals outside their tube ({', '.join(fails[:6])}"
             f"{', ...' if len(fails) > 6 else ''})"] if fails else []
    parts += [f"figures {', '.join(e['figure'] for e in c.figures if not e['passed'])}"] * any(
        not e["passed"] for e in c.figures)
    parts += [f"events {', '.join(e['event'] for e in c.events if not e['passed'])}"] * any(
        not e["passed"] for e in c.events)
    return "FAIL: " + "; ".join(parts)
