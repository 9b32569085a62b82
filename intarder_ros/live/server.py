"""The live view's Foxglove WebSocket server (foxglove-sdk), fed raw CDR messages.

`LiveServer.feed(topic, msgtype, data, receive_ns)` is all a source does: the
live_view node calls it from its raw ROS subscriptions, `intarder bag play
--live` from the bag. Nothing here knows ROS: a message is its CDR bytes.

Work is done only for what a client subscribed: a channel without a
subscriber costs a `has_sinks()` call; the CDR channel passes the bytes as
they are; the signals channel decodes (rosbags) and writes JSON. The 1 kHz
topics are decimated first (channels.Decimator), both channels alike.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from .. import topics as graph_topics
from . import channels as ch

DEFAULT_HOST = "127.0.0.1"  # loopback only; another address exposes the graph's signals to that network
DEFAULT_PORT = 8765  # the Foxglove app's default for a Foxglove WebSocket connection
DEFAULT_DECIMATE_HZ = 100.0


def ecu_cutback_degC() -> tuple[float, float]:
    """The ECU's cutback band (start, end) [degC] from the package's parameter file."""
    from ..models import parameter_set

    ecu = parameter_set.section("ecu")
    return float(ecu.cutback_start_degC), float(ecu.cutback_end_degC)


class LiveError(Exception):
    """The server cannot start (port in use, bad address, bad parameter): a one-line message."""


@dataclass
class _Topic:
    msgtype: str
    mirror: object  # foxglove.Channel, CDR
    signals: object | None  # foxglove.Channel, JSON
    decimator: ch.Decimator | None
    served: int = 0


@dataclass
class LiveServer:
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    decimate_hz: float = DEFAULT_DECIMATE_HZ
    cutback_degC: tuple[float, float] | None = None  # (start, end): /signals/cutback_band
    name: str = "intarder_ros live_view"
    topics: dict = field(default_factory=dict)

    def start(self) -> LiveServer:
        import foxglove

        if not 0 < self.port < 65536:
            raise LiveError(f"port {self.port}: valid 1 .. 65535")
        if not 0.0 < self.decimate_hz <= 1000.0:
            raise LiveError(f"decimate_hz {self.decimate_hz}: valid more than 0 .. 1000 [Hz]")
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=self.name, host=self.host, port=self.port, context=self.context)
        except RuntimeError as err:  # FoxgloveError: Failed to bind port: Address already in use
            why = "in use" if "in use" in str(err) else str(err).split(": ", 1)[-1]
            raise LiveError(f"port {self.port} on {self.host}: {why}; give another with --live-port "
                            f"(or the live_view parameter port)") from None
        self.port = self.server.port  # port 0: the one the OS chose
        self.cutback = None
        if self.cutback_degC is not None:
            self.cutback = self._channel(ch.CUTBACK_TOPIC, schema=ch.cutback_schema())
        return self

    def _channel(self, topic: str, **kwargs):
        import foxglove

        return foxglove.Channel(topic, context=self.context, **kwargs)

    def add_topic(self, topic: str, msgtype: str, typestore=None) -> None:
        """Advertise `topic` (CDR, and its signals if it has them); the types come from rosbags' store."""
        import foxglove

        if topic in self.topics:
            return
        schema = foxglove.Schema(name=msgtype, encoding="ros2msg",
                                 data=ch.ros2msg_schema(msgtype, typestore).encode())
        meta = {"ros_type": msgtype}
        dec = None
        if ch.is_fast(topic):
            meta["decimated_to_hz"] = f"{self.decimate_hz:g}"
            dec = ch.Decimator(round(1e9 / self.decimate_hz))
        mirror = self._channel(topic, message_encoding="cdr", schema=schema, metadata=meta)
        signals = None
        if ch.has_signals(topic) and msgtype == _graph_type(topic):
            signals = self._channel(ch.signals_topic(topic), schema=ch.signals_schema(topic),
                                    metadata={"source": topic, **meta})
        self.topics[topic] = _Topic(msgtype, mirror, signals, dec)

    def add_topics(self, pairs: Iterable[tuple[str, str]], typestore=None) -> None:
        for topic, msgtype in pairs:
            self.add_topic(topic, msgtype, typestore)

    def wanted(self) -> set[str]:
        """The topics that a client subscribed to (one of their channels)."""
        out = {t for t, c in self.topics.items()
               if c.mirror.has_sinks() or (c.signals is not None and c.signals.has_sinks())}
        if self.cutback is not None and self.cutback.has_sinks() and "/cooling/state" in self.topics:
            out.add("/cooling/state")
        return out

    def subscribed_channels(self) -> int:
        """How many of the advertised channels a client subscribed to (raw, signals, the cutback band)."""
        chans = [c.mirror for c in self.topics.values()] + [c.signals for c in self.topics.values() if c.signals]
        return sum(1 for c in chans + ([self.cutback] if self.cutback is not None else []) if c.has_sinks())

    def feed(self, topic: str, data: bytes, receive_ns: int) -> bool:
        """One message of `topic` (CDR); returns whether it was served (not decimated away)."""
        t = self.topics.get(topic)
        if t is None:
            return False
        stamp = ch.log_time_ns(t.msgtype, data, receive_ns)
        if t.decimator is not None and not t.decimator.keep(stamp):
            return False
        if t.mirror.has_sinks():
            t.mirror.log(bytes(data), log_time=stamp)
        if t.signals is not None and t.signals.has_sinks():
            t.signals.log(ch.signals(topic, t.msgtype, data), log_time=stamp)
        if topic == "/cooling/state" and self.cutback is not None and self.cutback.has_sinks():
            band = dict(zip(ch.CUTBACK_FIELDS, self.cutback_degC))
            self.cutback.log({ch.STAMP_FIELD: stamp * 1e-9, **band}, log_time=stamp)
        t.served += 1
        return True

    def stop(self) -> None:
        server = getattr(self, "server", None)
        if server is not None:
            server.stop()
            self.server = None


def _graph_type(topic: str) -> str | None:
    t = graph_topics.TOPIC_BY_NAME.get(topic)
    return t.type if t else None
