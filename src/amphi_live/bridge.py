"""The ROS side of a live run: node ``/live`` forwards the run's topics to the live view's Foxglove server.

    python -m amphi_live.bridge --ros-args --params-file live.yaml      # amphi run --live starts it

It knows the run's topics from the scenario (``amphi_msgs_py.all_topics``, as the recorder) and advertises them all
at once, plus ``/tf``; it subscribes a topic (raw: the CDR bytes go out unchanged) only while a client watches it,
and the poses while a client watches ``/tf``. The sim serializes its observer topics (poses, markers, ``/clock``)
only while someone subscribes them, so a live view nobody watches costs the run nothing. Its status on
``/diagnostics`` (``state=ready`` once the server listens; ``url``, ``clients``, ``forwarded``) lets ``amphi run``
wait for it before the start, so a viewer connected early sees the run from its first sample.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.subscription import Subscription

from amphi_formation.scenario import ScenarioError, load_scenario
from amphi_live.address import DEFAULT, parse_address
from amphi_live.server import LiveServer
from amphi_live.transforms import tf_from_pose
from amphi_msgs_py import rawcdr, topics
from amphi_ros.node_status import STATUS_PERIOD_S, NodeStatus, declare_parameters
from amphi_ros.params import MODES
from amphi_ros.record_topics import RecordTopic, scenario_topics
from amphi_ros.runtime import NODE_OPTIONS, QUIET_SUB, run_node, wall_timer

NODE_NAME = topics.LIVE_NODE_NAME
DEPTH = 50  # queued messages per subscription: a viewer is never a reason for the run to wait (keep last)


@dataclass(frozen=True)
class LiveParams:
    """The bridge's ROS parameters."""

    scenario_file: str = ""
    mode: str = "lockstep"  # selects the stereo QoS, as for every node of the run
    address: str = DEFAULT  # HOST:PORT of the WebSocket server
    wait_for_viewer: bool = False  # report ready only once a client watches and its topics are matched


def bridge_params(scenario_file: str, mode: str, address: str, wait_for_viewer: bool = False) -> dict[str, Any]:
    """The bridge's ``ros__parameters`` for a run (write them with ``amphi_ros.params.write_params``)."""
    return {"scenario_file": str(scenario_file), "mode": mode, "address": address, "wait_for_viewer": wait_for_viewer}


def bridge_command(python: str, params_file: str) -> list[str]:
    return [python, "-m", "amphi_live.bridge", "--ros-args", "--params-file", str(params_file)]


def _viewer_qos(profile: QoSProfile) -> QoSProfile:
    """The publisher's reliability and durability (latched topics reach a late viewer), keep last DEPTH."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(DEPTH, int(profile.depth)),
                      reliability=profile.reliability, durability=profile.durability)


class LiveBridge(Node):
    """Forwards the watched topics of a run to a :class:`~amphi_live.server.LiveServer`."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__(NODE_NAME, **{**NODE_OPTIONS, **node_options})
        self.finished, self.exit_code = False, 0  # runs until it is stopped
        p = declare_parameters(self, LiveParams)
        self._wait_for_viewer = p.wait_for_viewer
        if p.mode not in MODES:
            raise ScenarioError("mode", f"must be one of {', '.join(MODES)}, got {p.mode!r}")
        if not p.scenario_file:
            raise ScenarioError("scenario_file", "parameter required (path of the scenario YAML)")
        try:
            host, port = parse_address(p.address)
        except ValueError as exc:
            raise ScenarioError("address", str(exc)) from None
        self._topics: dict[str, RecordTopic] = {t.name: t for t in scenario_topics(load_scenario(p.scenario_file),
                                                                                     p.mode)}
        self._subs: dict[str, Subscription] = {}
        self._forward: frozenset[str] = frozenset()  # watched topics (a snapshot, read by the callbacks)
        self._tf = False  # a client watches /tf
        self._latest_ns = 0  # the newest stamp seen: the run's clock
        self._announced_ns = -1
        self._changed = threading.Event()
        self._wake = self.create_guard_condition(self._reconcile)
        channels = [(t.name, t.type_name) for t in self._topics.values()] + [(topics.TF, topics.TF_TYPE)]
        try:
            self.server = LiveServer(channels, host, port, on_watch=self._on_watch)
        except RuntimeError as exc:  # foxglove raises it when it cannot bind
            raise ScenarioError("address", f"{host}:{port}: cannot serve there ({exc})") from None
        self.status = NodeStatus(self, NODE_NAME, lambda: self._latest_ns)
        self._ticks = 0
        wall_timer(self, STATUS_PERIOD_S / 2, self._on_timer)
        print(f"amphi live: the live view is at {self.server.url} (Foxglove: Open connection -> Foxglove "
              f"WebSocket; layout docs/foxglove/amphi.json)", file=sys.stderr, flush=True)
        self._publish_status()

    # ---- which topics to take ---------------------------------------------------------------------------------
    def _on_watch(self) -> None:
        """On the server's thread: wake the executor, which changes the subscriptions on its own thread."""
        self._changed.set()
        self._wake.trigger()

    def _reconcile(self) -> None:
        if not self._changed.is_set() and self._subs.keys() == self._needed():
            return
        self._changed.clear()
        watched = self.server.watched()
        self._forward = frozenset(watched)
        self._tf = topics.TF in watched
        needed = self._needed()
        for name in [n for n in self._subs if n not in needed]:
            self.destroy_subscription(self._subs.pop(name))
        for name in sorted(needed - self._subs.keys()):
            t = self._topics[name]
            self._subs[name] = self.create_subscription(t.msg_type, name, self._callback(t), _viewer_qos(t.qos),
                                                        raw=True, event_callbacks=QUIET_SUB)

    def _needed(self) -> set[str]:
        poses = {n for n in self._topics if topics.pose_topic_robot(n) is not None} if self._tf else set()
        return (set(self._forward) & self._topics.keys()) | poses

    def _callback(self, t: RecordTopic) -> Callable[[bytes], None]:
        name, type_name = t.name, t.type_name
        is_pose = topics.pose_topic_robot(name) is not None
        log = self.server.log

        def on_message(data: bytes) -> None:
            stamp = rawcdr.message_stamp_ns(type_name, data)
            if stamp is None:
                stamp = self._latest_ns
            elif stamp > self._latest_ns:
                self._latest_ns = stamp
            if name in self._forward:
                log(name, data, stamp)
            if is_pose and self._tf and (tf := tf_from_pose(name, data)) is not None:
                log(topics.TF, tf[1], tf[0])

        return on_message

    # ---- status -----------------------------------------------------------------------------------------------
    def _on_timer(self) -> None:
        self._reconcile()
        if self._latest_ns != self._announced_ns:  # the app's clock: the run's time
            self._announced_ns = self._latest_ns
            self.server.broadcast_time(self._latest_ns)
        self._ticks += 1
        if self._ticks % (2 if self._ticks < 50 else 10) == 0:  # 5 Hz for the first 5 s (readiness), then 1 Hz
            self._publish_status()

    def state(self) -> str:
        """``ready``; with ``wait_for_viewer`` only once a client watches something and every topic it watches
        that is published before the start has its publisher matched (so nothing of the run is missed)."""
        if not self._wait_for_viewer:
            return "ready"
        if not self._subs:
            return "waiting"
        early = [s for name, s in self._subs.items() if name != topics.START]
        return "ready" if all(s.get_publisher_count() > 0 for s in early) else "waiting"

    def status_values(self) -> dict[str, object]:
        return {"state": self.state(), "url": self.server.url, "clients": self.server.clients_seen(),
                "watched": " ".join(sorted(self._forward)), "forwarded": self.server.sent}

    def _publish_status(self) -> None:
        self.status.publish(self.status_values())

    def destroy_node(self) -> None:
        self.server.stop()
        super().destroy_node()


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m amphi_live.bridge --ros-args --params-file F``."""
    return run_node(LiveBridge, argv)


if __name__ == "__main__":
    sys.exit(main())
