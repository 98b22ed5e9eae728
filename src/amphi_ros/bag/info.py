"""``ros2 bag info`` for our bags: what metadata.yaml records, plus the state of the files on disk."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path, PurePath
from typing import Any

from .metadata import METADATA_NAME, MetadataError, load_metadata
from .split import STAGING_NAME


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag."""

    name: str
    msgtype: str
    message_count: int
    serialization_format: str = "cdr"


@dataclass(frozen=True)
class StorageFileInfo:
    """One storage file of a bag (``end_ns`` = latest timestamp)."""

    name: str
    size_bytes: int
    message_count: int
    start_ns: int
    duration_ns: int


@dataclass(frozen=True)
class BagInfo:
    """Summary of a bag, like ``ros2 bag info``; times in ns since the epoch, ``end_ns`` inclusive."""

    path: Path
    version: int
    storage_id: str
    ros_distro: str
    files: tuple[StorageFileInfo, ...]
    size_bytes: int
    message_count: int
    start_ns: int
    end_ns: int
    topics: tuple[TopicInfo, ...]
    custom_data: dict[str, str] = field(default_factory=dict)
    unfinished: bool = False
    """A writer did not close the bag (``.writing/`` exists): run repair."""
    missing_files: tuple[str, ...] = ()
    """Files metadata.yaml lists that do not exist."""
    unlisted_files: tuple[str, ...] = ()
    """``*.mcap`` files in the directory that metadata.yaml does not list."""

    @property
    def duration_ns(self) -> int:
        """Latest minus earliest timestamp."""
        return self.end_ns - self.start_ns


def _int(mapping: Any, *keys: str) -> int:
    value = mapping
    for key in keys:
        value = value.get(key, 0) if isinstance(value, dict) else 0
    return int(value or 0)


def bag_info(path: Path) -> BagInfo:
    """Read the summary of the bag at ``path`` from its metadata.yaml.

    Raises:
        MetadataError: metadata.yaml is missing or malformed (:func:`repair` rebuilds it).
    """
    # Long on purpose (complexity 17): one expression per field of ros2 bag info, each with its default when the
    # metadata lacks it; split up it would only scatter the field list.
    bag = Path(path)
    meta = load_metadata(bag)
    try:
        files_meta = {str(x["path"]): x for x in meta.get("files") or []}
        names = [PurePath(str(x)).name for x in meta.get("relative_file_paths") or []]
        topics = tuple(
            TopicInfo(
                str(x["topic_metadata"]["name"]),
                str(x["topic_metadata"]["type"]),
                int(x.get("message_count", 0)),
                str(x["topic_metadata"].get("serialization_format", "cdr")),
            )
            for x in meta.get("topics_with_message_count") or []
        )
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        msg = f"{bag / METADATA_NAME} is malformed: {exc!r}"
        raise MetadataError(msg) from None
    files: list[StorageFileInfo] = []
    for name in names:
        entry = files_meta.get(name, {})
        file_path = bag / name
        files.append(
            StorageFileInfo(
                name,
                file_path.stat().st_size if file_path.exists() else 0,
                _int(entry, "message_count"),
                _int(entry, "starting_time", "nanoseconds_since_epoch"),
                _int(entry, "duration", "nanoseconds"),
            )
        )
    start = _int(meta, "starting_time", "nanoseconds_since_epoch")
    custom = meta.get("custom_data")
    return BagInfo(
        path=bag,
        version=_int(meta, "version"),
        storage_id=str(meta.get("storage_identifier", "")),
        ros_distro=str(meta.get("ros_distro", "")),
        files=tuple(files),
        size_bytes=sum(x.size_bytes for x in files),
        message_count=_int(meta, "message_count"),
        start_ns=start,
        end_ns=start + _int(meta, "duration", "nanoseconds"),
        topics=topics,
        custom_data={str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {},
        unfinished=(bag / STAGING_NAME).exists(),
        missing_files=tuple(x for x in names if not (bag / x).exists()),
        unlisted_files=tuple(sorted(x.name for x in bag.glob("*.mcap") if x.name not in set(names))),
    )


SIM_TIME_BEFORE_NS = 365 * 86400 * 10**9  # a bag whose times end within 1970 was recorded on sim time
SIM_TIME_NOTE = ("sim time (seconds since the run's start, t0 = 0): the tools show it as Jan 01 1970, the start of "
                 "the clock they count from")


def _clock(info: BagInfo) -> str:
    """What the receive times count (a bag with messages): sim time, else the recording host's system clock."""
    if info.end_ns < SIM_TIME_BEFORE_NS:
        return SIM_TIME_NOTE
    # ROS's own clock topic, spelled here: this package reads bags without the message packages amphi_msgs_py loads
    return "system time" + ("" if any(x.name == "/clock" for x in info.topics) else " (no /clock topic)")


def _size(size: int) -> str:
    value = float(size)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    raise AssertionError  # unreachable


def _stamp(ns: int) -> str:
    moment = datetime.fromtimestamp(ns // 10**9, tz=UTC)
    return f"{moment:%b %d %Y %H:%M:%S}.{ns % 10**9:09d} UTC ({ns // 10**9}.{ns % 10**9:09d})"


def _block(label: str, lines: list[str]) -> list[str]:
    lines = lines or [""]
    return [f"{label:<19}{lines[0]}".rstrip(), *(f"{'':<19}{x}" for x in lines[1:])]


def format_bag_info(info: BagInfo) -> str:
    """Text like ``ros2 bag info`` (times in UTC)."""
    # Complexity 16 on purpose: one conditional per optional line of ros2 bag info's layout, read top to bottom.
    width = max((len(x.name) for x in info.topics), default=0)
    type_width = max((len(x.msgtype) for x in info.topics), default=0)
    count_width = max((len(str(x.message_count)) for x in info.topics), default=0)
    lines = [
        *_block("Files:", [x.name for x in info.files]),
        *_block("Bag size:", [_size(info.size_bytes)]),
        *_block("Storage id:", [info.storage_id]),
        *_block("ROS Distro:", [info.ros_distro]),
        *_block("Duration:", [f"{info.duration_ns / 1e9:.9f}s"]),
        *_block("Start:", [_stamp(info.start_ns)] if info.message_count else []),
        *_block("End:", [_stamp(info.end_ns)] if info.message_count else []),
        *(_block("Clock:", [_clock(info)]) if info.message_count else []),
        *_block("Messages:", [str(info.message_count)]),
        *_block(
            "Topic information:",
            [
                f"Topic: {x.name:<{width}} | Type: {x.msgtype:<{type_width}} | "
                f"Count: {x.message_count:>{count_width}} | Serialization Format: {x.serialization_format}"
                for x in info.topics
            ],
        ),
    ]
    if info.custom_data:
        custom = []
        for key, value in info.custom_data.items():
            first, *rest = value.splitlines() or [""]
            more = f" ... ({len(rest)} more lines)" if rest else ""
            custom.append(f"{key}: {first}{more}")
        lines += _block("Custom data:", custom)
    warnings = []
    if info.unfinished:
        warnings.append("the writer did not close this bag; run repair: it salvages what of the open split reached "
                        "the disk (often nothing: the writer holds up to a chunk in memory)")
    if info.missing_files:
        warnings.append(f"missing files: {', '.join(info.missing_files)}")
    if info.unlisted_files:
        warnings.append(f"files not in metadata.yaml: {', '.join(info.unlisted_files)} (run repair)")
    lines += _block("Warning:", warnings) if warnings else []
    return "\n".join(lines) + "\n"
