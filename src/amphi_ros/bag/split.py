"""One storage file of a bag, written with rosbags' MCAP storage writer and finalized as a whole.

A split is written inside ``<bag>/.writing/<stem>/`` and moved to ``<bag>/<stem>.mcap`` only after it is
closed (summary, indexes, footer), so every ``*.mcap`` in the bag directory is a complete MCAP file; a crash
leaves at most the unfinished split behind in ``.writing``.

rosbags' high-level ``Writer`` serializes QoS and metadata with ruamel's pure-Python YAML emitter: with 60
topics, opening and closing one file cost ~0.4 s of CPU, far too much for one file per second. So this uses
the storage plugin it delegates to (``McapWriter``, rosbags' ``StorageWriter`` protocol) directly and hands
it text serialized once with libyaml; the files are byte-for-byte what ``Writer`` would produce except
for the YAML formatting of those strings.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinition, MessageDefinitionFormat
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter

from .metadata import VERSION, FileStats, MetadataBuilder, TopicRecord, fsync_dir
from .topics import channel_qos_text

STAGING_NAME = ".writing"


def split_stem(bag: Path, index: int) -> str:
    """``<bag name>_<index>``, rosbag2's naming of split storage files."""
    return f"{bag.name}_{index}"


class OpenSplit:
    """A storage file being written."""

    def __init__(
        self,
        bag: Path,
        stem: str,
        topics: Sequence[TopicRecord],
        custom_data: Mapping[str, str],
        *,
        staging_name: str = STAGING_NAME,
    ) -> None:
        self.bag = bag
        self.stem = stem
        self.staging = bag / staging_name / stem
        self.stats = FileStats(path=f"{stem}.mcap")
        self.opened_at = time.monotonic()
        self._topics = list(topics)
        self._custom_data = dict(custom_data)
        self.staging.mkdir(parents=True)
        self._storage = McapWriter(self.staging, CompressionMode.NONE)  # creates <staging>/<stem>.mcap
        self._connections: dict[str, Connection] = {}
        schemas: set[str] = set()
        for index, record in enumerate(self._topics, start=1):
            connection = Connection(
                id=index,
                topic=record.name,
                msgtype=record.msgtype,
                msgdef=MessageDefinition(MessageDefinitionFormat.MSG, record.msgdef),
                digest=record.type_hash,
                msgcount=0,
                ext=ConnectionExtRosbag2(record.serialization_format, list(record.qos)),
                owner=self,
            )
            if record.msgtype not in schemas:
                self._storage.add_msgtype(connection)
                schemas.add(record.msgtype)
            self._storage.add_connection(connection, channel_qos_text(record.qos))
            self._connections[record.name] = connection

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized message (``KeyError`` for an undeclared topic)."""
        connection = self._connections[topic]
        self._storage.write(connection, timestamp_ns, data)
        self.stats.add(topic, timestamp_ns)

    def finish(self, *, fsync: bool = False) -> FileStats:
        """Close the MCAP file, move it into the bag directory and return its statistics."""
        information = MetadataBuilder(self._topics, self._custom_data)
        information.add_file(self.stats)
        self._storage.close(VERSION, information.information().strip())
        source = self.staging / f"{self.stem}.mcap"
        target = self.bag / self.stats.path
        if fsync:
            with source.open("rb") as stream:
                os.fsync(stream.fileno())
        os.replace(source, target)
        if fsync:
            fsync_dir(self.bag)
        shutil.rmtree(self.staging, ignore_errors=True)
        return self.stats

    def abort(self) -> None:
        """Drop the split without finalizing it."""
        self._storage.abort()
        shutil.rmtree(self.staging, ignore_errors=True)
