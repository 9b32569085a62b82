"""Opening a python-can bus from a `--can` spec such as "socketcan:can0".

Spec: `INTERFACE[:CHANNEL]`. "virtual" (channel default "intarder") is
python-can's in-process bus: only buses of the same process see each other.
"remote:ws://HOST:PORT/" joins a bus served over WebSocket by
python-can-remote (`intarder can serve`, see serve.py): a bus that several
processes (or a second PC) share without a kernel CAN module.
"""
from __future__ import annotations

import errno
import socket
import time
from urllib.parse import urlparse

import can

DEFAULT_VIRTUAL_CHANNEL = "intarder"
DEFAULT_BITRATE = 250_000  # J1939-11 / -14: 250 kbit/s (500 kbit/s on newer trucks)
DEFAULT_REMOTE_PORT = 54701  # python-can-remote's default port
CONNECT_TIMEOUT_S = 5.0  # remote: TCP connect and WebSocket handshake
SHUTDOWN_WAIT_S = 2.0  # remote: how long shutdown waits for the server's close answer
# interfaces whose buses in different processes share one bus (what a plant graph and `intarder ecu` need)
CROSS_PROCESS = ("remote", "socketcan", "pcan", "kvaser", "vector", "ixxat", "neovi", "slcan", "serial",
                 "gs_usb", "nican", "systec", "canalystii", "etas", "nixnet")


def parse_can_spec(spec: str) -> tuple[str, str | None]:
    """("socketcan", "can0") from "socketcan:can0"; ("virtual", "intarder") from "virtual";
    ("remote", "ws://127.0.0.1:54701/") from "remote:ws://127.0.0.1:54701/"."""
    interface, _, channel = spec.strip().partition(":")
    interface = interface.lower()
    if not interface:
        raise ValueError(f"empty CAN spec {spec!r}; use e.g. virtual, socketcan:can0, pcan:PCAN_USBBUS1, "
                         f"remote:ws://127.0.0.1:{DEFAULT_REMOTE_PORT}/")
    if interface == "udp_multicast":
        raise ValueError("udp_multicast leaves the machine; use virtual (one process), remote:ws://127.0.0.1:PORT/ "
                         "(several processes) or socketcan:vcan0")
    if interface == "virtual" and not channel:
        channel = DEFAULT_VIRTUAL_CHANNEL
    if interface == "remote":
        channel = remote_url(channel, spec)
    return interface, channel or None


def remote_url(channel: str, spec: str = "") -> str:
    """The checked WebSocket URL of a remote spec (ws:// or wss://, a host and a port)."""
    url = channel.strip()
    if not url:
        raise ValueError(f"CAN spec {spec!r}: remote needs a URL, e.g. remote:ws://127.0.0.1:{DEFAULT_REMOTE_PORT}/")
    if "://" not in url:
        url = "ws://" + url
    try:
        u = urlparse(url)
        port = u.port
    except ValueError as exc:
        raise ValueError(f"CAN spec {spec or url!r}: bad URL: {exc}") from None
    if u.scheme not in ("ws", "wss") or not u.hostname or port is None:
        raise ValueError(f"CAN spec {spec or url!r}: valid remote:ws://HOST:PORT/ (or wss://), port 1 .. 65535")
    if not u.path:
        url += "/"
    return url


def check_spec(spec: str, in_process: bool = False) -> tuple[str, str | None]:
    """(interface, channel) of a `--can` spec this package can open, checked before anything starts
    (`intarder ecu`, `intarder graph --can`): one ValueError naming the spec and the valid interfaces.
    in_process: "virtual" is valid too (`graph --can virtual`: both bus roles in one process); else
    only interfaces a plant and an ECU in different processes can share (CROSS_PROCESS)."""
    interface, channel = parse_can_spec(spec)
    if interface == "virtual" and in_process:
        return interface, channel
    if interface == "virtual":
        raise ValueError("--can virtual is in-process only: the plant graph could not see this ECU; use "
                         "remote:ws://127.0.0.1:PORT/ (intarder can serve) or a real interface, e.g. socketcan:can0")
    if interface not in CROSS_PROCESS:
        valid = ("virtual",) * in_process + CROSS_PROCESS
        raise ValueError(f"--can {spec}: interface {interface!r} unknown here; valid: {', '.join(valid)}")
    return interface, channel


def probe_bus(spec: str) -> None:
    """Open and close the bus once (a remote: connect within CONNECT_TIMEOUT_S), so that a wrong
    address or a server that is not running is a one-line ValueError before ROS starts."""
    try:
        open_bus(spec).shutdown()
    except Exception as exc:  # OSError, CanError, ImportError (a driver missing): all one line
        hint = " (is `intarder can serve` running there?)" if parse_can_spec(spec)[0] == "remote" else ""
        raise ValueError(f"cannot open CAN bus {spec!r}: {' '.join(str(exc).split()) or type(exc).__name__}"
                         f"{hint}") from None


def open_bus(spec: str, bitrate: int = DEFAULT_BITRATE, **kwargs) -> can.BusABC:
    """A python-can bus for `spec`. SocketCAN takes its bitrate from `ip link`, not from here."""
    interface, channel = parse_can_spec(spec)
    if interface == "remote":
        return open_remote(channel, bitrate=bitrate, **kwargs)
    if interface in ("virtual", "socketcan"):
        return can.Bus(interface=interface, channel=channel, **kwargs)
    return can.Bus(interface=interface, channel=channel, bitrate=bitrate, **kwargs)


def open_remote(url: str, **config) -> can.BusABC:
    """Join the bus a python-can-remote server serves at `url` (see RemoteBus below).

    Raises OSError (refused, timed out, or something else listening there) or can.CanError,
    ImportError without python-can-remote."""
    cls = remote_bus_class()
    # the library's client has no connect timeout: a port that accepts and never answers would
    # block for ever; a default timeout for the sockets made here, restored at once
    old = socket.getdefaulttimeout()
    socket.setdefaulttimeout(CONNECT_TIMEOUT_S)
    try:
        bus = cls(url, **config)
    except AssertionError as exc:  # the client asserts on the HTTP upgrade answer
        raise ConnectionError(f"{url}: not a python-can-remote server ({exc or 'no WebSocket upgrade'})") from None
    except TimeoutError:
        raise TimeoutError(errno.ETIMEDOUT, f"{url}: no answer within {CONNECT_TIMEOUT_S:.0f} s") from None
    except Exception as exc:
        if isinstance(exc, (OSError, can.CanError)):
            raise
        raise ConnectionError(f"{url}: {type(exc).__name__}: {exc}") from None
    finally:
        socket.setdefaulttimeout(old)
    bus.socket.settimeout(None)  # reads wait in select(); sends block as on any bus
    return bus


_REMOTE_CLASS = None


def remote_bus_class():
    """python-can-remote's RemoteBus with three things changed (see doc/can.md, "remote"):

    - periodic sending runs in this process (python-can's thread tasks calling send()): the
      library's own periodic tasks run in the server, keyed by CAN ID (a TSC1 counter sequence of
      8 frames would collapse into its last frame) and its client's modify_data raises TypeError;
    - shutdown waits at most SHUTDOWN_WAIT_S for the server's close answer (the library's loop
      waits for ever when the server stopped answering);
    - recv after the connection closed raises BusLost (a CanOperationError naming the URL).
    """
    global _REMOTE_CLASS
    if _REMOTE_CLASS is not None:
        return _REMOTE_CLASS
    from can_remote import RemoteBus as LibraryRemoteBus
    from can_remote.websocket import WebsocketClosed

    class RemoteBus(LibraryRemoteBus):
        _send_periodic_internal = can.BusABC._send_periodic_internal

        def recv(self, timeout=None):
            try:
                return super().recv(timeout)
            except (WebsocketClosed, OSError, ValueError) as exc:
                raise self._lost(exc) from None

        def send(self, msg, timeout=None):
            try:
                super().send(msg, timeout)
            except (WebsocketClosed, OSError, ValueError) as exc:
                raise self._lost(exc) from None

        def _lost(self, exc):
            # ValueError: select() on the closed socket, or a malformed message (then not lost)
            if isinstance(exc, ValueError) and self.socket.fileno() != -1:
                return can.CanOperationError(f"{self.channel}: {exc}")
            return BusLost(f"connection to {self.channel} closed ({exc or type(exc).__name__})")

        def shutdown(self):
            if self._is_shutdown:
                return
            try:
                self.remote_protocol.close()
                end = time.monotonic() + SHUTDOWN_WAIT_S
                while time.monotonic() < end:
                    self.remote_protocol.recv(0.1)
            except Exception:  # closed (the normal end), reset or gone: nothing more to wait for
                pass
            try:
                self.socket.close()
            except OSError:
                pass
            can.BusABC.shutdown(self)

    _REMOTE_CLASS = RemoteBus
    return RemoteBus


class BusLost(can.CanOperationError):
    """The bus is gone for good (a remote server went away, an interface vanished)."""


def is_bus_lost(exc: BaseException) -> bool:
    """Whether a recv/send error means the bus is gone (not a frame-level error)."""
    if isinstance(exc, BusLost):
        return True
    if isinstance(exc, OSError):
        return exc.errno in (errno.ENETDOWN, errno.ENODEV, errno.ENXIO, errno.EBADF, errno.EPIPE,
                             errno.ECONNRESET) or isinstance(exc, ConnectionError)
    return False
