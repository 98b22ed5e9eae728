"""What a recorder records (``amphi_ros.recorder_node``, the live view's bridge): the topics, their types and the
publishers' QoS, from a scenario (``scenario_topics``: the wire contract, ``amphi_msgs_py.all_topics``) or from the
ROS graph (``discover_topics``, as rosbag2 does), and the subscription QoS that takes every message of them.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from amphi_formation.scenario import Scenario
from amphi_msgs_py import topics
from amphi_ros.bag import qos_yaml
from amphi_ros.bag.typestore import message_definition

SUBSCRIPTION_DEPTH = 2000
"""History depth of every recorder subscription: messages buffered while the recorder is busy (e.g. closing)."""
DISCOVERY_SETTLE_S = 1.0
"""Discovery without a topic list: the set of published topics must stay the same this long."""
HIDDEN_BY_DEFAULT = ("/rosout", "/parameter_events")


class RecorderError(ValueError):
    """A recording cannot start (bad parameter, unknown topic, no publisher): one line, exit status 2."""


@dataclass(frozen=True)
class RecordTopic:
    """A topic to record: name, type, message class, the publishers' QoS, whether a publisher precedes the start."""

    name: str
    type_name: str
    msg_type: type
    qos: QoSProfile
    offered_qos_yaml: str
    expect_publisher: bool = True


def profile_yaml(profile: QoSProfile) -> str:
    """One rclpy QoS profile as rosbag2 ``offered_qos_profiles`` YAML."""
    reliability: Literal["reliable", "best_effort"] = (
        "best_effort" if profile.reliability == ReliabilityPolicy.BEST_EFFORT else "reliable")
    durability: Literal["volatile", "transient_local"] = (
        "transient_local" if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile")
    return qos_yaml(reliability, durability, max(1, int(profile.depth)))


def subscription_qos(profile: QoSProfile) -> QoSProfile:
    """The publishers' reliability and durability, keep last :data:`SUBSCRIPTION_DEPTH`."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(SUBSCRIPTION_DEPTH, int(profile.depth)),
                      reliability=profile.reliability, durability=profile.durability)


def message_class(type_name: str) -> type:
    """The rclpy message class of ``pkg/msg/Type`` (RecorderError if it is not installed)."""
    package, kind, name = [*type_name.split("/"), "", ""][:3]
    try:
        module = importlib.import_module(f"{package}.{kind}")
        cls = getattr(module, name)
    except (ImportError, AttributeError, ValueError):
        raise RecorderError(f"message type {type_name} is not installed") from None
    if not isinstance(cls, type):
        raise RecorderError(f"message type {type_name} is not installed")
    return cls


def scenario_topics(sc: Scenario, mode: str, images: bool = False) -> list[RecordTopic]:
    """Every topic a run of ``sc`` publishes (``amphi_msgs_py.all_topics``), with the publishers' QoS.

    Scripted robots run no robot node: their stereo and cmd_vel topics are left out. The IMU topics are in when the
    robots take their heading from them (``heading.source: imu``). ``images``: also the controlled robots' camera
    topics (``amphi_msgs_py.camera_topics``); RecorderError unless the scenario senses with images.
    """
    scripted = [sc.ids[k] for k in range(sc.n) if k not in sc.controlled]
    absent = {topics.stereo_topic(i) for i in scripted} | {topics.cmd_vel_topic(i) for i in scripted}
    imu_ids = [sc.ids[i] for i in sc.controlled] if sc.heading.source == "imu" else []
    specs = topics.all_topics(sc.ids, [(e.head, e.tail) for e in sc.edges], lockstep=mode == "lockstep",
                              imu_ids=imu_ids)
    if images:
        if not sc.sensing.spec.images:
            raise RecorderError(f"images: the scenario senses with {sc.sensing.mode!r}, not images: it has no camera "
                                "topics to record")
        for i in sc.controlled:
            rid = sc.ids[i]
            specs += topics.camera_topics(rid, len(sc.robot_rigs(rid)), lockstep=mode == "lockstep")
    return [RecordTopic(s.name, s.type_name, s.msg_type, s.qos, profile_yaml(s.qos), s.name != topics.START)
            for s in specs if s.name not in absent]


def select(available: Sequence[RecordTopic], wanted: Sequence[str]) -> list[RecordTopic]:
    """The topics named in ``wanted`` (all if empty), in ``available`` order."""
    if not wanted:
        return list(available)
    by_name = {t.name: t for t in available}
    if unknown := [w for w in wanted if w not in by_name]:
        raise RecorderError(f"not a topic of this scenario: {', '.join(unknown)}")
    keep = set(wanted)
    return [t for t in available if t.name in keep]


def combined_qos(profiles: Sequence[QoSProfile]) -> QoSProfile:
    """A subscription profile matching every publisher (rosbag2's rule: reliable / transient local only if all are)."""
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(int(p.depth) for p in profiles),
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _published(node: Node) -> dict[str, list[Any]]:
    """Every topic with a publisher other than ``node`` itself: name -> the publishers' endpoint infos."""
    own = node.get_fully_qualified_name()
    out = {}
    for name, _types in node.get_topic_names_and_types():
        infos = [x for x in node.get_publishers_info_by_topic(name)
                 if f"{x.node_namespace.rstrip('/')}/{x.node_name}" != own]
        if infos:
            out[name] = infos
    return out


def _wait_for_publishers(node: Node, wanted: Sequence[str], timeout_s: float, should_stop: Callable[[], bool]
                         ) -> dict[str, list[Any]]:
    """The published topics once ``wanted`` all have a publisher, or (``wanted`` empty) once the set of published
    topics has not changed for :data:`DISCOVERY_SETTLE_S`; RecorderError on timeout or a stop."""
    deadline = time.monotonic() + timeout_s
    settled = _Settled()
    while True:
        found = _published(node)
        if all(w in found for w in wanted) if wanted else settled(found):
            return found
        if should_stop():
            raise RecorderError("interrupted while discovering topics")
        if time.monotonic() > deadline:
            missing = [w for w in wanted if w not in found] if wanted else []
            what = f"no publisher of {', '.join(missing)}" if missing else "no published topic"
            raise RecorderError(f"{what} after {timeout_s:g} s (start the system first, or pass the scenario)")
        time.sleep(0.05)  # polling the graph cache, which DDS discovery updates in the background


class _Settled:
    """True once the set of published topics (besides ``HIDDEN_BY_DEFAULT``) is non-empty and has not changed for
    :data:`DISCOVERY_SETTLE_S`."""

    def __init__(self) -> None:
        self._since, self._last = time.monotonic(), frozenset[str]()

    def __call__(self, found: Mapping[str, Any]) -> bool:
        names = frozenset(n for n in found if n not in HIDDEN_BY_DEFAULT)
        if names != self._last:
            self._last, self._since = names, time.monotonic()
            return False
        return bool(names) and time.monotonic() - self._since >= DISCOVERY_SETTLE_S


def _discovered(node: Node, name: str, infos: list[Any], strict: bool) -> RecordTopic | None:
    """The topic to record from its publishers' infos; None (with a warning) if it cannot be, or RecorderError
    when ``strict`` (the topic was asked for by name)."""
    type_names = sorted({x.topic_type for x in infos})
    if len(type_names) != 1:
        node.get_logger().warning(f"{name}: publishers disagree on the type {type_names}; not recorded")
        return None
    type_name = type_names[0]
    try:
        message_definition(type_name)
        cls = message_class(type_name)
    except (ValueError, RecorderError) as exc:
        if strict:
            raise RecorderError(f"{name}: {exc}") from None
        node.get_logger().warning(f"{name}: {exc}; not recorded")
        return None
    profiles = [x.qos_profile for x in infos]
    offered = "".join(profile_yaml(p) for p in profiles)
    return RecordTopic(name, type_name, cls, combined_qos(profiles), offered, True)


def discover_topics(node: Node, wanted: Sequence[str], timeout_s: float, should_stop: Callable[[], bool]
                    ) -> list[RecordTopic]:
    """Topics from the ROS graph: those in ``wanted`` once each has a publisher, or (``wanted`` empty) every
    published topic once the set has not changed for :data:`DISCOVERY_SETTLE_S`. Polls the graph (no spinning
    needed); raises RecorderError on timeout. Types outside the Jazzy standard messages are skipped with a warning.
    """
    found = _wait_for_publishers(node, wanted, timeout_s, should_stop)
    names = list(wanted) if wanted else sorted(n for n in found if n not in HIDDEN_BY_DEFAULT)
    out = [t for name in names if (t := _discovered(node, name, found[name], bool(wanted))) is not None]
    if not out:
        raise RecorderError("no recordable topic found")
    return out
