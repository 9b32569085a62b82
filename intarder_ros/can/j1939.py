"""SAE J1939 helpers as pure functions: 29-bit IDs, TSC1 counter/checksum, NAME.

Identifier layout (J1939-21): priority (3 bits) | EDP (1) | DP (1) | PF (8) |
PS (8) | SA (8). PF < 240 is PDU1: PS is the destination address (DA) and the
PGN carries PS = 0. PF >= 240 is PDU2: PS is the group extension, part of the
PGN, and the frame is broadcast.

No python-can objects here: frames are `(can_id, data)` pairs.
"""
from __future__ import annotations

from dataclasses import dataclass

# Protocol PGNs (J1939-21 / J1939-81)
PGN_ACK = 0xE800  # 59392 acknowledgement (ACK/NACK)
PGN_REQUEST = 0xEA00  # 59904 request
PGN_TP_DT = 0xEB00  # 60160 transport protocol, data transfer
PGN_TP_CM = 0xEC00  # 60416 transport protocol, connection management
PGN_ADDRESS_CLAIM = 0xEE00  # 60928 address claimed / cannot claim
PROTOCOL_PGNS = frozenset({PGN_ACK, PGN_REQUEST, PGN_TP_DT, PGN_TP_CM, PGN_ADDRESS_CLAIM})

ADDRESS_GLOBAL = 0xFF
ADDRESS_NULL = 0xFE  # "cannot claim" source address


@dataclass(frozen=True)
class FrameId:
    """A decoded 29-bit J1939 identifier."""

    priority: int
    pgn: int
    sa: int
    da: int  # destination address; ADDRESS_GLOBAL for PDU2 (broadcast)


def is_pdu1(pgn_or_pf: int) -> bool:
    """True for a PDU1 (destination-specific) PGN or PF value."""
    pf = (pgn_or_pf >> 8) & 0xFF if pgn_or_pf > 0xFF else pgn_or_pf
    return pf < 240


def pack_id(priority: int, pgn: int, sa: int, da: int = ADDRESS_GLOBAL) -> int:
    """29-bit CAN ID from priority 0..7, PGN, source address and (PDU1) destination."""
    if not (0 <= priority <= 7 and 0 <= pgn <= 0x3FFFF and 0 <= sa <= 0xFF and 0 <= da <= 0xFF):
        raise ValueError(f"bad J1939 id fields priority={priority} pgn={pgn:#x} sa={sa:#x} da={da:#x}")
    if is_pdu1(pgn):
        if pgn & 0xFF:
            raise ValueError(f"PDU1 PGN {pgn:#x} must have PS = 0; give the destination as da")
        pgn |= da
    return (priority << 26) | (pgn << 8) | sa


def unpack_id(can_id: int) -> FrameId:
    """Priority, PGN (DA masked out for PDU1), SA and DA of a 29-bit CAN ID."""
    sa = can_id & 0xFF
    ps = (can_id >> 8) & 0xFF
    pf = (can_id >> 16) & 0xFF
    dp = (can_id >> 24) & 0x3  # EDP and DP
    prio = (can_id >> 26) & 0x7
    if pf < 240:
        return FrameId(prio, (dp << 16) | (pf << 8), sa, ps)
    return FrameId(prio, (dp << 16) | (pf << 8) | ps, sa, ADDRESS_GLOBAL)


def pgn_of(can_id: int) -> int:
    """The PGN of a 29-bit CAN ID (source and, for PDU1, destination address masked)."""
    pf = (can_id >> 16) & 0xFF
    if pf < 240:
        return (can_id >> 8) & 0x3FF00
    return (can_id >> 8) & 0x3FFFF


# --- TSC1 message counter (SPN 4206) and checksum (SPN 4207) -----------------
# J1939-71, SPN 4206: the counter counts 0..7 and wraps; 8..14 reserved,
# 15 = not available. SPN 4207: "Checksum = (Byte1 + ... + Byte7 +
# (message counter & 0Fh) + message ID low byte + message ID mid low byte +
# message ID mid high byte + message ID high byte); Message Checksum =
# (((Checksum >> 6) & 03h) + (Checksum >> 3) + Checksum) & 07h", 15 = not
# available. Counter in bits 1-4 of byte 8, checksum in bits 5-8.
TSC1_COUNTER_MODULO = 8
TSC1_NOT_AVAILABLE = 0xF


def tsc1_checksum(data: bytes, counter: int, can_id: int) -> int:
    """SPN 4207 message checksum (0..7) of a TSC1 frame's first 7 bytes."""
    total = sum(data[:7]) + (counter & 0x0F)
    total += (can_id & 0xFF) + ((can_id >> 8) & 0xFF) + ((can_id >> 16) & 0xFF) + ((can_id >> 24) & 0xFF)
    return (((total >> 6) & 0x03) + (total >> 3) + total) & 0x07


def tsc1_with_counter(data: bytes, counter: int, can_id: int) -> bytes:
    """Return `data` (8 bytes) with byte 8 = checksum << 4 | counter."""
    counter &= 0x0F
    out = bytearray(data)
    out[7] = (tsc1_checksum(data, counter, can_id) << 4) | counter
    return bytes(out)


def tsc1_sequence(data: bytes, can_id: int) -> list[bytes]:
    """The 8 frames (counter 0..7) a periodic task cycles through.

    Kernel-timed periodic transmit (SocketCAN BCM) cannot call back per frame,
    so the whole counter sequence is computed up front and handed over at once.
    """
    return [tsc1_with_counter(data, c, can_id) for c in range(TSC1_COUNTER_MODULO)]


def tsc1_check(data: bytes, can_id: int) -> tuple[bool, int | None]:
    """Verify a received TSC1 frame's checksum: (ok, counter or None if not available). A reserved counter
    (8..14) is never ok; a checksum of 15 ("not available": the sender has no SPN 4207) is accepted."""
    counter = data[7] & 0x0F
    checksum = data[7] >> 4
    if TSC1_COUNTER_MODULO <= counter < TSC1_NOT_AVAILABLE:  # 8..14 reserved: never a valid frame
        return False, None
    if checksum == TSC1_NOT_AVAILABLE:  # sender does not support SPN 4207
        return True, None if counter == TSC1_NOT_AVAILABLE else counter
    if counter == TSC1_NOT_AVAILABLE:
        return False, None
    return checksum == tsc1_checksum(data, counter, can_id), counter


# --- NAME and address claim (J1939-81) ---------------------------------------
@dataclass(frozen=True)
class Name:
    """The 64-bit J1939 NAME of a controller application (J1939-81).

    Lower NAME value wins an address contention.
    """

    identity_number: int = 0  # 21 bits, unique per device of a manufacturer
    manufacturer_code: int = 0  # 11 bits (SAE-assigned; 0 = none registered)
    ecu_instance: int = 0  # 3 bits
    function_instance: int = 0  # 5 bits
    function: int = 255  # 8 bits
    vehicle_system: int = 0  # 7 bits
    vehicle_system_instance: int = 0  # 4 bits
    industry_group: int = 1  # 3 bits, 1 = on-highway
    arbitrary_address_capable: bool = False

    _FIELDS = (  # (name, bit offset, width)
        ("identity_number", 0, 21),
        ("manufacturer_code", 21, 11),
        ("ecu_instance", 32, 3),
        ("function_instance", 35, 5),
        ("function", 40, 8),
        ("vehicle_system", 49, 7),
        ("vehicle_system_instance", 56, 4),
        ("industry_group", 60, 3),
        ("arbitrary_address_capable", 63, 1),
    )

    def __post_init__(self):
        for field, _, width in self._FIELDS:
            v = int(getattr(self, field))
            if not 0 <= v < (1 << width):
                raise ValueError(f"NAME field {field}={v} does not fit in {width} bits")

    @property
    def value(self) -> int:
        v = 0
        for field, offset, _ in self._FIELDS:
            v |= int(getattr(self, field)) << offset
        return v  # reserved bit 48 stays 0

    def to_bytes(self) -> bytes:
        """Little-endian 8 bytes, as in the address-claimed frame."""
        return self.value.to_bytes(8, "little")

    @classmethod
    def from_bytes(cls, data: bytes) -> Name:
        v = int.from_bytes(bytes(data[:8]), "little")
        kw = {f: (v >> o) & ((1 << w) - 1) for f, o, w in cls._FIELDS}
        kw["arbitrary_address_capable"] = bool(kw["arbitrary_address_capable"])
        return cls(**kw)


def address_claim_frame(name: Name, sa: int) -> tuple[int, bytes]:
    """Address Claimed (PGN 60928) to global from `sa`; sa = ADDRESS_NULL is Cannot Claim."""
    return pack_id(6, PGN_ADDRESS_CLAIM, sa, ADDRESS_GLOBAL), name.to_bytes()


def request_frame(pgn: int, sa: int, da: int = ADDRESS_GLOBAL) -> tuple[int, bytes]:
    """Request (PGN 59904) for `pgn`, 3 data bytes little-endian (J1939-21)."""
    return pack_id(6, PGN_REQUEST, sa, da), pgn.to_bytes(3, "little")


def requested_pgn(data: bytes) -> int | None:
    """The PGN asked for in a Request frame, None if the frame is too short."""
    if len(data) < 3:
        return None
    return data[0] | (data[1] << 8) | (data[2] << 16)


def nack_frame(pgn: int, sa: int, requester: int) -> tuple[int, bytes]:
    """Negative acknowledgement (PGN 59392, control byte 1) of a request for `pgn`.

    Sent to global, with the requester's address in byte 5 (J1939-21).
    """
    data = bytes([1, 0xFF, 0xFF, 0xFF, requester & 0xFF]) + pgn.to_bytes(3, "little")
    return pack_id(6, PGN_ACK, sa, ADDRESS_GLOBAL), data
