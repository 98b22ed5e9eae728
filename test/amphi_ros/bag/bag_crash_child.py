"""Child process for the crash test: records poses at a fixed rate until it is killed.

Usage: python bag_crash_child.py BAG RATE_HZ SPLIT_SECONDS. Prints ``ready`` after the first message.
Message ``n`` of ``/robot1/pose`` has ``pose.position.x == n`` and timestamp = wall time of writing.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from amphi_ros.bag import QOS_LATCHED, BagWriter, TopicSpec
from amphi_ros.bag.typestore import jazzy_typestore

MAX_SECONDS = 30.0  # stop on our own if nobody kills us


def main() -> None:
    bag, rate, split_seconds = Path(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    store = jazzy_typestore()
    T = store.types
    topics = [
        TopicSpec("/robot1/pose", "geometry_msgs/msg/PoseStamped"),
        TopicSpec("/formation/start", "std_msgs/msg/Header", QOS_LATCHED),
    ]
    writer = BagWriter(bag, topics, {"scenario": "crash test\n"}, split_seconds=split_seconds)

    def header(ns: int) -> object:
        return T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](ns // 10**9, ns % 10**9), "world")

    now = time.time_ns()
    writer.write("/formation/start", now, bytes(store.serialize_cdr(header(now), "std_msgs/msg/Header")))
    started = time.monotonic()
    n = 0
    while time.monotonic() - started < MAX_SECONDS:
        now = time.time_ns()
        pose = T["geometry_msgs/msg/Pose"](
            T["geometry_msgs/msg/Point"](float(n), 0.0, 0.0), T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)
        )
        msg = T["geometry_msgs/msg/PoseStamped"](header(now), pose)
        writer.write("/robot1/pose", now, bytes(store.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped")))
        if n == 0:
            print("ready", flush=True)
        n += 1
        delay = started + n / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    writer.close()


if __name__ == "__main__":
    main()
