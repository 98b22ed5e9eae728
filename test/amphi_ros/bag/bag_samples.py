"""Sample messages of every type the recorder stores, serialized with rosbags' Jazzy typestore."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from amphi_ros.bag import QOS_BEST_EFFORT, QOS_LATCHED, QOS_RELIABLE, TopicSpec
from amphi_ros.bag.typestore import jazzy_typestore

STORE = jazzy_typestore()
T = STORE.types


def header(i: int, frame: str = "world") -> object:
    return T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](i // 100, (i % 100) * 10_000_000), frame)


def vector3_stamped(i: int) -> object:
    return T["geometry_msgs/msg/Vector3Stamped"](header(i, "robot2"), T["geometry_msgs/msg/Vector3"](i, -0.5, 1e-3))


def point_stamped(i: int) -> object:
    return T["geometry_msgs/msg/PointStamped"](header(i, "robot1/base_link"), T["geometry_msgs/msg/Point"](1.0, i, 0))


def pose_stamped(i: int) -> object:
    pose = T["geometry_msgs/msg/Pose"](
        T["geometry_msgs/msg/Point"](float(i), 2.0, 0.0), T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)
    )
    return T["geometry_msgs/msg/PoseStamped"](header(i), pose)


def twist_stamped(i: int) -> object:
    twist = T["geometry_msgs/msg/Twist"](
        T["geometry_msgs/msg/Vector3"](0.1 * i, 0, 0), T["geometry_msgs/msg/Vector3"](0, 0, 1)
    )
    return T["geometry_msgs/msg/TwistStamped"](header(i, "robot1/base_link"), twist)


def clock(i: int) -> object:
    return T["rosgraph_msgs/msg/Clock"](T["builtin_interfaces/msg/Time"](i // 100, (i % 100) * 10_000_000))


def start_header(i: int) -> object:
    return header(i, f"paper_fig8 ü #{i}")


def float64_multi_array(i: int) -> object:
    layout = T["std_msgs/msg/MultiArrayLayout"]([T["std_msgs/msg/MultiArrayDimension"]("links", 4, 4)], 0)
    return T["std_msgs/msg/Float64MultiArray"](layout, np.array([1.0, 0.5, -0.25, float(i)]))


def diagnostic_array(i: int) -> object:
    status = T["diagnostic_msgs/msg/DiagnosticStatus"](
        level=b"\x00"[0],
        name="robot1/trigger",
        message=f"event {i}",
        hardware_id="robot1",
        values=[T["diagnostic_msgs/msg/KeyValue"]("rejected", str(i % 3))],
    )
    return T["diagnostic_msgs/msg/DiagnosticArray"](header(i), [status])


def marker_array(i: int) -> object:
    marker = T["visualization_msgs/msg/Marker"](
        header=header(i),
        ns="robots",
        id=i % 5,
        type=2,
        action=0,
        pose=pose_stamped(i).pose,  # type: ignore[attr-defined]
        scale=T["geometry_msgs/msg/Vector3"](0.3, 0.3, 0.3),
        color=T["std_msgs/msg/ColorRGBA"](1.0, 0.0, 0.0, 1.0),
        lifetime=T["builtin_interfaces/msg/Duration"](0, 0),
        frame_locked=False,
        points=[T["geometry_msgs/msg/Point"](0.0, 0.0, 0.0)],
        colors=[],
        texture_resource="",
        texture=T["sensor_msgs/msg/CompressedImage"](header(i), "", np.array([], dtype=np.uint8)),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=T["visualization_msgs/msg/MeshFile"]("", np.array([], dtype=np.uint8)),
        mesh_use_embedded_materials=False,
    )
    return T["visualization_msgs/msg/MarkerArray"]([marker])


def point_cloud(i: int, points: int = 64) -> object:
    fields = [T["sensor_msgs/msg/PointField"](name, 4 * k, 7, 1) for k, name in enumerate(("x", "y", "z"))]
    xyz = np.arange(points * 3, dtype=np.float32) + i
    data = xyz.view(np.uint8)
    return T["sensor_msgs/msg/PointCloud2"](
        header(i, "robot1/stereo"), 1, points, fields, False, 12, 12 * points, data, True
    )


@dataclass(frozen=True)
class Sample:
    spec: TopicSpec
    make: Callable[[int], object]

    def cdr(self, i: int) -> bytes:
        return bytes(STORE.serialize_cdr(self.make(i), self.spec.msgtype))


SAMPLES = (
    Sample(TopicSpec("/clock", "rosgraph_msgs/msg/Clock", QOS_BEST_EFFORT), clock),
    Sample(TopicSpec("/formation/start", "std_msgs/msg/Header", QOS_LATCHED), start_header),
    Sample(TopicSpec("/formation/links", "std_msgs/msg/Float64MultiArray", QOS_LATCHED), float64_multi_array),
    Sample(TopicSpec("/robot1/stereo/robot2", "geometry_msgs/msg/PointStamped", QOS_RELIABLE), point_stamped),
    Sample(TopicSpec("/robot1/edges/robot2/event", "geometry_msgs/msg/Vector3Stamped", QOS_LATCHED), vector3_stamped),
    Sample(TopicSpec("/robot1/cmd_vel", "geometry_msgs/msg/TwistStamped", QOS_RELIABLE), twist_stamped),
    Sample(TopicSpec("/robot1/pose", "geometry_msgs/msg/PoseStamped"), pose_stamped),
    Sample(TopicSpec("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", QOS_RELIABLE), diagnostic_array),
    Sample(TopicSpec("/sim/markers", "visualization_msgs/msg/MarkerArray", QOS_RELIABLE), marker_array),
    Sample(TopicSpec("/robot1/stereo/cloud", "sensor_msgs/msg/PointCloud2", QOS_BEST_EFFORT), point_cloud),
)

CUSTOM_DATA = {
    "scenario": 'name: paper_fig8\nrobots:\n  - {id: 1, type: amphibious}\nnote: "quoted: yes" # ü\n',
    "amphi_version": "0.1.0",
    "empty": "",
    "looks_like_null": "null",
    "leading_space": "  x: 1",
}
