"""CAN at the edge: J1939 codec, bus roles and log writer (python-can, cantools; no rclpy).

Public API
----------
- :class:`PlantSide`, :class:`EcuSide` (roles.py): the two bus roles;
  :func:`make_role` picks one by name ("plant" / "ecu").
- :class:`RetarderCommand`, :class:`VehicleInputs`, :class:`Status`,
  :class:`Level`: what the roles return.
- :class:`Codec` / :func:`load_codec` (dbc.py): the DBC, encode/decode by PGN.
- :func:`load_role_config`, :class:`RoleConfig`, :class:`ConfigError` (config.py).
- :func:`open_bus`, :func:`parse_can_spec`, `check_spec`, `probe_bus` (bus.py): `--can socketcan:can0`, checked and
  probed before a run starts (`intarder ecu`, `intarder graph --can`).
- :class:`CanLogRecorder`, :class:`CanLogWriter` (log.py): `--can-log FILE`.
- :mod:`intarder_ros.can.j1939`: IDs, TSC1 counter/checksum, NAME.

May import: the base modules only (units, paths, exit_codes, benchjson); never rclpy.
"""
from .bus import open_bus, parse_can_spec
from .config import ConfigError, RoleConfig, load_role_config
from .dbc import Codec, CodecError
from .dbc import load as load_codec
from .log import CanLogRecorder, CanLogWriter
from .roles import EcuSide, PlantSide, RetarderCommand, VehicleInputs, make_role
from .status import Level, Status

__all__ = [
    "CanLogRecorder", "CanLogWriter", "Codec", "CodecError", "ConfigError", "EcuSide", "Level",
    "PlantSide", "RetarderCommand", "RoleConfig", "Status", "VehicleInputs", "load_codec",
    "load_role_config", "make_role", "open_bus", "parse_can_spec",
]
