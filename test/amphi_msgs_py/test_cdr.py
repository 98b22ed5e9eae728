"""Messages survive CDR serialization (what DDS and rosbag2 carry) bit-exactly. Needs no rclpy.init."""

from __future__ import annotations

from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray, Header

import amphi_msgs_py as m


def _cdr(msg: object, cls: type) -> Any:
    return deserialize_message(serialize_message(msg), cls)


def _detections(k: int) -> st.SearchStrategy[tuple[np.ndarray, np.ndarray]]:
    """k ids and k x 3 float64 of arbitrary bit patterns (NaN payloads, -0.0, subnormals, infinities)."""
    xyz = hnp.arrays(np.uint64, (k, 3)).map(lambda u: u.view(np.float64))
    return st.tuples(hnp.arrays(np.uint32, k), xyz)


@settings(max_examples=200)
@given(st.integers(0, 50).flatmap(_detections))
def test_point_cloud_cdr_round_trip_bit_exact(data: tuple[np.ndarray, np.ndarray]) -> None:
    ids, xyz = data
    msg = m.points_to_cloud(1_234_567_890_123, "robot7/base_link", ids, xyz)
    back = _cdr(msg, PointCloud2)
    assert back == msg
    assert m.check_cloud(back, "robot7/base_link", set(ids.tolist()), np.inf) in (
        None,
        "nonfinite",
        "self_id",
        "duplicate_id",
    )
    ids2, xyz2 = m.cloud_to_points(back)
    np.testing.assert_array_equal(ids2, ids.astype(np.int64))
    np.testing.assert_array_equal(xyz2.view(np.uint64), xyz.view(np.uint64))
    assert m.stamp_to_ns(back.header.stamp) == 1_234_567_890_123


def test_other_messages_cdr_round_trip() -> None:
    msgs = [
        (m.vector3_stamped(5, "robot2", [1.0, -2.0, 1e-300]), Vector3Stamped),
        (m.twist_stamped(5, "robot2/base_link", [0.6, 0.0, -0.1]), TwistStamped),
        (m.pose_stamped(5, [6.0, 6.0, 0.0], 1.0), PoseStamped),
        (m.links_msg([[0.75 * np.pi, np.sqrt(2)], [np.pi / 2, 1.0]]), Float64MultiArray),
        (m.start_msg(3 * 10**9, "paper_fig8"), Header),
        (m.clock_msg(42), Clock),
    ]
    for msg, cls in msgs:
        assert _cdr(msg, cls) == msg, cls


def test_diagnostic_level_survives_cdr() -> None:
    # rclpy 7.1.6 mis-serializes a plain int in an octet field; the builder stores bytes.
    statuses = [m.diagnostic_status("robot1/trigger", "robot1", lvl, {"n": lvl}) for lvl in range(4)]
    arr = m.diagnostic_array(1, statuses)
    back = _cdr(arr, DiagnosticArray)
    assert [s.level for s in back.status] == [b"\x00", b"\x01", b"\x02", b"\x03"]
    assert back == arr
