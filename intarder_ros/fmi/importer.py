"""Stepping any FMI 2.0 co-simulation FMU, ours or a supplier's, through fmpy (the fmu_node's importer).

- The FMU is extracted once into a cache folder named by its content hash (INTARDER_FMU_CACHE, else
  ~/.cache/intarder_ros/fmu/<hash>/) and reused: a Python FMU compiles its code there once (ours: numba's
  cache beside the kernels), not at every start.
- The FMU's log messages are collected, with its debug logging on (pythonfmu's library drops every
  message, its errors too, without it); the last warning or error names what went wrong; a call that returns
  fmi2Error or fmi2Fatal (or fmi2Discard: a step not done) raises FmuCallError with the call, the
  status, the model time and those messages, in one line.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from ctypes import byref, c_double, c_uint
from pathlib import Path

from .errors import FmuError
from .info import read

STATUS = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal", 5: "fmi2Pending"}
KEEP_MESSAGES = 20


class FmuCallError(RuntimeError):
    """An FMU call that returned fmi2Discard, fmi2Error or fmi2Fatal: `status`, and the message in one line."""

    def __init__(self, message: str, status: int):
        super().__init__(message)
        self.status = status


def _fmpy():
    """fmpy's FMI 2.0 module and its logger proxy (FmuError if fmpy is not installed)."""
    try:
        from fmpy import fmi2
        from fmpy.logging import addLoggerProxy
    except ImportError:
        raise FmuError("fmpy is not installed: pip install 'intarder_ros[fmi]' (or fmpy)") from None
    return fmi2, addLoggerProxy


def cache_root() -> Path:
    return Path(os.environ.get("INTARDER_FMU_CACHE") or Path.home() / ".cache" / "intarder_ros" / "fmu")


def extracted(path) -> Path:
    """The FMU's folder in the cache (extracted on first use, atomically)."""
    data = Path(path).read_bytes()
    folder = cache_root() / hashlib.sha256(data).hexdigest()[:20]
    if (folder / "modelDescription.xml").is_file():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    from fmpy import extract

    tmp = Path(tempfile.mkdtemp(prefix=".part-", dir=folder.parent))
    try:
        extract(str(path), str(tmp))
        try:
            os.rename(tmp, folder)
        except OSError:  # another process extracted it first
            pass
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return folder


class Fmu:
    """One instance of an FMI 2.0 co-simulation FMU: instantiate, set starts, initialise, step, read."""

    def __init__(self, path, instance_name: str = "intarder", logging_on: bool = True):
        fmi2, add_logger_proxy = _fmpy()
        self.path = Path(path)
        self.md = read(self.path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variable = {v.name: v for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self.time = 0.0
        self.alive = False
        self.fatal = False  # after fmi2Fatal no call may follow, not even fmi2FreeInstance (FMI 2.0, 2.1.3)
        folder = extracted(self.path)
        self.slave = fmi2.FMU2Slave(guid=self.md.guid, unzipDirectory=str(folder),
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        self._logger = fmi2.fmi2CallbackLoggerTYPE(self._log)  # kept: the FMU calls it as long as it lives
        self._callbacks = fmi2.fmi2CallbackFunctions()
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmi2.calloc)
        self._callbacks.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmi2.free)
        add_logger_proxy(byref(self._callbacks))  # formats the FMU's printf-style messages
        self._call("fmi2Instantiate", lambda: self.slave.instantiate(callbacks=self._callbacks, loggingOn=logging_on))
        self.alive = True

    def _log(self, env, instance, status, category, message) -> None:
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.messages.append((int(status), " ".join(text.split())))
        del self.messages[:-KEEP_MESSAGES]

    def last_error(self) -> str:
        bad = [m for s, m in self.messages if s >= 1]
        return bad[-1] if bad else "(the FMU logged no message)"

    def _call(self, what: str, f):
        from fmpy.fmi1 import FMICallException

        try:
            return f()
        except FMICallException as exc:
            self.fatal = self.fatal or exc.status >= 4
            raise FmuCallError(f"{self.path.name}: {what} returned {STATUS.get(exc.status, exc.status)} at t = "
                               f"{self.time:g} s: {self.last_error()}", exc.status) from None
        except Exception as exc:  # instantiate: "Failed to instantiate model"
            self.fatal = True
            raise FmuCallError(f"{self.path.name}: {what} failed: {self.last_error()} ({exc})", 4) from None

    def refs(self, names) -> tuple:
        """The value references of `names`, as a ctypes array and its length (for set_real / get_real)."""
        missing = [n for n in names if n not in self.vr]
        if missing:
            raise FmuError(f"{self.path}: no variable {missing[0]!r}")
        return (c_uint * len(names))(*[self.vr[n] for n in names]), len(names)

    def set_real(self, refs: tuple, values) -> None:
        arr, n = refs
        self._call("fmi2SetReal", lambda: self.slave.fmi2SetReal(self.slave.component, arr, n, (c_double * n)(*values)))

    def get_real(self, refs: tuple, out=None):
        """The values of `refs` (into `out`, a ctypes double array of their length, if given)."""
        arr, n = refs
        buf = out if out is not None else (c_double * n)()
        self._call("fmi2GetReal", lambda: self.slave.fmi2GetReal(self.slave.component, arr, n, buf))
        return buf

    def initialize(self, start: dict[str, float], t0: float = 0.0) -> None:
        """Setup experiment, the start values (parameters), enter and exit initialisation mode."""
        self.time = t0
        self._call("fmi2SetupExperiment", lambda: self.slave.setupExperiment(startTime=t0))
        if start:
            self.set_real(self.refs(list(start)), list(start.values()))
        self._call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)
        self._call("fmi2ExitInitializationMode", self.slave.exitInitializationMode)

    def step(self, t: float, h: float) -> None:
        """fmi2DoStep from t [s] by h [s] (the caller counts time: no sum of steps drifts)."""
        self.time = t
        self._call("fmi2DoStep", lambda: self.slave.doStep(currentCommunicationPoint=t, communicationStepSize=h))
        self.time = t + h

    def close(self) -> None:
        """fmi2Terminate and fmi2FreeInstance; after fmi2Fatal nothing (pythonfmu's library has freed the
        instance's Python object then: a call would use it)."""
        if not self.alive or self.fatal:
            self.alive = False
            return
        self.alive = False
        try:
            self.slave.terminate()
        except Exception:  # an FMU that failed may refuse to terminate: it is freed all the same
            pass
        try:
            self.slave.freeInstance()
        except Exception:
            pass
