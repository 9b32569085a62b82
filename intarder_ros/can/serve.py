"""`intarder can serve`: one CAN bus that several processes (or PCs) join, over WebSocket.

python-can-remote's server hosts python-can's in-process `virtual` bus (channel
"intarder"); every client that connects (`--can remote:ws://HOST:PORT/`) gets
its own bus object on that channel, so every client sees the frames of every
other client, as on a wire. No kernel CAN module is needed.

The server has NO authentication and no encryption: whoever reaches the port
reads and sends frames. It therefore binds 127.0.0.1 unless told otherwise;
never let it listen on a vehicle or office network without a firewall (and
then only on a dedicated bench link). Two changes to the library's server:
- a request carrying an `Origin` header (what every web browser sends) is
  refused, so a web page open in a browser on this machine cannot join the
  bus through 127.0.0.1; the library's trace web page is not served;
- the clients' buses are fixed to `virtual` on our channel with
  `receive_own_messages` off: a client cannot make the server open another
  interface (a client's own config is merged under ours).
"""
from __future__ import annotations

import ipaddress
import logging
import signal
import sys
import threading

from ..exit_codes import ExitCode
from .bus import DEFAULT_REMOTE_PORT, DEFAULT_VIRTUAL_CHANNEL

DEFAULT_HOST = "127.0.0.1"
log = logging.getLogger(__name__)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def make_server(host: str = DEFAULT_HOST, port: int = DEFAULT_REMOTE_PORT, channel: str = DEFAULT_VIRTUAL_CHANNEL):
    """A python-can-remote server for one virtual bus, bound to host:port (port 0: any free port).
    Raises OSError when the address is in use or cannot be bound. Call serve_forever() on it."""
    from can_remote.server import ClientRequestHandler, RemoteServer

    class Handler(ClientRequestHandler):
        def do_GET(self):
            if self.headers.get("Origin") is not None:
                self.send_error(403, "browsers are refused: this CAN bus server has no authentication")
                return
            if self.headers.get("Upgrade", "").lower() != "websocket":
                self.send_error(404, "a python-can-remote CAN bus: connect with interface 'remote'")
                return
            self.start_websocket()

    class Server(RemoteServer):
        def handle_error(self, request, client_address):  # one line, not the socketserver traceback
            exc = sys.exc_info()[1]
            log.warning("client %s: %s: %s", client_address[0], type(exc).__name__, exc)

    server = Server(host, port, interface="virtual", channel=channel, receive_own_messages=False)
    server.RequestHandlerClass = Handler
    return server


def _quiet_thread_errors(args) -> None:
    """A client that vanished (SIGKILL, unplugged) breaks the library's send thread: one line, no traceback."""
    log.warning("client connection ended: %s: %s", args.exc_type.__name__, args.exc_value)


def serve(host: str = DEFAULT_HOST, port: int = DEFAULT_REMOTE_PORT, channel: str = DEFAULT_VIRTUAL_CHANNEL,
          say=print) -> int:
    """Serve until SIGINT/SIGTERM; 0 when stopped, 2 (one line) when the address cannot be bound."""
    logging.basicConfig(format="%(asctime)s intarder can serve: %(message)s", level=logging.WARNING)
    try:
        server = make_server(host, port, channel)  # its own start-up lines (a browser link) are not said
    except OSError as exc:
        say(f"intarder can serve: error: cannot listen on {host}:{port}: {exc.strerror or exc} "
            "(another server on that port? choose one with --port N)", file=sys.stderr)
        return ExitCode.BAD_INPUT
    threading.excepthook = _quiet_thread_errors
    logging.getLogger("can_remote").setLevel(logging.INFO)  # clients connecting and leaving
    url = f"ws://{host}:{server.server_port}/"
    say(f"intarder can serve: CAN bus virtual:{channel} at {url} - join with --can remote:{url}", flush=True)
    if not is_loopback(host):
        say(f"intarder can serve: WARNING: listening on {host}, beyond loopback; the server has no "
            "authentication: anyone who reaches this port reads and sends frames", file=sys.stderr, flush=True)

    def stop(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, stop)
    try:
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        server.server_close()
    say("intarder can serve: stopped", flush=True)
    return 0


def main(argv=None) -> int:
    """`python -m intarder_ros.can.serve [--port N] [--host H]`: the same as `intarder can serve`,
    without loading the other commands (the benchmark and the tests start it this way)."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m intarder_ros.can.serve", description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, default=DEFAULT_REMOTE_PORT)
    ap.add_argument("--host", default=DEFAULT_HOST)
    ap.add_argument("--channel", default=DEFAULT_VIRTUAL_CHANNEL)
    a = ap.parse_args(argv)
    if not 0 <= a.port <= 65535:
        print(f"intarder can serve: error: --port {a.port}: valid 0 .. 65535 (0: any free port)", file=sys.stderr)
        return ExitCode.BAD_INPUT
    return serve(a.host, a.port, a.channel)


if __name__ == "__main__":
    sys.exit(main())
