"""The DBC codec: load `config/intarder_j1939.dbc` once, encode and decode by PGN.

J1939 rules applied on top of cantools (with `strict=True` on encode):
- lookup by PGN, not by full CAN ID: the source address (and for PDU1 the
  destination address) is masked, so a frame from another SA still decodes;
- a signal of 8 bits or more that has a `NotAvailable` value in the DBC's
  value table is a J1939 parameter: raw values above the valid maximum
  (0xFA.., 0xFAFF.., ...) are *error indicator* (0xFE..) or *not available*
  (0xFF..), decoded as ``None``; anything in between is reserved and makes
  the frame out of range;
- every other decoded value must lie in the DBC's [minimum, maximum];
- on encode, ``None`` means "not available": the field is sent as all ones.

:meth:`Codec.decode_marked` (what the bus roles use) tells the two apart and also
reads the value tables of the discrete fields (a 2-bit switch's 2 "Error" and 3
"NotAvailable", a torque mode's 15 "NotAvailable"): such a signal comes back as
:data:`NOT_AVAILABLE` or :data:`ERROR`, never as a number (J1939-71: a receiver
treats them as "no information").

Every failure is a :class:`CodecError` with a short `reason` ("unknown_id",
"dlc", "range", "nan", "reserved", "encode") that callers count; nothing else
escapes from :meth:`Codec.decode`.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from functools import lru_cache
from pathlib import Path

import cantools
from cantools.database import Message

from . import j1939

DBC_NAME = "intarder_j1939.dbc"


class CodecError(ValueError):
    """A frame or a value the codec refuses; `reason` is a short counter key."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


class Mark(Enum):
    """What a J1939 signal says instead of a number (decode_marked)."""

    NOT_AVAILABLE = "not available"  # 0xFF.., 2-bit 11, or the value table's NotAvailable
    ERROR = "error"  # 0xFE.. (error indicator), 2-bit 10, or the value table's Error

    def __repr__(self) -> str:
        return self.name


NOT_AVAILABLE = Mark.NOT_AVAILABLE
ERROR = Mark.ERROR
_MARK_NAMES = {"NotAvailable": NOT_AVAILABLE, "Error": ERROR, "ErrorIndicator": ERROR}


@dataclass(frozen=True)
class Decoded:
    """A decoded frame. `values`: signal name -> physical value (DBC unit),
    ``None`` for not available / error indicator, int for status fields."""

    name: str
    pgn: int
    sa: int
    da: int
    values: dict


@dataclass(frozen=True)
class _Sig:
    name: str
    scale: float
    offset: float
    minimum: float
    maximum: float
    length: int
    j1939_param: bool  # error/not-available ranges apply
    all_ones: int
    max_valid_raw: int  # for j1939 params: 0xFA followed by 0xFF bytes
    marks: tuple = ()  # discrete fields: ((raw, Mark), ...) from the value table

    def mark(self, raw: int):
        """Physical value, a Mark (error / not available; discrete fields by their value table), or
        raise CodecError."""
        if self.j1939_param and raw > self.max_valid_raw:
            top = raw >> (self.length - 8)
            if top in (0xFE, 0xFF):
                return NOT_AVAILABLE if top == 0xFF else ERROR
            raise CodecError("reserved", f"{self.name}: reserved raw value {raw:#x}")
        for r, m in self.marks:
            if raw == r:
                return m
        return self._value(raw)

    def classify(self, raw: int):
        """Physical value, None (error / not available of a J1939 parameter; discrete fields keep
        their raw value), or raise CodecError."""
        if self.j1939_param and raw > self.max_valid_raw:
            self.mark(raw)  # raises CodecError for a reserved value
            return None
        return self._value(raw)

    def _value(self, raw: int):
        value = raw * self.scale + self.offset
        tol = abs(self.scale) * 1e-6
        if value < self.minimum - tol or value > self.maximum + tol:
            raise CodecError("range", f"{self.name}={value} outside [{self.minimum}, {self.maximum}]")
        if not self.j1939_param and self.scale == 1 and self.offset == 0:
            return raw
        return value

    def to_raw(self, value) -> int:
        """Raw integer for a physical value (None: all ones = not available)."""
        if value is None:
            return self.all_ones
        v = float(value)
        if not math.isfinite(v):
            raise CodecError("nan", f"{self.name}: non-finite value {value!r}")
        tol = abs(self.scale) * 1e-6
        if v < self.minimum - tol or v > self.maximum + tol:
            raise CodecError("range", f"{self.name}={v} outside [{self.minimum}, {self.maximum}]")
        return int(math.floor((v - self.offset) / self.scale + 0.5))


def default_dbc_path() -> Path:
    """The package's DBC (source checkout, pip install or ament share)."""
    from ..paths import config_dir

    return config_dir() / DBC_NAME


class Codec:
    """Encode and decode the messages of one DBC by J1939 PGN.

    Parameters
    ----------
    path : DBC file; default: the package's `config/intarder_j1939.dbc`.
    """

    def __init__(self, path: str | Path | None = None):
        self.path = Path(path) if path is not None else default_dbc_path()
        self.db = cantools.database.load_file(str(self.path), strict=True)
        self._by_name: dict[str, Message] = {}
        self._by_pgn: dict[int, Message] = {}
        self._sigs: dict[str, tuple[_Sig, ...]] = {}
        for m in self.db.messages:
            pgn = j1939.pgn_of(m.frame_id)
            if pgn in self._by_pgn:
                raise ValueError(f"{self.path}: PGN {pgn:#x} defined twice")
            self._by_name[m.name] = m
            self._by_pgn[pgn] = m
            self._sigs[m.name] = tuple(_make_sig(s) for s in m.signals)

    # --- lookup ---------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return list(self._by_name)

    def message(self, name: str) -> Message:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"message {name!r} not in {self.path.name}; known: {self.names}") from None

    def by_pgn(self, pgn: int) -> Message | None:
        return self._by_pgn.get(pgn)

    def pgn(self, name: str) -> int:
        return j1939.pgn_of(self.message(name).frame_id)

    def cycle_time_s(self, name: str) -> float | None:
        """GenMsgCycleTime in seconds, None for on-request messages."""
        ms = self.message(name).cycle_time
        return ms / 1000.0 if ms else None

    def frame_id(self, name: str, sa: int | None = None, da: int | None = None) -> int:
        """29-bit ID of `name`, with the DBC's priority, from `sa` (default: DBC's)."""
        fid = self.message(name).frame_id
        if sa is not None:
            fid = (fid & ~0xFF) | (sa & 0xFF)
        if da is not None:
            if not j1939.is_pdu1(j1939.pgn_of(fid)):
                raise ValueError(f"{name} is PDU2 (broadcast): no destination address")
            fid = (fid & ~0xFF00) | ((da & 0xFF) << 8)
        return fid

    def signal_names(self, name: str) -> list[str]:
        return [s.name for s in self._sigs[name]]

    def node_address(self, node: str) -> int | None:
        """The DBC's NmStationAddress of a node (its J1939 source address)."""
        for n in self.db.nodes:
            if n.name == node:
                attr = (n.dbc.attributes if n.dbc else {}).get("NmStationAddress")
                return int(attr.value) if attr is not None else None
        raise KeyError(f"node {node!r} not in {self.path.name}")

    def check(self, name: str, signal: str, value) -> None:
        """Raise CodecError ("nan" or "range") unless `value` can be encoded."""
        for s in self._sigs[name]:
            if s.name == signal:
                s.to_raw(value)
                return
        raise KeyError(f"{name} has no signal {signal!r}")

    # --- encode / decode ------------------------------------------------------
    def encode(self, name: str, values: Mapping[str, object] | None = None) -> bytes:
        """Payload of message `name` from physical values (DBC units).

        Signals not given, or given as None, are sent as not available (all
        ones). Unknown signal names raise KeyError (a programming error);
        non-finite or out-of-range values raise CodecError.
        """
        values = values or {}
        msg = self.message(name)
        sigs = self._sigs[name]
        unknown = set(values) - {s.name for s in sigs}
        if unknown:
            raise KeyError(f"{name} has no signal(s) {sorted(unknown)}")
        raw = {s.name: s.to_raw(values.get(s.name)) for s in sigs}
        try:
            return msg.encode(raw, scaling=False, padding=True, strict=True)
        except (cantools.database.EncodeError, ValueError, OverflowError) as exc:
            raise CodecError("encode", f"{name}: {exc}") from None

    def decode(self, can_id: int, data: bytes) -> Decoded:
        """Decode a 29-bit frame by its PGN; raise CodecError (never anything else)."""
        fid = j1939.unpack_id(can_id)
        msg = self._by_pgn.get(fid.pgn)
        if msg is None:
            raise CodecError("unknown_id", f"no message for PGN {fid.pgn:#x} (id {can_id:#x})")
        return Decoded(msg.name, fid.pgn, fid.sa, fid.da, self.decode_payload(msg.name, data))

    def decode_payload(self, name: str, data: bytes) -> dict:
        """Signal values of `name` from its payload (exact length required)."""
        raw = self._raw(name, data)
        return {s.name: s.classify(raw[s.name]) for s in self._sigs[name]}

    def _raw(self, name: str, data: bytes) -> dict:
        """The raw (unscaled) signal values of `name`'s payload; CodecError "dlc" or "decode"."""
        msg = self.message(name)
        if len(data) != msg.length:
            raise CodecError("dlc", f"{name}: {len(data)} data bytes, expected {msg.length}")
        try:
            return msg.decode(bytes(data), decode_choices=False, scaling=False, allow_truncated=False)
        except Exception as exc:  # cantools DecodeError, bitstruct errors
            raise CodecError("decode", f"{name}: {exc}") from None

    def decode_marked(self, name: str, data: bytes) -> dict:
        """Like decode_payload, but a signal that is "not available" or "error" (J1939 ranges by bit
        length, the value tables of discrete fields) is NOT_AVAILABLE or ERROR instead of None or a raw
        number; CodecError ("dlc", "decode", "reserved", "range") for a frame to refuse."""
        raw = self._raw(name, data)
        return {s.name: s.mark(raw[s.name]) for s in self._sigs[name]}

    # --- documentation ----------------------------------------------------------
    def markdown_table(self) -> str:
        """The DBC as a Markdown table (one row per signal), for doc/can.md."""
        rows = [
            "| message | PGN | ID | sender | cycle [ms] | signal | SPN | start bit | length | resolution "
            "| offset | range | unit | source |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for m in self.db.messages:
            cyc = str(m.cycle_time) if m.cycle_time else "on request"
            pgn = j1939.pgn_of(m.frame_id)
            for i, s in enumerate(m.signals):
                head = ((m.name, f"{pgn} (0x{pgn:04X})", f"0x{m.frame_id:08X}", ", ".join(m.senders), cyc)
                        if i == 0 else ("", "", "", "", ""))
                rows.append(
                    "| " + " | ".join(head) + f" | {s.name} | {s.spn or '-'} | {s.start} | {s.length} | "
                    f"{_g(s.scale)} | {_g(s.offset)} | {_g(s.minimum)} .. {_g(s.maximum)} | {s.unit or ''} | "
                    f"{_source(s.comment)} |"
                )
        return "\n".join(rows)


def _source(comment) -> str:
    src = (comment or "").partition("source: ")[2]
    if src.startswith("SAE J1939-71"):
        return "J1939-71"
    if src.startswith("ours"):
        return "ours (PropB)"
    return "J1939-71 RC layout" if src else "-"


def _g(x) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _make_sig(s) -> _Sig:
    all_ones = (1 << s.length) - 1
    choices = s.choices or {}
    j1939_param = s.length >= 8 and str(choices.get(all_ones, "")) == "NotAvailable"
    max_valid = (0xFA << (s.length - 8)) | ((1 << (s.length - 8)) - 1) if s.length >= 8 else all_ones
    marks = () if j1939_param else tuple((int(raw), _MARK_NAMES[str(n)]) for raw, n in choices.items()
                                         if str(n) in _MARK_NAMES)
    return _Sig(
        name=s.name,
        scale=float(s.scale),
        offset=float(s.offset),
        minimum=float(s.minimum if s.minimum is not None else s.offset),
        maximum=float(s.maximum if s.maximum is not None else all_ones * s.scale + s.offset),
        length=s.length,
        j1939_param=j1939_param,
        all_ones=all_ones,
        max_valid_raw=max_valid,
        marks=marks,
    )


@lru_cache(maxsize=4)
def load(path: str | None = None) -> Codec:
    """The codec for `path` (default DBC), loaded once per process."""
    return Codec(path)
