"""What ``amphi run`` says about the bag when a run stops early: read from the bag, not the recorder's exit status
(Fast DDS can crash the recorder's participant teardown, SIGSEGV, after the bag is closed)."""

from __future__ import annotations

from pathlib import Path

from amphi_cli.orchestrator.session import _bag_closed, recorder_exit_note
from amphi_ros.bag import QOS_LATCHED, BagWriter, TopicSpec

TOPICS = [TopicSpec("/formation/start", "std_msgs/msg/Header", QOS_LATCHED)]


def test_a_closed_bag_counts_as_closed(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    BagWriter(bag, TOPICS, {}, split_seconds=3600).close()
    assert _bag_closed(str(bag))


def test_a_bag_with_its_split_still_open_does_not(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    writer = BagWriter(bag, TOPICS, {}, split_seconds=3600)  # what a killed recorder leaves: .writing/ in place
    try:
        assert not _bag_closed(str(bag))
    finally:
        writer.close()
    assert _bag_closed(str(bag))


def test_no_bag_or_no_metadata_does_not(tmp_path: Path) -> None:
    assert not _bag_closed(str(tmp_path / "missing"))
    (tmp_path / "empty").mkdir()
    assert not _bag_closed(str(tmp_path / "empty"))
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "metadata.yaml").write_bytes(b"\xff\x00 not yaml: [")
    assert not _bag_closed(str(tmp_path / "garbage"))


def test_after_a_normal_end_a_recorder_that_exited_0_says_nothing() -> None:
    assert recorder_exit_note("bag", 0, True) is None
    assert recorder_exit_note("bag", None, True) is None


def test_after_a_normal_end_a_recorder_crash_after_closing_is_a_note() -> None:
    got = recorder_exit_note("run.bag", -11, closed=True)
    assert got is not None
    entry, line = got
    assert entry == {"complete": True, "recorder": "killed by SIGSEGV"}
    assert "killed by SIGSEGV" in line and "after it had closed the bag run.bag" in line and "\n" not in line


def test_after_a_normal_end_a_recorder_gone_before_closing_is_a_warning_with_the_repair() -> None:
    got = recorder_exit_note("run.bag", -9, closed=False)
    assert got is not None
    entry, line = got
    assert entry == {"complete": False, "recorder": "killed by SIGKILL"}
    assert line.startswith("amphi run: warning:") and "amphi bag repair run.bag" in line
