"""A Foxglove WebSocket client written for the tests, on the `websockets` library.

It speaks the protocol itself (the SDK's client code is not used): it offers
the subprotocol, reads serverInfo and advertise, sends subscribe (JSON) and
reads the binary message data (opcode 0x01, uint32 subscription id, uint64
log time, payload). CDR payloads are decoded with rosbags from the advertised
ros2msg schema, JSON payloads with json.
"""
from __future__ import annotations

import asyncio
import json
import struct
import threading
import time
from dataclasses import dataclass, field

import websockets
from rosbags.typesys import get_types_from_msg

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


def types_from_ros2msg(schema_name: str, text: str) -> dict:
    """rosbags type definitions from a ros2msg schema (main type, then `MSG: pkg/Name` sections)."""
    parts = text.split("=" * 80 + "\n")
    types = dict(get_types_from_msg(parts[0], schema_name))
    for part in parts[1:]:
        head, _, body = part.partition("\n")
        name = head.removeprefix("MSG: ").strip()
        pkg, _, base = name.rpartition("/")
        types.update(get_types_from_msg(body, f"{pkg}/msg/{base}" if "/msg/" not in name else name))
    return types


@dataclass
class Received:
    topic: str
    log_time_ns: int
    payload: bytes
    wall_s: float


@dataclass
class Session:
    """What one connection saw: server info, channels by topic, messages by topic."""
    subprotocol: str | None = None
    server_info: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)  # topic -> advertised channel
    messages: dict = field(default_factory=dict)  # topic -> [Received]
    closed_by_server: bool = False

    def decode(self, topic: str) -> list:
        """(log_time_ns, message) per message: a dict for JSON, a rosbags object for CDR."""
        c = self.channels[topic]
        if c["encoding"] == "json":
            return [(m.log_time_ns, json.loads(m.payload)) for m in self.messages.get(topic, [])]
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.EMPTY)
        store.register(types_from_ros2msg(c["schemaName"], c["schema"]))
        return [(m.log_time_ns, store.deserialize_cdr(m.payload, c["schemaName"]))
                for m in self.messages.get(topic, [])]


async def _read_advertised(ws, session: Session, settle_s: float) -> None:
    end = time.monotonic() + settle_s
    while time.monotonic() < end:
        try:
            raw = await asyncio.wait_for(ws.recv(), timeout=max(0.01, end - time.monotonic()))
        except asyncio.TimeoutError:
            break
        if isinstance(raw, bytes):
            continue
        msg = json.loads(raw)
        if msg["op"] == "serverInfo":
            session.server_info = msg
        elif msg["op"] == "advertise":
            for c in msg["channels"]:
                session.channels[c["topic"]] = c


async def _session(url: str, topics, duration_s: float, settle_s: float, stop: threading.Event,
                   session: Session) -> None:
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        session.subprotocol = ws.subprotocol
        await _read_advertised(ws, session, settle_s)
        wanted = [t for t in (topics if topics is not None else session.channels) if t in session.channels]
        by_sub = {i: t for i, t in enumerate(wanted, 1)}
        if by_sub:
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": session.channels[t]["id"]} for i, t in by_sub.items()]}))
        end = time.monotonic() + duration_s
        while time.monotonic() < end and not stop.is_set():
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=0.2)
            except asyncio.TimeoutError:
                continue
            except websockets.ConnectionClosed:  # the server stopped (the end of the run)
                session.closed_by_server = True
                return
            if isinstance(raw, bytes) and raw[0] == MESSAGE_DATA:
                sub, t_ns = struct.unpack_from("<IQ", raw, 1)
                topic = by_sub[sub]
                session.messages.setdefault(topic, []).append(Received(topic, t_ns, raw[13:], time.monotonic()))
            elif isinstance(raw, str):
                msg = json.loads(raw)
                if msg["op"] == "advertise":
                    for c in msg["channels"]:
                        session.channels[c["topic"]] = c


def connect_and_listen(url: str, topics=None, duration_s: float = 10.0, settle_s: float = 1.0,
                       stop: threading.Event | None = None) -> Session:
    """Connect, read the advertisements for settle_s, subscribe `topics` (None: every channel),
    collect messages until duration_s or `stop`."""
    session = Session()
    asyncio.run(_session(url, topics, duration_s, settle_s, stop or threading.Event(), session))
    return session


class Background:
    """connect_and_listen in a thread: start(), then stop() returns the Session."""

    def __init__(self, url: str, topics=None, duration_s: float = 600.0, retry_s: float = 30.0):
        self.stop_event = threading.Event()
        self.session = None
        self.error = None

        def run():
            end = time.monotonic() + retry_s
            while not self.stop_event.is_set():
                try:
                    self.session = connect_and_listen(url, topics, duration_s, stop=self.stop_event)
                    return
                except OSError as err:  # not serving yet
                    self.error = err
                    if time.monotonic() > end:
                        return
                    time.sleep(0.2)

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()

    def stop(self) -> Session | None:
        self.stop_event.set()
        self.thread.join(timeout=10.0)
        return self.session
