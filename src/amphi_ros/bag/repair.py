"""Make a bag whose writer crashed readable again and rebuild its metadata.yaml from the files."""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import yaml
from rosbags.rosbag2 import Reader

from .mcap_scan import McapScan, scan_mcap
from .metadata import METADATA_NAME, FileStats, MetadataBuilder, MetadataError, TopicRecord, load_metadata
from .metadata import write_atomic as _write_atomic
from .split import STAGING_NAME, OpenSplit, split_stem
from .topics import parse_qos_yaml
from .typestore import type_hash

REPAIR_STAGING = ".repair"

Action = Literal["kept", "recovered", "dropped"]


@dataclass(frozen=True)
class FileRepair:
    """What repair did with one storage file."""

    name: str
    action: Action
    messages: int
    detail: str = ""


@dataclass(frozen=True)
class RepairReport:
    """Outcome of :func:`repair`."""

    path: Path
    files: tuple[FileRepair, ...]
    message_count: int
    """Messages in the repaired bag."""
    recovered_messages: int
    """Messages salvaged from unfinished or damaged files."""
    metadata_changed: bool
    custom_data_source: Literal["metadata.yaml", "mcap", "none"]

    @property
    def changed(self) -> bool:
        """Whether repair modified the bag."""
        return self.metadata_changed or any(x.action != "kept" for x in self.files)

    def format(self) -> str:
        """Human-readable summary."""
        lines = [f"Repaired {self.path}: {self.message_count} messages in {self.kept_count} files"]
        for item in self.files:
            detail = f" ({item.detail})" if item.detail else ""
            lines.append(f"  {item.action:<9} {item.name}: {item.messages} messages{detail}")
        lines.append(f"  metadata.yaml {'rebuilt' if self.metadata_changed else 'unchanged'}")
        return "\n".join(lines)

    @property
    def kept_count(self) -> int:
        """Storage files in the repaired bag."""
        return sum(1 for x in self.files if x.action != "dropped")


def _order_key(bag: Path, name: str) -> tuple[int, int, str]:
    match = re.fullmatch(rf"{re.escape(bag.name)}_(\d+)\.mcap", name)
    return (0, int(match.group(1)), name) if match else (1, 0, name)


def _inspect(path: Path) -> tuple[FileStats, list[TopicRecord]]:
    """Statistics and topics of a complete storage file, reading every message (raises if unreadable)."""
    stats = FileStats(path.name)
    with Reader(path) as reader:
        for connection, timestamp, _ in reader.messages():
            stats.add(connection.topic, timestamp)
        records = [
            TopicRecord(
                x.topic,
                x.msgtype,
                x.digest,
                tuple(getattr(x.ext, "offered_qos_profiles", ())),
                getattr(x.ext, "serialization_format", "cdr"),
                msgdef=x.msgdef.data,
            )
            for x in reader.connections
        ]
    return stats, records


def _embedded_custom_data(scan: McapScan) -> dict[str, str] | None:
    serialized = scan.metadata.get("rosbag2", {}).get("serialized_metadata")
    if not serialized:
        return None
    try:
        document = yaml.safe_load(serialized)
    except yaml.YAMLError:
        return None
    custom = document.get("custom_data") if isinstance(document, dict) else None
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else None


class _Repairer:
    def __init__(self, bag: Path) -> None:
        self.bag = bag
        self.actions: list[FileRepair] = []
        self.files: list[FileStats] = []
        self.topics: dict[str, TopicRecord] = {}
        self.recovered = 0
        self.old_text: str | None = None
        self.custom_data: dict[str, str] | None = None
        self.custom_source: Literal["metadata.yaml", "mcap", "none"] = "none"
        self._load_old_metadata()

    def _load_old_metadata(self) -> None:
        try:
            self.old_text = (self.bag / METADATA_NAME).read_text(encoding="utf-8")
            info = load_metadata(self.bag)
        except (OSError, UnicodeDecodeError, MetadataError):
            return
        custom = info.get("custom_data")
        if isinstance(custom, dict):
            self.custom_data = {str(k): str(v) for k, v in custom.items()}
            self.custom_source = "metadata.yaml"
        elif "custom_data" in info:
            self.custom_data, self.custom_source = {}, "metadata.yaml"
        for item in info.get("topics_with_message_count") or []:
            try:
                meta = item["topic_metadata"]
                qos = meta.get("offered_qos_profiles") or []
                profiles = parse_qos_yaml(qos)
                record = TopicRecord(
                    meta["name"],
                    meta["type"],
                    meta.get("type_description_hash", ""),
                    tuple(profiles),
                    meta.get("serialization_format", "cdr"),
                )
            except (KeyError, TypeError, ValueError, AttributeError):
                continue
            self.topics.setdefault(record.name, record)

    def _add_topics(self, records: Iterable[TopicRecord]) -> None:
        for record in records:
            known = self.topics.get(record.name)
            if known is None or not known.msgdef:
                digest = record.type_hash
                if not digest and known is not None and known.msgtype == record.msgtype:
                    digest = known.type_hash
                self.topics[record.name] = TopicRecord(
                    record.name,
                    record.msgtype,
                    digest or type_hash(record.msgtype, record.msgdef),
                    record.qos,
                    record.serialization_format,
                    msgdef=record.msgdef,
                )

    def _recover(self, scan: McapScan, stem: str) -> FileStats | None:
        """Write the intact messages of ``scan`` as ``<bag>/<stem>.mcap`` (a complete file)."""
        # Complexity 16: each kind of damage a killed writer leaves (no schema, another encoding, a torn message)
        # is one branch of this one pass over the records; kept in one place so the salvage rules read together.
        by_channel: dict[int, TopicRecord] = {}
        records: dict[str, TopicRecord] = {}
        for channel in scan.channels.values():
            schema = scan.schemas.get(channel.schema_id)
            if schema is None or schema.encoding != "ros2msg":
                continue
            known = self.topics.get(channel.topic)
            try:
                qos = tuple(parse_qos_yaml(channel.metadata.get("offered_qos_profiles")))
            except ValueError:
                qos = known.qos if known else ()
            digest = known.type_hash if known and known.msgtype == schema.name else ""
            record = records.setdefault(
                channel.topic,
                TopicRecord(
                    channel.topic,
                    schema.name,
                    digest or type_hash(schema.name, schema.data),
                    qos,
                    channel.message_encoding,
                    msgdef=schema.data,
                ),
            )
            if record.msgtype == schema.name:
                by_channel[channel.id] = record
        messages = [x for x in scan.messages if x.channel_id in by_channel]
        if not messages:
            return None
        split = OpenSplit(self.bag, stem, list(records.values()), self.custom_data or {}, staging_name=REPAIR_STAGING)
        try:
            for message in messages:
                split.write(by_channel[message.channel_id].name, message.log_time, message.data)
            stats = split.finish()
        except BaseException:
            split.abort()
            raise
        self._add_topics(records.values())
        self.recovered += stats.message_count
        return stats

    def _take_custom_data(self, scan: McapScan) -> None:
        if self.custom_data is None and (custom := _embedded_custom_data(scan)) is not None:
            self.custom_data, self.custom_source = custom, "mcap"

    def complete_files(self) -> None:
        for path in sorted(self.bag.glob("*.mcap"), key=lambda x: _order_key(self.bag, x.name)):
            try:
                stats, records = _inspect(path)
            except Exception as exc:
                self._damaged(path, exc)
                continue
            if self.custom_data is None:
                self._take_custom_data(scan_mcap(path))
            self._add_topics(records)
            self.files.append(stats)
            self.actions.append(FileRepair(path.name, "kept", stats.message_count))

    def _damaged(self, path: Path, exc: Exception) -> None:
        scan = scan_mcap(path)
        self._take_custom_data(scan)
        stats = self._recover(scan, path.stem)  # replaces the damaged file
        if stats is None:
            os.replace(path, path.with_name(f"{path.name}.unreadable"))
            self.actions.append(FileRepair(path.name, "dropped", 0, f"unreadable ({exc}); renamed *.unreadable"))
            return
        self.files.append(stats)
        self.actions.append(FileRepair(path.name, "recovered", stats.message_count, scan.error or ""))

    def unfinished_files(self) -> None:
        staging = self.bag / STAGING_NAME
        paths = sorted(staging.glob("*/*.mcap"), key=lambda x: _order_key(self.bag, x.name))
        taken = {x.name for x in self.bag.glob("*.mcap")}
        next_index = 1 + max((k[1] for x in taken if (k := _order_key(self.bag, x))[0] == 0), default=-1)
        for path in paths:
            if path.name in taken:
                self.actions.append(FileRepair(path.name, "dropped", 0, "stale copy of a complete file"))
                shutil.rmtree(path.parent, ignore_errors=True)
                continue
            scan = scan_mcap(path)
            self._take_custom_data(scan)
            stem = path.stem
            if _order_key(self.bag, path.name)[0] != 0:
                stem, next_index = split_stem(self.bag, next_index), next_index + 1
            stats = self._recover(scan, stem)
            if stats is None:
                # an empty open split is the usual case after a kill: the writer holds a chunk in memory until it is
                # full, so a short or quiet split never reached the disk
                empty = path.stat().st_size == 0
                why = "empty: nothing of it reached the disk" if empty else scan.error or "no messages"
                self.actions.append(FileRepair(path.name, "dropped", 0, why))
            else:
                self.files.append(stats)
                taken.add(stats.path)
                self.actions.append(FileRepair(path.name, "recovered", stats.message_count, scan.error or ""))
            shutil.rmtree(path.parent, ignore_errors=True)
        shutil.rmtree(staging, ignore_errors=True)

    def finish(self) -> RepairReport:
        shutil.rmtree(self.bag / REPAIR_STAGING, ignore_errors=True)
        builder = MetadataBuilder(self.topics.values(), self.custom_data or {})
        for stats in sorted(self.files, key=lambda x: _order_key(self.bag, x.path)):
            builder.add_file(stats)
        text = builder.render()
        changed = text != self.old_text
        if changed:
            _write_atomic(self.bag / METADATA_NAME, text)
        return RepairReport(
            path=self.bag,
            files=tuple(self.actions),
            message_count=builder.totals()[0],
            recovered_messages=self.recovered,
            metadata_changed=changed,
            custom_data_source=self.custom_source,
        )


def repair(path: Path) -> RepairReport:
    """Repair a bag after its writer crashed (no process may be writing it).

    * complete ``*.mcap`` files are kept (every message is read to verify them and to count);
    * damaged ones and the unfinished split in ``.writing/`` are salvaged: every intact chunk is rewritten
      into a complete file; a file with nothing intact is dropped (damaged ones renamed ``*.unreadable``);
    * metadata.yaml is rebuilt from the files (topics, counts, times), keeping the old custom data, or
      the custom data embedded in the MCAP files when metadata.yaml is gone.

    Afterwards the bag opens with rosbags' ``Reader`` and every file with independent MCAP readers.
    Running it again changes nothing.
    """
    bag = Path(path)
    if not bag.is_dir():
        msg = f"{bag} is not a bag directory"
        raise FileNotFoundError(msg)
    repairer = _Repairer(bag)
    repairer.complete_files()
    repairer.unfinished_files()
    return repairer.finish()
