"""Reference folders: a run stored with where it came from, and what differs from the run compared with it.

A reference folder is a run folder (summary.json, signals.csv: any tool that reads a run reads it)
plus reference.json: the commit of the package's source checkout (and whether it had uncommitted
changes), the scenario (its name and its file's content), the model parameters (every value, by
`section.name`, from the package's parameter files or the --config folder the run used), when it was
recorded, and the kind and name of the run it was made from. A comparison against a reference of
another scenario content or parameter set warns and names what differs (`provenance_warnings`).
"""
from __future__ import annotations

import dataclasses
import json
import shutil
import time
from pathlib import Path

import numpy as np

from ..paths import source_commit as commit
from ..yamlfile import short
from .errors import CompareError
from .runs import REFERENCE_FILE, load_run

FORMAT = 1
# scenario keys that do not change the signals: not compared
NOT_EXPERIMENT = frozenset({"name", "description", "expect", "reference", "r13"})
MAX_LISTED = 6  # differing parameters named in one warning


def flat_parameters(ps) -> dict:
    """Every model parameter of a ModelSet by `section.name` (lists for the blending tables)."""
    out = {}
    for f in dataclasses.fields(ps):
        value = getattr(ps, f.name)
        if dataclasses.is_dataclass(value):
            for k, v in dataclasses.asdict(value).items():
                out[f"{f.name}.{k}"] = list(v) if isinstance(v, tuple) else v
        else:
            out[f.name] = value
    return out


def provenance(scenario=None, params=None, *, config: str | None = None) -> dict:
    """What a run came from: the commit, the scenario (a sim.scenario.Scenario) and the parameters
    (a ModelSet; None: the parameter files of `config`, default the package's)."""
    from ..models import parameter_set

    ps = params if params is not None else parameter_set.load(Path(config) if config else None)
    sc = None if scenario is None else {"name": scenario.name, "file": Path(scenario.source).name,
                                        "content": scenario.raw}
    return {"format": FORMAT, "commit": commit(), "scenario": sc, "parameters": flat_parameters(ps),
            "parameters_from": f"--config {Path(config).name}" if config else "the package's parameter files"}


def _experiment(doc: dict) -> dict:
    return {k: v for k, v in (doc or {}).items() if k not in NOT_EXPERIMENT}


def provenance_warnings(ref: dict, run: dict) -> list[str]:
    """What differs between the provenance of a reference and of a run (both known): scenario content,
    parameters. Empty when either side does not record it."""
    out = []
    a, b = (ref.get("scenario") or {}).get("content"), (run.get("scenario") or {}).get("content")
    if a is not None and b is not None:
        ea, eb = _experiment(a), _experiment(b)
        keys = [k for k in sorted(set(ea) | set(eb)) if ea.get(k) != eb.get(k)]
        if keys:
            out.append("the reference comes from another scenario content: " + "; ".join(
                f"{k} {short(ea.get(k), 50)} in the reference, {short(eb.get(k), 50)} in the run" for k in keys))
    pa, pb = ref.get("parameters"), run.get("parameters")
    if pa is not None and pb is not None:
        keys = [k for k in sorted(set(pa) | set(pb)) if pa.get(k) != pb.get(k)]
        if keys:
            listed = "; ".join(f"{k} {pa.get(k)!r} in the reference, {pb.get(k)!r} in the run" for k in keys[:MAX_LISTED])
            more = f"; and {len(keys) - MAX_LISTED} more" if len(keys) > MAX_LISTED else ""
            out.append(f"the reference comes from another parameter set ({len(keys)} differ): {listed}{more}")
    return out


def _empty_or_reference(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise CompareError(f"--out {out}: is a file; give a folder for the reference")
    if out.is_dir() and any(out.iterdir()) and not (out / REFERENCE_FILE).is_file():
        raise CompareError(f"--out {out}: not empty and not a reference folder: give a new folder "
                           f"(a reference folder is replaced)")


def record(run_path: str | Path, out: str | Path, *, scenario: str | None = None, config: str | None = None,
           signals: list[str] | None = None) -> Path:
    """Store a run folder or bag as a reference folder `out`; returns reference.json's path.

    scenario: the scenario it ran (name or path; default the one its summary names, if it is loadable);
    config: the parameter folder it ran with (default the package's); signals: keep only these (and t).
    """
    from ..sim import scenario as scenario_mod
    from ..sim.output import write_signals_csv

    run = load_run(run_path)
    out = Path(out)
    _empty_or_reference(out)
    name = scenario or run.scenario
    try:
        sc = scenario_mod.load(name) if name else None
    except FileNotFoundError:
        if scenario:
            raise CompareError(f"--scenario {scenario}: no such scenario") from None
        sc = None  # a scenario file that is not shipped: its name is recorded from the summary
    keep = [n for n in run.signals if n == "t" or (run.has(n) and (not signals or n in signals))]
    if missing := [n for n in signals or () if n not in keep]:
        raise CompareError(f"--signals {' '.join(missing)}: not in the run {run.label}")
    out.mkdir(parents=True, exist_ok=True)
    if run.kind in ("folder", "reference") and len(keep) == len(run.signals):
        shutil.copyfile(run.file, out / "signals.csv")
    else:
        write_signals_csv({n: run.signals[n] for n in keep}, run.units, out)
    (out / "summary.json").write_text(json.dumps(run.summary, indent=2, default=_plain) + "\n", encoding="utf-8")
    meta = provenance(sc, config=config)
    if sc is None:
        meta["scenario"] = {"name": run.scenario, "file": None, "content": None}
    meta.update(recorded_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                source={"kind": run.kind, "name": Path(run.label).name, "engine": run.summary.get("engine")})
    path = out / REFERENCE_FILE
    path.write_text(json.dumps(meta, indent=2, default=_plain) + "\n", encoding="utf-8")
    return path


def _plain(x):
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"{type(x).__name__} is not JSON")
