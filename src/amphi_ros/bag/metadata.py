"""rosbag2 ``metadata.yaml`` (version 9): statistics of closed files, rendering, atomic replacement.

The document is rewritten after every closed split, so its rendering must stay cheap for thousands of
files: the per-file entries are serialized once and cached; only the small rest is serialized each time.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Qos

from .topics import dump_qos_profiles

METADATA_NAME = "metadata.yaml"
VERSION = 9
STORAGE_ID = "mcap"
ROS_DISTRO = "jazzy"

_Dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class MetadataError(RuntimeError):
    """metadata.yaml is missing or not a rosbag2 metadata document."""


@dataclass(frozen=True)
class TopicRecord:
    """A topic as metadata.yaml lists it; ``qos`` are its offered QoS profiles (empty: unknown)."""

    name: str
    msgtype: str
    type_hash: str
    qos: tuple[Qos, ...] = ()
    serialization_format: str = "cdr"
    msgdef: str = field(default="", compare=False, repr=False)
    """ros2msg definition with dependencies (embedded in every storage file, not in metadata.yaml)."""


@dataclass
class FileStats:
    """Messages of one closed storage file; ``end_ns`` is the latest timestamp (inclusive)."""

    path: str
    message_count: int = 0
    start_ns: int = 0
    end_ns: int = 0
    topic_counts: dict[str, int] = field(default_factory=dict)

    def add(self, topic: str, timestamp_ns: int) -> None:
        """Count one message."""
        if self.message_count == 0:
            self.start_ns = self.end_ns = timestamp_ns
        else:
            self.start_ns = min(self.start_ns, timestamp_ns)
            self.end_ns = max(self.end_ns, timestamp_ns)
        self.message_count += 1
        self.topic_counts[topic] = self.topic_counts.get(topic, 0) + 1

    @property
    def duration_ns(self) -> int:
        """Latest minus earliest timestamp (rosbag2's convention)."""
        return self.end_ns - self.start_ns if self.message_count else 0


def dump_yaml(data: object) -> str:
    """Block-style YAML with libyaml's emitter (ruamel, which rosbags uses, is ~10x slower)."""
    return str(yaml.dump(data, Dumper=_Dumper, default_flow_style=False, sort_keys=False, allow_unicode=True))


def _indent(text: str) -> str:
    return "".join(f"  {line}\n" for line in text.splitlines())


class MetadataBuilder:
    """Accumulates closed files and renders metadata.yaml incrementally."""

    def __init__(self, topics: Iterable[TopicRecord], custom_data: Mapping[str, str]) -> None:
        self.topics = list(topics)
        self.custom_data = dict(custom_data)
        self.files: list[FileStats] = []
        self._file_entries: list[str] = []
        self._path_entries: list[str] = []

    def add_file(self, stats: FileStats) -> None:
        """Append a closed file (in bag order)."""
        self.files.append(stats)
        entry = {
            "path": stats.path,
            "starting_time": {"nanoseconds_since_epoch": stats.start_ns},
            "duration": {"nanoseconds": stats.duration_ns},
            "message_count": stats.message_count,
        }
        self._file_entries.append(_indent(dump_yaml([entry])))
        self._path_entries.append(_indent(dump_yaml([stats.path])))

    def totals(self) -> tuple[int, int, int, dict[str, int]]:
        """``(message_count, start_ns, end_ns, {topic: count})`` over all files."""
        counts: dict[str, int] = {x.name: 0 for x in self.topics}
        used = [x for x in self.files if x.message_count]
        for stats in used:
            for topic, count in stats.topic_counts.items():
                counts[topic] = counts.get(topic, 0) + count
        if not used:
            return 0, 0, 0, counts
        start = min(x.start_ns for x in used)
        end = max(x.end_ns for x in used)
        return sum(x.message_count for x in used), start, end, counts

    def _head(self) -> dict[str, object]:
        total, start, end, counts = self.totals()
        return {
            "version": VERSION,
            "storage_identifier": STORAGE_ID,
            "duration": {"nanoseconds": end - start},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": x.name,
                        "type": x.msgtype,
                        "serialization_format": x.serialization_format,
                        "offered_qos_profiles": dump_qos_profiles(list(x.qos)),
                        "type_description_hash": x.type_hash,
                    },
                    "message_count": counts.get(x.name, 0),
                }
                for x in self.topics
            ],
            "compression_format": "",
            "compression_mode": "",
            "custom_data": self.custom_data or None,
            "ros_distro": ROS_DISTRO,
        }

    def information(self) -> str:
        """The ``rosbag2_bagfile_information`` mapping alone (embedded in each MCAP file)."""
        return dump_yaml(
            {
                **self._head(),
                "relative_file_paths": [x.path for x in self.files],
                "files": [
                    {
                        "path": x.path,
                        "starting_time": {"nanoseconds_since_epoch": x.start_ns},
                        "duration": {"nanoseconds": x.duration_ns},
                        "message_count": x.message_count,
                    }
                    for x in self.files
                ],
            }
        )

    def render(self) -> str:
        """The metadata.yaml text (only the small head is serialized again; file entries are cached)."""
        parts = ["rosbag2_bagfile_information:\n", _indent(dump_yaml(self._head()))]
        for key, entries in (("relative_file_paths", self._path_entries), ("files", self._file_entries)):
            parts.append(f"  {key}:\n" if entries else f"  {key}: []\n")
            parts.extend(entries)
        return "".join(parts)


def write_atomic(path: Path, text: str, *, fsync: bool = False) -> None:
    """Replace ``path`` by ``text`` so that readers see the old or the new file, never a partial one."""
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", encoding="utf-8") as stream:
        stream.write(text)
        if fsync:
            stream.flush()
            os.fsync(stream.fileno())
    os.replace(tmp, path)
    if fsync:
        fsync_dir(path.parent)


def fsync_dir(path: Path) -> None:
    """Persist the directory entries of ``path`` (renames) on power loss."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def load_metadata(bag: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of a bag directory.

    Raises:
        MetadataError: Missing or malformed metadata.yaml.
    """
    path = bag / METADATA_NAME
    try:
        document = yaml.load(path.read_text(encoding="utf-8"), Loader=_Loader)
    except FileNotFoundError:
        msg = f"{path} does not exist"  # the callers name the repair command with its bag
        raise MetadataError(msg) from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        msg = f"{path} is not readable: {exc}"
        raise MetadataError(msg) from None
    info = document.get("rosbag2_bagfile_information") if isinstance(document, dict) else None
    if not isinstance(info, dict):
        msg = f"{path} has no rosbag2_bagfile_information mapping"
        raise MetadataError(msg)
    return info
