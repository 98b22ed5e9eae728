"""The perception node (docs/ros_protocol.md "Images"): one robot's camera pipeline, from its rigs' image pairs to
the ``/robot{i}/stereo/points`` cloud its robot node consumes.

    python -m amphi_ros.perception_node --ros-args --params-file perception1.yaml -r __ns:=/robot1

Node ``perception`` in namespace ``/robot{i}``. Subscribes ``/robot{i}/stereo{k}/{left,right}/image_rect`` (taken
raw, read by ``amphi_msgs_py.camera``) and ``.../camera_info`` of every rig, ``/formation/start`` and, in lockstep,
``/clock`` (the sample ticks of the zero-order hold); publishes the cloud and its status. What it does with each input
is ``amphi_perception.loop.PerceptionLoop`` (ROS-free); calibration comes from camera_info YAML files
(``calibration_dir``: ``stereo{k}_left.yaml``, ``stereo{k}_right.yaml``) or, without one, from the scenario's rigs.
It never imports the simulator.
"""

from __future__ import annotations

import contextlib
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import Header

from amphi_formation.scenario import Scenario, ScenarioError, load_scenario
from amphi_msgs_py import qos, rawcdr, topics
from amphi_msgs_py.camera import CORRUPT_IMAGE, UnreadableImage, camera_info_arrays, decode_image
from amphi_msgs_py.convert import stamp_to_ns, start_from_msg
from amphi_perception.loop import DONE, READY, RUNNING, WAITING, Cloud, PerceptionLoop
from amphi_perception.perceiver import load_calibrations
from amphi_ros.guard import GuardRotation, PublisherGuard, intruder_report, parse_names
from amphi_ros.node_status import STATUS_PERIOD_S, NodeStatus, declare_parameters
from amphi_ros.params import MODES
from amphi_ros.roster import Roster
from amphi_ros.runtime import NODE_OPTIONS, publisher, run_node, subscription, wall_timer

NODE_NAME = topics.PERCEPTION_NODE_NAME
IMAGE_HOLD = 4  # images kept while their publisher is not yet identified (amphi_ros.guard)


@dataclass(frozen=True)
class PerceptionParams:
    """The perception node's ROS parameters (docs/ros_protocol.md "Per-node parameters")."""

    scenario_file: str = ""
    robot_id: int = 0  # 0: from the namespace /robot<id>
    mode: str = "lockstep"
    run_dir: str = ""
    calibration_dir: str = ""  # camera_info YAML files of the robot's rigs; empty: the scenario's rigs
    image_publishers: str = topics.sim_node()  # comma-separated node names allowed on the image topics
    check_publishers: bool = True
    roster_file: str = ""  # amphi run's roster of participants (amphi_ros.roster); empty: first come
    start_publishers: str = topics.START_PUBLISHERS  # node names allowed on /formation/start
    max_hold_s: float = 0.5  # realtime: a held measurement is repeated for at most this long


class PerceptionNode(Node):
    """Robot ``robot_id``'s perception. ``scenario``/``robot_id``/``mode`` arguments override the parameters."""

    def __init__(self, scenario: Scenario | None = None, robot_id: int | None = None, mode: str | None = None,
                 *, node_name: str = NODE_NAME, namespace: str | None = None, **node_options: Any) -> None:
        if namespace is None and robot_id is not None:
            namespace = topics.robot_namespace(robot_id)
        super().__init__(node_name, namespace=namespace or "", **{**NODE_OPTIONS, **node_options})
        self.finished, self.exit_code = False, 0
        p = self.params = declare_parameters(self, PerceptionParams)
        sc = self.scenario = scenario or _load(p.scenario_file)
        if not sc.sensing.spec.images:
            raise ScenarioError("sensing.mode", f"the perception node needs image sensing, {sc.name} has "
                                f"{sc.sensing.mode!r}")
        rid = self.robot_id = self._robot_id(sc, robot_id or p.robot_id)
        self.mode = mode or p.mode
        if self.mode not in MODES:
            raise ScenarioError("mode", f"must be one of {', '.join(MODES)}, got {self.mode!r}")
        if not p.max_hold_s > 0:
            raise ScenarioError("max_hold_s", f"must be > 0, got {p.max_hold_s:g}")
        cals = load_calibrations(sc, rid, p.calibration_dir or None)
        self.loop = PerceptionLoop(sc, rid, self.mode, cals, p.max_hold_s)
        lockstep = self.mode == "lockstep"
        self._frame = topics.base_frame(rid)
        self._start_sub = subscription(self, Header, topics.START, self._on_start, qos.latched_qos())
        self._info_subs = [subscription(self, CameraInfo, topics.camera_info_topic(rid, k, side),
                                        partial(self._on_info, k, s), qos.image_qos(lockstep))
                           for k in range(self.loop.n_rigs) for s, side in enumerate(topics.CAMERA_SIDES)]
        self._image_subs = [subscription(self, Image, topics.image_topic(rid, k, side),
                                         partial(self._on_image, k, s), qos.image_qos(lockstep), decode=decode_image)
                            for k in range(self.loop.n_rigs) for s, side in enumerate(topics.CAMERA_SIDES)]
        self._clock_sub = (subscription(self, Clock, topics.CLOCK, self._on_clock, qos.clock_qos(reliable=True),
                                        decode=rawcdr.decode_clock_ns) if lockstep else None)
        self._pub_guards = self._make_guards(p)
        self._guard_rotation = GuardRotation(self._pub_guards)
        self._cloud_pub = publisher(self, PointCloud2, topics.stereo_topic(rid), qos.stereo_qos(lockstep))
        # hardware_id robot{i}/perception: the sim reads the robot's own state from hardware_id robot{i}
        self.status = NodeStatus(self, topics.perception_node(rid).lstrip("/"), self._now_ns)
        self._unmatched: list[str] = []
        wall_timer(self, STATUS_PERIOD_S, self._on_status_timer)
        if not lockstep:  # realtime: the held cloud of each sample without a frame (PerceptionLoop.realtime_tick)
            self.create_timer(sc.dt, self._on_tick)

    def _robot_id(self, sc: Scenario, given: int) -> int:
        ns_id = topics.parse_robot_name(self.get_namespace().strip("/"))
        rid = given or ns_id
        if not rid or rid not in sc.ids:
            raise ScenarioError("robot_id", f"expected one of the scenario's robots {sc.ids} (parameter or "
                                f"namespace /robot<id>), got {rid or 'none'}")
        if ns_id is not None and ns_id != rid:
            raise ScenarioError("robot_id", f"robot {rid} runs in the namespace of robot {ns_id}: use "
                                f"-r __ns:={topics.robot_namespace(rid)}")
        if not sc.robots[sc.index(rid)].controlled:
            raise ScenarioError("robot_id", f"robot {rid} is scripted: it has no perception")
        return rid

    def _make_guards(self, p: PerceptionParams) -> list[PublisherGuard]:
        """Images and camera_info only from the roster's camera source (the sim, or the robot's camera drivers):
        one guard per subscription, in the subscriptions' order (camera k*2 + side); the start only from its
        publishers (``start_publishers``; per message, as the robot node's: a latched foreign start, even one
        published before the run, is never taken)."""
        names = parse_names(p.image_publishers)
        self._image_guards: list[PublisherGuard] = []
        self._info_guards: list[PublisherGuard] = []
        self._start_guard: PublisherGuard | None = None
        if not p.check_publishers:
            return []
        rejects, roster = self.loop.rejects, Roster(p.roster_file)
        if names:
            self._image_guards = [PublisherGuard(self, sub, names, rejects,
                                                 partial(self._accept_image, c // 2, c % 2), hold=IMAGE_HOLD,
                                                 roster=roster) for c, sub in enumerate(self._image_subs)]
            self._info_guards = [PublisherGuard(self, sub, names, rejects,
                                                partial(self._accept_info, c // 2, c % 2), hold=IMAGE_HOLD,
                                                roster=roster) for c, sub in enumerate(self._info_subs)]
        if starters := parse_names(p.start_publishers):
            self._start_guard = PublisherGuard(self, self._start_sub, starters, rejects, self._accept_start,
                                               roster=roster, decode=partial(deserialize_message,
                                                                             message_type=Header))
            self._start_guard.attach()
        return [*self._image_guards, *self._info_guards, *([self._start_guard] if self._start_guard else [])]

    # ---- inputs -------------------------------------------------------------------------------------------------
    def _on_start(self, msg: Header) -> None:
        if self._start_guard is None or self._start_guard.admit(msg):
            self._accept_start(msg)

    def _accept_start(self, msg: Header) -> None:
        t0_ns, name = start_from_msg(msg)
        if self.loop.start(t0_ns, name):
            self._publish(self.loop.take_early())
            self._publish_status()

    def _on_info(self, rig: int, side: int, msg: CameraInfo) -> None:
        if not self._info_guards or self._info_guards[2 * rig + side].admit(msg):
            self._accept_info(rig, side, msg)

    def _accept_info(self, rig: int, side: int, msg: CameraInfo) -> None:
        try:
            info = camera_info_arrays(msg)
        except ValueError:
            self.loop.rejects.add(CORRUPT_IMAGE)
            return
        self.loop.camera_info(rig, side, info)

    def _on_image(self, rig: int, side: int, msg: Any) -> None:
        if not self._image_guards or self._image_guards[2 * rig + side].admit(msg):
            self._accept_image(rig, side, msg)

    def _accept_image(self, rig: int, side: int, msg: Any) -> None:
        if isinstance(msg, UnreadableImage):
            self.loop.rejects.add(CORRUPT_IMAGE)
            return
        self._publish(self.loop.image(rig, side, stamp_to_ns(msg.header.stamp), msg))

    def _on_clock(self, stamp_ns: int) -> None:
        self._publish(self.loop.clock(stamp_ns))

    def _on_tick(self) -> None:
        """Realtime: the sample the clock is in (stamps t_k are sample starts: now - dt/2 rounds to it)."""
        if self.loop.state == RUNNING:
            self._publish(self.loop.realtime_tick(self._now_ns() - round(self.scenario.dt * 0.5e9)))

    def _publish(self, clouds: Sequence[Cloud]) -> None:
        for c in clouds:
            self._cloud_pub.publish(rawcdr.encode_cloud(c.stamp_ns, self._frame, c.ids, c.xyz))
        if clouds and self.loop.state == DONE:
            self._publish_status()
            if self.params.run_dir:  # the final counters, for scripts and tests without a ROS observer
                path = Path(self.params.run_dir) / f"{topics.robot_name(self.robot_id)}.perception.status.json"
                with contextlib.suppress(OSError):
                    path.write_text(json.dumps(self.status_values(), indent=1))

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # ---- readiness and diagnostics --------------------------------------------------------------------------------
    def unmatched(self) -> list[str]:
        """Topics still unmatched: the cloud needs a subscriber; every image, camera_info (and /clock in lockstep)
        subscription a publisher."""
        missing = [self._cloud_pub.topic_name] if self._cloud_pub.get_subscription_count() < 1 else []
        subs = [*self._image_subs, *self._info_subs, *([self._clock_sub] if self._clock_sub is not None else [])]
        missing += [s.topic_name for s in subs if s.get_publisher_count() < 1]
        return missing + [f"{g.topic}(foreign:{','.join(g.foreign)})" for g in self._pub_guards if not g.refresh()]

    def _on_status_timer(self) -> None:
        early = self.loop.state in (WAITING, READY)
        if early:
            self._unmatched = self.unmatched()
            self.loop.state = WAITING if self._unmatched else READY
        else:
            self._guard_rotation.tick()
        if self.status.due(early):
            self._publish_status()

    def status_values(self) -> dict[str, object]:
        values = self.loop.status_values()
        if self.loop.state == WAITING:
            values["unmatched"] = " ".join(self._unmatched)
        if intruders := intruder_report(self._pub_guards):
            values["intruders"] = intruders
        return values

    def _publish_status(self) -> None:
        self.status.publish(self.status_values())


def _load(scenario_file: str) -> Scenario:
    if not scenario_file:
        raise ScenarioError("scenario_file", "parameter required (path of the scenario YAML)")
    return load_scenario(scenario_file)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m amphi_ros.perception_node --ros-args --params-file F -r __ns:=/robot<id>``."""
    return run_node(PerceptionNode, argv)


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["PerceptionNode", "PerceptionParams", "main"]
