"""Writing a rosbag2 bag (MCAP storage) with rosbags, and repairing one whose writer died.

A bag is a directory holding ``metadata.yaml`` and ``<dir>.mcap``; rosbags writes the MCAP
summary and ``metadata.yaml`` when the bag is closed. To keep a bag readable after kill -9,
``BagWriter.flush`` closes the pending MCAP chunk and flushes the file (``record`` calls it
once a second): the ``.mcap`` is then a valid MCAP stream up to the last flush, which the
``mcap`` library's streaming reader reads, and ``repair_bag`` rewrites it as a complete bag
(index, summary and ``metadata.yaml``).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

# rosbag2's encoding of an infinite duration (deadline, lifespan, lease) in offered QoS.
INFINITE_QOS_TIME = QosTime(2147483647, 4294967295)


def typestore():
    """The ROS 2 Jazzy message definitions (rosbags), for schemas and decoding."""
    return get_typestore(Stores.ROS2_JAZZY)


@dataclass(frozen=True)
class OfferedQos:
    """One publisher's offered QoS, as plain values (the ROS shell fills it from rclpy).

    Durations in ns; None means infinite."""
    reliable: bool
    transient_local: bool
    depth: int = 1
    keep_all: bool = False
    deadline_ns: int | None = None
    lifespan_ns: int | None = None
    liveliness_lease_ns: int | None = None

    def to_rosbags(self) -> Qos:
        def t(ns):
            return INFINITE_QOS_TIME if ns is None else QosTime(ns // 10**9, ns % 10**9)
        return Qos(history=QosHistory.KEEP_ALL if self.keep_all else QosHistory.KEEP_LAST,
                   depth=int(self.depth),
                   reliability=(QosReliability.RELIABLE if self.reliable
                                else QosReliability.BEST_EFFORT),
                   durability=(QosDurability.TRANSIENT_LOCAL if self.transient_local
                               else QosDurability.VOLATILE),
                   deadline=t(self.deadline_ns), lifespan=t(self.lifespan_ns),
                   liveliness=QosLiveliness.AUTOMATIC,
                   liveliness_lease_duration=t(self.liveliness_lease_ns),
                   avoid_ros_namespace_conventions=False)


@dataclass
class WriterStats:
    messages: int = 0
    bytes: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    per_topic: dict = field(default_factory=dict)

    @property
    def seconds(self) -> float:
        """Time between the first and the last message written (receive clock), s."""
        if self.first_ns is None:
            return 0.0
        return (self.last_ns - self.first_ns) / 1e9


class BagWriter:
    """A rosbag2 bag with MCAP storage in a new directory ``path``.

    Args:
        path: the bag directory; must not exist yet.

    Raises:
        ValueError: the path exists or its parent is not a writable directory.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if self.path.exists():
            raise ValueError(f'{self.path} exists already; record writes a new bag directory '
                             '(choose another --output or delete it)')
        if not self.path.parent.is_dir():
            raise ValueError(f'{self.path.parent} is not a directory')
        self._store = typestore()
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.stats = WriterStats()

    def knows_type(self, msgtype: str) -> bool:
        """Whether the Jazzy typestore has ``msgtype`` (e.g. 'sensor_msgs/msg/Image')."""
        return msgtype in self._store.types

    def add_topic(self, topic: str, msgtype: str, offered: list[OfferedQos] = ()) -> None:
        """Add one topic (absolute name) with its type and its publishers' offered QoS."""
        if topic in self._connections:
            raise ValueError(f'topic {topic} added twice')
        if not self.knows_type(msgtype):
            raise ValueError(f'{msgtype} is not a ROS 2 Jazzy message type that the bag '
                             'writer knows')
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self._store,
            offered_qos_profiles=[q.to_rosbags() for q in offered])
        self.stats.per_topic[topic] = 0

    def write(self, topic: str, receive_ns: int, data: bytes) -> None:
        """Write one CDR-serialised message, stamped with its receive time (ns)."""
        self._writer.write(self._connections[topic], int(receive_ns), data)
        s = self.stats
        s.messages += 1
        s.bytes += len(data)
        s.per_topic[topic] += 1
        s.first_ns = receive_ns if s.first_ns is None else min(s.first_ns, receive_ns)
        s.last_ns = receive_ns if s.last_ns is None else max(s.last_ns, receive_ns)

    def flush(self) -> None:
        """Put everything written so far on disk as complete MCAP records (the pending chunk
        is closed early), so that a killed recorder loses nothing before this call."""
        storage = self._writer.storage
        chunk = getattr(storage, 'chunk', None)
        if chunk is not None and chunk.bio.tell():
            storage.close_chunk()
        bio = getattr(storage, 'bio', None)
        if bio is not None:
            bio.flush()     # into the OS: survives the process being killed

    def close(self) -> None:
        """Write the MCAP summary and metadata.yaml."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def mcap_file(path: str | os.PathLike) -> Path:
    """The .mcap file of a bag directory (or the file itself)."""
    path = Path(path)
    if path.is_file():
        return path
    files = sorted(path.glob('*.mcap'))
    if not files:
        raise ValueError(f'{path} holds no .mcap file: not an MCAP rosbag2 bag')
    return files[0]


def read_mcap_stream(path: str | os.PathLike):
    """Messages of an MCAP file in file order, also from a file cut short (a killed writer):
    yields (schema, channel, message) with the ``mcap`` library's streaming reader and stops
    at the first incomplete record."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader
    with open(mcap_file(path), 'rb') as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        try:
            # File order: a time-ordered read would hold everything back until the end.
            yield from reader.iter_messages(log_time_order=False)
        except (McapError, EOFError, ValueError, OSError):
            return


def bag_is_complete(path: str | os.PathLike) -> bool:
    """Whether the bag directory has its metadata.yaml (its writer closed it)."""
    return (Path(path) / 'metadata.yaml').is_file()


def repair_bag(path: str | os.PathLike) -> int:
    """Rewrite a bag whose writer was killed (no metadata.yaml, no MCAP summary) as a complete
    bag in the same directory, from the messages that reached the disk.

    Returns:
        The number of messages recovered.

    Raises:
        ValueError: not a bag directory, already complete, or nothing recoverable.
    """
    import yaml
    from rosbags.rosbag2.metadata import parse_qos
    path = Path(path)
    if not path.is_dir():
        raise ValueError(f'{path} is not a bag directory')
    if bag_is_complete(path):
        raise ValueError(f'{path} is complete (it has metadata.yaml): nothing to repair')
    source = mcap_file(path)
    broken = path.with_name(path.name + '.broken')
    if broken.exists():
        raise ValueError(f'{broken} exists (an earlier repair was interrupted); remove it')
    path.rename(broken)
    store = typestore()
    count = 0
    try:
        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        connections = {}
        for schema, channel, message in read_mcap_stream(broken / source.name):
            if channel.id not in connections:
                if schema is None or schema.name not in store.types:
                    connections[channel.id] = None
                    continue
                qos = channel.metadata.get('offered_qos_profiles', '')
                qos = parse_qos(yaml.safe_load(qos) if qos else [])
                connections[channel.id] = writer.add_connection(
                    channel.topic, schema.name, typestore=store,
                    serialization_format=channel.message_encoding, offered_qos_profiles=qos)
            if connections[channel.id] is not None:
                writer.write(connections[channel.id], message.log_time, message.data)
                count += 1
        writer.close()
    except Exception:
        shutil.rmtree(path, ignore_errors=True)
        broken.rename(path)
        raise
    if count == 0:
        shutil.rmtree(path, ignore_errors=True)
        broken.rename(path)
        raise ValueError(f'{source} holds no complete message: nothing to recover')
    shutil.rmtree(broken)
    return count
