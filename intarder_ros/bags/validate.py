"""`intarder validate BAG --model retarder|cooling|vehicle`: open-loop model validation.

A recorded run's inputs to one model are fed to that model alone (open loop,
:mod:`intarder_ros.sim.openloop`, the same compiled step functions the nodes
run) and its outputs are compared with the recorded ones: RMS and max error
per signal (validation.json) and plots of recorded against replayed and of
the error (validation.png), as the thesis validated its models in ch. 3 and 5.

Time base: the messages' header stamps (the nodes stamp every output with its
model time), not the bag time, so a bag recorded with receive stamps (the
default; in sim time the start of the current 10 Hz slot) works as well as
one with header stamps. Stamps below SIM_TIME_MAX_S are model time (a
sim-time graph run, origin 0); larger ones are wall-clock time, and the
origin is the first stamp of the topics used.

Lockstep order (intarder_ros/runtime/__init__.py, sim/engine.py), reproduced here:

- retarder (1 kHz): step k (output stamped k ms) uses /retarder/command and
  the /vehicle/joint_states driveshaft speed stamped (k-1) ms;
- vehicle (1 kHz): step k uses the /retarder/joint_states driveshaft torque
  of (k-1) ms and the /harness/inputs slot ((k-1) // 100) * 100 ms; the
  driver's accelerator, brake and gear request are outputs of the vehicle
  node itself, recorded only in the 10 Hz /vehicle/state: step k takes the
  sample at the end of its slot (stamp 100 * ceil(k / 100) ms), which is
  exact for steps 100n and for changes at slot boundaries (the lever), and
  up to 99 ms early for a change inside a slot (a gear request);
- cooling (10 Hz): step m (stamped m * 100 ms) uses the mean retarder power
  (energy_J at m minus energy_J at m-1, over 0.1 s), the /vehicle/state of
  m * 100 ms and the /harness/inputs ambient of (m-1) * 100 ms.

In general an input at a step is the latest message stamped at or before the
time that step needs (hold); before a topic's first message the retarder's and
the controller's outputs are 0 (their initial outputs), other topics hold their
first message. Recorded outputs stamped at the origin (the initial outputs,
before any step) are not compared.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from .validate_compute import (
    REPLAYS,
    compare,
)
from .validate_io import (
    check_model,
    load_params,
    parse_sets,
    read_bag,
)
from .validate_plot import plot
from .validate_spec import (
    MODELS,
    SPECS,
    ValidationError,
)

# --------------------------------------------------------------------------
# the whole validation
# --------------------------------------------------------------------------

def validate(bag_path: str | Path, model: str, out_dir: str | Path | None = None, sets: dict | None = None,
             config: str | Path | None = None, scenario: str | None = None, plots: bool = True) -> dict:
    """Replay `model` open loop from the bag's inputs and compare; returns the validation.json content.

    Raises ValidationError / BagError / ParameterError (a ValueError) with a message for the user.
    """
    t_wall = time.perf_counter()
    check_model(model)
    rp = load_params(model, config, sets, scenario)
    series, info = read_bag(bag_path, model)
    notes: dict = {}
    t_end, out = REPLAYS[model](series, rp, notes)
    compared = compare(series, model, t_end, out)
    spec = SPECS[model]
    result = {
        "bag": str(bag_path), "model": model, "primary": spec.primary,
        "config": str(config) if config else None, "scenario": scenario,
        "parameters_changed": rp.changed, "scenario_overrides": rp.scenario_overrides,
        **({"air_pressure_bar": rp.air_pressure_bar} if model == "retarder" else {}),
        **info, "model_step_s": spec.dt_ns * 1e-9, "steps": int(t_end.size), "replayed_until_s": float(t_end[-1] * 1e-9),
        "inputs": {n: f"{s.topic}: {s.column}" for n, s in spec.inputs.items()},
        **notes,
        "signals": {c.name: c.figures() for c in compared},
        "not_compared": [n for n in spec.outputs if n not in {c.name for c in compared}],
        "error_sign": "replayed - recorded",
    }
    files = []
    if out_dir is not None:
        out_dir = Path(out_dir)
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            if plots and compared:
                changed = ", ".join(f"{n}={c['to']:g}" for n, c in rp.changed.items())
                files = plot(compared, model, out_dir, f"{model} model open loop on {Path(bag_path).name}"
                             + (f" ({changed})" if changed else " (recorded parameters)"))
            result["files"] = [str(p) for p in files] + [str(out_dir / "validation.json")]
            result["wall_s"] = time.perf_counter() - t_wall
            (out_dir / "validation.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
        except OSError as err:
            raise ValidationError(f"cannot write to {out_dir}: {err.strerror or err}") from None
    result.setdefault("wall_s", time.perf_counter() - t_wall)
    return result


def format_result(res: dict) -> str:
    head = (f"{res['model']} model open loop on {res['bag']}: {res['steps']} steps of {res['model_step_s']:g} s "
            f"({res['time_base']})")
    lines = [head]
    for n, c in res["parameters_changed"].items():
        lines.append(f"  --set {n}: {c['from']:g} -> {c['to']:g} [{c['unit']}]")
    for n, f in res.get("inputs_filled", {}).items():
        lines.append(f"  note: {n} missing before {f['until_s']:.3f} s ({f['steps']} steps): {f['filled_with']}")
    for t, f in res.get("topics", {}).items():
        if f["gaps"]:
            lines.append(f"  note: {t} lacks {f['gaps']} messages between its first and last (held over)")
    lines.append(f"  {'signal':24s} {'unit':>7s} {'rate':>8s} {'RMS error':>11s} {'max error':>11s} {'at [s]':>8s}"
                 f" {'recorded RMS':>12s}")
    for n, f in res["signals"].items():
        lines.append(f"  {n:24s} {f['unit']:>7s} {f['rate_hz']:>6g}Hz {f['rms_error']:11.4g} {f['max_abs_error']:11.4g}"
                     f" {f['t_max_abs_error_s']:8.3f} {f['recorded_rms']:12.4g}")
    for p in res.get("files", []):
        lines.append(f"  wrote {p}")
    return "\n".join(lines)


def cmd_validate(args) -> int:
    """`intarder validate`: 0 on success; BagError, ValidationError, ... are one line and exit 2 (intarder.cli)."""
    import sys

    from ..exit_codes import ExitCode

    try:
        res = validate(args.bag, args.model, args.out, sets=parse_sets(args.set), config=args.config,
                       scenario=args.scenario, plots=not args.no_plots)
    except FileNotFoundError as err:
        print(f"intarder: error: {err}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    print(format_result(res))
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "validate", help="replay one model open loop from a bag's recorded inputs; RMS/max error, plots",
        description="Feed a recorded run's inputs to one model (open loop) and compare its outputs with the "
                    "recorded ones: validation.json (RMS and max error per signal) and validation.png. "
                    "See doc/bags.md.")
    p.add_argument("bag", help="bag folder (or a lone .mcap file) of a node-graph run")
    p.add_argument("--model", required=True, choices=MODELS, help="the model to replay")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (validation.json, validation.png)")
    p.add_argument("--set", nargs="+", action="extend", metavar="NAME=VALUE",
                   help="change model parameters for the replay (range-checked), e.g. shape_factor=0.0192; "
                        "retarder also air_pressure_bar")
    p.add_argument("--config", metavar="DIR", help="folder with alternative <node>.param.yaml files")
    p.add_argument("--scenario", metavar="NAME", help="the run's scenario: its vehicle mass for --model vehicle")
    p.add_argument("--no-plots", action="store_true", help="only validation.json")
    p.set_defaults(func=cmd_validate)
