"""`intarder fmu build MODEL --out FILE.fmu`, `intarder fmu list`, `intarder fmu info FILE.fmu` (doc/fmi.md).

A bad MODEL, FILE or a missing compiler is an FmuError: one line, exit 2 (cli.INPUT_ERRORS).
"""
from __future__ import annotations

from pathlib import Path

from ..exit_codes import ExitCode


def cmd_build(args) -> int:
    from .build import build
    from .variables import model_identifier

    out = build(args.model, Path(args.out))
    print(f"wrote {out} ({model_identifier(args.model)}, FMI 2.0 co-simulation)")
    return ExitCode.OK


def cmd_list(args) -> int:
    from .plants import PLANTS
    from .variables import MODEL_DESCRIPTIONS

    for name, plant in PLANTS.items():
        print(f"{name:9} step {plant.STEP_S:g} s, {len(plant.INPUTS)} inputs, {len(plant.OUTPUTS)} outputs: "
              f"{MODEL_DESCRIPTIONS[name]}")
    return ExitCode.OK


def cmd_info(args) -> int:
    from .info import summary_text

    print(summary_text(args.fmu))
    return ExitCode.OK


def register(sub) -> None:
    p = sub.add_parser("fmu", help="our models as FMI 2.0 co-simulation FMUs: build, list, info (doc/fmi.md)")
    fmu = p.add_subparsers(dest="fmu_command", required=True, metavar="WHAT")
    b = fmu.add_parser("build", help="build one model as an FMU (needs pythonfmu and a C compiler)")
    b.add_argument("model", metavar="MODEL", help="retarder, cooling, vehicle, est42 or truck (`intarder fmu list`)")
    b.add_argument("--out", required=True, metavar="FILE.fmu", help="the FMU file to write")
    b.set_defaults(func=cmd_build)
    ls = fmu.add_parser("list", help="the models `fmu build` builds")
    ls.set_defaults(func=cmd_list)
    i = fmu.add_parser("info", help="any FMU's variables with causality, units, start and range")
    i.add_argument("fmu", metavar="FILE.fmu")
    i.set_defaults(func=cmd_info)
