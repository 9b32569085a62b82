"""`intarder fmu build MODEL --out FILE.fmu`: one of our models as an FMI 2.0 co-simulation FMU.

What goes into the FMU (doc/fmi.md, "What is inside"):
- modelDescription.xml (description.py) of the variable table (variables.py);
- resources/<module>.py, the entry module pythonfmu's library loads (slavemodule.txt names it), and
  resources/intarder_fmu_<hash>/: the package's models/, units.py, fmi/plants.py and fmi/slave.py, and
  pythonfmu's Fmi2Slave (MIT licence, its LICENSE beside it), under a name of their own: the FMU runs
  these copies, never an installed intarder_ros, and two FMUs built from other sources can share a
  Python process; resources/variables.json, the table again, for slave.py;
- binaries/linux64/<modelIdentifier>.so, the loader (loader.c, compiled here with the system C
  compiler) and binaries/linux64/libpythonfmu-export.so, pythonfmu's library.

Reproducible: the same source, parameter files, pythonfmu and compiler give the same bytes (entries
in a fixed order, fixed dates and modes; no date in the description; the GUID is a hash of the
content). Linux x86-64 only (binaries/linux64).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path

from .. import __version__
from .description import model_description
from .errors import FmuError
from .plants import PLANTS
from .variables import MODEL_DESCRIPTIONS, model_identifier, table

PKG = Path(__file__).resolve().parents[1]
#: the package's files an FMU carries (paths under intarder_ros/)
BUNDLED = ("units.py", "models/__init__.py", "models/blending.py", "models/cooling.py", "models/driver.py",
           "models/ecu.py", "models/engine_brake.py", "models/jit.py", "models/params.py", "models/retarder.py",
           "models/vehicle.py", "fmi/__init__.py", "fmi/plants.py", "fmi/slave.py")
#: pythonfmu's files its Fmi2Slave needs
PYTHONFMU_FILES = ("fmi2slave.py", "enums.py", "logmsg.py", "variables.py", "default_experiment.py", "_version.py")
EXPORT_LIB = "libpythonfmu-export.so"
# pythonfmu's library (0.7.0, findClass) releases the entry module's globals once more than it holds them
# each time it instantiates the FMU (a Py_DECREF of PyModule_GetDict's borrowed reference): a second
# instance in one process found the module emptied. It runs the entry module's code again each time, so
# this line, run each time, holds one reference more and the module stays whole.
HOLD_GLOBALS = ("# pythonfmu's library drops one reference to these globals per instance: hold one more each time\n"
                'globals().setdefault("_held_by_each_instance", []).append(globals())\n')
ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the earliest date a zip entry can carry: fixed, for reproducible bytes
CFLAGS = ("-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-Wno-unused-parameter")


def pylib() -> str:
    """The soname of the libpython the FMU's loader loads in a process without a Python (this Python's)."""
    return f"libpython{sys.version_info.major}.{sys.version_info.minor}.so.1.0"


def _pythonfmu() -> Path:
    try:
        import pythonfmu
    except ImportError:
        raise FmuError("pythonfmu is not installed: pip install 'intarder_ros[fmi]' (or pythonfmu fmpy)") from None
    return Path(pythonfmu.__file__).parent


def _sources() -> dict[str, bytes]:
    """The Python files an FMU carries, by path under the bundled package (before its name is known)."""
    pf = _pythonfmu()
    files = {rel: (PKG / rel).read_bytes() for rel in BUNDLED}
    files.update({f"_pythonfmu/{f}": (pf / f).read_bytes() for f in PYTHONFMU_FILES})
    lic = sorted(pf.parent.glob("pythonfmu-*.dist-info/licenses/LICENSE")) or sorted(pf.parent.glob("pythonfmu-*.dist-info/LICENSE"))
    files["_pythonfmu/LICENSE"] = lic[0].read_bytes() if lic else b"pythonfmu: MIT License, NTNU and Safran SA\n"
    files["_pythonfmu/__init__.py"] = b'"""pythonfmu\'s Fmi2Slave (MIT License: LICENSE beside this file), as this FMU carries it."""\n'
    files["__init__.py"] = (f'"""intarder_ros {__version__}: the models this FMU runs (doc/fmi.md)."""\n'
                            f'__version__ = "{__version__}"\n').encode()
    return files


def _digest(parts) -> str:
    h = hashlib.sha256()
    for name, data in parts:
        h.update(name.encode() + b"\0" + len(data).to_bytes(8, "little") + data)
    return h.hexdigest()


def compile_loader(cc: str | None = None) -> bytes:
    """The FMU's binary, compiled from loader.c (FmuError without a C compiler)."""
    cc = cc or os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise FmuError(f"no C compiler {cc!r} on PATH: `intarder fmu build` compiles the FMU's loader (loader.c); "
                       "install gcc, or set CC")
    with tempfile.TemporaryDirectory(prefix="intarder_fmu_") as tmp:
        src, out = Path(tmp) / "loader.c", Path(tmp) / "loader.so"
        shutil.copyfile(PKG / "fmi" / "loader.c", src)
        cmd = [cc, *CFLAGS, f'-DPYLIB="{pylib()}"', "-o", str(out), str(src), "-ldl", "-lpthread"]
        res = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
        if res.returncode != 0:
            raise FmuError(f"loader.c: {cc} failed: {' '.join(res.stderr.split())[:400]}")
        return out.read_bytes()


def fmu_files(model: str, params=None, cc: str | None = None) -> dict[str, bytes]:
    """Every entry of the FMU of `model`, by its path in the zip."""
    if model not in PLANTS:
        raise FmuError(f"MODEL {model!r}: unknown; valid: {', '.join(PLANTS)}")
    identifier = model_identifier(model)
    sources = _sources()
    src_hash = _digest(sorted(sources.items()))[:12]
    pkg, module = f"intarder_fmu_{src_hash}", f"{identifier}_{src_hash}"
    variables = table(model, params)
    spec = json.dumps({"model": model, "variables": variables}, indent=1, sort_keys=True).encode() + b"\n"
    stub = (f'"""The entry module of the FMU {identifier} (pythonfmu loads the Fmi2Slave class named here)."""\n'
            f"from {pkg}.fmi.slave import IntarderFmu as {''.join(w.title() for w in identifier.split('_'))}  # noqa: F401\n"
            + HOLD_GLOBALS)
    files = {f"resources/{pkg}/{rel}": data for rel, data in sources.items()}
    files[f"resources/{module}.py"] = stub.encode()
    files["resources/slavemodule.txt"] = module.encode()
    files["resources/variables.json"] = spec
    files[f"binaries/linux64/{identifier}.so"] = compile_loader(cc)
    files[f"binaries/linux64/{EXPORT_LIB}"] = (_pythonfmu() / "resources" / "binaries" / "linux64" / EXPORT_LIB).read_bytes()
    content = _digest(sorted(files.items()))
    guid = "{" + str(uuid.UUID(content[:32])) + "}"
    from pythonfmu import __version__ as pythonfmu_version

    files["modelDescription.xml"] = model_description(
        variables, identifier=identifier, guid=guid, description=MODEL_DESCRIPTIONS[model],
        version=f"{__version__}+{content[:8]}", tool=f"intarder_ros {__version__} (pythonfmu {pythonfmu_version})",
        step_s=PLANTS[model].STEP_S).encode()
    return files


def write_zip(files: dict[str, bytes], out: Path) -> None:
    """The FMU file: entries sorted, fixed dates and modes (the same bytes for the same files)."""
    tmp = out.with_name(out.name + ".part")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3  # unix: the mode below is read
            info.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
            z.writestr(info, files[name])
    os.replace(tmp, out)


def build(model: str, out: Path, params=None, cc: str | None = None) -> Path:
    """Build the FMU of `model` into `out` (a .fmu file); returns its path."""
    out = Path(out)
    if out.suffix != ".fmu":
        raise FmuError(f"--out {out}: an FMU file ends in .fmu")
    if out.is_dir():
        raise FmuError(f"--out {out}: is a folder; give a file name ending in .fmu")
    if not out.parent.is_dir():
        raise FmuError(f"--out {out}: the folder {out.parent} does not exist")
    write_zip(fmu_files(model, params, cc), out)
    return out
