"""Every FMU we build loads and steps in a master that is not a Python process: a small C program,
built here with the system compiler, that dlopens the FMU's binary and calls the FMI 2.0 functions,
with nothing preloaded (no LD_PRELOAD of libpython: the FMU's loader loads it).

The Python the FMU starts there is the system's libpython, which sees its own site-packages only:
the one setting a user needs (doc/fmi.md) is PYTHONPATH naming a site-packages with numpy and numba.
The test proves that it works (the C master's outputs equal fmpy's, to the last digit), and that
without it the FMU says what it misses.
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from intarder_ros.fmi.importer import Fmu, extracted
from intarder_ros.fmi.info import read
from intarder_ros.fmi.plants import PLANTS

MASTER_C = r"""
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
typedef void* C;
typedef struct { void (*logger)(void*, const char*, int, const char*, const char*, ...);
                 void* (*alloc)(size_t, size_t); void (*release)(void*); void (*done)(void*, int); void* env; } Callbacks;
static void logger(void* env, const char* name, int status, const char* category, const char* fmt, ...) {
    va_list ap; va_start(ap, fmt); printf("LOG %d ", status); vprintf(fmt, ap); printf("\n"); va_end(ap);
}
#define FN(name, ...) typedef int (*t_##name)(__VA_ARGS__); \
    t_##name name = (t_##name)dlsym(lib, #name); if (!name) { printf("MISSING %s\n", #name); return 2; }
/* one FMU: binary resources-uri guid step n vr_in value vr_out... : set one input, step n times, print outputs */
static int run(int argc, char** argv) {
    void* lib = dlopen(argv[0], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("DLOPEN %s\n", dlerror()); return 2; }
    typedef C (*t_inst)(const char*, int, const char*, const char*, const Callbacks*, int, int);
    t_inst instantiate = (t_inst)dlsym(lib, "fmi2Instantiate");
    typedef void (*t_free)(C);
    t_free free_instance = (t_free)dlsym(lib, "fmi2FreeInstance");
    FN(fmi2SetupExperiment, C, int, double, double, int, double)
    FN(fmi2EnterInitializationMode, C)
    FN(fmi2ExitInitializationMode, C)
    FN(fmi2DoStep, C, double, double, int)
    FN(fmi2GetReal, C, const unsigned*, size_t, double*)
    FN(fmi2SetReal, C, const unsigned*, size_t, const double*)
    FN(fmi2Terminate, C)
    Callbacks cb = {logger, calloc, free, NULL, NULL};
    C c = instantiate("c_master", 1, argv[2], argv[1], &cb, 0, 0);
    if (!c) { printf("INSTANTIATE failed\n"); return 3; }
    double h = atof(argv[3]), t = 0.0;
    int n = atoi(argv[4]), status = 0;
    unsigned in = (unsigned)atoi(argv[5]);
    double value = atof(argv[6]);
    status |= fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) | fmi2EnterInitializationMode(c) | fmi2ExitInitializationMode(c);
    status |= fmi2SetReal(c, &in, 1, &value);
    for (int k = 0; k < n && status == 0; k++) { status = fmi2DoStep(c, t, h, 1); t = (k + 1) * h; }
    printf("STEPPED %d\n", status);
    for (int a = 7; a < argc; a++) {
        unsigned vr = (unsigned)atoi(argv[a]);
        double y = 0.0;
        fmi2GetReal(c, &vr, 1, &y);
        printf("OUT %u %.17g\n", vr, y);
    }
    printf("HALF_STEP %d\n", fmi2DoStep(c, t, h * 0.5, 1));
    fmi2Terminate(c);
    free_instance(c);
    return 0;
}

/* the FMUs one after the other (one process, one Python), their arguments separated by "--" */
int main(int argc, char** argv) {
    int first = 1, code = 0;
    for (int a = 1; a <= argc; a++) {
        if (a == argc || strcmp(argv[a], "--") == 0) {
            printf("FMU %s\n", argv[first]);
            code |= run(a - first, argv + first);
            first = a + 1;
        }
    }
    return code;
}
"""
STEPS = 20


@pytest.fixture(scope="module")
def master(tmp_path_factory) -> Path:
    cc = shutil.which("gcc") or shutil.which("cc")
    assert cc, "the C master needs the system C compiler"
    folder = tmp_path_factory.mktemp("c_master")
    (folder / "master.c").write_text(MASTER_C)
    subprocess.run([cc, "-O1", "-o", str(folder / "master"), str(folder / "master.c"), "-ldl"], check=True)
    return folder / "master"


def _site_packages() -> str:
    """The site-packages folders of this Python's numpy and numba: what the FMU's Python must find."""
    import numba
    import numpy

    return os.pathsep.join(sorted({str(Path(m.__file__).parents[1]) for m in (numpy, numba)}))


def _spec(fmu: Path, model: str) -> tuple:
    """The C master's arguments for one FMU (its first input set to the middle of its range), and what it sets."""
    md = read(fmu)
    var = {v.name: v for v in md.modelVariables}
    first = var[PLANTS[model].INPUTS[0]]
    value = (float(first.min) + float(first.max)) / 2.0
    outs = [var[n].valueReference for n in PLANTS[model].OUTPUTS[:6]]
    folder = extracted(fmu)
    args = [str(folder / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"), (folder / "resources").as_uri(),
            md.guid, repr(PLANTS[model].STEP_S), str(STEPS), str(first.valueReference), repr(value), *map(str, outs)]
    return args, (first.name, value, outs)


def _run(master: Path, specs: list, pythonpath: str | None) -> dict:
    """The C master on the FMUs of `specs` in one process; its output lines per FMU binary."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LD_PRELOAD", "PYTHONHOME", "LD_LIBRARY_PATH")}
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath
    cmd = [str(master)]
    for args in specs:
        cmd += [*args, "--"]
    res = subprocess.run(cmd[:-1], env=env, capture_output=True, text=True, timeout=300)
    out, current = {}, None
    for ln in res.stdout.splitlines():
        if ln.startswith("FMU "):
            current = out.setdefault(ln[4:], [])
        elif current is not None:
            current.append(ln)
    return out


def _fmpy_outputs(fmu: Path, model: str, name: str, value: float, outs: list) -> list:
    f = Fmu(fmu, "fmpy_side")
    try:
        f.initialize({})
        f.set_real(f.refs([name]), [value])
        for k in range(STEPS):
            f.step(k * PLANTS[model].STEP_S, PLANTS[model].STEP_S)
        by_vr = {v.valueReference: v.name for v in f.md.modelVariables}
        return list(f.get_real(f.refs([by_vr[vr] for vr in outs])))
    finally:
        f.close()


def test_every_fmu_loads_and_steps_in_a_c_master_with_nothing_preloaded(fmus, master):
    specs = {model: _spec(fmu, model) for model, fmu in fmus.items()}
    out = _run(master, [args for args, _ in specs.values()], _site_packages())
    for model, (args, (name, value, outs)) in specs.items():
        lines = out[args[0]]
        assert "STEPPED 0" in lines, (model, lines)
        got = [float(ln.split()[2]) for ln in lines if ln.startswith("OUT ")]
        assert got == _fmpy_outputs(fmus[model], model, name, value, outs), model
        assert "HALF_STEP 3" in lines, (model, lines)  # fmi2Error ...
        assert any(ln.startswith("LOG 3 ") and "whole multiple of the model step" in ln for ln in lines)  # ... logged


def test_without_pythonpath_the_fmu_names_what_its_python_misses(fmus, master):
    args, _ = _spec(fmus["cooling"], "cooling")
    lines = _run(master, [args], None)[args[0]]
    if "STEPPED 0" in lines:  # the system's own Python has numpy and numba: no setting needed
        return
    assert "INSTANTIATE failed" in lines
    assert any(ln.startswith("LOG 4 ") for ln in lines) and any("No module named" in ln for ln in lines), lines
