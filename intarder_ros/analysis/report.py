"""`intarder report DIR`: one Markdown page of a run folder, with its PNGs.

Reads what the commands left in DIR and skips what is absent:
- `intarder sim`: summary.json (summary table, expectations), overview.png
  (thesis Fig. 6.1 layout), retarder.png (Fig. 3.6/3.7 signals);
- `intarder graph` in real time also: its `real_time` (per node the model time skipped, catch-up ticks,
  stale inputs; the CAN gateway's achieved rate) and with `--can` its `can` record (frames, per message
  sent and received the cycle figures, late, missing and refused frames, the ECU's silences);
- `intarder frf`: margins.json (margins per amplitude), frf.json (settings,
  limit cycle), nyquist.png (Fig. 6.8), bode.png, margins.png,
  limit_cycle.png (Fig. 6.3/6.10), phase_plane.png (Fig. 6.9);
- `intarder fit`: fit.json, fit.png.
Images are linked by relative path, so the page renders wherever DIR is
copied (a CI artifact, a merge request).
"""
from __future__ import annotations

import json
from pathlib import Path

SUMMARY_ROWS = (
    ("scenario", "scenario", "", None),
    ("sim_time_s", "simulated time", "s", ".1f"),
    ("realtime_factor", "real-time factor", "x", ".0f"),
    ("max_speed_kmh", "max speed", "km/h", ".2f"),
    ("mean_speed_kmh", "mean speed", "km/h", ".2f"),
    ("min_speed_kmh", "min speed", "km/h", ".2f"),
    ("final_speed_kmh", "final speed", "km/h", ".2f"),
    ("max_torque_ds_Nm", "max retarder torque (driveshaft)", "Nm", ".0f"),
    ("max_retarder_outlet_temp_degC", "max retarder outlet temperature", "degC", ".1f"),
    ("cutback_first_s", "first temperature cutback", "s", ".1f"),
    ("braking_count", "lever/demand braking episodes", "", None),
    ("full_torque_first_s", "full torque, first braking", "s", ".1f"),
    ("full_torque_second_s", "full torque, second braking", "s", ".1f"),
    ("speed_oscillation_pp_kmh", "Bremsomatic speed oscillation (p-p)", "km/h", ".2f"),
    ("speed_oscillation_period_s", "Bremsomatic oscillation period", "s", ".1f"),
    ("energy_retarder_driveshaft_J", "retarder energy (driveshaft)", "MJ", "mega"),
    ("energy_balance_rel_error", "retarder heat balance error", "-", ".2e"),
    ("nan_detected", "NaN detected", "", None),
)
SIM_FIGURES = (("overview.png", "Speed, grade, valve current, torque and temperatures (thesis Fig. 6.1 layout)"),
               ("retarder.png", "Retarder internals: torque, pressures, fill (thesis Fig. 3.6/3.7 signals)"))
FRF_FIGURES = (("nyquist.png", "Nyquist plot of the loop L = -V/U per excitation amplitude (thesis Fig. 6.8)"),
               ("bode.png", "Bode diagram and coherence of L (thesis appendix 9)"),
               ("margins.png", "Phase margin and crossover against the excitation amplitude"),
               ("limit_cycle.png", "Bremsomatic speed and valve current, last 60 s (thesis Fig. 6.3, 6.10)"),
               ("phase_plane.png", "Phase plane of the vehicle speed (thesis Fig. 6.9)"))


def _load(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None


def _num(v, spec) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool) or spec is None:
        return str(v)
    if spec == "mega":
        return f"{v / 1e6:.1f}"
    return format(v, spec)


def _figure(lines: list, folder: Path, name: str, caption: str) -> None:
    if (folder / name).exists():
        lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]


def _verdict(e: dict) -> str:
    """An expect entry's result: pass, FAIL, or not judged (a run cut short of its window, sim/checks.py)."""
    return "not judged" if e.get("passed") is None else ("pass" if e["passed"] else "**FAIL**")


def summary_section(summary: dict) -> list[str]:
    lines = ["## Summary", "", "| figure | value | unit |", "|---|---|---|"]
    for key, label, unit, spec in SUMMARY_ROWS:
        if key in summary:
            lines.append(f"| {label} | {_num(summary[key], spec)} | {unit} |")
    lines.append("")
    exp = summary.get("expect") or []
    if exp:
        lines += ["| expectation | value | bounds | result |", "|---|---|---|---|"]
        for e in exp:
            bounds = " ".join(f"{k} {e[k]}" for k in ("min", "max", "equals") if k in e)
            lines.append(f"| `{e['key']}` | {e.get('value')} | {bounds} | {_verdict(e)} |")
        lines.append("")
    return lines


def real_time_section(summary: dict) -> list[str]:
    """`real_time` of a real-time graph run: what each loop node skipped, and the CAN gateway's rate."""
    rt = summary.get("real_time")
    if not rt:
        return []
    lines = ["## Real time", "", "| node | model time skipped [s] | catch-up ticks | stale input [s] | "
             "achieved rate [Hz] | target [Hz] | per second min / median / max [Hz] |", "|---|---|---|---|---|---|---|"]
    for node, v in rt.items():
        s = v.get("per_second_hz") or {}
        per_s = " / ".join(_num(s.get(k), ".0f") for k in ("min", "p50", "max")) if s else "-"
        lines.append(f"| {node} | {_num(v.get('model_time_skipped_s'), '.3f')} | {_num(v.get('catchup_ticks'), None)} | "
                     f"{_num(v.get('stale_input_s'), '.3f')} | {_num(v.get('achieved_rate_hz'), '.0f')} | "
                     f"{_num(v.get('target_rate_hz'), '.0f')} | {per_s} |")
    return lines + [""]


CYCLE_COLUMNS = ("count", "cycle_ms", "p50_ms", "p99_ms", "max_ms", "late", "missing")


def can_section(summary: dict) -> list[str]:
    """`can` of a --can graph run: the ECU's silences, frames per role, each message's cycle figures."""
    can = summary.get("can")
    if not can:
        return []
    def spans(key):
        return f" at {can[key]} s" if can.get(key) else ""

    lines = ["## CAN", "", f"Gateway role `{can.get('role')}`; ECU heard: {_num(can.get('ecu_heard'), None)}; "
             f"ECU silent {_num(can.get('ecu_silent_s'), '.3f')} s{spans('ecu_silent_spans')}, its valve current "
             f"not available {_num(can.get('ecu_unavailable_s'), '.3f')} s{spans('ecu_unavailable_spans')}; "
             f"bus lost: {can.get('bus_lost') or 'no'}.", ""]
    for role, f in (can.get("frames") or {}).items():
        lines.append(f"- {role}: {_num(f.get('tx_frames'), None)} frames sent, {_num(f.get('rx_frames'), None)} "
                     "accepted")
    lines += ["", "Late: an interval over 1.5 cycles; missing: frames due by the cycle that never came (doc/can.md). "
              "Refused: wrong length, undecodable, from a foreign sender.", "",
              "| role | | message | frames | cycle [ms] | p50 [ms] | p99 [ms] | max [ms] | late | missing | refused |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for side in ("tx", "rx"):
        for role, msgs in (can.get(side) or {}).items():
            for name, f in msgs.items():
                refused = sum(f.get(k, 0) for k in ("wrong_dlc", "undecodable", "foreign")) if side == "rx" else "-"
                cells = " | ".join(_num(f.get(k), None if k in ("count", "late", "missing") else "g")
                                   for k in CYCLE_COLUMNS)
                lines.append(f"| {role} | {'sent' if side == 'tx' else 'received'} | {name} | {cells} | {refused} |")
    return lines + [""]


def margins_section(rows: list, info: dict | None) -> list[str]:
    lines = ["## Summing-node frequency response (thesis 6.2)", ""]
    if info:
        c = info.get("config", {})
        lines.append(
            f"Scenario `{c.get('scenario')}`, {info.get('controller')} controller; excitation w at Ip "
            f"(u = v + w), repeating sweep {c.get('f0_hz')}-{c.get('f1_hz')} Hz of {c.get('sweep_s')} s, "
            f"{c.get('duration_s')} s per amplitude after {c.get('settle_s')} s settling; "
            f"{c.get('estimator')} estimator, coherence >= {c.get('coherence_min')}, "
            f"{info.get('sign_convention')}. Wall time {info.get('wall_frf_s', 0):.1f} s "
            f"({info.get('workers')} workers).")
        lines.append("")
    lines += ["| amplitude [A] | controller | phase margin [deg] | gain margin [dB] | crossover [Hz] | "
              "coherence (mean) | points kept |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['amplitude_A']:.4f} | {r.get('controller', '-')} | {_num(r.get('phase_margin_deg'), '.2f')} | "
                     f"{_num(r.get('gain_margin_db'), '.2f')} | {_num(r.get('crossover_hz'), '.4f')} | "
                     f"{_num(r.get('coherence_mean'), '.2f')} | {r.get('points_kept', '-')}/{r.get('points_in_range', '-')} |")
    lines.append("")
    lc = (info or {}).get("limit_cycle")
    if lc:
        lines += ["| controller | limit cycle | speed p-p [km/h] | period [s] | Ip p-p [A] |", "|---|---|---|---|---|"]
        for x in lc:
            lines.append(f"| {x['controller']} | {'yes' if x['limit_cycle'] else 'no'} | "
                         f"{_num(x.get('speed_pp_kmh'), '.3g')} | {_num(x.get('period_s'), '.1f')} | "
                         f"{_num(x.get('ip_pp_A'), '.3f')} |")
        lines.append("")
    return lines


def fit_section(doc: dict) -> list[str]:
    lines = ["## Parameter fit", "",
             f"{doc['model']} model on `{doc['data']}` ({doc['n_samples']} samples), Nelder-Mead, "
             f"cost {doc['cost_definition']}: {doc['cost_initial']:.4g} -> {doc['cost']:.4g} {doc['cost_unit']} "
             f"({doc['evaluations']} model runs, {doc['wall_s']:.1f} s).", "",
             "| parameter | start | fitted | change | unit |", "|---|---|---|---|---|"]
    for n, p in doc["parameters"].items():
        ch = "-" if p.get("change_rel") is None else f"{100 * p['change_rel']:+.1f} %"
        lines.append(f"| `{n}` | {p['initial']:.5g} | {p['fitted']:.5g} | {ch} | {p['unit']} |")
    lines.append("")
    return lines


def build(folder: Path) -> str:
    """The Markdown page of a run folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such run folder")
    if (folder / "sweep.json").exists():
        raise ValueError(f"{folder}: a sweep folder; `intarder sweep report {folder}` draws its summary and plots")
    summary = _load(folder / "summary.json")
    rows = _load(folder / "margins.json")
    info = _load(folder / "frf.json")
    fitdoc = _load(folder / "fit.json")
    if summary is None and rows is None and fitdoc is None:
        raise FileNotFoundError(f"{folder}: no summary.json, margins.json or fit.json "
                                "(run `intarder sim`, `intarder frf` or `intarder fit` with --out here)")
    title = (summary or {}).get("scenario") or ((info or {}).get("config") or {}).get("scenario") or folder.name
    lines = [f"# Run report: {title}", ""]
    if summary is not None:
        lines += summary_section(summary) + real_time_section(summary) + can_section(summary)
        for name, cap in SIM_FIGURES:
            _figure(lines, folder, name, cap)
    if rows is not None:
        lines += margins_section(rows, info)
        for name, cap in FRF_FIGURES:
            _figure(lines, folder, name, cap)
    if fitdoc is not None:
        lines += fit_section(fitdoc)
        _figure(lines, folder, "fit.png", "Measured and modelled output before and after the fit")
    return "\n".join(lines).rstrip() + "\n"


def write_report(folder: Path, out: Path | None = None) -> Path:
    """Write the page to `out` (default DIR/report.md) and return its path."""
    text = build(folder)
    path = Path(out) if out else Path(folder) / "report.md"
    path.write_text(text, encoding="utf-8")
    return path
