"""A SIGKILLed writer loses at most about one split: repair() recovers everything older."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from amphi_ros.bag import bag_info, read_messages, repair

CHILD = Path(__file__).with_name("bag_crash_child.py")
RATE_HZ = 200
SPLIT_SECONDS = 1.0
ALLOWED_LOSS_S = 1.2


def run_and_kill(bag: Path, seconds: float) -> int:
    """Start the recording child, SIGKILL it ``seconds`` after its first message; returns the kill time."""
    process = subprocess.Popen(
        [sys.executable, str(CHILD), str(bag), str(RATE_HZ), str(SPLIT_SECONDS)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=dict(os.environ),
        text=True,
    )
    try:
        assert process.stdout is not None
        line = process.stdout.readline()
        assert line.strip() == "ready", process.stderr.read() if process.stderr else line
        time.sleep(seconds)
        assert process.poll() is None, "the writer exited before it was killed"
        killed_ns = time.time_ns()
        process.kill()
        process.wait(timeout=10)
        return killed_ns
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=10)


def test_sigkill_loses_at_most_one_split(tmp_path: Path, record_property: pytest.RecordProperty) -> None:
    bag = tmp_path / "crashed"
    killed_ns = run_and_kill(bag, 3.0)

    before = bag_info(bag)
    assert before.unfinished
    assert before.message_count >= 1  # closed splits are already listed and readable
    with Reader(bag) as reader:
        assert sum(1 for _ in reader.messages()) == before.message_count

    report = repair(bag)

    poses = list(read_messages(bag, ["/robot1/pose"]))
    numbers = [int(x.msg.pose.position.x) for x in poses]  # type: ignore[attr-defined]
    assert numbers == list(range(len(numbers))), "messages are missing in the middle"
    loss_s = (killed_ns - poses[-1].timestamp_ns) / 1e9
    record_property("loss_s", loss_s)
    print(f"SIGKILL loss: {loss_s:.3f} s, {report.recovered_messages} messages recovered from the open split")
    assert loss_s <= ALLOWED_LOSS_S
    assert len(numbers) >= (3.0 - ALLOWED_LOSS_S) * RATE_HZ * 0.9

    latched = list(read_messages(bag, ["/formation/start"]))
    assert len(latched) == 1
    info = bag_info(bag)
    assert not info.unfinished and info.message_count == len(poses) + 1
    assert info.custom_data == {"scenario": "crash test\n"}
    with Reader(bag) as reader:
        assert reader.message_count == info.message_count
    decoded = 0
    for file_info in info.files:
        with (bag / file_info.name).open("rb") as stream:
            reader_ = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
            decoded += sum(1 for _ in reader_.iter_decoded_messages())
    assert decoded == info.message_count
