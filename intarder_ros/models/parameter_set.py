"""The full default parameter set, read from the nodes' parameter files.

`config/<node>.param.yaml` is the single home of every model parameter value;
this module reads the `model:` (and `driver:`) sections of those files, so
`intarder sim` and the nodes use the same numbers.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..paths import config_dir
from .blending import BlendingParams
from .cooling import CoolingParams
from .driver import DriverParams
from .ecu import EcuParams
from .engine_brake import EngineBrakeParams
from .params import ParameterError, from_mapping, read_param_file, vector
from .retarder import RetarderParams
from .vehicle import VehicleParams

# (node file, section, dataclass)
SECTIONS = {
    "retarder": ("retarder_plant", "model", RetarderParams),
    "cooling": ("cooling_system", "model", CoolingParams),
    "vehicle": ("vehicle_dynamics", "model", VehicleParams),
    "driver": ("vehicle_dynamics", "driver", DriverParams),
    "ecu": ("bremsomatic_controller", "model", EcuParams),
    "engine_brake": ("vehicle_dynamics", "engine_brake", EngineBrakeParams),
    "blending": ("bremsomatic_controller", "blending", BlendingParams),
}


@dataclass(frozen=True)
class ModelSet:
    retarder: RetarderParams
    cooling: CoolingParams
    vehicle: VehicleParams
    driver: DriverParams
    ecu: EcuParams
    engine_brake: EngineBrakeParams
    blending: BlendingParams
    air_pressure_bar: float

    def vectors(self) -> dict[str, np.ndarray]:
        return {k: vector(getattr(self, k)) for k in SECTIONS}


def node_params(node: str, folder: Path | None = None) -> dict:
    """The ros__parameters mapping of config/<node>.param.yaml."""
    return read_param_file(Path(folder or config_dir()) / f"{node}.param.yaml")


def section(name: str, folder: Path | None = None):
    """One model's parameter dataclass from its node's file."""
    node, key, cls = SECTIONS[name]
    params = node_params(node, folder)
    if key not in params:
        raise ParameterError(f"{node}.param.yaml: missing section {key!r}")
    return from_mapping(cls, params[key], f"{node}.{key}")


_LOADED: dict = {}  # (folder, the files' stat) -> ModelSet


def load(folder: Path | None = None) -> ModelSet:
    """All model parameters from the parameter files in `folder` (default: package config).

    The result is kept while the files stay as they are (same modification time and size):
    a batch of runs in one process reads and checks them once (a ModelSet is immutable)."""
    base = Path(folder or config_dir())
    key = (str(base.resolve()), tuple(_stat(base / f"{node}.param.yaml") for node in _NODES))
    if key not in _LOADED:
        parts = {name: section(name, folder) for name in SECTIONS}
        air = node_params("retarder_plant", folder).get("air_pressure_bar", 8.0)
        if not isinstance(air, (int, float)) or not 0.0 <= float(air) <= 20.0:
            raise ParameterError(f"retarder_plant.air_pressure_bar = {air!r}: valid 0 .. 20 [bar]")
        _LOADED.clear()
        _LOADED[key] = ModelSet(air_pressure_bar=float(air), **parts)
    return _LOADED[key]


_NODES = sorted({node for node, _, _ in SECTIONS.values()})


def _stat(path: Path) -> tuple:
    try:
        st = path.stat()
    except OSError:
        return (str(path), None)  # reading it raises the error naming the file
    return (str(path), st.st_mtime_ns, st.st_size)
