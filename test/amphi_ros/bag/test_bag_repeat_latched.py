"""BagWriter(repeat_latched=...): every split after a latched message opens with its newest copy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bag_samples import STORE, T, header, pose_stamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from amphi_ros.bag import QOS_LATCHED, BagWriter, TopicSpec, bag_info, read_messages

START = "/formation/start"
LINKS = "/formation/links"
POSE = "/robot1/pose"
TOPICS = [TopicSpec(START, "std_msgs/msg/Header", QOS_LATCHED),
          TopicSpec(LINKS, "std_msgs/msg/Float64MultiArray", QOS_LATCHED),
          TopicSpec(POSE, "geometry_msgs/msg/PoseStamped")]


def cdr(msg: object, msgtype: str) -> bytes:
    return bytes(STORE.serialize_cdr(msg, msgtype))


def links(value: float) -> bytes:
    layout = T["std_msgs/msg/MultiArrayLayout"]([], 0)
    return cdr(T["std_msgs/msg/Float64MultiArray"](layout, np.array([value, 1.0])), "std_msgs/msg/Float64MultiArray")


def test_latched_messages_open_every_later_split(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    with BagWriter(bag, TOPICS, {}, split_seconds=3600, repeat_latched=[START, LINKS]) as writer:
        writer.write(POSE, 10, cdr(pose_stamped(0), "geometry_msgs/msg/PoseStamped"))  # split 0: before the start
        writer.rotate()
        writer.write(START, 20, cdr(header(0), "std_msgs/msg/Header"))  # split 1 opens with the start itself
        writer.write(LINKS, 21, links(0.5))
        writer.write(POSE, 22, cdr(pose_stamped(1), "geometry_msgs/msg/PoseStamped"))
        writer.rotate()
        writer.write(POSE, 30, cdr(pose_stamped(2), "geometry_msgs/msg/PoseStamped"))  # split 2: start + links
        writer.write(LINKS, 31, links(0.7))
        writer.rotate()
        writer.write(LINKS, 40, links(0.9))  # split 3 opens with a new links message: only the start is repeated
        assert writer.message_count == 7
        assert writer.repeated_count == 3
    per_file = []
    for item in bag_info(bag).files:
        with (bag / item.name).open("rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            per_file.append([(c.topic, m.log_time, list(getattr(d, "data", []))[:1])
                             for _, c, m, d in reader.iter_decoded_messages(log_time_order=False)])
    assert per_file == [
        [(POSE, 10, [])],
        [(START, 20, []), (LINKS, 21, [0.5]), (POSE, 22, [])],
        [(START, 30, []), (LINKS, 30, [0.5]), (POSE, 30, []), (LINKS, 31, [0.7])],
        [(START, 40, []), (LINKS, 40, [0.9])],
    ]
    counts = {t.name: t.message_count for t in bag_info(bag).topics}
    assert counts == {START: 3, LINKS: 4, POSE: 3}
    assert sum(1 for _ in read_messages(bag)) == 10


def test_repeat_latched_topics_must_be_declared(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not declared"):
        BagWriter(tmp_path / "bag", TOPICS, {}, repeat_latched=["/nope"])
