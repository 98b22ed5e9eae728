"""repair(): salvage what a killed writer left, rebuild metadata.yaml, open with both readers."""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest
from bag_samples import CUSTOM_DATA, SAMPLES, STORE, point_cloud
from hypothesis import example, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from amphi_ros.bag import BagWriter, bag_info, read_messages, repair
from amphi_ros.bag.mcap_scan import scan_mcap

BASE_NS = 1_735_689_600_000_000_000
CLOUD = SAMPLES[-1]
POSE = SAMPLES[6]
FIRST = 50  # poses in the closed split


@dataclass(frozen=True)
class Crashed:
    """A complete bag plus what a crash during its second split would have left on disk."""

    path: Path
    metadata_after_first_split: str
    second_split: bytes
    stamps: list[int]  # timestamps of the second split's messages, in write order
    chunk_ends: list[tuple[int, int]]  # (end offset of a chunk, messages in the chunks up to it)

    @property
    def total(self) -> int:
        return len(self.stamps)


def mcap_messages(path: Path) -> list[tuple[str, int]]:
    """Decode every message of a storage file with the mcap package."""
    with path.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        return [(c.topic, m.log_time) for _, c, m, _ in reader.iter_decoded_messages()]


def chunk_ends(path: Path, stamps: list[int]) -> list[tuple[int, int]]:
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    ends, total = [], 0
    for index in sorted(summary.chunk_indexes, key=lambda x: x.chunk_start_offset):
        total += sum(1 for t in stamps if index.message_start_time <= t <= index.message_end_time)
        ends.append((index.chunk_start_offset + index.chunk_length, total))
    return ends


@pytest.fixture(scope="module")
def crashed(tmp_path_factory: pytest.TempPathFactory) -> Crashed:
    path = tmp_path_factory.mktemp("template") / "run"
    stamps: list[int] = []
    with BagWriter(path, [x.spec for x in SAMPLES], CUSTOM_DATA, split_seconds=3600) as writer:
        for i in range(FIRST):
            writer.write(POSE.spec.name, BASE_NS + i, POSE.cdr(i))
        writer.rotate()
        metadata = (path / "metadata.yaml").read_text()
        for i in range(40):  # ~100 KiB clouds: rosbags closes a chunk every ~1 MiB
            timestamp = BASE_NS + 10**9 + i * 10**6
            cloud = STORE.serialize_cdr(point_cloud(i, points=8500), CLOUD.spec.msgtype)
            writer.write(CLOUD.spec.name, timestamp, bytes(cloud))
            writer.write(POSE.spec.name, timestamp + 1, POSE.cdr(i))
            stamps.extend([timestamp, timestamp + 1])
    second = path / "run_1.mcap"
    return Crashed(path, metadata, second.read_bytes(), stamps, chunk_ends(second, stamps))


def simulate_crash(crashed: Crashed, target: Path, keep: int) -> Path:
    """The directory a SIGKILL leaves: split 0 closed and listed, a ``keep``-byte prefix of split 1."""
    bag = target / "run"
    shutil.copytree(crashed.path, bag)
    (bag / "run_1.mcap").unlink()
    (bag / "metadata.yaml").write_text(crashed.metadata_after_first_split)
    staging = bag / ".writing" / "run_1"
    staging.mkdir(parents=True)
    (staging / "run_1.mcap").write_bytes(crashed.second_split[:keep])
    return bag


def test_template_has_several_chunks(crashed: Crashed) -> None:
    assert len(crashed.chunk_ends) >= 3
    assert crashed.chunk_ends[-1][1] == crashed.total


@settings(max_examples=12, deadline=None)
@given(fraction=st.floats(min_value=0, max_value=1))
@example(fraction=0.0)
@example(fraction=1.0)
def test_repair_recovers_every_complete_chunk(crashed: Crashed, fraction: float) -> None:
    keep = int(fraction * len(crashed.second_split))
    expected = max([n for end, n in crashed.chunk_ends if end <= keep], default=0)
    with tempfile.TemporaryDirectory() as tmp:
        bag = simulate_crash(crashed, Path(tmp), keep)
        assert bag_info(bag).unfinished
        with Reader(bag) as reader:  # readable even before repair: it lists the closed split only
            assert reader.message_count == FIRST

        report = repair(bag)

        assert report.recovered_messages == expected
        assert report.message_count == FIRST + expected
        assert not (bag / ".writing").exists()
        with Reader(bag) as reader:
            assert reader.message_count == FIRST + expected
            assert sum(1 for _ in reader.messages()) == FIRST + expected
            assert reader.storage.metadata.custom == CUSTOM_DATA  # type: ignore[attr-defined]
        decoded = [m for f in sorted(bag.glob("*.mcap")) for m in mcap_messages(f)]
        assert len(decoded) == FIRST + expected
        assert [t for _, t in decoded[FIRST:]] == crashed.stamps[:expected]
        info = bag_info(bag)
        assert not info.unfinished and info.message_count == FIRST + expected
        assert [x.name for x in info.files] == (["run_0.mcap", "run_1.mcap"] if expected else ["run_0.mcap"])
        assert len(list(read_messages(bag))) == FIRST + expected
        assert not repair(bag).changed  # idempotent


def test_an_empty_open_split_is_said_to_be_empty(crashed: Crashed, tmp_path: Path) -> None:
    # the usual leftover of a killed recorder (the writer holds a chunk in memory): it said "not an MCAP file (bad
    # magic)", as if something had been damaged
    report = repair(simulate_crash(crashed, tmp_path, 0))
    assert [(f.name, f.action, f.detail) for f in report.files if f.action == "dropped"] == \
        [("run_1.mcap", "dropped", "empty: nothing of it reached the disk")]


def test_repair_of_a_healthy_bag_changes_nothing(crashed: Crashed, tmp_path: Path) -> None:
    bag = tmp_path / "run"
    shutil.copytree(crashed.path, bag)
    before = (bag / "metadata.yaml").read_text()
    report = repair(bag)
    assert not report.changed and report.message_count == FIRST + crashed.total
    assert [x.action for x in report.files] == ["kept", "kept"]
    assert (bag / "metadata.yaml").read_text() == before


def test_repair_rebuilds_lost_metadata_with_embedded_custom_data(crashed: Crashed, tmp_path: Path) -> None:
    bag = simulate_crash(crashed, tmp_path, crashed.chunk_ends[1][0])
    (bag / "metadata.yaml").unlink()
    report = repair(bag)
    assert report.custom_data_source == "mcap"
    info = bag_info(bag)
    assert info.custom_data == CUSTOM_DATA
    assert info.message_count == FIRST + crashed.chunk_ends[1][1]
    assert {x.name for x in info.topics} == {x.spec.name for x in SAMPLES}  # channels declare every topic
    counts = {x.name: x.message_count for x in info.topics}
    assert counts[POSE.spec.name] + counts[CLOUD.spec.name] == info.message_count
    with Reader(bag) as reader:
        assert sum(1 for _ in reader.messages()) == info.message_count


def test_repair_salvages_or_drops_damaged_complete_files(crashed: Crashed, tmp_path: Path) -> None:
    bag = tmp_path / "run"
    shutil.copytree(crashed.path, bag)
    data = (bag / "run_1.mcap").read_bytes()
    (bag / "run_1.mcap").write_bytes(data[: crashed.chunk_ends[0][0] + 100])  # footer gone
    (bag / "run_2.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 50)  # nothing intact
    report = repair(bag)
    actions = {x.name: x.action for x in report.files}
    assert actions == {"run_0.mcap": "kept", "run_1.mcap": "recovered", "run_2.mcap": "dropped"}
    assert (bag / "run_2.mcap.unreadable").exists()
    assert report.message_count == FIRST + crashed.chunk_ends[0][1]
    with Reader(bag) as reader:
        assert sum(1 for _ in reader.messages()) == report.message_count
    assert "recovered" in report.format() and "dropped" in report.format()


def test_scan_of_a_complete_file_matches_the_mcap_reader(crashed: Crashed) -> None:
    scan = scan_mcap(crashed.path / "run_1.mcap")
    assert scan.complete and scan.error is None
    assert scan.valid_bytes == scan.size - 8  # everything but the closing magic
    assert [m.log_time for m in scan.messages] == crashed.stamps
    assert {c.topic for c in scan.channels.values()} == {x.spec.name for x in SAMPLES}
    assert "rosbag2" in scan.metadata
