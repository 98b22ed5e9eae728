"""Crash-bounded rosbag2 (MCAP) writer for already serialized CDR messages.

rosbags keeps an MCAP file's index (and its current 1 MiB chunk) in memory until the file is closed, so a
killed process leaves an unreadable file. :class:`BagWriter` therefore closes the current storage file
every ``split_seconds`` of wall time (``<bag>_0.mcap``, ``<bag>_1.mcap``, ...) and then atomically
replaces metadata.yaml. A SIGKILL loses only the messages of the split still open: at most
``split_seconds`` plus the time to close one split (a few tens of ms). :func:`~amphi_ros.bag.repair.repair`
recovers complete chunks of that split and re-counts the bag.

Latched topics (``repeat_latched``) have their newest message written again at the start of every later split,
stamped with the timestamp of the message that opens the split (what rosbag2 >= 0.33 does with
``--repeat-transient-local``), so each storage file opens alone in Foxglove with the start signal and the
current formation. Readers that need each message once drop a repeat by its bytes: it equals the topic's
previous message.
"""

from __future__ import annotations

import math
import shutil
import threading
import time
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from types import TracebackType

from .metadata import METADATA_NAME, FileStats, MetadataBuilder, TopicRecord, write_atomic
from .split import STAGING_NAME, OpenSplit, split_stem
from .topics import TopicSpec
from .typestore import message_definition

_MAX_TIMESTAMP = 2**63 - 1


class BagWriteError(RuntimeError):
    """The bag can no longer be written (closed, or closing a split failed)."""


def topic_records(topics: Sequence[TopicSpec]) -> list[TopicRecord]:
    """Metadata records (with message definitions and type hashes) of the declared topics."""
    seen: set[str] = set()
    records: list[TopicRecord] = []
    for spec in topics:
        if spec.name in seen:
            msg = f"topic {spec.name!r} is declared twice"
            raise ValueError(msg)
        seen.add(spec.name)
        msgdef, type_hash = message_definition(spec.msgtype)
        records.append(TopicRecord(spec.name, spec.msgtype, type_hash, tuple(spec.qos_profiles), msgdef=msgdef))
    return records


class BagWriter:
    """Writes a rosbag2 bag in MCAP storage, bounding what a crash of the writing process loses.

    Thread safe: :meth:`write` may be called from several threads. A background thread closes the open
    split when it is ``split_seconds`` old, so the bound holds even when messages stop arriving.

    Args:
        path: Bag directory to create (must not exist).
        topics: Topics that will be written; every storage file declares all of them.
        custom_data: String pairs stored in metadata.yaml (and in every MCAP file), e.g. the scenario.
        split_seconds: Wall time after which the open storage file is closed (the crash-loss bound).
        fsync: Also fsync closed files and metadata.yaml (protects against power loss, not needed for a
            killed process).
        repeat_latched: Declared topics whose newest message is re-written at the start of every later split
            (counted in the file's and the bag's message counts, and in :attr:`repeated_count`).
    """

    def __init__(
        self,
        path: Path,
        topics: Sequence[TopicSpec],
        custom_data: Mapping[str, str],
        split_seconds: float = 1.0,
        *,
        fsync: bool = False,
        repeat_latched: Collection[str] = (),
    ) -> None:
        if not (math.isfinite(split_seconds) and split_seconds > 0):
            msg = f"split_seconds must be a positive number, got {split_seconds!r}"
            raise ValueError(msg)
        bad = [k for k, v in custom_data.items() if not (isinstance(k, str) and isinstance(v, str))]
        if bad:
            msg = f"custom_data keys and values must be strings: {bad!r}"
            raise TypeError(msg)
        self.path = Path(path)
        self.split_seconds = float(split_seconds)
        self.fsync = fsync
        self._records = topic_records(topics)
        self._topics = frozenset(x.name for x in self._records)
        if unknown := sorted(set(repeat_latched) - self._topics):
            msg = f"repeat_latched topics were not declared: {', '.join(unknown)}"
            raise ValueError(msg)
        self._repeat = frozenset(repeat_latched)
        self._latched: dict[str, bytes] = {}  # newest message of each repeat_latched topic (insertion order)
        self._repeated = 0
        self._custom_data = dict(custom_data)
        self._builder = MetadataBuilder(self._records, self._custom_data)

        self.path.mkdir(parents=True, exist_ok=False)
        (self.path / STAGING_NAME).mkdir()
        self._write_metadata()

        self._lock = threading.Lock()  # the open split, the split index and the closed/error state
        self._finish_lock = threading.Lock()  # finishing splits and metadata.yaml, in split order
        self._split: OpenSplit | None = None
        self._next_index = 0
        self._written = 0
        self._closing = False
        self._error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._rotate_loop, name=f"bag-splitter:{self.path.name}", daemon=True)
        self._thread.start()

    @property
    def files(self) -> tuple[FileStats, ...]:
        """The closed storage files, in order."""
        with self._finish_lock:
            return tuple(self._builder.files)

    @property
    def message_count(self) -> int:
        """Messages written so far (including the open split), without the repeats of latched messages."""
        return self._written

    @property
    def repeated_count(self) -> int:
        """Latched messages re-written at the start of a split (see ``repeat_latched``)."""
        return self._repeated

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one CDR-serialized message (e.g. rclpy's raw subscription bytes), unchanged.

        Raises:
            ValueError: Undeclared topic or timestamp outside [0, 2**63).
            BagWriteError: The writer is closed or a split could not be closed.
        """
        if topic not in self._topics:
            msg = f"topic {topic!r} was not declared when the bag was created"
            raise ValueError(msg)
        if not 0 <= timestamp_ns <= _MAX_TIMESTAMP:
            msg = f"timestamp {timestamp_ns!r} ns is outside [0, 2**63)"
            raise ValueError(msg)
        with self._lock:
            self._check_usable()
            if self._split is None:
                self._split = self._open_split()
                for name, latched in self._latched.items():
                    if name != topic:
                        self._split.write(name, timestamp_ns, latched)
                        self._repeated += 1
            self._split.write(topic, timestamp_ns, data)
            self._written += 1
            if topic in self._repeat:
                self._latched[topic] = bytes(data)

    def rotate(self) -> FileStats | None:
        """Close the open split now (if it has messages); the next message starts a new one."""
        with self._finish_lock:
            with self._lock:
                self._check_usable()
                split, self._split = self._split, None
            return self._finish_or_fail(split) if split is not None else None

    def close(self) -> None:
        """Close the last split, write the final metadata.yaml and remove the staging directory."""
        with self._lock:
            if self._closing:
                return
            self._closing = True
        self._stop.set()
        self._thread.join()
        with self._finish_lock:
            with self._lock:
                split, self._split = self._split, None
            try:
                if split is None and not self._builder.files and self._error is None:
                    split = self._open_split()  # an empty bag still gets one file declaring every topic
                if split is not None:
                    self._finish_or_fail(split)
            except BaseException:
                if self._error is None:
                    raise
            if self._error is None:
                shutil.rmtree(self.path / STAGING_NAME, ignore_errors=True)
            # else: a split that failed to close stays in .writing for repair() to salvage
            self._write_metadata()
        if self._error is not None:
            msg = f"bag {self.path} lost data: {self._error!r}"
            raise BagWriteError(msg) from self._error

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _check_usable(self) -> None:
        if self._error is not None:
            msg = f"bag {self.path} failed to close a split: {self._error!r}"
            raise BagWriteError(msg) from self._error
        if self._closing:
            msg = f"bag {self.path} is closed"
            raise BagWriteError(msg)

    def _open_split(self) -> OpenSplit:
        stem = split_stem(self.path, self._next_index)
        self._next_index += 1
        return OpenSplit(self.path, stem, self._records, self._custom_data)

    def _finish(self, split: OpenSplit) -> FileStats:
        """Finalize ``split`` and publish it in metadata.yaml (caller holds ``_finish_lock``)."""
        stats = split.finish(fsync=self.fsync)
        self._builder.add_file(stats)
        self._write_metadata()
        return stats

    def _finish_or_fail(self, split: OpenSplit) -> FileStats:
        """:meth:`_finish`, remembering a failure so that later writes and close() report it."""
        try:
            return self._finish(split)
        except BaseException as exc:
            with self._lock:
                self._error = self._error or exc
            raise

    def _write_metadata(self) -> None:
        write_atomic(self.path / METADATA_NAME, self._builder.render(), fsync=self.fsync)

    def _rotate_loop(self) -> None:
        poll = min(0.05, max(0.005, self.split_seconds / 20))
        while not self._stop.wait(poll):
            with self._lock:
                split = self._split
                due = split is not None and time.monotonic() - split.opened_at >= self.split_seconds
            if not due:
                continue
            try:
                with self._finish_lock:
                    with self._lock:
                        if split is None or self._split is not split or self._closing:
                            continue
                        self._split = None
                    self._finish_or_fail(split)
            except BaseException:  # kept in self._error for write()/close()
                return
