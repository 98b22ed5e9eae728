"""Topic declarations of a bag: name, message type and the QoS offered by its publishers."""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache
from typing import Any, Literal

import yaml
from rosbags.interfaces import Qos
from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

Reliability = Literal["reliable", "best_effort"]
Durability = Literal["volatile", "transient_local"]

_INFINITE = "{sec: 9223372036, nsec: 854775807}"
"""rmw's infinite duration as rosbag2 (Jazzy, metadata version 9) serializes it."""

_MSGTYPE = re.compile(r"^[A-Za-z][\w]*/msg/[A-Za-z][\w]*$")


def qos_yaml(reliability: Reliability = "reliable", durability: Durability = "volatile", depth: int = 10) -> str:
    """One keep-last QoS profile in rosbag2's ``offered_qos_profiles`` YAML (metadata version 9)."""
    if depth < 1:
        msg = f"QoS depth must be >= 1, got {depth}"
        raise ValueError(msg)
    return (
        f"- history: keep_last\n  depth: {depth}\n  reliability: {reliability}\n  durability: {durability}\n"
        f"  deadline: {_INFINITE}\n  lifespan: {_INFINITE}\n  liveliness: automatic\n"
        f"  liveliness_lease_duration: {_INFINITE}\n  avoid_ros_namespace_conventions: false\n"
    )


QOS_RELIABLE = qos_yaml("reliable", "volatile", 10)
"""Reliable, volatile, keep last 10 (the ROS default profile)."""
QOS_LATCHED = qos_yaml("reliable", "transient_local", 1)
"""Reliable, transient local, keep last 1: latched topics (``/formation/start``, edge events)."""
QOS_BEST_EFFORT = qos_yaml("best_effort", "volatile", 5)
"""Best effort, volatile, keep last 5 (rclpy's sensor-data profile)."""


def parse_qos_yaml(text: str | list[Any] | None) -> list[Qos]:
    """Parse ``offered_qos_profiles`` (YAML text or its parsed list); ``None`` or empty: unknown (``[]``)."""
    if not text:
        return []
    try:
        profiles = parse_qos(text)
    except (ReaderError, KeyError, TypeError, AttributeError) as exc:
        msg = f"invalid offered_qos_profiles YAML: {exc!r}"
        raise ValueError(msg) from None
    for profile in profiles:
        unknown = [
            field
            for field in ("history", "reliability", "durability", "liveliness")
            if getattr(profile, field).name == "UNKNOWN"
        ]
        if unknown:
            msg = f"invalid offered_qos_profiles YAML: unknown value of {', '.join(unknown)}"
            raise ValueError(msg)
    return profiles


def dump_qos_profiles(profiles: list[Qos]) -> list[dict[str, object]]:
    """QoS profiles as the list of mappings that metadata.yaml (version 9) stores."""
    return [dict(x) for x in dump_qos_v9(profiles)]


@cache
def channel_qos_text(profiles: tuple[Qos, ...]) -> str:
    """The ``offered_qos_profiles`` string of an MCAP channel (what rosbags' writer stores, version 9)."""
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    return str(yaml.dump(dump_qos_profiles(list(profiles)), Dumper=dumper, default_flow_style=False)).strip()


@dataclass(frozen=True)
class TopicSpec:
    """A topic to record.

    Attributes:
        name: Absolute topic name, e.g. ``/robot1/edges/robot2/event``.
        msgtype: ROS 2 message type, e.g. ``geometry_msgs/msg/Vector3Stamped``.
        qos: ``offered_qos_profiles`` YAML (see :func:`qos_yaml`, :data:`QOS_LATCHED`); ``None``: unknown.
    """

    name: str
    msgtype: str
    qos: str | None = None

    def __post_init__(self) -> None:
        if not self.name.startswith("/") or self.name.endswith("/") or "//" in self.name:
            msg = f'topic name {self.name!r} must be absolute, like "/robot1/pose"'
            raise ValueError(msg)
        if not _MSGTYPE.match(self.msgtype):
            msg = f'message type {self.msgtype!r} must look like "geometry_msgs/msg/Vector3Stamped"'
            raise ValueError(msg)
        parse_qos_yaml(self.qos)

    @property
    def qos_profiles(self) -> list[Qos]:
        """The parsed QoS profiles."""
        return parse_qos_yaml(self.qos)
