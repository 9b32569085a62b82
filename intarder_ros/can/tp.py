"""J1939-21 transport protocol: sending (BAM) through the `can-j1939` package, receiving (BAM and
RTS/CTS) with our own small receiver (TpReceiver).

We do not let can-j1939 own the bus: its ElectronicControlUnit gets our send
function (so every frame it emits passes the role's TX guard and is counted)
and keeps its own job thread for the packet timing (50 ms between BAM packets).
It is fed no received frame: what comes in goes to TpReceiver, which opens a
session only for a PGN the role expects from its sender (the plant: RC from the
retarder), so traffic that is not ours (a BAM that is never followed by data,
an RTS from a tool) costs no buffer and puts nothing on the bus. Its sessions
time out as J1939-21 says (T1 750 ms between packets, T2 1,250 ms after our CTS)
and free their buffer; at most one session per sender and destination.
T3 and T4 are a sender's timeouts: our only multi-packet send is a BAM, which
has no handshake to wait for.

Limitation of can-j1939 2.0: a PDU2 PGN (such as RC, 65249) longer than 8
bytes is always sent as BAM, also when the request came from one address.
J1939-21 allows that (a broadcast answer reaches the requester too).
"""
from __future__ import annotations

import logging
from collections.abc import Callable

try:
    import j1939 as can_j1939
except ImportError:  # the package must depend on can-j1939; without it no TP
    can_j1939 = None

from .j1939 import ADDRESS_GLOBAL, PGN_TP_CM, PGN_TP_DT, is_pdu1, pack_id

log = logging.getLogger(__name__)

TP_PGNS = frozenset({PGN_TP_CM, PGN_TP_DT})
AVAILABLE = can_j1939 is not None
MISSING = "the J1939 transport protocol needs the can-j1939 package (pip install can-j1939)"


class Transport:
    """Multi-packet send (BAM) for one role through can-j1939.

    Parameters
    ----------
    send : callable(can_id, data) -> None, the role's guarded protocol send.
    """

    def __init__(self, send: Callable[[int, bytes], None]):
        if not AVAILABLE:
            raise ImportError(MISSING)
        self._send = send
        # minimum_tp_bam_dt_interval must stay None in can-j1939 2.0.12 (any
        # other value leaves the attribute unset); None means 50 ms.
        self._ecu = can_j1939.ElectronicControlUnit(send_message=self._ecu_send)

    def _ecu_send(self, can_id, extended_id, data, fd_format=False):
        self._send(int(can_id), bytes(data))

    def send(self, pgn: int, sa: int, data: bytes, da: int = ADDRESS_GLOBAL, priority: int = 6) -> bool:
        """Start sending `data` (> 8 bytes) for `pgn`; False if a session is already busy."""
        pf = (pgn >> 8) & 0xFF
        ps = da if is_pdu1(pgn) else pgn & 0xFF
        return bool(self._ecu.send_pgn((pgn >> 16) & 1, pf, ps, priority, sa, list(data)))

    def stop(self) -> None:
        self._ecu.stop()


# J1939-21 TP.CM control bytes and receiver timeouts [s]
CM_RTS, CM_CTS, CM_EOM_ACK, CM_BAM, CM_ABORT = 16, 17, 19, 32, 255
ABORT_TIMEOUT = 3  # connection abort reason: a timeout occurred
T1_S = 0.75  # receiver: time since the last data packet when more are expected
T2_S = 1.25  # receiver: time after a CTS until its data arrive
MAX_SIZE = 1785  # bytes: 255 packets of 7
TP_PRIORITY = 7


class _Session:
    __slots__ = ("pgn", "size", "packets", "data", "next_seq", "deadline", "rts", "window", "window_end")

    def __init__(self, pgn: int, size: int, packets: int, deadline: float, rts: bool, window: int):
        self.pgn, self.size, self.packets = pgn, size, packets
        self.data = bytearray()
        self.next_seq = 1
        self.deadline = deadline
        self.rts = rts
        self.window = window  # packets per CTS (RTS only)
        self.window_end = 0  # the last packet the newest CTS allowed


class TpReceiver:
    """Receive multi-packet messages (J1939-21 BAM and RTS/CTS) that a role expects.

    accepts(pgn, sa) -> bool: the role expects this PGN from this sender; local: the addresses an RTS
    may be addressed to; send(can_id, data): the role's guarded protocol send; on_message(pgn, sa, data);
    count(key, detail): the role's counters (tp_refused, tp_timeouts, rx_tp_errors)."""

    def __init__(self, accepts, local, send, on_message, count):
        self._accepts, self._local = accepts, frozenset(local)
        self._send, self._on_message, self._count = send, on_message, count
        self.sessions: dict[tuple[int, int], _Session] = {}

    def on_cm(self, sa: int, da: int, data: bytes, now: float) -> None:
        """A TP.CM frame from `sa` to `da` (ours or global)."""
        ctrl = data[0]
        pgn = data[5] | data[6] << 8 | data[7] << 16
        if ctrl not in (CM_BAM, CM_RTS):
            if ctrl == CM_ABORT and self.sessions.pop((sa, da), None) is not None:
                self._count("tp_aborted", f"TP from {sa:#x}: aborted by the sender")
            else:  # CTS, EOM_ACK: we never send with RTS/CTS; or an unknown control byte
                self._count("tp_refused", f"TP.CM {ctrl} from {sa:#x}: no session of ours")
            return
        size, packets = data[1] | data[2] << 8, data[3]
        if not self._accepts(pgn, sa) or (ctrl == CM_RTS and da not in self._local) or (
                ctrl == CM_BAM and da != ADDRESS_GLOBAL):
            self._count("tp_refused", f"TP.CM {'BAM' if ctrl == CM_BAM else 'RTS'} for PGN {pgn:#x} from {sa:#x}")
            return
        if not 9 <= size <= MAX_SIZE or packets != -(-size // 7):
            self._count("rx_tp_errors", f"TP.CM from {sa:#x}: {size} bytes in {packets} packets")
            return
        if self.sessions.pop((sa, da), None) is not None:  # a new announcement ends the unfinished one
            self._count("tp_aborted", f"TP from {sa:#x}: a new announcement replaced an unfinished one")
        if ctrl == CM_BAM:
            self.sessions[(sa, da)] = _Session(pgn, size, packets, now + T1_S, False, 0)
            return
        window = packets if data[4] == 0xFF else max(1, min(data[4], packets))
        s = self.sessions[(sa, da)] = _Session(pgn, size, packets, now + T2_S, True, window)
        self._cts(s, sa, da)

    def on_dt(self, sa: int, da: int, data: bytes, now: float) -> None:
        """A TP.DT frame; data of a session we did not open is refused."""
        s = self.sessions.get((sa, da))
        if s is None:
            self._count("tp_refused", f"TP.DT from {sa:#x}: no session")
            return
        if data[0] != s.next_seq:
            del self.sessions[(sa, da)]
            self._count("rx_tp_errors", f"TP.DT from {sa:#x}: packet {data[0]}, expected {s.next_seq}")
            return
        s.data += bytes(data[1:8])
        s.next_seq += 1
        if s.next_seq > s.packets:
            del self.sessions[(sa, da)]
            if s.rts:
                self._reply(da, sa, bytes([CM_EOM_ACK, s.size & 0xFF, s.size >> 8, s.packets, 0xFF]), s.pgn)
            self._on_message(s.pgn, sa, bytes(s.data[:s.size]))
            return
        if s.rts and s.next_seq > s.window_end:
            s.deadline = now + T2_S
            self._cts(s, sa, da)
        else:
            s.deadline = now + T1_S

    def expire(self, now: float) -> None:
        """Drop the sessions whose timeout ran out (J1939-21: an RTS/CTS session is aborted)."""
        for key in [k for k, s in self.sessions.items() if now > s.deadline]:
            s = self.sessions.pop(key)
            self._count("tp_timeouts", f"TP from {key[0]:#x}: PGN {s.pgn:#x} incomplete "
                                       f"({s.next_seq - 1} of {s.packets} packets)")
            if s.rts:
                self._reply(key[1], key[0], bytes([CM_ABORT, ABORT_TIMEOUT, 0xFF, 0xFF, 0xFF]), s.pgn)

    def _cts(self, s: _Session, sa: int, da: int) -> None:
        n = min(s.window, s.packets - s.next_seq + 1)
        s.window_end = s.next_seq + n - 1
        self._reply(da, sa, bytes([CM_CTS, n, s.next_seq, 0xFF, 0xFF]), s.pgn)

    def _reply(self, src: int, dst: int, head: bytes, pgn: int) -> None:
        self._send(pack_id(TP_PRIORITY, PGN_TP_CM, src, dst), head + pgn.to_bytes(3, "little"))
