"""`intarder bag info`: what a bag holds (time span, per topic type, count, rate; for the CAN topics,
/can/tx and /can/rx, also per message ID)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from intarder_ros.bags.can_frames import CAN_FRAME_TYPE, per_id
from intarder_ros.bags.reader import open_bag


@dataclass
class TopicInfo:
    name: str
    type: str
    count: int = 0
    first_ns: int = 0
    last_ns: int = 0
    by_id: dict[int, tuple[int, float]] | None = None  # can_msgs/msg/Frame: ID -> (frames, rate [Hz])

    @property
    def rate_hz(self) -> float:
        """Mean rate: (count - 1) intervals over the first-to-last span; 0 if undefined."""
        span = (self.last_ns - self.first_ns) * 1e-9
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


@dataclass
class BagInfo:
    path: Path
    storage_file: Path
    size_bytes: int
    start_ns: int
    end_ns: int
    message_count: int
    topics: list[TopicInfo] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def as_dict(self) -> dict:
        return {
            "path": str(self.path),
            "size_bytes": self.size_bytes,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration_s,
            "message_count": self.message_count,
            "topics": [
                {"name": t.name, "type": t.type, "count": t.count, "rate_hz": t.rate_hz}
                | ({} if t.by_id is None else {"ids": {f"0x{i:X}": {"count": n, "rate_hz": r} for i, (n, r) in t.by_id.items()}})
                for t in self.topics
            ],
        }


def bag_info(path: str | Path) -> BagInfo:
    """Read the whole bag once (which also checks that every chunk is readable).

    Counts and rates come from the messages themselves, not only from the
    index, so a bag whose metadata disagrees with its data is caught here.
    """
    with open_bag(path) as bag:
        topics = {name: TopicInfo(name, typ) for name, (typ, _) in bag.topics().items()}
        frames: dict[str, tuple[list, list]] = {t: ([], []) for t, i in topics.items() if i.type == CAN_FRAME_TYPE}
        for msg in bag.messages():
            info = topics[msg.topic]
            if info.count == 0:
                info.first_ns = msg.timestamp_ns
            info.last_ns = msg.timestamp_ns
            info.count += 1
            if msg.topic in frames:
                frames[msg.topic][0].append(bag.decode(msg).id)
                frames[msg.topic][1].append(msg.timestamp_ns)
        for topic, (ids, times) in frames.items():
            topics[topic].by_id = per_id(ids, times)
        files = [bag.path] if bag.path.is_file() else [p for p in bag.path.iterdir() if p.is_file()]
        counted = sum(t.count for t in topics.values())
        starts = [t.first_ns for t in topics.values() if t.count]
        ends = [t.last_ns for t in topics.values() if t.count]
        return BagInfo(
            path=bag.path,
            storage_file=bag.file,
            size_bytes=sum(p.stat().st_size for p in files),
            start_ns=min(starts, default=0),
            end_ns=max(ends, default=0),
            message_count=counted,
            topics=sorted(topics.values(), key=lambda t: t.name),
        )


def _stamp(ns: int) -> str:
    """Seconds with ns digits; for wall-clock bags also the UTC date."""
    text = f"{ns / 1e9:.9f} s"
    if ns > 10**18:  # after 2001: a wall-clock stamp, not sim time
        import datetime

        date = datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.timezone.utc)
        text += f" ({date:%Y-%m-%d %H:%M:%S.%f} UTC)"
    return text


def format_info(info: BagInfo) -> str:
    width = max([len(t.name) for t in info.topics] + [5])
    twidth = max([len(t.type) for t in info.topics] + [4])
    lines = [
        f"bag:       {info.path}",
        f"file:      {info.storage_file.name} ({info.size_bytes / 1e6:.1f} MB)",
        f"duration:  {info.duration_s:.3f} s",
        f"start:     {_stamp(info.start_ns)}",
        f"end:       {_stamp(info.end_ns)}",
        f"messages:  {info.message_count}",
        f"{'topic':<{width}}  {'type':<{twidth}}  {'count':>9}  {'rate [Hz]':>9}",
    ]
    for t in info.topics:
        lines.append(f"{t.name:<{width}}  {t.type:<{twidth}}  {t.count:>9}  {t.rate_hz:>9.2f}")
        for can_id, (count, rate) in (t.by_id or {}).items():  # a CAN topic: per message ID
            lines.append(f"{'':<{width}}  {f'  id 0x{can_id:X}':<{twidth}}  {count:>9}  {rate:>9.2f}")
    return "\n".join(lines)
