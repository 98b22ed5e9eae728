"""Decoded messages of a bag, via rosbags and the Jazzy typestore."""

from __future__ import annotations

from collections.abc import Collection, Iterator
from pathlib import Path, PurePath
from typing import NamedTuple

from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2 import Reader

from .metadata import load_metadata
from .typestore import typestore_for


class BagMessage(NamedTuple):
    """One decoded message (``msg`` is a rosbags message dataclass)."""

    topic: str
    msgtype: str
    timestamp_ns: int
    msg: object


def storage_files(path: Path) -> list[Path]:
    """The storage files of a bag, in the order metadata.yaml lists them."""
    bag = Path(path)
    meta = load_metadata(bag)
    return [bag / PurePath(str(x)).name for x in meta.get("relative_file_paths") or []]


def read_messages(path: Path, topics: Collection[str] | None = None) -> Iterator[BagMessage]:
    """Yield ``(topic, msgtype, timestamp_ns, msg)`` for the bag at ``path``.

    Files are read one after the other (only one is open at a time, so bags with thousands of splits are
    fine); messages are in timestamp order within each file, and the files in recording order.

    Args:
        path: Bag directory.
        topics: Only these topics (``None``: all).

    Raises:
        ValueError: A requested topic is not in the bag.
    """
    bag = Path(path)
    wanted = None if topics is None else set(topics)
    if wanted is not None:
        meta = load_metadata(bag)
        known = {x["topic_metadata"]["name"] for x in meta.get("topics_with_message_count") or []}
        if unknown := sorted(wanted - known):
            msg = f"topics not in bag {bag}: {', '.join(unknown)}"
            raise ValueError(msg)
    for file_path in storage_files(bag):
        with Reader(file_path) as reader:
            connections = [x for x in reader.connections if wanted is None or x.topic in wanted]
            if not connections:
                continue
            store = typestore_for(
                {x.msgtype: x.msgdef.data for x in connections if x.msgdef.format == MessageDefinitionFormat.MSG}
            )
            for connection, timestamp, data in reader.messages(connections=connections):
                decoded = store.deserialize_cdr(data, connection.msgtype)
                yield BagMessage(connection.topic, connection.msgtype, timestamp, decoded)
