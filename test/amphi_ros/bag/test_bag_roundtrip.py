"""BagWriter output read back with rosbags and with the independent mcap reader."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from bag_samples import CUSTOM_DATA, SAMPLES, STORE
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from amphi_ros.bag import BagWriter, bag_info, format_bag_info, read_messages, storage_files
from amphi_ros.bag.topics import parse_qos_yaml

BASE_NS = 1_735_689_600_000_000_000
COUNT = 3000
ROTATE_EVERY = 700


@dataclass(frozen=True)
class Written:
    path: Path
    messages: list[tuple[str, str, int, bytes]]  # topic, msgtype, timestamp, cdr

    def count(self, topic: str) -> int:
        return sum(1 for x in self.messages if x[0] == topic)


def write_sample_bag(path: Path, count: int = COUNT, rotate_every: int = ROTATE_EVERY) -> Written:
    messages = []
    with BagWriter(path, [x.spec for x in SAMPLES], CUSTOM_DATA, split_seconds=3600) as writer:
        for i in range(count):
            sample = SAMPLES[i % len(SAMPLES)] if i % 3 else SAMPLES[6]  # more poses than the rest
            data = sample.cdr(i)
            timestamp = BASE_NS + i * 1_000_000
            writer.write(sample.spec.name, timestamp, data)
            messages.append((sample.spec.name, sample.spec.msgtype, timestamp, data))
            if (i + 1) % rotate_every == 0:
                writer.rotate()
    return Written(path, messages)


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> Written:
    return write_sample_bag(tmp_path_factory.mktemp("roundtrip") / "run")


def test_files_are_splits(written: Written) -> None:
    names = [x.name for x in storage_files(written.path)]
    expected = -(-COUNT // ROTATE_EVERY)
    assert names == [f"run_{i}.mcap" for i in range(expected)]
    assert sorted(x.name for x in written.path.iterdir()) == sorted([*names, "metadata.yaml"])


def test_rosbags_reader_returns_every_message_unchanged(written: Written) -> None:
    with Reader(written.path) as reader:
        assert reader.message_count == COUNT
        assert reader.storage.metadata.custom == CUSTOM_DATA  # type: ignore[attr-defined]
        got = [(c.topic, c.msgtype, t, bytes(d)) for c, t, d in reader.messages()]
        assert {k: v.msgcount for k, v in reader.topics.items()} == {
            x.spec.name: written.count(x.spec.name) for x in SAMPLES
        }
    assert got == written.messages
    for topic, msgtype, _, data in got:  # every message decodes and re-serializes to the same bytes
        assert bytes(STORE.serialize_cdr(STORE.deserialize_cdr(data, msgtype), msgtype)) == data, topic


def test_read_messages_decodes_every_message(written: Written) -> None:
    got = list(read_messages(written.path))
    assert [(x.topic, x.msgtype, x.timestamp_ns) for x in got] == [x[:3] for x in written.messages]
    for message, (_, msgtype, _, data) in zip(got, written.messages, strict=True):
        assert bytes(STORE.serialize_cdr(message.msg, msgtype)) == data
    poses = list(read_messages(written.path, topics=["/robot1/pose"]))
    assert len(poses) == written.count("/robot1/pose")
    assert all(x.msg.header.frame_id == "world" for x in poses)  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="/nope"):
        list(read_messages(written.path, topics=["/nope"]))


def test_mcap_reader_decodes_every_message(written: Written) -> None:
    decoded = []
    for path in storage_files(written.path):
        with path.open("rb") as stream:
            reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
            assert reader.get_header().profile == "ros2"
            summary = reader.get_summary()
            assert summary is not None and summary.statistics is not None
            assert {x.topic for x in summary.channels.values()} == {x.spec.name for x in SAMPLES}
            assert {x.encoding for x in summary.schemas.values()} == {"ros2msg"}
            for channel in summary.channels.values():
                assert channel.message_encoding == "cdr"
                parse_qos_yaml(channel.metadata["offered_qos_profiles"])
            for schema, channel, message, msg in reader.iter_decoded_messages():
                decoded.append((channel.topic, schema.name, message.log_time, msg))
            (meta,) = [x for x in reader.iter_metadata() if x.name == "rosbag2"]
            assert "paper_fig8" in meta.metadata["serialized_metadata"]
    assert [x[:3] for x in decoded] == [x[:3] for x in written.messages]
    by_type = {x[1]: x[3] for x in decoded}
    assert by_type["geometry_msgs/msg/PoseStamped"].header.frame_id == "world"
    assert by_type["std_msgs/msg/Header"].frame_id.startswith("paper_fig8 ü")
    assert len(by_type["sensor_msgs/msg/PointCloud2"].data) == 12 * 64
    assert by_type["visualization_msgs/msg/MarkerArray"].markers[0].ns == "robots"
    assert by_type["diagnostic_msgs/msg/DiagnosticArray"].status[0].values[0].key == "rejected"
    assert list(by_type["std_msgs/msg/Float64MultiArray"].data)[:3] == [1.0, 0.5, -0.25]
    vectors = [x[3] for x in decoded if x[1] == "geometry_msgs/msg/Vector3Stamped"]
    assert [v.vector.x for v in vectors] == [
        float(STORE.deserialize_cdr(m[3], m[1]).vector.x)  # type: ignore[attr-defined]
        for m in written.messages
        if m[1] == "geometry_msgs/msg/Vector3Stamped"
    ]


def test_metadata_counts_and_times(written: Written) -> None:
    info = bag_info(written.path)
    assert info.storage_id == "mcap" and info.version == 9 and info.ros_distro == "jazzy"
    assert info.message_count == COUNT
    assert sum(x.message_count for x in info.files) == COUNT
    assert [x.message_count for x in info.files[:-1]] == [ROTATE_EVERY] * (len(info.files) - 1)
    assert {x.name: x.message_count for x in info.topics} == {x.spec.name: written.count(x.spec.name) for x in SAMPLES}
    assert {x.name: x.msgtype for x in info.topics} == {x.spec.name: x.spec.msgtype for x in SAMPLES}
    assert info.start_ns == BASE_NS
    assert info.end_ns == BASE_NS + (COUNT - 1) * 1_000_000
    assert info.files[1].start_ns == BASE_NS + ROTATE_EVERY * 1_000_000
    assert info.custom_data == CUSTOM_DATA
    assert not info.unfinished and not info.unlisted_files and not info.missing_files
    assert info.size_bytes == sum(x.stat().st_size for x in written.path.glob("*.mcap"))
    text = format_bag_info(info)
    assert "Messages:          3000" in text
    assert "Topic: /robot1/pose " in text and f"Count: {written.count('/robot1/pose')} " in text
    assert "Start:             Jan 01 2025 00:00:00.000000000 UTC (1735689600.000000000)" in text
    assert "scenario: name: paper_fig8 ... (3 more lines)" in text


def test_latched_qos_is_recorded(written: Written) -> None:
    with Reader(written.path) as reader:
        (start,) = [c for c in reader.connections if c.topic == "/formation/start"]
        (qos,) = start.ext.offered_qos_profiles  # type: ignore[union-attr]
        assert qos.durability.name == "TRANSIENT_LOCAL" and qos.reliability.name == "RELIABLE"
        assert qos.depth == 1
        (pose,) = [c for c in reader.connections if c.topic == "/robot1/pose"]
        assert pose.ext.offered_qos_profiles == []  # type: ignore[union-attr]


def test_splits_close_on_wall_time_even_without_traffic(tmp_path: Path) -> None:
    sample = SAMPLES[4]
    writer = BagWriter(tmp_path / "timed", [sample.spec], {}, split_seconds=0.1)
    try:
        writer.write(sample.spec.name, BASE_NS, sample.cdr(0))
        deadline = time.monotonic() + 5
        while not writer.files and time.monotonic() < deadline:
            time.sleep(0.01)
        assert [x.message_count for x in writer.files] == [1]  # closed by the background thread
        assert bag_info(tmp_path / "timed").message_count == 1  # and published in metadata.yaml
        for i in range(1, 40):
            writer.write(sample.spec.name, BASE_NS + i, sample.cdr(i))
            time.sleep(0.01)
    finally:
        writer.close()
    assert len(writer.files) >= 3
    assert sum(x.message_count for x in writer.files) == 40
    assert len(list(read_messages(tmp_path / "timed"))) == 40


def test_empty_bag_has_one_file_declaring_all_topics(tmp_path: Path) -> None:
    BagWriter(tmp_path / "empty", [x.spec for x in SAMPLES], {"k": "v"}).close()
    info = bag_info(tmp_path / "empty")
    assert [x.name for x in info.files] == ["empty_0.mcap"] and info.message_count == 0
    with Reader(tmp_path / "empty") as reader:
        assert reader.message_count == 0 and len(reader.connections) == len(SAMPLES)
    assert list(read_messages(tmp_path / "empty")) == []
    assert "Messages:          0" in format_bag_info(info)


@pytest.mark.parametrize(("first_ns", "clock"), [
    (BASE_NS, "system time (no /clock topic)"),  # a realtime run at 1x: receive times of the system clock
    (1_000_000_000, "sim time (seconds since the run's start"),  # lockstep: sim time from t0 = 0
])
def test_clock_line_says_what_the_times_count(tmp_path: Path, first_ns: int, clock: str) -> None:
    (pose,) = [x for x in SAMPLES if x.spec.name == "/robot1/pose"]
    with BagWriter(tmp_path / "bag", [pose.spec], {}) as writer:
        for i in range(3):
            writer.write(pose.spec.name, first_ns + i * 1_000_000, pose.cdr(i))
    text = format_bag_info(bag_info(tmp_path / "bag"))
    (line,) = [x for x in text.splitlines() if x.startswith("Clock:")]
    assert line.startswith(f"{'Clock:':<19}{clock}"), text


def test_an_empty_bag_has_no_empty_clock_line(tmp_path: Path) -> None:
    BagWriter(tmp_path / "empty", [x.spec for x in SAMPLES], {}).close()
    assert "Clock:" not in format_bag_info(bag_info(tmp_path / "empty"))


def test_bag_is_readable_while_being_written(tmp_path: Path) -> None:
    sample = SAMPLES[6]
    with BagWriter(tmp_path / "live", [sample.spec], {}) as writer:
        assert bag_info(tmp_path / "live").message_count == 0
        writer.write(sample.spec.name, BASE_NS, sample.cdr(0))
        writer.rotate()
        writer.write(sample.spec.name, BASE_NS + 1, sample.cdr(1))
        with Reader(tmp_path / "live") as reader:  # the closed split, listed in metadata.yaml
            assert [t for _, t, _ in reader.messages()] == [BASE_NS]
        assert bag_info(tmp_path / "live").unfinished
    assert bag_info(tmp_path / "live").message_count == 2


def test_invalid_use_is_rejected(tmp_path: Path) -> None:
    spec = SAMPLES[0].spec
    with pytest.raises(ValueError, match="not a standard"):
        BagWriter(tmp_path / "a", [type(spec)("/x", "amphi_msgs/msg/Nope")], {})
    with pytest.raises(ValueError, match="twice"):
        BagWriter(tmp_path / "b", [spec, spec], {})
    with pytest.raises(TypeError, match="strings"):
        BagWriter(tmp_path / "c", [spec], {"n": 1})  # type: ignore[dict-item]
    with pytest.raises(ValueError, match="split_seconds"):
        BagWriter(tmp_path / "d", [spec], {}, split_seconds=0)
    with pytest.raises(ValueError, match="absolute"):
        type(spec)("clock", spec.msgtype)
    with pytest.raises(ValueError, match="offered_qos_profiles"):
        type(spec)("/clock", spec.msgtype, "- history: keep_last\n  depth: 1\n")
    with pytest.raises(ValueError, match="unknown value"):
        type(spec)("/clock", spec.msgtype, SAMPLES[0].spec.qos.replace("best_effort", "bestest"))  # type: ignore[union-attr]
    assert not any(tmp_path.iterdir())
    writer = BagWriter(tmp_path / "e", [spec], {})
    with pytest.raises(ValueError, match="not declared"):
        writer.write("/other", 0, b"")
    with pytest.raises(ValueError, match="timestamp"):
        writer.write(spec.name, -1, b"")
    writer.close()
    writer.close()  # idempotent
    with pytest.raises(Exception, match="closed"):
        writer.write(spec.name, 0, SAMPLES[0].cdr(0))
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / "e", [spec], {})


def test_concurrent_writers_and_fast_splits(tmp_path: Path) -> None:
    import threading

    specs = [x.spec for x in SAMPLES[3:7]]
    payloads = {x.spec.name: x.cdr(1) for x in SAMPLES[3:7]}
    writer = BagWriter(tmp_path / "threads", specs, {}, split_seconds=0.02, fsync=True)

    def produce(topic: str) -> None:
        for i in range(400):
            writer.write(topic, BASE_NS + i, payloads[topic])
            if i % 50 == 0:
                time.sleep(0.005)

    threads = [threading.Thread(target=produce, args=(x.name,)) for x in specs]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    writer.close()
    info = bag_info(tmp_path / "threads")
    assert info.message_count == 1600 and len(info.files) >= 2
    assert [x.name for x in info.files] == [f"threads_{i}.mcap" for i in range(len(info.files))]
    assert {x.message_count for x in info.topics} == {400}
    with Reader(tmp_path / "threads") as reader:
        assert sum(1 for _ in reader.messages()) == 1600


def test_a_failed_split_is_reported_and_left_for_repair(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from amphi_ros.bag import BagWriteError, repair
    from amphi_ros.bag.split import OpenSplit

    sample = SAMPLES[6]
    writer = BagWriter(tmp_path / "full", [sample.spec], {})
    writer.write(sample.spec.name, BASE_NS, sample.cdr(0))
    writer.rotate()

    def disk_full(self: OpenSplit, *, fsync: bool = False) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(OpenSplit, "finish", disk_full)
    writer.write(sample.spec.name, BASE_NS + 1, sample.cdr(1))
    with pytest.raises(OSError, match="No space"):
        writer.rotate()
    with pytest.raises(BagWriteError, match="No space"):
        writer.write(sample.spec.name, BASE_NS + 2, sample.cdr(2))
    with pytest.raises(BagWriteError, match="lost data"):
        writer.close()
    monkeypatch.undo()
    assert bag_info(tmp_path / "full").unfinished  # the failed split waits in .writing
    report = repair(tmp_path / "full")
    assert report.message_count == 1 and [x.action for x in report.files] == ["kept", "dropped"]
    assert [x.timestamp_ns for x in read_messages(tmp_path / "full")] == [BASE_NS]
