"""Topic names, frame names, node names and the topic list of the amphi wire contract (docs/design.md §13).

Robot ids are positive ints; robot ``i`` is named ``robot{i}``, its body frame is ``robot{i}/base_link``, its
node is ``robot`` in namespace ``/robot{i}`` (``/robot{i}/robot``) and all of its topics live under
``/robot{i}``; the simulator node is ``/sim``, the recorder ``/recorder``.  This module is the only place these
strings are spelled.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, NamedTuple, SupportsIndex

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, Imu, PointCloud2
from std_msgs.msg import Float64MultiArray, Header
from visualization_msgs.msg import MarkerArray

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

WORLD_FRAME = "world"
"""Fixed frame of ground-truth poses (metres, radians)."""

CLOCK = "/clock"
"""rosgraph_msgs/Clock, sim time published by the sim."""
START = "/formation/start"
"""std_msgs/Header, latched: stamp = t0 of the trigger threshold decay, frame_id = scenario name."""
STOP = "/formation/stop"
"""std_msgs/Header, latched: the fleet's e-stop. frame_id ``stop`` (every thruster zero, every robot holds) or
``resume``; stamp = when it was issued (a node applies the newest)."""
LINKS = "/formation/links"
"""std_msgs/Float64MultiArray, latched: link states alpha_1 [rad], beta_1 [m], alpha_2, beta_2, ..."""
DIAGNOSTICS = "/diagnostics"
"""diagnostic_msgs/DiagnosticArray from every node."""
MARKERS = "/sim/markers"
"""visualization_msgs/MarkerArray from the sim."""
TF = "/tf"
"""tf2_msgs/TFMessage: ``world`` -> ``robot{i}/base_link`` from the ground-truth poses. Only in the live view
(amphi_live): rclpy here has no tf2_msgs package, so it never travels on DDS."""
TF_TYPE = "tf2_msgs/msg/TFMessage"

SIM_NODE_NAME = "sim"
"""Node name of the simulator (no namespace); also its diagnostics ``hardware_id``."""
ROBOT_NODE_NAME = "robot"
"""Node name of every robot node; robot ``i``'s runs in namespace ``/robot{i}``."""
RECORDER_NODE_NAME = "recorder"
"""Node name of the recorder (no namespace)."""
THRUSTER_NODE_NAME = "thrusters"
"""Node name of every thruster layer node; robot ``i``'s runs in namespace ``/robot{i}``."""
STOP_HOLDERS = frozenset({ROBOT_NODE_NAME, THRUSTER_NODE_NAME})
"""Node names of the nodes that hold on ``/formation/stop`` and report ``stopped`` on ``/diagnostics``."""
LIVE_NODE_NAME = "live"
"""Node name of the live view's bridge to Foxglove (no namespace)."""
ORCHESTRATOR_NODE_NAME = "amphi_run"
"""Node name of ``amphi run``'s own node (no namespace): it publishes ``/formation/start``."""
COMMAND_NODE_PREFIX = "amphi_"
"""``amphi start`` / ``amphi stop`` name their node ``amphi_<pid>``."""
START_PUBLISHERS = f"/{SIM_NODE_NAME},/{COMMAND_NODE_PREFIX}*"
"""Who may publish ``/formation/start`` (a guard's ``*_publishers`` list, ``*`` a suffix): the sim's autostart,
``amphi run`` and ``amphi start``. ``amphi run`` narrows it to its own node for its children."""
STOP_PUBLISHERS = f"/{COMMAND_NODE_PREFIX}*"
"""Who may publish ``/formation/stop``: ``amphi stop`` and ``amphi start`` (from any terminal: an e-stop)."""
LINKS_PUBLISHERS = f"/{SIM_NODE_NAME}"
"""Who may publish ``/formation/links``: the sim's reshape schedule (a reshaping operator tool adds its name)."""
PERCEPTION_NODE_NAME = "perception"
"""Node name of every perception node (image sensing); robot ``i``'s runs in namespace ``/robot{i}``."""
CAMERA_SIDES = ("left", "right")
"""The two cameras of a stereo rig, in the order their images are used."""

_ROBOT_NAME_RE = re.compile(r"robot([1-9][0-9]*)")
_EVENT_TOPIC_RE = re.compile(r"/robot([1-9][0-9]*)/edges/robot([1-9][0-9]*)/event")


def _robot_id(i: Any) -> int:
    """Return ``i`` as an int if it is a positive integer (bool excluded), else raise ValueError."""
    if isinstance(i, bool):
        raise ValueError(f"robot id must be a positive int, got {i!r}")
    try:
        value = i.__index__()
    except (AttributeError, TypeError):
        raise ValueError(f"robot id must be a positive int, got {i!r}") from None
    if value < 1:
        raise ValueError(f"robot id must be a positive int, got {i!r}")
    return int(value)


def robot_name(i: SupportsIndex) -> str:
    """Name of robot ``i`` (``robot{i}``); also the frame_id of an event sensed by robot ``i``."""
    return f"robot{_robot_id(i)}"


def parse_robot_name(name: str) -> int | None:
    """Inverse of :func:`robot_name`: the id in ``robot{i}``, or None if not a canonical robot name."""
    m = _ROBOT_NAME_RE.fullmatch(name)
    return int(m.group(1)) if m else None


def base_frame(i: SupportsIndex) -> str:
    """Body frame of robot ``i`` (``robot{i}/base_link``): stereo points and cmd_vel are expressed in it."""
    return f"{robot_name(i)}/base_link"


def parse_base_frame(frame_id: str) -> int | None:
    """Inverse of :func:`base_frame`: the robot id of ``robot{i}/base_link``, or None."""
    head, sep, tail = frame_id.partition("/")
    if not sep or tail != "base_link":
        return None
    return parse_robot_name(head)


def stereo_topic(i: SupportsIndex) -> str:
    """``/robot{i}/stereo/points``: one PointCloud2 per camera sample with every robot robot ``i`` detects."""
    return f"/{robot_name(i)}/stereo/points"


def _rig_camera(i: SupportsIndex, rig: SupportsIndex, side: str) -> str:
    k = int(rig.__index__())
    if k < 0 or side not in CAMERA_SIDES:
        raise ValueError(f"camera: expected a rig index >= 0 and a side in {CAMERA_SIDES}, got {k!r}, {side!r}")
    return f"{robot_name(i)}/stereo{k}"


def image_topic(i: SupportsIndex, rig: SupportsIndex, side: str) -> str:
    """``/robot{i}/stereo{k}/{left|right}/image_rect``: sensor_msgs/Image, the rectified image of a rig's camera."""
    return f"/{_rig_camera(i, rig, side)}/{side}/image_rect"


def camera_info_topic(i: SupportsIndex, rig: SupportsIndex, side: str) -> str:
    """``/robot{i}/stereo{k}/{left|right}/camera_info``: sensor_msgs/CameraInfo, published with every image."""
    return f"/{_rig_camera(i, rig, side)}/{side}/camera_info"


def optical_frame(i: SupportsIndex, rig: SupportsIndex, side: str) -> str:
    """``robot{i}/stereo{k}_{left|right}_optical``: a camera's optical frame (REP-103: z forward, x right, y down);
    the frame_id of its images and camera_info."""
    return f"{_rig_camera(i, rig, side)}_{side}_optical"


def event_topic(head: SupportsIndex, tail: SupportsIndex) -> str:
    """``/robot{head}/edges/robot{tail}/event``: Vector3Stamped Delta e of edge head <- tail at its events."""
    h, t = _robot_id(head), _robot_id(tail)
    if h == t:
        raise ValueError(f"an edge needs two distinct robots, got head = tail = {h}")
    return f"/robot{h}/edges/robot{t}/event"


def parse_event_topic(name: str) -> tuple[int, int] | None:
    """Inverse of :func:`event_topic`: ``(head, tail)``, or None if not a canonical event topic."""
    m = _EVENT_TOPIC_RE.fullmatch(name)
    if m is None:
        return None
    head, tail = int(m.group(1)), int(m.group(2))
    if head == tail:
        return None
    return head, tail


def cmd_vel_topic(i: SupportsIndex) -> str:
    """``/robot{i}/cmd_vel``: TwistStamped command in ``robot{i}/base_link``: linear velocity [m/s] and the turn
    rate about +z, ``angular.z`` [rad/s] (docs/design.md §16; 0 unless the heading law turns the robot)."""
    return f"/{robot_name(i)}/cmd_vel"


def imu_topic(i: SupportsIndex) -> str:
    """``/robot{i}/imu``: sensor_msgs/Imu of robot ``i`` (frame ``robot{i}/base_link``, the IMU at the body origin):
    ``orientation`` is the body's attitude in ``world`` (REP-145), from which the robot takes its yaw."""
    return f"/{robot_name(i)}/imu"


def pose_topic(i: SupportsIndex) -> str:
    """``/robot{i}/pose``: PoseStamped ground truth in ``world`` (sim -> recorder only)."""
    return f"/{robot_name(i)}/pose"


def sim_node() -> str:
    """``/sim``: fully qualified name of the simulator node (its params-file key and /diagnostics status name)."""
    return f"/{SIM_NODE_NAME}"


def robot_namespace(i: SupportsIndex) -> str:
    """``/robot{i}``: the namespace of robot ``i``'s node (``-r __ns:=/robot{i}``)."""
    return f"/{robot_name(i)}"


def robot_node(i: SupportsIndex) -> str:
    """``/robot{i}/robot``: fully qualified name of robot ``i``'s node (params-file key, /diagnostics status name,
    the publisher its cmd_vel and the events it senses must come from)."""
    return f"{robot_namespace(i)}/{ROBOT_NODE_NAME}"


def thruster_node(i: SupportsIndex) -> str:
    """``/robot{i}/thrusters``: fully qualified name of robot ``i``'s thruster layer (its /diagnostics status name)."""
    return f"{robot_namespace(i)}/{THRUSTER_NODE_NAME}"


def perception_node(i: SupportsIndex) -> str:
    """``/robot{i}/perception``: fully qualified name of robot ``i``'s perception node (params-file key,
    /diagnostics status name, the publisher its stereo cloud must come from under image sensing)."""
    return f"{robot_namespace(i)}/{PERCEPTION_NODE_NAME}"


def recorder_node() -> str:
    """``/recorder``: fully qualified name of the recorder node (params-file key, /diagnostics status name)."""
    return f"/{RECORDER_NODE_NAME}"


def orchestrator_node() -> str:
    """``/amphi_run``."""
    return f"/{ORCHESTRATOR_NODE_NAME}"


def live_node() -> str:
    """``/live``: fully qualified name of the live-view bridge node (params-file key, /diagnostics status name)."""
    return f"/{LIVE_NODE_NAME}"


def pose_topic_robot(topic: str) -> int | None:
    """The robot id of a ground-truth pose topic ``/robot{i}/pose`` (None for any other topic)."""
    parts = topic.split("/")
    if len(parts) != 3 or parts[0] or parts[2] != "pose":
        return None
    return parse_robot_name(parts[1])


def type_name(msg_type: type) -> str:
    """ROS 2 type string of a generated message class, e.g. ``'geometry_msgs/msg/Vector3Stamped'``."""
    package = msg_type.__module__.split(".", 1)[0]
    return f"{package}/msg/{msg_type.__name__}"


class TopicSpec(NamedTuple):
    """One topic of the contract: name, ROS type string, python message class, publisher QoS."""

    name: str
    type_name: str
    msg_type: type
    qos: QoSProfile


def _spec(name: str, msg_type: type, profile: QoSProfile) -> TopicSpec:
    return TopicSpec(name, type_name(msg_type), msg_type, profile)


def all_topics(
    robot_ids: Iterable[SupportsIndex],
    edges: Iterable[tuple[SupportsIndex, SupportsIndex]],
    *,
    lockstep: bool = True,
    imu_ids: Iterable[SupportsIndex] = (),
) -> list[TopicSpec]:
    """Every topic of a run (for a recorder), in a stable order without duplicates.

    ``robot_ids``: ids of all robots (controlled and scripted); ``edges``: ``(head, tail)`` pairs; ``imu_ids``: the
    robots whose IMU topic the run uses (after the per-robot topics). ``lockstep`` selects the stereo and IMU QoS.
    Each entry unpacks as ``(topic, type_string, msg_class, qos)``.
    """
    from amphi_msgs_py import qos  # imported here: the names and types above need no rclpy (`amphi report`)

    ids = sorted({_robot_id(i) for i in robot_ids})
    specs = [
        _spec(CLOCK, Clock, qos.clock_qos()),
        _spec(START, Header, qos.latched_qos()),
        _spec(LINKS, Float64MultiArray, qos.latched_qos()),
        _spec(DIAGNOSTICS, DiagnosticArray, qos.diagnostics_qos()),
        _spec(MARKERS, MarkerArray, qos.markers_qos()),
    ]
    for i in ids:
        specs.append(_spec(stereo_topic(i), PointCloud2, qos.stereo_qos(lockstep)))
        specs.append(_spec(cmd_vel_topic(i), TwistStamped, qos.cmd_qos()))
        specs.append(_spec(pose_topic(i), PoseStamped, qos.pose_qos()))
    specs += [_spec(imu_topic(i), Imu, qos.imu_qos(lockstep)) for i in sorted({_robot_id(i) for i in imu_ids})]
    seen: set[str] = set()
    for head, tail in edges:
        name = event_topic(head, tail)
        if name not in seen:
            seen.add(name)
            specs.append(_spec(name, Vector3Stamped, qos.event_qos()))
    return specs


def camera_topics(robot_id: SupportsIndex, rigs: int, *, lockstep: bool = True) -> list[TopicSpec]:
    """The image and camera_info topics of robot ``robot_id``'s ``rigs`` stereo rigs (image sensing), rig by rig,
    left then right, image before camera_info; ``lockstep`` selects their QoS (``qos.image_qos``)."""
    from amphi_msgs_py import qos  # imported here, as in all_topics

    profile = qos.image_qos(lockstep)
    return [_spec(name, kind, profile) for k in range(rigs) for side in CAMERA_SIDES
            for name, kind in ((image_topic(robot_id, k, side), Image), (camera_info_topic(robot_id, k, side),
                                                                          CameraInfo))]
