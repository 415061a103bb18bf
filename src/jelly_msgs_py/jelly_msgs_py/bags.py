"""Recordings of the twin's topics as rosbag2 bags: MCAP storage, CDR messages, the message
definitions of ROS 2 Jazzy in the file (so Foxglove, rerun and ``ros2 bag`` read it without
this package). ROS-free: `rosbags` writes and reads the bags, `mcap` recovers an unclosed one.

- Which topics a recording takes (`recorded_by_default`): every ``/jelly/*`` topic,
  ``/clock`` and ``/diagnostics``.
- `BagWriter`: raw CDR messages in, a bag folder out (``DIR/metadata.yaml``,
  ``DIR/DIR.mcap``). Messages are written in MCAP chunks; `BagWriter.flush` ends the chunk
  being filled and hands it to the operating system, so a writer killed afterwards leaves every
  message up to that flush readable. `BagWriter.close` adds the MCAP summary and
  ``metadata.yaml``.
- `Bag`: a bag folder or ``.mcap`` file opened for reading: its topics, their types and message
  counts, and its messages in log-time order (`BagMessage`, raw CDR). A folder without
  ``metadata.yaml`` is a recording whose writer did not close it (killed): its complete
  chunks are read by scanning the MCAP file (`Bag.complete` is False).

Every problem with a bag (missing, empty, not a bag, corrupt, an unknown topic) is a
`BagError` with one line naming the bag.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import NamedTuple

from jelly_msgs_py import topics as _t

#: Topics recorded when no list is given: every topic under this prefix, and ALWAYS_RECORDED.
RECORDED_PREFIX = "/jelly/"
ALWAYS_RECORDED = (_t.CLOCK, _t.DIAGNOSTICS)
METADATA_FILE = "metadata.yaml"


class BagError(ValueError):
    """A bag that cannot be written or read; the message names it and says why."""

    def __init__(self, path: str | Path, reason: str) -> None:
        super().__init__(f"{path}: {' '.join(str(reason).split())}")


class BagMessage(NamedTuple):
    topic: str
    type: str  # ROS interface name, e.g. "sensor_msgs/msg/PointCloud2"
    log_time: int  # [ns] when it was recorded (sim time for a recording of the twin)
    data: bytes  # the CDR-serialised message, as it travelled


def recorded_by_default(topic: str) -> bool:
    """True for the topics a recording takes when none are named."""
    return topic.startswith(RECORDED_PREFIX) or topic in ALWAYS_RECORDED


@functools.cache
def typestore():
    """The message definitions of ROS 2 Jazzy (the distribution the twin runs on)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def known_type(msgtype: str) -> bool:
    """True if the bag can describe ``msgtype`` (it is a message of Jazzy's standard set)."""
    return msgtype in typestore().fielddefs


class BagWriter:
    """A new bag folder at ``path`` (which must not exist) for raw CDR messages."""

    def __init__(self, path: str | Path) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

        self.path = Path(path)
        if self.path.exists():
            raise BagError(self.path, "exists already; give a new folder")
        if not self.path.parent.is_dir():
            raise BagError(self.path, f"no folder {str(self.path.parent)!r} to create it in")
        self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                              storage_plugin=StoragePlugin.MCAP)
        try:
            self._writer.open()
        except (WriterError, OSError) as err:
            raise BagError(self.path, err) from None
        self._connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Register ``topic`` of type ``msgtype``; BagError if the type is not known_type."""
        if not known_type(msgtype):
            raise BagError(self.path, f"{topic}: type {msgtype} is not a ROS 2 Jazzy message "
                           "this bag can describe")
        self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                               typestore=typestore())
        self.counts[topic] = 0

    def write(self, topic: str, log_time: int, data: bytes) -> None:
        """One message of a registered topic, ``log_time`` in ns."""
        self._writer.write(self._connections[topic], int(log_time), data)
        self.counts[topic] += 1

    def flush(self) -> None:
        """Write the messages so far as a complete MCAP chunk and hand it to the OS."""
        storage = self._writer.storage
        # rosbags keeps the chunk being filled in memory up to 1 MiB; ending it early is what
        # makes a killed writer lose at most the messages since the last flush.
        if storage.chunk.msgs:
            storage.close_chunk()
        storage.bio.flush()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.close()


class _TopicInfo(NamedTuple):
    type: str
    count: int


class Bag:
    """A bag opened for reading (see module doc); ``topics`` maps name -> (type, count)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(self.path, "no such bag (folder or .mcap file)")
        if self.path.is_dir():
            self._files = sorted(self.path.glob("*.mcap"))
            self.complete = (self.path / METADATA_FILE).exists()
            if not self.complete and not self._files:
                raise BagError(self.path, f"not a bag: no {METADATA_FILE} and no .mcap file")
        elif self.path.suffix == ".mcap":
            self._files, self.complete = [self.path], True
        else:
            raise BagError(self.path, "not a bag: a rosbag2 folder or an .mcap file is needed")
        self.topics: dict[str, _TopicInfo] = {}
        if self.complete:
            self.topics = self._index()
        else:
            for _ in self._scan(count=True):
                pass
        if not self.topics:
            raise BagError(self.path, "the bag holds no topics")

    def _reader(self):
        from rosbags.rosbag2 import Reader

        return Reader(self.path)

    def _index(self) -> dict[str, _TopicInfo]:
        try:
            with self._reader() as reader:
                return {name: _TopicInfo(info.msgtype or "", info.msgcount)
                        for name, info in reader.topics.items()}
        except Exception as err:  # noqa: BLE001 - rosbags raises many kinds for a corrupt file
            raise BagError(self.path, f"cannot read the bag: {err}") from None

    def _scan(self, wanted: set[str] | None = None, count: bool = False) -> Iterator[BagMessage]:
        """The complete records of unclosed MCAP files, in file order: reading a file stops at
        its first cut or broken record (where an interrupted writer stopped). With ``count``
        it fills ``topics``; BagError if no file holds a readable topic."""
        from mcap.exceptions import McapError
        from mcap.records import Channel, Message, Schema
        from mcap.stream_reader import StreamReader

        failure = ""
        for file in self._files:
            channels: dict[int, tuple[str, str]] = {}
            schemas: dict[int, str] = {}
            try:
                with open(file, "rb") as fh:
                    for record in StreamReader(fh).records:
                        if isinstance(record, Schema):
                            schemas[record.id] = record.name
                        elif isinstance(record, Channel):
                            channels[record.id] = (record.topic,
                                                   schemas.get(record.schema_id, ""))
                            if count:
                                self.topics.setdefault(record.topic, _TopicInfo(
                                    channels[record.id][1], 0))
                        elif isinstance(record, Message) and record.channel_id in channels:
                            topic, msgtype = channels[record.channel_id]
                            if count:
                                info = self.topics[topic]
                                self.topics[topic] = info._replace(count=info.count + 1)
                            if wanted is None or topic in wanted:
                                yield BagMessage(topic, msgtype, record.log_time,
                                                 bytes(record.data))
            except (McapError, OSError, ValueError, KeyError, IndexError, struct.error) as err:
                failure = f"{file.name}: {type(err).__name__} {err}".strip()
        if count and not self.topics:
            raise BagError(self.path, "not a readable bag: no complete MCAP record"
                           + (f" ({failure})" if failure else ""))

    def check_topics(self, names: Iterable[str]) -> list[str]:
        """``names`` as a list; BagError naming any the bag does not hold."""
        names = list(names)
        missing = [n for n in names if n not in self.topics]
        if missing:
            raise BagError(self.path, f"no topic {', '.join(missing)} in the bag; it holds "
                           f"{', '.join(sorted(self.topics))}")
        return names

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """The messages of ``topics`` (None = all), in log-time order (file order for an
        unclosed bag, whose writer wrote them in that order); BagError if the file turns out
        corrupt while reading."""
        wanted = None if topics is None else set(self.check_topics(topics))
        if not self.complete:
            yield from self._scan(wanted)
            return
        read = dict.fromkeys(self.topics if wanted is None else wanted, 0)
        try:
            with self._reader() as reader:
                conns = [c for c in reader.connections if c.topic in read]
                for conn, log_time, data in reader.messages(connections=conns):
                    read[conn.topic] += 1
                    yield BagMessage(conn.topic, conn.msgtype, log_time, bytes(data))
        except Exception as err:  # noqa: BLE001 - rosbags raises many kinds for a corrupt file
            raise BagError(self.path, f"cannot read the bag: {err}") from None
        short = [f"{t} {n} of {self.topics[t].count}" for t, n in read.items()
                 if n != self.topics[t].count]
        if short:  # rosbags skips a chunk it cannot parse
            raise BagError(self.path, f"corrupt: read {', '.join(short)} messages")
