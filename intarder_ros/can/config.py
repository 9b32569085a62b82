"""Gateway configuration: `config/can_gateway.yaml` as checked dataclasses.

:func:`load_role_config` reads one role ("plant" or "ecu");
:meth:`RoleConfig.validate` checks it against the DBC and raises
:class:`ConfigError` for anything a role must not do (see the YAML header).
"""
from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .j1939 import ADDRESS_NULL, Name

CONFIG_NAME = "can_gateway.yaml"
ROLES = ("plant", "ecu")
# [s] valid ignition_off_s (besides 0): longer than the ECU's power-down grace (can/ignition.py) plus a few of the
# host's 100 ms HILIO frames, at most a minute
IGNITION_OFF_RANGE_S = (0.5, 60.0)


class ConfigError(ValueError):
    """The gateway configuration asks for something not allowed or not in the DBC."""


@dataclass(frozen=True)
class Node:
    """A J1939 node (controller application) a role claims."""

    name: str  # DBC node name, e.g. "Engine"
    address: int  # source address 0..253
    j1939_name: Name


@dataclass(frozen=True)
class TxEntry:
    message: str
    sender: str
    period_ms: int | None = None  # None: the DBC's GenMsgCycleTime


@dataclass(frozen=True)
class RxEntry:
    message: str
    sender: str | None  # DBC node name; None: accept any source address
    address: int | None = None  # sender's SA; None: the DBC node's NmStationAddress
    watch: bool = True  # silence longer than the timeout is a fault
    period_ms: int | None = None  # sender's period if slower than the DBC's
    not_available: str = "hold"  # what a held signal does while the sender says "not available": hold | safe
    not_available_s: float | None = None  # [s] safe: after this long without a valid value; None: the timeout
    safe_values: dict = field(default_factory=dict)  # safe: signal -> value [DBC unit]; unlisted: not available


@dataclass
class RoleConfig:
    role: str
    nodes: dict[str, Node]
    tx: list[TxEntry]
    rx: list[RxEntry]
    on_request: list[TxEntry] = field(default_factory=list)
    requester: str | None = None
    rc: dict[str, float] = field(default_factory=dict)
    timeout_s: float = 0.3
    startup_grace_s: float = 2.0
    warn_hold_s: float = 5.0
    warn_on_unknown_id: bool = True
    raw_passthrough: bool = False
    answers_per_s: float = 20.0  # [1/s] the most one-off answers (NACK, address claim, RC) the role sends
    # [s] plant role: terminal 15 off this long at the start, then on (HILIO IgnitionTerminal15); 0: never switched
    ignition_off_s: float = 0.0

    def node_by_address(self) -> dict[int, Node]:
        return {n.address: n for n in self.nodes.values()}

    def validate(self, codec) -> None:
        """Raise ConfigError unless every entry is allowed by the DBC and the rules."""
        where = f"can_gateway role {self.role!r}"
        if self.role not in ROLES:
            raise ConfigError(f"{where}: role must be one of {ROLES}")
        if not self.nodes:
            raise ConfigError(f"{where}: no nodes to claim")
        addresses = [n.address for n in self.nodes.values()]
        if len(set(addresses)) != len(addresses):
            raise ConfigError(f"{where}: two nodes share an address: {addresses}")
        for n in self.nodes.values():
            if not 0 <= n.address < ADDRESS_NULL:
                raise ConfigError(f"{where}: node {n.name} address {n.address} outside 0..253")
        if not 0.01 <= self.timeout_s <= 10.0:
            raise ConfigError(f"{where}: timeout_s {self.timeout_s} outside 0.01..10 s")
        seen = set()
        for e, periodic in [(e, True) for e in self.tx] + [(e, False) for e in self.on_request]:
            try:
                msg = codec.message(e.message)
            except KeyError as exc:
                raise ConfigError(f"{where}: tx {exc.args[0]}") from None
            if (e.message, e.sender) in seen:
                raise ConfigError(f"{where}: {e.message} from {e.sender} listed twice")
            seen.add((e.message, e.sender))
            if e.sender not in self.nodes:
                raise ConfigError(f"{where}: {e.message} sender {e.sender!r} is not a node of this role "
                                  f"({sorted(self.nodes)})")
            if e.sender not in msg.senders:
                raise ConfigError(f"{where}: the DBC does not let {e.sender} send {e.message} "
                                  f"(senders: {msg.senders})")
            dbc_ms = msg.cycle_time
            if not periodic:
                if dbc_ms:
                    raise ConfigError(f"{where}: {e.message} is cyclic in the DBC, not on request")
                continue
            if not dbc_ms:
                raise ConfigError(f"{where}: {e.message} has no cycle time in the DBC: "
                                  "list it under on_request")
            if e.period_ms is not None and not dbc_ms <= e.period_ms <= 60000:
                raise ConfigError(f"{where}: {e.message} period {e.period_ms} ms faster than the "
                                  f"DBC's {dbc_ms} ms (or above 60 s)")
        self._validate_rx(where, codec)
        if not 0.1 <= self.answers_per_s <= 1000.0:
            raise ConfigError(f"{where}: answers_per_s {self.answers_per_s} outside 0.1..1000 per second")
        _check_ignition(where, self)
        if self.requester is not None and self.requester not in self.nodes:
            raise ConfigError(f"{where}: requester {self.requester!r} is not a node of this role")
        if self.rc:
            try:
                codec.encode("RC", self.rc)
            except Exception as exc:
                raise ConfigError(f"{where}: rc: {exc}") from None


    def _validate_rx(self, where: str, codec) -> None:
        rx_seen = set()
        for e in self.rx:
            try:
                codec.message(e.message)
            except KeyError as exc:
                raise ConfigError(f"{where}: rx {exc.args[0]}") from None
            if e.message in rx_seen:
                raise ConfigError(f"{where}: rx {e.message} listed twice")
            rx_seen.add(e.message)
            if e.sender is not None and e.sender in self.nodes:
                raise ConfigError(f"{where}: rx {e.message} from our own node {e.sender}")
            _check_not_available(where, e, codec)


def _check_ignition(where: str, cfg: RoleConfig) -> None:
    """ConfigError unless ignition_off_s is 0 (never switched) or IGNITION_OFF_RANGE_S, on the plant role."""
    lo, hi = IGNITION_OFF_RANGE_S
    if cfg.ignition_off_s and cfg.role != "plant":
        raise ConfigError(f"{where}: ignition_off_s is the plant's (the HIL host switches terminal 15)")
    if cfg.ignition_off_s != 0.0 and not lo <= cfg.ignition_off_s <= hi:
        raise ConfigError(f"{where}: ignition_off_s {cfg.ignition_off_s} outside {lo:g}..{hi:g} s (or 0: never switched)")


def _check_not_available(where: str, e: RxEntry, codec) -> None:
    """ConfigError unless an rx entry's not-available handling is one the role can apply."""
    from .dbc import CodecError
    from .rx import POLICIES

    if e.not_available not in POLICIES:
        raise ConfigError(f"{where}: rx {e.message} not_available {e.not_available!r}: use one of {POLICIES}")
    if e.not_available_s is not None and not 0.01 <= e.not_available_s <= 60.0:
        raise ConfigError(f"{where}: rx {e.message} not_available_s {e.not_available_s} outside 0.01..60 s")
    if e.safe_values and e.not_available != "safe":
        raise ConfigError(f"{where}: rx {e.message} safe_values need not_available: safe")
    for signal, value in e.safe_values.items():
        try:
            codec.check(e.message, signal, value)
        except (KeyError, CodecError) as exc:
            raise ConfigError(f"{where}: rx {e.message} safe_values {signal}: {exc}") from None


def _rx_entry(e: Mapping) -> RxEntry:
    na_s = e.get("not_available_s")
    return RxEntry(e["message"], e.get("sender"), e.get("address"), bool(e.get("watch", True)), e.get("period_ms"),
                   not_available=str(e.get("not_available", "hold")),
                   not_available_s=None if na_s is None else float(na_s),
                   safe_values=dict(e.get("safe_values") or {}))


def default_config_path() -> Path:
    from ..paths import config_dir

    return config_dir() / CONFIG_NAME


def load_config_file(path: str | Path | None = None) -> dict:
    """The raw YAML mapping of the gateway configuration."""
    p = Path(path) if path is not None else default_config_path()
    with open(p, encoding="utf-8") as f:
        data = yaml.safe_load(f)
    if not isinstance(data, Mapping) or "roles" not in data:
        raise ConfigError(f"{p}: expected a mapping with a 'roles' section")
    return data


def load_role_config(role: str, source: str | Path | Mapping | None = None,
                     **overrides: Any) -> RoleConfig:
    """Build the RoleConfig of `role` from a YAML path, a parsed mapping or the default file.

    `overrides` replace top-level keys (timeout_s, raw_passthrough, ...).
    """
    data = copy.deepcopy(dict(source)) if isinstance(source, Mapping) else load_config_file(source)
    data.update(overrides)
    roles = data.get("roles") or {}
    if role not in roles:
        raise ConfigError(f"can_gateway: no role {role!r} (have {sorted(roles)})")
    r = roles[role]
    try:
        nodes = {}
        for name, spec in (r.get("nodes") or {}).items():
            spec = dict(spec)
            address = int(spec.pop("address"))
            nodes[name] = Node(name, address, Name(**spec))
        tx = [TxEntry(e["message"], e["sender"], e.get("period_ms")) for e in r.get("tx") or []]
        on_request = [TxEntry(e["message"], e["sender"]) for e in r.get("on_request") or []]
        rx = [_rx_entry(e) for e in r.get("rx") or []]
        cfg = RoleConfig(
            role=role, nodes=nodes, tx=tx, rx=rx, on_request=on_request,
            requester=r.get("requester"), rc=dict(r.get("rc") or {}),
            timeout_s=float(data.get("timeout_s", 0.3)),
            startup_grace_s=float(data.get("startup_grace_s", 2.0)),
            warn_hold_s=float(data.get("warn_hold_s", 5.0)),
            warn_on_unknown_id=bool(data.get("warn_on_unknown_id", True)),
            raw_passthrough=bool(data.get("raw_passthrough", False)),
            answers_per_s=float(data.get("answers_per_s", 20.0)),
            ignition_off_s=float(r.get("ignition_off_s", 0.0)),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"can_gateway role {role!r}: malformed entry: {exc!r}") from None
    return cfg
