"""The J1939 runtime of a bus role, shared by the plant and the ECU roles (class Role): TX slots and
periodic tasks, the guarded send, the receive path, address claim, requests, transport protocol
hookup, timeouts, counters and status. The roles themselves are in roles.py; the status types
(Level, Status, the counter names) in status.py.

Threads per role: python-can's Notifier (receive), one periodic-send task per
TX message (kernel BCM on SocketCAN, a thread elsewhere), a service thread
(every 5 ms: hands changed values to the periodic tasks at most twice per
message period, checks timeouts and the bus state) and can-j1939's job thread
for the transport protocol. The public methods are thread-safe and cheap.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable

import can
from can.broadcastmanager import ThreadBasedCyclicSendTask

from . import j1939
from .bus import is_bus_lost
from .config import ConfigError, RoleConfig, load_role_config
from .cycles import CycleStats, figures_text
from .dbc import Codec, CodecError
from .dbc import load as load_codec
from .rx import RX_COUNTS_PREFIX, NotAvailablePolicy, RxSlot
from .status import CALLER_REJECTS, CYCLE_RX_PREFIX, CYCLE_TX_PREFIX, FOREIGN, HELD, MALFORMED, STAT_KEYS, Level, Status
from .tp import MISSING as TP_MISSING
from .tp import TpReceiver, Transport

log = logging.getLogger(__name__)

CLAIM_WAIT_S = 0.25  # J1939-81: wait after Address Claimed before other traffic
TX_ERROR_HOLD_S = 1.0  # a send error or bus-off keeps the status at ERROR this long
SERVICE_PERIOD_S = 0.005

# SocketCAN error-frame classes (linux/can/error.h), in the error frame's ID
CAN_ERR_CRTL = 0x004
CAN_ERR_BUSOFF = 0x040
CAN_ERR_RESTARTED = 0x100


class _OneLine(logging.Filter):
    """python-can logs every failed send of a thread-based periodic task with its traceback (`can.bcm`,
    ERROR) before our on_error counts it: keep the one line, drop the traceback."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.exc_info:
            exc = record.exc_info[1]
            record.msg, record.args = f"periodic send failed: {type(exc).__name__}: {exc}", ()
            record.exc_info = record.exc_text = None
        return True


_BCM_FILTER = _OneLine()


class _TxSlot:
    """One periodic TX message: its values, frames and python-can task, and the cycle figures of the frames
    it sent (`cycles`; a kernel task's frames are not seen: `kernel_since`, its start on the role's clock)."""

    def __init__(self, message: str, sender: str, sa: int, frame_id: int, period_s: float, dbc_cycle_s=None):
        self.message = message
        self.sender = sender
        self.sa = sa
        self.frame_id = frame_id
        self.period_s = period_s
        self.values: dict = {}
        self.dirty = True
        self.last_flush = -math.inf
        self.task = None
        self.is_tsc1 = message == "TSC1"
        self.cycles = CycleStats(period_s, dbc_cycle_s)
        self.kernel = False  # sent by the kernel (SocketCAN BCM): no frame seen, counted from the period
        self.kernel_since: float | None = None  # the running kernel task's start [role clock s]
        self.kernel_sent = 0  # frames of the kernel tasks stopped before


class _CountedSend:
    """The bus as a thread-based periodic task of one TX slot sees it: each frame the task got onto the
    bus is counted in the slot's cycle figures, at the role's clock (a failed send is not), and handed to
    `sent` (the role's on_sent hook)."""

    def __init__(self, bus: can.BusABC, slot: _TxSlot, clock: Callable[[], float],
                 sent: Callable[[can.Message], None]):
        self._bus, self._slot, self._clock, self._sent = bus, slot, clock, sent

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._bus.send(msg, timeout)
        self._slot.cycles.add(self._clock())
        self._sent(msg)

    def __getattr__(self, name: str):
        return getattr(self._bus, name)


class _AnswerBudget:
    """A token bucket: at most `rate` one-off answers a second (and as many at once), so that no
    flood of requests puts more than that on the bus."""

    def __init__(self, rate: float, clock: Callable[[], float]):
        self.rate, self.clock = rate, clock
        self.tokens, self.at = rate, clock()

    def take(self) -> bool:
        now = self.clock()
        self.tokens = min(self.rate, self.tokens + (now - self.at) * self.rate)
        self.at = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class _NodeState:
    def __init__(self, node):
        self.node = node
        self.held = False
        self.lost = False


class _RxListener(can.Listener):
    """Feeds a role from python-can's Notifier (a separate object: Notifier.stop() calls listener.stop())."""

    def __init__(self, role: Role):
        self._role = role

    def on_message_received(self, msg: can.Message) -> None:
        self._role.on_message_received(msg)

    def on_error(self, exc: Exception) -> None:
        self._role.on_error(exc)

    def stop(self) -> None:
        pass


class Role:
    """Common machinery; use :class:`PlantSide` or :class:`EcuSide`.

    Parameters
    ----------
    bus : a python-can bus (the caller opens and shuts it down).
    config : RoleConfig, a YAML path or a parsed mapping; default: the package's
        `config/can_gateway.yaml`. Checked against the DBC: ConfigError if the
        role would send anything not allowed.
    codec : the DBC codec (default: the package DBC, loaded once).
    listeners : extra python-can listeners (e.g. a log writer) fed every received frame.
    clock : monotonic time source [s].
    on_sent : called with every frame the role got onto the bus (periodic frames of thread-based tasks,
        protocol frames), on the thread that sent it (must not block; what it raises is counted); the
        frames a kernel task sends (SocketCAN BCM) are not seen.
    """

    ROLE = ""
    UPDATE_MAP: dict = {}
    READS: dict = {}  # RX message -> the signals the role uses (held through not available, counted)

    def __init__(self, bus: can.BusABC, config=None, *, codec: Codec | None = None,
                 listeners: Iterable = (), clock: Callable[[], float] = time.monotonic,
                 on_sent: Callable[[can.Message], None] | None = None):
        self.codec = codec or load_codec()
        self._on_sent = on_sent
        cfg = config if isinstance(config, RoleConfig) else load_role_config(self.ROLE, config)
        if cfg.role != self.ROLE:
            raise ConfigError(f"{type(self).__name__} needs the {self.ROLE!r} role config, got {cfg.role!r}")
        cfg.validate(self.codec)
        self.config = cfg
        self.bus = bus
        self._clock = clock
        self._listeners = list(listeners)
        self._lock = threading.RLock()
        self.stats = {k: 0 for k in STAT_KEYS}
        self._last_event: dict[str, float] = {}
        self._last_detail: dict[str, str] = {}
        self._nodes = {n.address: _NodeState(n) for n in cfg.nodes.values()}
        self._tx: dict[str, _TxSlot] = {}
        for e in cfg.tx:
            if e.message in self._tx:
                raise ConfigError(f"role {cfg.role!r}: {e.message} listed twice under tx")
            sa = cfg.nodes[e.sender].address
            dbc_ms = self.codec.message(e.message).cycle_time
            period_ms = e.period_ms or dbc_ms
            self._tx[e.message] = _TxSlot(e.message, e.sender, sa, self.codec.frame_id(e.message, sa=sa),
                                          period_ms / 1000.0, (dbc_ms or 0) / 1000.0 or None)
        self._rx: dict[int, RxSlot] = {self.codec.pgn(e.message): self._rx_slot_of(e) for e in cfg.rx}
        self._on_request_pgns = {self.codec.pgn(e.message): (e.message, cfg.nodes[e.sender].address)
                                 for e in cfg.on_request}
        self._started_at: float | None = None
        self._stopped_at: float | None = None
        self._running = False
        self._notifier: can.Notifier | None = None
        self._tp: Transport | None = None
        self._tp_rx = TpReceiver(self._tp_accepts, self._nodes, self._send_protocol, self._on_tp_message,
                                 self._count)
        self._answers = _AnswerBudget(cfg.answers_per_s, clock)
        self._service: threading.Thread | None = None
        self._stop_evt = threading.Event()
        self._bus_off_frame = False
        self._bus_off_state = False
        self._bus_lost: str | None = None
        if _BCM_FILTER not in logging.getLogger("can.bcm").filters:
            logging.getLogger("can.bcm").addFilter(_BCM_FILTER)
        self._init_values()

    def _rx_slot_of(self, e) -> RxSlot:
        """The RX slot of a config rx entry: expected sender, silence timeout (3 periods at least),
        not-available handling (default: after the silence timeout)."""
        sa = e.address if e.address is not None else (
            self.codec.node_address(e.sender) if e.sender is not None else None)
        dbc_ms = self.codec.message(e.message).cycle_time
        period_ms = e.period_ms or dbc_ms
        timeout = max(self.config.timeout_s, 3.0 * (period_ms or 1000) / 1000.0)
        policy = NotAvailablePolicy(e.not_available, e.not_available_s if e.not_available_s is not None else timeout,
                                    dict(e.safe_values))
        return RxSlot(e.message, sa, e.watch, timeout, period_ms / 1000.0 if period_ms else None, policy,
                      self.READS.get(e.message), (dbc_ms or 0) / 1000.0 or None)

    # --- lifecycle -------------------------------------------------------------
    def start(self):
        """Claim the addresses, then start receiving and the periodic transmit."""
        if self._running:
            return self
        self._stop_evt.clear()
        self._started_at = self._clock()
        try:
            self._tp = Transport(self._send_protocol)
        except ImportError as exc:  # runs without multi-packet messages
            self._tp = None
            log.warning("%s", exc)
        self._notifier = can.Notifier(self.bus, [_RxListener(self), *self._listeners], timeout=0.1)
        for ns in self._nodes.values():
            self._send_claim(ns)
        time.sleep(CLAIM_WAIT_S)  # contenders answer within 250 ms (J1939-81)
        with self._lock:
            for ns in self._nodes.values():
                ns.held = not ns.lost
            for slot in self._tx.values():
                if self._nodes[slot.sa].held:
                    self._start_task(slot)
            self._running = True
        self._service = threading.Thread(target=self._service_loop, daemon=True,
                                         name=f"intarder-can-{self.ROLE}-service")
        self._service.start()
        return self

    def stop(self) -> None:
        """Stop transmitting and receiving (the bus itself stays open)."""
        with self._lock:
            was_running = self._running
            self._running = False
            self._stopped_at = self._clock()  # the end of the record of the cycle figures
            for slot in self._tx.values():
                self._stop_task(slot)
        self._stop_evt.set()
        if self._service is not None:
            self._service.join(timeout=2.0)
            self._service = None
        if self._notifier is not None:
            self._notifier.stop(timeout=2.0)
            self._notifier = None
        if self._tp is not None:
            self._tp.stop()
            self._tp = None
        if was_running:
            log.debug("%s role stopped", self.ROLE)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    @property
    def running(self) -> bool:
        return self._running

    @property
    def addresses(self) -> dict[str, int]:
        """Node name -> source address this role claims."""
        return {ns.node.name: a for a, ns in self._nodes.items()}

    @property
    def bus_lost(self) -> str | None:
        """Why the bus is gone for good (a remote server went away, the interface vanished), else None."""
        return self._bus_lost

    def _lose_bus(self, exc: BaseException) -> None:
        """The bus is gone: say so once (ERROR in status, `bus_lost`), stop the periodic tasks."""
        with self._lock:
            if self._bus_lost is not None:
                return
            self._bus_lost = str(exc) if isinstance(exc, can.CanError) else f"{type(exc).__name__}: {exc}"
            self._count("bus_lost", self._bus_lost)
            for slot in self._tx.values():
                self._stop_task(slot)
        log.error("%s role: CAN bus lost: %s", self.ROLE, self._bus_lost)

    def tx_plan(self) -> dict[int, float]:
        """CAN ID -> period [s] of every periodic frame this role may send."""
        return {s.frame_id: s.period_s for s in self._tx.values()}

    # --- caller-side input ------------------------------------------------------
    def _init_values(self) -> None:
        """Initial TX values (all signals not available unless a role says otherwise)."""

    def _update(self, kwargs: dict) -> int:
        """Validate SI keyword values and store them in the TX slots; return how many were accepted."""
        accepted = 0
        with self._lock:
            for key, value in kwargs.items():
                if value is None:
                    continue
                targets = self.UPDATE_MAP.get(key)
                if targets is None:
                    raise TypeError(f"{type(self).__name__}.update() got an unknown value {key!r}; "
                                    f"known: {sorted(self.UPDATE_MAP)}")
                if self._store(key, value, targets):
                    accepted += 1
        return accepted

    def _store(self, key: str, value, targets) -> bool:
        """Check all targets of one input, then store them together (or none)."""
        try:
            finite = math.isfinite(float(value))
        except (TypeError, ValueError):
            raise TypeError(f"{key} must be a number, got {value!r}") from None
        if not finite:
            self._count("tx_rejected_nan", f"{key}={value}")
            return False
        staged = []
        for message, signal, fn in targets:
            slot = self._tx.get(message)
            if slot is None:  # this role's config does not send that message
                continue
            v = fn(value)
            try:
                self.codec.check(message, signal, v)
            except CodecError as exc:
                self._count(f"tx_rejected_{exc.reason}", f"{key}={value}: {exc}")
                return False
            staged.append((slot, signal, v))
        for slot, signal, v in staged:
            if slot.values.get(signal) != v:
                slot.values[signal] = v
                slot.dirty = True
        return True

    def _set_signal(self, message: str, signal: str, value) -> None:
        """Role-internal assignment of an already valid value."""
        slot = self._tx.get(message)
        if slot is not None and slot.values.get(signal) != value:
            slot.values[signal] = value
            slot.dirty = True

    def send_raw(self, can_id: int, data: bytes, is_extended_id: bool = True) -> bool:
        """Send an arbitrary frame: only if the config sets raw_passthrough (counted as refused otherwise)."""
        if not self.config.raw_passthrough:
            self._count("tx_refused", f"raw frame {can_id:#x}: raw_passthrough is off")
            return False
        return self._send_frame(can_id, bytes(data), is_extended_id)

    # --- periodic transmit -------------------------------------------------------
    def _frames(self, slot: _TxSlot) -> list[can.Message] | None:
        try:
            data = self.codec.encode(slot.message, slot.values)
        except CodecError as exc:
            self._count("tx_encode_errors", str(exc))
            return None
        payloads = j1939.tsc1_sequence(data, slot.frame_id) if slot.is_tsc1 else [data]
        return [can.Message(arbitration_id=slot.frame_id, is_extended_id=True, data=d) for d in payloads]

    def _start_task(self, slot: _TxSlot) -> None:
        msgs = self._frames(slot)
        if msgs is None:
            return
        try:
            task = self.bus.send_periodic(msgs, slot.period_s, autostart=False)
            if isinstance(task, ThreadBasedCyclicSendTask):
                task.on_error = self._on_periodic_error  # keep sending, count the error
                task.bus = _CountedSend(task.bus, slot, self._clock, self._sent)  # tx_frames, cycle figures, on_sent
            else:  # the kernel (SocketCAN BCM) times it: counted from the period
                slot.kernel, slot.kernel_since = True, self._clock()
            task.start()
        except Exception as exc:
            self._count("tx_errors", f"cannot start {slot.message}: {exc}")
            return
        slot.task = task
        slot.dirty = False
        slot.last_flush = self._clock()

    def _stop_task(self, slot: _TxSlot) -> None:
        if slot.kernel_since is not None:
            slot.kernel_sent, slot.kernel_since = self._periodic_sent(slot, self._clock()), None
        if slot.task is not None:
            try:
                slot.task.stop()
            except Exception as exc:
                log.debug("stopping %s: %s", slot.message, exc)
            slot.task = None

    def _on_periodic_error(self, exc: Exception) -> bool:
        if is_bus_lost(exc):
            self._lose_bus(exc)
            return False  # this task stops: nothing to send on
        self._count("tx_errors", f"periodic send: {exc}")
        return True

    def _flush(self, now: float) -> None:
        for slot in self._tx.values():
            if slot.dirty and slot.task is not None and now - slot.last_flush >= slot.period_s / 2:
                msgs = self._frames(slot)
                slot.dirty = False
                slot.last_flush = now
                if msgs is None:
                    continue
                try:
                    slot.task.modify_data(msgs)
                except Exception as exc:
                    self._count("tx_errors", f"modify {slot.message}: {exc}")

    # --- guarded one-off transmit (protocol frames only) -------------------------
    def _send_protocol(self, can_id: int, data: bytes) -> None:
        fid = j1939.unpack_id(can_id)
        ns = self._nodes.get(fid.sa)
        if fid.pgn == j1939.PGN_ADDRESS_CLAIM:
            ok = fid.sa == j1939.ADDRESS_NULL or ns is not None
        elif fid.pgn in j1939.PROTOCOL_PGNS:
            ok = ns is not None and ns.held
        else:
            ok = False
        if not ok:
            self._count("tx_refused", f"frame {can_id:#x} (PGN {fid.pgn:#x}) not allowed from SA {fid.sa:#x}")
            return
        self._send_frame(can_id, data)

    def _send_frame(self, can_id: int, data: bytes, is_extended_id: bool = True) -> bool:
        msg = can.Message(arbitration_id=can_id, is_extended_id=is_extended_id, data=data)
        try:
            self.bus.send(msg)
        except Exception as exc:  # CanError, OSError, closed bus
            if is_bus_lost(exc):
                self._lose_bus(exc)
            self._count("tx_errors", f"send {can_id:#x}: {exc}")
            return False
        self.stats["tx_frames"] += 1
        self._sent(msg)
        return True

    def _sent(self, msg: can.Message) -> None:
        """A frame got onto the bus: to the on_sent hook (a bag's /can/tx), which must not stop the sender."""
        if self._on_sent is not None:
            try:
                self._on_sent(msg)
            except Exception as exc:  # noqa: BLE001 - the sending thread goes on; counted
                self._count("tx_hook_errors", repr(exc))

    def _send_claim(self, ns: _NodeState) -> None:
        self._send_protocol(*j1939.address_claim_frame(ns.node.j1939_name, ns.node.address))

    # --- receive path (fed by the Notifier; never raises) ------------------------
    def on_message_received(self, msg: can.Message) -> None:
        try:
            self._receive(msg)
        except Exception as exc:  # a bug of ours must not stop the receive thread
            self._count("rx_internal_errors", repr(exc))
            log.exception("CAN receive path")

    def on_error(self, exc: Exception) -> None:
        """Called by the Notifier when bus.recv() raises (e.g. interface down, remote server gone)."""
        if is_bus_lost(exc):
            self._lose_bus(exc)
            time.sleep(0.2)  # the bus will not come back: the Notifier's retries stay rare and quiet
            return
        self._count("rx_internal_errors", f"recv: {exc}")
        time.sleep(0.05)  # don't spin on a dead interface

    def _receive(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self._on_error_frame(msg)
            return
        if not msg.is_rx:  # our own frame looped back (receive_own_messages)
            return
        if msg.is_remote_frame:
            self._count("rx_remote_frames", f"remote frame {msg.arbitration_id:#x}")
            return
        if not msg.is_extended_id:
            self._count("rx_unknown_id", f"11-bit id {msg.arbitration_id:#x}")
            return
        self._bus_off_frame = False  # receiving again
        fid = j1939.unpack_id(msg.arbitration_id)
        if fid.pgn in j1939.PROTOCOL_PGNS:
            self._on_protocol(fid, msg)
            return
        slot = self._rx.get(fid.pgn)
        if slot is None:
            if self.codec.by_pgn(fid.pgn) is None:
                self._count("rx_unknown_id", f"id {msg.arbitration_id:#x}")
            else:
                self.stats["rx_ignored"] += 1
            return
        if j1939.is_pdu1(fid.pgn) and fid.da != j1939.ADDRESS_GLOBAL and fid.da not in self._nodes:
            self.stats["rx_not_for_us"] += 1
            return
        if slot.sa is not None and fid.sa != slot.sa:
            slot.counts["foreign"] += 1
            self._count("rx_unexpected_sa", f"{slot.message} from SA {fid.sa:#x}, expected {slot.sa:#x}")
            return
        marked = self._decode(slot, fid, msg)
        if marked is None:
            return
        now = self._clock()
        with self._lock:
            kind, frame, held = slot.accept(marked, now)
            self.stats["rx_frames"] += 1
            if held:
                self._count(f"rx_{kind}", f"{slot.message} from {fid.sa:#x}: {', '.join(held)} held")
            self._on_frame(slot.message, frame, fid)

    def _decode(self, slot: RxSlot, fid: j1939.FrameId, msg: can.Message) -> dict | None:
        """The frame's signals with marks for not available / error (codec.decode_marked); None for a frame
        to refuse (wrong DLC, undecodable, a bad TSC1 checksum or counter), counted."""
        try:
            marked = self.codec.decode_marked(slot.message, msg.data)
        except CodecError as exc:
            slot.counts["wrong_dlc" if exc.reason == "dlc" else "undecodable"] += 1
            self._count(f"rx_{exc.reason}", str(exc))
            return None
        if slot.message == "TSC1":
            ok, counter = j1939.tsc1_check(msg.data, msg.arbitration_id)
            if not ok:
                slot.counts["undecodable"] += 1
                self._count("rx_checksum", f"TSC1 from {fid.sa:#x}: bad checksum or reserved counter")
                return None
            # each sender counts on its own, per destination (two valid senders interleave their 0..7 sequences)
            stream = (fid.sa, fid.da)
            if counter is not None and counter == slot.last_counter.get(stream):
                slot.counts["undecodable"] += 1
                self._count("rx_counter", f"TSC1 from {fid.sa:#x}: counter {counter} repeated")
                return None
            slot.last_counter[stream] = counter
        return marked

    def _on_frame(self, message: str, values: dict, fid: j1939.FrameId) -> None:
        """Role hook: an accepted frame of an RX message arrived (called under the lock). `values` are the
        frame's own (None: not available or error); the slot holds the last valid ones."""

    def _on_error_frame(self, msg: can.Message) -> None:
        cls = msg.arbitration_id
        self._count("rx_error_frames", f"error class {cls:#x}")
        if cls & CAN_ERR_BUSOFF:
            self._count("bus_off", "bus-off (error frame)")
            self._bus_off_frame = True
        if cls & CAN_ERR_RESTARTED:
            self._bus_off_frame = False
        if cls & CAN_ERR_CRTL and len(msg.data) > 1 and msg.data[1] & 0x30:
            self._count("error_passive", "controller error-passive")

    def _on_protocol(self, fid: j1939.FrameId, msg: can.Message) -> None:
        if fid.pgn == j1939.PGN_ADDRESS_CLAIM:
            self._on_address_claim(fid.sa, bytes(msg.data))
            return
        if fid.da != j1939.ADDRESS_GLOBAL and fid.da not in self._nodes:
            self.stats["rx_not_for_us"] += 1  # a session or request between other nodes
            return
        if fid.pgn == j1939.PGN_REQUEST:
            self._on_request(fid, bytes(msg.data))
        elif fid.pgn in (j1939.PGN_TP_CM, j1939.PGN_TP_DT):
            if len(msg.data) != 8:
                self._count("rx_tp_errors", f"TP frame {msg.arbitration_id:#x} with {len(msg.data)} bytes")
                return
            with self._lock:
                feed = self._tp_rx.on_cm if fid.pgn == j1939.PGN_TP_CM else self._tp_rx.on_dt
                feed(fid.sa, fid.da, bytes(msg.data), self._clock())
        else:  # an acknowledgement: we send nothing that waits for one
            self.stats["rx_ignored"] += 1

    def _answer_allowed(self, what: str) -> bool:
        """Take one answer from the budget (answers_per_s); a request beyond it is counted, not answered."""
        if self._answers.take():
            return True
        self._count("requests_dropped", f"{what}: more than {self.config.answers_per_s:g} answers a second")
        return False

    def _on_address_claim(self, sa: int, data: bytes) -> None:
        ns = self._nodes.get(sa)
        if ns is None or ns.lost:
            return
        if len(data) != 8:
            self._count("rx_dlc", f"address claim from {sa:#x} with {len(data)} bytes")
            return
        theirs = j1939.Name.from_bytes(data).value
        ours = ns.node.j1939_name.value
        if ours < theirs:  # we win (lower NAME): repeat our claim
            self._count("address_contests", f"{ns.node.name} {sa:#x} contested, kept")
            if self._answer_allowed(f"address claim contest on {sa:#x}"):
                self._send_claim(ns)
            return
        with self._lock:  # we lose: stop everything from that address
            ns.held = False
            ns.lost = True
            for slot in self._tx.values():
                if slot.sa == sa:
                    self._stop_task(slot)
        self._count("address_lost", f"{ns.node.name} lost address {sa:#x} to NAME {theirs:#018x}")
        self._send_protocol(*j1939.address_claim_frame(ns.node.j1939_name, j1939.ADDRESS_NULL))

    def _on_request(self, fid: j1939.FrameId, data: bytes) -> None:
        """J1939-21: answer what we send on request, our address claims; NACK a destination-specific request
        for anything else, say nothing to a global one; at most answers_per_s answers a second."""
        pgn = j1939.requested_pgn(data)
        if pgn is None:
            self._count("rx_dlc", f"request from {fid.sa:#x} with {len(data)} bytes")
            return
        if pgn == j1939.PGN_ADDRESS_CLAIM:
            nodes = [ns for addr, ns in self._nodes.items() if ns.held and fid.da in (j1939.ADDRESS_GLOBAL, addr)]
            if nodes and self._answer_allowed(f"request for the address claim from {fid.sa:#x}"):
                for ns in nodes:
                    self._send_claim(ns)
            return
        answer = self._on_request_pgns.get(pgn)
        if answer is not None and fid.da in (j1939.ADDRESS_GLOBAL, answer[1]) and self._nodes[answer[1]].held:
            if self._answer_allowed(f"request for {answer[0]} from {fid.sa:#x}"):
                self._answer_request(pgn, answer[0], answer[1], fid.sa)
            return
        if fid.da == j1939.ADDRESS_GLOBAL:
            self.stats["requests_ignored"] += 1
            return
        if self._nodes[fid.da].held and self._answer_allowed(f"request for PGN {pgn:#x} from {fid.sa:#x}"):
            self.stats["requests_nacked"] += 1
            self._send_protocol(*j1939.nack_frame(pgn, fid.da, fid.sa))

    def _answer_request(self, pgn: int, message: str, sa: int, requester: int) -> None:
        data = self._request_payload(message)
        if data is None:
            return
        if self._tp is None:  # cannot send multi-packet: say so
            self._count("tp_unavailable", f"{message} requested: {TP_MISSING}")
            self.stats["requests_nacked"] += 1
            self._send_protocol(*j1939.nack_frame(pgn, sa, requester))
            return
        if self._tp.send(pgn, sa, data, da=requester):
            self.stats["requests_answered"] += 1
            self.stats["tp_sent"] += 1
        else:
            self._count("tx_refused", f"{message}: transport session busy")

    def _request_payload(self, message: str) -> bytes | None:
        """Role hook: payload of an on-request message."""
        return None

    def _tp_accepts(self, pgn: int, sa: int) -> bool:
        """Role hook: a multi-packet transfer of `pgn` from `sa` is one we expect (else it is refused)."""
        return False

    def _on_tp_message(self, pgn: int, sa: int, data: bytes) -> None:
        msg = self.codec.by_pgn(pgn)
        if msg is None:
            self._count("rx_unknown_id", f"multi-packet PGN {pgn:#x} from {sa:#x}")
            return
        try:
            values = self.codec.decode_payload(msg.name, data)
        except CodecError as exc:
            self._count(f"rx_{exc.reason}", f"multi-packet {exc}")
            return
        with self._lock:
            self.stats["tp_received"] += 1
            self._on_multipacket(msg.name, values, sa)

    def _on_multipacket(self, message: str, values: dict, sa: int) -> None:
        """Role hook: a reassembled multi-packet message arrived (under the lock)."""

    def request(self, message: str, da: int, requester: str | None = None) -> bool:
        """Send a Request (PGN 59904) for `message` to `da` from one of our nodes."""
        node = requester or self.config.requester or next(iter(self.config.nodes))
        sa = self.config.nodes[node].address
        if not self._nodes[sa].held:
            return False
        self._send_protocol(*j1939.request_frame(self.codec.pgn(message), sa, da))
        return True

    # --- service thread ------------------------------------------------------------
    def _service_loop(self) -> None:
        next_state_check = 0.0
        while not self._stop_evt.wait(SERVICE_PERIOD_S):
            try:
                now = self._clock()
                with self._lock:
                    self._service_tick(now)
                    self._flush(now)
                    self._check_timeouts(now)
                    self._tp_rx.expire(now)
                if now >= next_state_check:
                    next_state_check = now + 0.1
                    self._check_bus_state()
            except Exception as exc:
                self._count("service_errors", repr(exc))
                log.exception("CAN service loop")

    def _service_tick(self, now: float) -> None:
        """Role hook: the service thread's turn, before the flush (called under the lock)."""

    def _check_timeouts(self, now: float) -> None:
        for slot in self._rx.values():
            stale = slot.last_rx is None or now - slot.last_rx > slot.timeout_s
            if stale and not slot.stale and slot.watch:
                self._count("rx_timeouts", f"{slot.message} silent for more than {slot.timeout_s:.3g} s")
            slot.stale = stale

    def _check_bus_state(self) -> None:
        try:
            state = self.bus.state
        except Exception:
            return
        off = state == can.BusState.ERROR
        if off and not self._bus_off_state:
            self._count("bus_off", "bus state ERROR")
        self._bus_off_state = off

    def _fresh(self, slot: RxSlot | None, now: float) -> bool:
        return slot is not None and slot.fresh(now)

    def _rx_slot(self, message: str) -> RxSlot | None:
        try:
            return self._rx.get(self.codec.pgn(message))
        except KeyError:
            return None

    # --- status ------------------------------------------------------------------
    def _count(self, key: str, detail: str = "") -> None:
        self.stats[key] = self.stats.get(key, 0) + 1
        self._last_event[key] = self._clock()
        if detail:
            self._last_detail[key] = detail
            log.debug("%s: %s", key, detail)

    def _recent(self, key: str, now: float, hold: float) -> bool:
        t = self._last_event.get(key)
        return t is not None and now - t <= hold

    def status(self) -> Status:
        """(level, message, key-values) for /diagnostics; cheap, call at ~1 Hz. The values: every counter,
        each node's address, the age of every RX message and its counts (`rx <MESSAGE>`: rx.RX_KINDS)."""
        now = self._clock()
        errors: list[str] = []
        warns: list[str] = []
        with self._lock:
            self._status_lines(now, errors, warns)
            self._role_status(now, errors, warns)
            hold = self.config.warn_hold_s
            quiet = () if self.config.warn_on_unknown_id else ("rx_unknown_id",) + FOREIGN
            keys = [k for k in MALFORMED + FOREIGN + HELD + CALLER_REJECTS + (
                "tx_refused", "tx_encode_errors", "tp_unavailable", "tp_timeouts", "tp_aborted", "requests_dropped",
                "rx_internal_errors", "service_errors") if k not in quiet]
            bad = [k for k in keys if self._recent(k, now, hold)]
            if bad:
                warns.append("rejected: " + ", ".join(f"{k}={self.stats[k]} ({self._last_detail.get(k, '')})"
                                                      for k in bad))
            values = self._status_values(now)
        level = Level.ERROR if errors else Level.WARN if warns else Level.OK
        return Status(level, "; ".join(errors + warns) or "ok", values)

    def _status_lines(self, now: float, errors: list, warns: list) -> None:
        """The role's own faults: the bus, the addresses, send errors, silent RX messages."""
        if self._bus_lost is not None:
            errors.append(f"bus lost: {self._bus_lost}")
        if not self._running:
            warns.append("not started" if self._started_at is None else "stopped")
        for ns in self._nodes.values():
            if ns.lost:
                errors.append(f"address {ns.node.address:#04x} ({ns.node.name}) lost to another node")
        if self._bus_off_frame or self._bus_off_state or self._recent("bus_off", now, TX_ERROR_HOLD_S):
            errors.append("bus-off")
        if self._recent("tx_errors", now, TX_ERROR_HOLD_S):
            errors.append(f"send errors ({self.stats['tx_errors']}): {self._last_detail.get('tx_errors', '')}")
        if not self._running:
            return
        for slot in self._rx.values():
            if not slot.watch or self._fresh(slot, now):
                continue
            if slot.last_rx is None:
                if now - self._started_at <= self.config.startup_grace_s:
                    warns.append(f"waiting for {slot.message}")
                else:
                    errors.append(f"no {slot.message} received")
            else:
                errors.append(f"{slot.message} silent for {now - slot.last_rx:.2f} s")

    def _status_values(self, now: float) -> dict[str, str]:
        values = {k: str(v) for k, v in self.stats.items()}
        values["tx_frames"] = str(self.stats["tx_frames"] + sum(self._periodic_sent(s, now) for s in self._tx.values()))
        end = now if self._running or self._stopped_at is None else self._stopped_at
        values.update({f"{CYCLE_TX_PREFIX}{s.message}": figures_text(s.cycles.figures(end))
                       for s in self._tx.values() if not s.kernel})
        values.update({f"{CYCLE_RX_PREFIX}{s.message}": figures_text(s.cycles.figures(end)) for s in self._rx.values()})
        if self._bus_lost is not None:
            values["bus lost"] = self._bus_lost
        values.update({f"address_{ns.node.name}": f"{a:#04x}{'' if ns.held else ' (not held)'}"
                       for a, ns in self._nodes.items()})
        for slot in self._rx.values():
            values[f"age_{slot.message}_s"] = "never" if slot.last_rx is None else f"{now - slot.last_rx:.3f}"
            values[f"{RX_COUNTS_PREFIX}{slot.message}"] = slot.counts_text()
        values["tp sessions"] = str(len(self._tp_rx.sessions))
        return values

    @staticmethod
    def _periodic_sent(slot: _TxSlot, now: float) -> int:
        """The periodic frames of a TX slot on the bus: counted as sent (thread tasks), or as the kernel's
        schedule has them since the task started (SocketCAN BCM: one at the start, then one a period)."""
        running = 0 if slot.kernel_since is None else int((now - slot.kernel_since) / slot.period_s) + 1
        return slot.cycles.count + slot.kernel_sent + running

    def rx_counts(self) -> dict[str, dict[str, int]]:
        """Per RX message: its counts (rx.RX_KINDS)."""
        with self._lock:
            return {slot.message: dict(slot.counts) for slot in self._rx.values()}

    def _role_status(self, now: float, errors: list, warns: list) -> None:
        """Role hook for extra status lines (called under the lock)."""
