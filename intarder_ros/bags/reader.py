"""Open rosbag2 bags for reading, with errors that name the file and the cause.

`open_bag(path)` accepts a bag folder (metadata.yaml + storage file) or a
single .mcap / .db3 file (what is left when the recorder could not write
metadata.yaml). Messages come out raw (CDR bytes) in time order; `decode`
turns them into rosbags message objects using the ROS 2 Jazzy type store,
plus any type whose definition the bag carries, and can_msgs/msg/Frame (can_frames.py).
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

from intarder_ros.bags import can_frames
from intarder_ros.bags.errors import BagError
from intarder_ros.yamlfile import UniqueKeyLoader


@dataclass(frozen=True)
class RawMessage:
    topic: str
    msgtype: str
    timestamp_ns: int  # bag time (receive time or header stamp, see doc/bags.md)
    data: bytes  # CDR


class Bag:
    """A bag opened for reading; use as a context manager."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"bag {self.path} not found")
        if self.path.is_dir() and not (self.path / "metadata.yaml").exists():
            stores = sorted(self.path.glob("*.mcap")) + sorted(self.path.glob("*.db3"))
            hint = (
                f"; the recorder did not close this bag (killed, crashed or disk full): "
                f"try the storage file itself ({stores[0]}) or `ros2 bag reindex` on a ROS install"
                if stores else ""
            )
            raise BagError(f"{self.path / 'metadata.yaml'} is missing: not a complete rosbag2 bag{hint}")
        if self.path.is_dir():
            _check_metadata(self.path / "metadata.yaml")
        self.file = self._storage_file()
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except (ReaderError, OSError, ValueError) as err:
            raise BagError(f"cannot read bag {self.file}: {_cause(err)}") from None
        except Exception as err:  # rosbags' parsers raise many kinds on bad bytes
            raise BagError(f"cannot read bag {self.file}: corrupted ({type(err).__name__}: {err})") from None
        self.connections = list(self._reader.connections)
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self._register_bag_types()
        can_frames.register(self.typestore)  # /can/tx, /can/rx of a bag that lacks the definition

    def _storage_file(self) -> Path:
        if self.path.is_file():
            return self.path
        files = sorted(self.path.glob("*.mcap")) + sorted(self.path.glob("*.db3"))
        return files[0] if len(files) == 1 else self.path

    def _register_bag_types(self) -> None:
        """Add the definitions the bag carries for types the Jazzy store lacks."""
        for conn in self.connections:
            if conn.msgtype in self.typestore.fielddefs or not conn.msgdef.data:
                continue
            try:
                if conn.msgdef.format == MessageDefinitionFormat.MSG:
                    types = get_types_from_msg(conn.msgdef.data, conn.msgtype)
                else:
                    types = {}
                    for part in conn.msgdef.data.split("=" * 80 + "\n"):
                        if part.startswith("IDL: "):
                            types.update(get_types_from_idl(part.split("\n", 1)[1]))
                self.typestore.register(types)
            except Exception:  # an unusable definition: decode() reports the type as unknown
                pass

    # -- summary ------------------------------------------------------------
    @property
    def start_ns(self) -> int:
        return self._reader.start_time if self._reader.message_count else 0

    @property
    def end_ns(self) -> int:
        """Time stamp of the last message (rosbags' end_time is one past it)."""
        return self._reader.end_time - 1 if self._reader.message_count else 0

    @property
    def message_count(self) -> int:
        return self._reader.message_count

    def topics(self) -> dict[str, tuple[str, int]]:
        """topic -> (message type, message count), as the bag's index says."""
        out: dict[str, tuple[str, int]] = {}
        for conn in self.connections:
            typ, count = out.get(conn.topic, (conn.msgtype, 0))
            out[conn.topic] = (typ, count + conn.msgcount)
        return out

    # -- messages -----------------------------------------------------------
    def messages(self, topics: Sequence[str] | None = None) -> Iterator[RawMessage]:
        """Raw messages in time order, of all topics or of the given ones."""
        conns = self.connections
        if topics is not None and not topics:
            return
        if topics is not None:
            known = {c.topic for c in conns}
            if missing := [t for t in topics if t not in known]:
                raise BagError(f"topic(s) {', '.join(missing)} not in bag {self.file}; it has {', '.join(sorted(known))}")
            conns = [c for c in conns if c.topic in topics]
        count = 0
        try:
            for conn, t_ns, data in self._reader.messages(connections=conns):
                yield RawMessage(conn.topic, conn.msgtype, t_ns, data)
                count += 1
        except (ReaderError, OSError) as err:
            raise BagError(f"cannot read bag {self.file} after {count} messages: {_cause(err)}") from None
        except Exception as err:  # decompression and parse errors of damaged chunks
            raise BagError(
                f"bag {self.file} is corrupted after {count} messages ({type(err).__name__}: {err})"
            ) from None

    def check_type(self, msgtype: str, topic: str = "") -> None:
        if msgtype not in self.typestore.fielddefs:
            where = f" on topic {topic}" if topic else ""
            raise BagError(
                f"unknown message type {msgtype}{where} in {self.file}: not a ROS 2 Jazzy type "
                f"and the bag carries no usable definition of it"
            )

    def decode(self, msg: RawMessage):
        """The message as a rosbags object (fields as attributes, arrays as numpy)."""
        self.check_type(msg.msgtype, msg.topic)
        try:
            return self.typestore.deserialize_cdr(msg.data, msg.msgtype)
        except Exception as err:
            raise BagError(
                f"a {msg.msgtype} message on {msg.topic} in {self.file} (t={msg.timestamp_ns} ns) "
                f"cannot be decoded: corrupted ({type(err).__name__}: {err})"
            ) from None

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _check_metadata(meta: Path) -> None:
    """BagError in one line (file, line, problem) for a metadata.yaml that is not rosbag2 metadata YAML.

    rosbags reports a YAML error over several lines ("in <unicode string>", a caret, a URL); this
    check reads the small file first and says it in one.
    """
    try:
        text = meta.read_bytes().decode("utf-8-sig")
    except OSError as err:
        raise BagError(f"{meta}: cannot read: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise BagError(f"{meta}: not UTF-8 text (byte {err.start} cannot be decoded)") from None
    try:
        doc = yaml.load(text, Loader=UniqueKeyLoader)
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        where = "" if mark is None else f" line {mark.line + 1}, column {mark.column + 1}:"
        what = " ".join(", ".join(x for x in (err.context, err.problem) if x).split())
        raise BagError(f"{meta}:{where} not valid YAML: {what}") from None
    except (yaml.YAMLError, RecursionError) as err:
        raise BagError(f"{meta}: not valid YAML: {' '.join(str(err).split()) or 'nested too deeply'}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("rosbag2_bagfile_information"), dict):
        raise BagError(f"{meta}: not rosbag2 metadata: no rosbag2_bagfile_information mapping at top level")


def _cause(err: Exception) -> str:
    text = str(err)
    if "end magic" in text or "seems to be empty" in text:
        text += " (the file is truncated: the recorder did not close it)"
    return text


def open_bag(path: str | Path) -> Bag:
    """Open a bag folder or a single .mcap/.db3 file; raises BagError."""
    return Bag(path)
