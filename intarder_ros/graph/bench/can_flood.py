"""`intarder bench can --flood`: the two-program bench (`intarder ecu` and the plant graph on a bus served by
python-can-remote) with a third client flooding the bus with bad frames (can/flood.py: short, "not
available", "error", foreign, unknown, BAM announcements, requests) at a share of 250 kbit/s, against the same
run without it, in the same sitting; the plant graph composed and one process per node.

Per run: the plant's exit code, first cutback, mean speed, silent and not-available spans (summary `can`);
the CPU [cores] of each plant process, the ECU program, the bus server and the flood; their RSS [MB] at the
flood's start and end; the listener's frames outside the TX plan. Per flooded run the counts: what the flood
sent and what a J1939 receiver should count (its `expected`), what the listener saw (the server's drops to
one client), and what the plant's summary and the ECU program's last log line (`CAN counts: {...}`) counted.
`targets` judges the issue's targets (provisional on a shared machine).
"""
from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import can

from ...benchjson import write_bench_json
from ...can import listener
from ...can.flood import FOREIGN_SA, targets
from ...nodes.gateway.ecu_silence import COUNTS_LOG_PREFIX
from ...procfs import cpu_s
from .can_processes import _start, _stop, _wait_for, serve_process

TARGETS = {"cutback_s": 0.3, "mean_speed_kmh": 0.3, "rss_growth_MB": 5.0, "frames_outside_plan": 0}
WARMUP_S = 10.0  # the RSS at the flood's start is taken this long after it (start-up allocations settle)
FLOOD_DELAY_S = 3.0  # the flood starts this long after the plant's gateway has its roles on the bus
FLOOD_MARGIN_S = 6.0  # and lasts the run's duration less this (it ends before the run: every count is in)


def rss_mb(pid: int) -> float | None:
    """Resident set size [MB] of a process (/proc/<pid>/status VmRSS), None when it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class _Sampler:
    """CPU time and RSS of named processes every 0.5 s in a thread."""

    def __init__(self):
        self.pids: dict[str, int] = {}
        self.samples: dict[str, list[tuple[float, float, float]]] = {}
        self.on = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def add(self, name: str, pid: int) -> None:
        self.pids[name] = pid

    def _run(self) -> None:
        while self.on:
            for name, pid in list(self.pids.items()):
                try:
                    c, r = cpu_s(pid), rss_mb(pid)
                except OSError:
                    continue
                if r is not None:
                    self.samples.setdefault(name, []).append((time.monotonic(), c, r))
            time.sleep(0.5)

    def stop(self, window: tuple[float, float]) -> dict:
        """Per process: CPU [cores] over its samples; RSS [MB] WARMUP_S into the window [monotonic s] (the
        flood's, or where it would have been) and at its end, and the growth between."""
        self.on = False
        self.thread.join(timeout=2.0)
        out = {}
        for name, s in self.samples.items():
            inside = [x for x in s if window[0] + WARMUP_S <= x[0] <= window[1]]
            if len(s) < 2 or not inside:
                continue
            a, b = inside[0], inside[-1]
            out[name] = {"cpu_cores": round((s[-1][1] - s[0][1]) / (s[-1][0] - s[0][0]), 3),
                         "rss_start_MB": round(a[2], 1), "rss_end_MB": round(b[2], 1),
                         "rss_growth_MB": round(b[2] - a[2], 2), "rss_window_s": round(b[0] - a[0], 1)}
        return out


def seen_by_listener(log: Path, window: tuple[float, float]) -> dict:
    """The flood's frames in the listener's log, by kind: from the foreign address by PF (and whether the
    rest of the ID is one a role reads); on the IDs a role reads by content (a real frame there is never
    short, and never all 0xFF or all 0xFE)."""
    reads = targets()["reads"]
    read_heads = {k & ~0xFF for k in reads}
    out = {}
    for m in can.LogReader(str(log)):
        if m.is_error_frame or not m.is_extended_id or not window[0] - 0.5 <= m.timestamp <= window[1] + 0.5:
            continue
        i, d = m.arbitration_id, bytes(m.data)
        pf = (i >> 16) & 0xFF
        if i & 0xFF == FOREIGN_SA:
            if pf == 0xEC:
                kind = "bam"
            elif pf == 0xEA:
                kind = "request_global" if (i >> 8) & 0xFF == 0xFF else "request_specific"
            else:
                kind = "foreign" if i & ~0xFF in read_heads else "unknown"
        elif i in reads and len(d) < 8:
            kind = "short"
        elif i in reads and d in (b"\xff" * 8, b"\xfe" * 8) and reads[i][1] != "TSC1":
            kind = "not_available" if d[0] == 0xFF else "error"
        else:
            continue
        out[kind] = out.get(kind, 0) + 1
    return out


def ecu_counts(log: Path) -> dict | None:
    """The ECU program's receive counts from its last `CAN counts: {...}` log line."""
    lines = [ln for ln in log.read_text(errors="replace").splitlines() if COUNTS_LOG_PREFIX in ln]
    return json.loads(lines[-1].split(COUNTS_LOG_PREFIX, 1)[1]).get("ecu") if lines else None


def _per_role_counts(flood: dict, plant: dict, ecu: dict | None) -> dict:
    """For each role: what the flood expects it to count against what it counted."""
    sides = {"plant": plant, "ecu": ecu or {"rx": {}, "other": {}}}
    out = {}
    for target, exp in flood["expected"].items():
        role, message = target.split(".")
        got = sides[role]["rx"].get(message, {})
        out[target] = {k: {"expected": n, "counted": got.get(k)} for k, n in exp.items()}
    sent = flood["sent"]
    for role, side in sides.items():
        o = side["other"]
        out[role] = {"rx_unknown_id": {"expected": sum(sent["unknown"].values()), "counted": o.get("rx_unknown_id")},
                     "tp_refused": {"expected": sum(sent["bam"].values()), "counted": o.get("tp_refused")},
                     "requests_ignored": {"expected": sum(sent["request_global"].values()),
                                          "counted": o.get("requests_ignored")},
                     "requests_nacked+dropped": {"expected": sent["request_specific"].get(role, 0),
                                                 "counted": (o.get("requests_nacked") or 0)
                                                 + (o.get("requests_dropped") or 0)},
                     "requests_nacked": o.get("requests_nacked"), "rx_timeouts": o.get("rx_timeouts")}
    return out


def _when_on_the_bus(logs: Path, then, timeout_s: float = 90.0) -> None:
    """Call `then` (in a thread) FLOOD_DELAY_S after the plant's gateway has logged its roles on the bus."""
    def wait():
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if any(" role plant: " in f.read_text(errors="replace") for f in logs.glob("*.log")):
                time.sleep(FLOOD_DELAY_S)
                then()
                return
            time.sleep(0.2)
    threading.Thread(target=wait, daemon=True).start()


def one_run(work: Path, scenario: str, duration_s: float, compose: bool, load: float | None, say) -> dict:
    """Bus server, listener, ECU program and the plant graph; with `load`, the flood from FLOOD_DELAY_S after
    the plant's gateway is on the bus, for duration_s - FLOOD_MARGIN_S (it ends before the run does, so every
    count is in the summary); without, the same window for the RSS."""
    from ..plan import GraphOptions
    from ..processes import free_domain
    from ..supervisor import run_graph

    work.mkdir(parents=True)
    server, url = serve_process(work)
    spec = f"remote:{url}"
    sampler = _Sampler()
    sampler.add("bus_server", server.pid)
    lst = _start([sys.executable, "-m", "intarder_ros.can.listener", "--can", spec, "--log", str(work / "bus.blf")],
                 work / "listener.log")
    flood, window, ecu = [], [], None
    flood_s = duration_s - FLOOD_MARGIN_S
    d1 = free_domain()
    d2 = next(d for d in (free_domain() for _ in range(50)) if d != d1)

    def start_flood():
        window.append(time.monotonic())
        if load:
            flood.append(_start([sys.executable, "-m", "intarder_ros.can.flood", "--can", spec, "--load", str(load),
                                 "--duration", str(flood_s), "--out", str(work / "flood.json")], work / "flood.log"))
            sampler.add("flood", flood[0].pid)

    def started(g):
        for p in g.procs:
            sampler.add(f"plant.{p.name}", p.popen.pid)
        _when_on_the_bus(work / "plant" / "logs", start_flood)

    try:
        _wait_for(work / "listener.log", "listener: recording", lst)
        ecu = _start([sys.executable, "-m", "intarder_ros.cli", "ecu", scenario, "--can", spec,
                      "--domain-id", str(d1)], work / "ecu.log")
        sampler.add("ecu_program", ecu.pid)
        _wait_for(work / "ecu.log", "role ecu", ecu)
        say(f"[bench can --flood] {'composed' if compose else 'separate'}, "
            f"{'flood at ' + format(load, '.0%') if load else 'no flood'}: {duration_s:.0f} s")
        code = run_graph(scenario, work / "plant", GraphOptions(
            sim_time=False, without=("bremsomatic_controller",), can=spec, duration_s=duration_s, domain_id=d2,
            compose=compose, quiet=True, on_started=started))
        for f in flood:
            f.wait(timeout=30)
    finally:
        for f in flood:
            _stop(f)
        _stop(lst)
        ecu_rc = _stop(ecu) if ecu is not None else None
        t0 = window[0] if window else time.monotonic()
        procs = sampler.stop((t0, t0 + flood_s))
        _stop(server, signal.SIGTERM)
    return _results(work, code, ecu_rc, procs, load)


def _results(work: Path, code, ecu_rc, procs: dict, load: float | None) -> dict:
    s = json.loads((work / "plant" / "summary.json").read_text())
    bus = listener.analyse(work / "bus.blf")
    ours = set(listener.tx_plan()["addresses"])
    r = {"exit_code": int(code), "ecu_exit_code": ecu_rc if ecu_rc is None else int(ecu_rc), "cutback_s": s.get("cutback_first_s"),
         "mean_speed_kmh": s.get("mean_speed_kmh"),
         "can": {k: v for k, v in (s.get("can") or {}).items() if k not in ("rx", "other")},
         "processes": procs, "frames": bus["frames"],
         "frames_outside_plan_from_our_addresses": sum(n for i, n in bus["outside_plan_ids"].items()
                                                        if int(i, 16) & 0xFF in ours)}
    if load:
        fl = json.loads((work / "flood.json").read_text())
        plant_counts = {"rx": s["can"]["rx"]["plant"], "other": s["can"]["other"]["plant"]}
        r["flood"] = {k: fl[k] for k in ("load", "frames", "frames_per_s", "bits_per_s", "duration_s", "send_errors",
                                         "sent")}
        r["flood"]["seen_by_listener"] = seen_by_listener(work / "bus.blf", (fl["wall_start_s"], fl["wall_end_s"]))
        r["counts"] = _per_role_counts(fl, plant_counts, ecu_counts(work / "ecu.log"))
    return r


def judge(r: dict) -> list[dict]:
    """Each target of the issue per layout, with its value (None: not measured)."""
    rows = []
    for layout, runs in r["runs"].items():
        for name, value, target, met in _targets(runs["baseline"], runs["flood"]):
            rows.append({"layout": layout, "figure": name, "value": value, "target": target, "met": met})
    return rows


def _targets(base: dict, fl: dict) -> list[tuple]:
    rows = [("exit code, flood vs without", [fl["exit_code"], base["exit_code"]], "equal",
             fl["exit_code"] == base["exit_code"]),
            ("ECU silences under the flood [spans]", len(fl["can"].get("ecu_silent_spans") or []), "0",
             not fl["can"].get("ecu_silent_spans")),
            ("not-available spans under the flood", len(fl["can"].get("ecu_unavailable_spans") or []), "0",
             not fl["can"].get("ecu_unavailable_spans"))]
    for k in ("cutback_s", "mean_speed_kmh"):
        d = None if base.get(k) is None or fl.get(k) is None else round(fl[k] - base[k], 3)
        rows.append((f"{k}, flood minus without", d, f"abs <= {TARGETS[k]}", None if d is None else abs(d) <= TARGETS[k]))
    n = fl["frames_outside_plan_from_our_addresses"]
    rows.append(("frames of ours outside the TX plan", n, "0", n == 0))
    worst = max((p["rss_growth_MB"] for name, p in fl["processes"].items() if name.startswith(("plant.", "ecu"))),
                default=None)
    rows.append(("RSS growth under the flood, worst plant or ECU process [MB]", worst, f"< {TARGETS['rss_growth_MB']}",
                 None if worst is None else worst < TARGETS["rss_growth_MB"]))
    off = {k: v for k, v in _flatten(fl.get("counts", {})).items() if v["expected"] != v["counted"]}
    rows.append(("counts that differ from what the flood sent", off, "none (within the listener's drops)", not off))
    return rows


def _flatten(counts: dict) -> dict:
    out = {}
    for target, kinds in counts.items():
        for k, v in kinds.items():
            if isinstance(v, dict):
                out[f"{target}.{k}"] = v
    return out


def run(out_path: str | Path, scenario: str = "mountain_sine", duration_s: float = 70.0, load: float = 0.5,
        layouts=("composed", "separate"), say=None) -> dict:
    """The whole benchmark; writes the JSON to out_path and returns it."""
    import platform
    from importlib.metadata import version

    say = say or (lambda *a: print(*a, file=sys.stderr, flush=True))
    work = Path(tempfile.mkdtemp(prefix="intarder_bench_can_flood_"))
    r = {"benchmark": "can --flood", "date": time.strftime("%Y-%m-%d"), "scenario": scenario,
         "duration_s": duration_s, "load": load, "bitrate": 250_000, "python": platform.python_version(),
         "python_can": can.__version__, "python_can_remote": version("python-can-remote"),
         "machine": {"cpus": os.cpu_count(), "loadavg_1min_at_start": round(os.getloadavg()[0], 2)}, "runs": {}}
    say(f"[bench can --flood] logs and the runs' folders in {work}")
    for layout in layouts:
        runs = r["runs"][layout] = {}
        for name, lo in (("baseline", None), ("flood", load)):
            runs[name] = one_run(work / f"{layout}_{name}", scenario, duration_s, layout == "composed", lo, say)
    r["machine"]["loadavg_1min_at_end"] = round(os.getloadavg()[0], 2)
    r["targets"] = judge(r)
    write_bench_json(r, out_path)
    return r
