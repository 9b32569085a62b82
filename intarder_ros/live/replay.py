"""`intarder bag play BAG --live`: serve a recorded run on the live view's server, no ROS.

The bag's messages go straight from the file to LiveServer.feed at the bag's
pace (times `rate`), with the player's timing (bags/timeline.py): the same
channels, decimation and log times as a live graph, for every topic of the
bag (types the Jazzy store lacks are served from the definitions the bag
carries). Nothing is published on DDS.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..bags import timeline
from ..bags.errors import BagError
from ..bags.reader import open_bag
from .server import LiveServer


@dataclass
class ServeResult:
    fed: int = 0
    served: int = 0
    worst_late_s: float = 0.0
    topics: list[str] = field(default_factory=list)
    waited_s: float = 0.0


def wait_for_client(server: LiveServer, timeout_s: float, poll_s: float = 0.05) -> float:
    """Up to timeout_s until a client subscribed to a channel; returns the time waited [s]."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s and not server.wanted():
        time.sleep(poll_s)
    return time.monotonic() - t0


def settle(server: LiveServer, quiet_s: float, most_s: float = 10.0, poll_s: float = 0.05) -> None:
    """Until no new channel subscription came for quiet_s (at most most_s): a client subscribes to its
    channels one by one, and a message fed before a channel's subscription is lost to it (seen on a
    loaded host: the signals channel of the first 10 Hz message)."""
    end = time.monotonic() + most_s
    n, since = server.subscribed_channels(), time.monotonic()
    while time.monotonic() < end and time.monotonic() - since < quiet_s:
        time.sleep(poll_s)
        m = server.subscribed_channels()
        if m != n:
            n, since = m, time.monotonic()


def serve_bag(bag_path: str | Path, server: LiveServer, *, rate: float = 1.0, topics: Sequence[str] | None = None,
              loop: bool = False, delay_s: float = 0.5, wait_for_client_s: float = 0.0,
              ok=lambda: True) -> ServeResult:
    """Serve a bag on a started LiveServer; returns what was fed and served."""
    if rate <= 0:
        raise BagError(f"--rate must be > 0, got {rate}")
    with open_bag(bag_path) as bag:
        conns = [c for c in bag.connections if topics is None or c.topic in topics]
        if topics is not None and (missing := sorted(set(topics) - {c.topic for c in conns})):
            raise BagError(f"topic(s) {', '.join(missing)} not in bag {bag.file}")
        selected = sorted({c.topic for c in conns})
        server.add_topics(((c.topic, c.msgtype) for c in conns), typestore=bag.typestore)
        result = ServeResult(topics=selected)
        result.waited_s = wait_for_client(server, wait_for_client_s)
        settle(server, delay_s)

        def feed(msg) -> None:
            result.fed += 1
            result.served += server.feed(msg.topic, msg.data, msg.timestamp_ns)

        events = timeline.looped(lambda: ((m.timestamp_ns, m) for m in bag.messages(selected)),
                                 start_ns=bag.start_ns, end_ns=bag.end_ns, rate=rate, loop=loop)
        _, result.worst_late_s = timeline.replay(events, feed, lambda t_ns: None, ok=ok)
    return result
