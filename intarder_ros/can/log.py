"""`--can-log FILE`: every frame on the bus, in a format python-can and CAN tools read.

The format follows the suffix, through python-can's writers: `.log` candump
(can-utils), `.asc` Vector ASCII, `.blf` Vector binary, `.trc` PEAK, `.csv`.
Read back with `can.LogReader(FILE)`.

A frame without a channel of its own (python-can-remote's frames carry none) is written on the channel
the log was opened for: in a `.log` line the bus's spec (`remote:ws://127.0.0.1:54701/`), not
python-can's default `vcan0`; `.asc`, `.blf` and `.trc` number their channels.

The recorder opens its *own* bus on the same interface and channel, like
candump: on `virtual` and SocketCAN it then sees the frames of every role,
including their periodic frames; on `remote` it is one more client of the
bus server and sees every other client's frames. Interfaces that allow one handle per
channel (PCAN) cannot do that: pass the role's bus opened with
`receive_own_messages=True` to a role as a listener instead (see
:class:`CanLogWriter`).
"""
from __future__ import annotations

import copy
import threading
import time
from pathlib import Path

import can
from can.util import channel2int

# BLF stores a frame's channel number + 1 as an unsigned 16-bit number; python-can takes the number
# from the channel name's trailing digits ("can0" -> 0), so a name like "bench-82267" overflows it
BLF_MAX_CHANNEL = 0xFFFF - 1


class CanLogWriter(can.Listener):
    """A listener writing each frame it gets to `path` (thread-safe). channel: the name a `.log` (candump)
    line gives a frame that has no channel of its own (default: python-can's "vcan0")."""

    def __init__(self, path: str | Path, channel: str | None = None):
        self.path = Path(path)
        named = channel is not None and self.path.suffix.lower() == ".log"
        self._writer = can.Logger(str(self.path), **({"channel": str(channel)} if named else {}))
        self._blf = isinstance(self._writer, can.BLFWriter)
        self._lock = threading.Lock()
        self.frames = 0
        self._closed = False

    def on_message_received(self, msg: can.Message) -> None:
        if self._blf and not 0 <= (channel2int(msg.channel) or 0) <= BLF_MAX_CHANNEL:
            msg = copy.copy(msg)
            msg.channel = None  # no BLF channel number in its name: the file's own channel (1)
        with self._lock:
            if not self._closed:
                self._writer.on_message_received(msg)
                self.frames += 1

    def on_error(self, exc: Exception) -> None:
        """The recorder's own bus failed (python-can's Notifier asks its listeners; an error nobody takes
        is raised in the Notifier's thread, a traceback): the log keeps what it has, and the roles, on
        their own bus, name the lost bus; not spinning on a dead interface."""
        from .bus import is_bus_lost

        time.sleep(0.2 if is_bus_lost(exc) else 0.05)

    def stop(self) -> None:
        with self._lock:
            if not self._closed:
                self._closed = True
                self._writer.stop()


class CanLogRecorder:
    """Record all traffic of a channel to `path` from a bus of its own.

    Parameters
    ----------
    path : output file; the suffix picks the format (.log, .asc, .blf, ...).
    bus : an already open bus to read from (the recorder shuts it down on stop
        only if it opened it); or give `interface` and `channel` (and
        python-can bus keyword arguments) to open one.
    """

    def __init__(self, path: str | Path, bus: can.BusABC | None = None, *,
                 interface: str | None = None, channel=None, **bus_kwargs):
        self._own_bus = bus is None
        if bus is None and interface == "remote":  # a client of its own on the bus server, like candump
            from .bus import open_remote

            bus = open_remote(channel, **bus_kwargs)
        self.bus = bus if bus is not None else can.Bus(interface=interface, channel=channel, **bus_kwargs)
        # the bus's spec names a frame that comes without a channel (remote): "remote:ws://127.0.0.1:54701/"
        name = f"{interface}:{channel}" if interface and channel else (interface or channel)
        self.writer = CanLogWriter(path, channel=name)
        self._notifier = can.Notifier(self.bus, [self.writer], timeout=0.1)

    @property
    def frames(self) -> int:
        return self.writer.frames

    def stop(self) -> None:
        """Flush and close the file (and the bus if the recorder opened it)."""
        if self._notifier is not None:
            self._notifier.stop(timeout=10.0)  # also stops (flushes) the writer; its reader thread ends first
            self._notifier = None
            if self._own_bus:
                self.bus.shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
