"""Conversions between amphi's wire messages and numpy (docs/design.md §13).

Units: positions and vectors in metres, velocities in m/s, angles in radians, times as integer nanoseconds
(``*_ns``) or float seconds (``*_s``). Builders copy their inputs; readers return fresh float64 arrays.
"""

from __future__ import annotations

import functools
import itertools
import math
import operator
import sys
from collections.abc import Mapping, Sequence
from typing import Any, SupportsIndex

import numpy as np
import numpy.typing as npt
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3, Vector3Stamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, PointCloud2, PointField
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension

from amphi_msgs_py.topics import WORLD_FRAME

NS_PER_S = 1_000_000_000
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
_UINT32_MAX = 2**32 - 1

# ----------------------------------------------------------------------------------------------- time


def ns_to_stamp(ns: SupportsIndex) -> Time:
    """Integer nanoseconds -> ``builtin_interfaces/Time`` (sec floors, nanosec in [0, 1e9)).

    Raises TypeError for non-integers (floats would silently lose precision), ValueError if sec leaves int32.
    """
    value = operator.index(ns)
    sec, nanosec = divmod(value, NS_PER_S)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise ValueError(f"stamp {value} ns does not fit builtin_interfaces/Time (int32 seconds)")
    return Time(sec=sec, nanosec=nanosec)


def stamp_to_ns(stamp: Time) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def dt_to_ns(dt_s: float) -> int:
    """Control period [s] -> integer nanoseconds (rounded: 0.01 s -> 10_000_000). ValueError if not > 0."""
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt must be a positive finite number of seconds, got {dt_s!r}")
    dt_ns = round(dt_s * NS_PER_S)
    if dt_ns < 1:
        raise ValueError(f"dt {dt_s!r} s is below 1 ns")
    return dt_ns


def sample_time_ns(k: SupportsIndex, t0_ns: SupportsIndex, dt_s: float) -> int:
    """Stamp [ns] of sample ``k``: ``t0 + k * dt`` in exact integer arithmetic (inverse of sample_index)."""
    return operator.index(t0_ns) + operator.index(k) * dt_to_ns(dt_s)


def sample_index(stamp_ns: SupportsIndex, t0_ns: SupportsIndex, dt_s: float) -> int:
    """Index k of the sample nearest to ``stamp_ns`` (t_k = t0 + k dt; halves round up; may be negative)."""
    dt_ns = dt_to_ns(dt_s)
    return (operator.index(stamp_ns) - operator.index(t0_ns) + dt_ns // 2) // dt_ns


def _header(stamp_ns: SupportsIndex, frame_id: str) -> Header:
    return Header(stamp=ns_to_stamp(stamp_ns), frame_id=frame_id)


def clock_msg(ns: SupportsIndex) -> Clock:
    """``rosgraph_msgs/Clock`` at ``ns`` nanoseconds of sim time."""
    return Clock(clock=ns_to_stamp(ns))


def start_msg(t0_ns: SupportsIndex, scenario_name: str) -> Header:
    """``/formation/start`` message: ``std_msgs/Header`` with stamp = t0 and frame_id = scenario name."""
    return _header(t0_ns, scenario_name)


def start_from_msg(msg: Header) -> tuple[int, str]:
    """Inverse of :func:`start_msg`: ``(t0_ns, scenario_name)``."""
    return stamp_to_ns(msg.stamp), msg.frame_id


STOP_FRAME, RESUME_FRAME = "stop", "resume"


def stop_msg(stamp_ns: SupportsIndex, stopped: bool) -> Header:
    """``/formation/stop`` message: ``std_msgs/Header``, frame_id ``stop`` or ``resume``, stamp = when issued."""
    return _header(stamp_ns, STOP_FRAME if stopped else RESUME_FRAME)


def stop_from_msg(msg: Header) -> tuple[int, bool]:
    """Inverse of :func:`stop_msg`: ``(stamp_ns, stopped)``; ValueError for another frame_id."""
    if msg.frame_id not in (STOP_FRAME, RESUME_FRAME):
        raise ValueError(f"frame_id must be {STOP_FRAME!r} or {RESUME_FRAME!r}, got {msg.frame_id[:40]!r}")
    return stamp_to_ns(msg.stamp), msg.frame_id == STOP_FRAME


def twist_angular_z(msg: Any) -> float:
    """The yaw rate (angular z, rad/s) of a ``TwistStamped`` (or an ``amphi_msgs_py.rawcdr`` view)."""
    return float(msg.twist.angular.z)


# ------------------------------------------------------------------------------------------- vectors


def _vec3(v: npt.ArrayLike, what: str) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,):
        raise ValueError(f"{what} must have shape (3,), got {a.shape}")
    return float(a[0]), float(a[1]), float(a[2])


def vector3_stamped(stamp_ns: SupportsIndex, frame_id: str, v: npt.ArrayLike) -> Vector3Stamped:
    """``geometry_msgs/Vector3Stamped`` from ``v`` (3,) [m]; edge events use frame_id = sensing robot."""
    x, y, z = _vec3(v, "v")
    return Vector3Stamped(header=_header(stamp_ns, frame_id), vector=Vector3(x=x, y=y, z=z))


def vector3_to_np(msg: Vector3Stamped | Vector3) -> npt.NDArray[np.float64]:
    """``Vector3Stamped`` (or bare ``Vector3``, or an ``amphi_msgs_py.rawcdr`` view of either) -> (3,) float64."""
    v = msg.vector if isinstance(msg, Vector3Stamped) else getattr(msg, "vector", msg)
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def twist_stamped(stamp_ns: SupportsIndex, frame_id: str, linear: npt.ArrayLike,
                  angular_z: float = 0.0) -> TwistStamped:
    """``geometry_msgs/TwistStamped`` with linear velocity ``linear`` (3,) [m/s] and turn rate ``angular_z`` about +z
    [rad/s] (angular x, y are 0)."""
    x, y, z = _vec3(linear, "linear")
    msg = TwistStamped(header=_header(stamp_ns, frame_id))
    msg.twist.linear = Vector3(x=x, y=y, z=z)
    msg.twist.angular = Vector3(x=0.0, y=0.0, z=float(angular_z))
    return msg


def twist_linear_to_np(msg: TwistStamped) -> npt.NDArray[np.float64]:
    """Linear part of a ``TwistStamped`` -> (3,) float64 [m/s]."""
    return vector3_to_np(msg.twist.linear)


# ----------------------------------------------------------------------------------------------- imu


def imu_msg(stamp_ns: SupportsIndex, frame_id: str, q: npt.ArrayLike, yaw_variance: float = 0.0) -> Imu:
    """``sensor_msgs/Imu`` carrying an orientation only: ``q`` (4,) unit quaternion (x, y, z, w) of the body in
    ``world``, its covariance diagonal ``yaw_variance`` [rad²]; angular velocity and linear acceleration are marked
    absent (element 0 of their covariance = -1, as the message definition says)."""
    a = np.asarray(q, dtype=np.float64)
    if a.shape != (4,):
        raise ValueError(f"q must have shape (4,), got {a.shape}")
    msg = Imu(header=_header(stamp_ns, frame_id))
    o = msg.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in a)
    var = float(yaw_variance)
    msg.orientation_covariance = [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var]
    msg.angular_velocity_covariance[0] = -1.0
    msg.linear_acceleration_covariance[0] = -1.0
    return msg


def imu_orientation_to_np(msg: Imu) -> npt.NDArray[np.float64]:
    """The orientation of a ``sensor_msgs/Imu`` (or an ``amphi_msgs_py.rawcdr`` view of one) -> (4,) float64
    (x, y, z, w)."""
    o = msg.orientation
    return np.array([o.x, o.y, o.z, o.w], dtype=np.float64)


def pose_stamped(stamp_ns: SupportsIndex, p: npt.ArrayLike, yaw: float) -> PoseStamped:
    """Ground-truth ``geometry_msgs/PoseStamped`` in ``world``: position ``p`` (3,) [m], yaw [rad]."""
    x, y, z = _vec3(p, "p")
    msg = PoseStamped(header=_header(stamp_ns, WORLD_FRAME))
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
    half = 0.5 * float(yaw)
    msg.pose.orientation.z = math.sin(half)
    msg.pose.orientation.w = math.cos(half)
    return msg


def pose_to_np(msg: PoseStamped) -> tuple[npt.NDArray[np.float64], float]:
    """``PoseStamped`` -> (position (3,) float64 [m], yaw [rad] in (-pi, pi]) (yaw of any quaternion, ZYX)."""
    pos, q = msg.pose.position, msg.pose.orientation
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    return np.array([pos.x, pos.y, pos.z], dtype=np.float64), yaw


# --------------------------------------------------------------------------------------------- links


def links_msg(states: npt.ArrayLike) -> Float64MultiArray:
    """``/formation/links`` from ``states`` (L, 2) rows (alpha [rad], beta [m]): data alpha_1, beta_1, ..."""
    a = np.asarray(states, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"link states must have shape (L, 2), got {a.shape}")
    n = a.shape[0]
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label="link", size=n, stride=2 * n),
        MultiArrayDimension(label="alpha_beta", size=2, stride=2),
    ]
    msg.data = a.reshape(-1).tolist()
    return msg


def links_from_msg(msg: Float64MultiArray) -> npt.NDArray[np.float64]:
    """Inverse of :func:`links_msg`: (L, 2) float64 rows (alpha, beta). ValueError on an odd length."""
    data = np.asarray(msg.data, dtype=np.float64)
    offset = int(msg.layout.data_offset)
    if offset:
        data = data[offset:]
    if data.size % 2:
        raise ValueError(f"/formation/links needs (alpha, beta) pairs, got {data.size} values")
    return data.reshape(-1, 2).copy()


# --------------------------------------------------------------------------------------- point cloud

CLOUD_FIELDS: tuple[tuple[str, int, int], ...] = (
    ("x", 0, PointField.FLOAT64),
    ("y", 8, PointField.FLOAT64),
    ("z", 16, PointField.FLOAT64),
    ("id", 24, PointField.UINT32),
)
"""Layout written by :func:`points_to_cloud`: (name, offset, datatype); x, y, z [m], id = detected robot."""
CLOUD_POINT_STEP = 32
"""Bytes per point written by :func:`points_to_cloud` (28 used, padded to keep float64 8-byte aligned)."""

_POINTFIELD_DTYPE: dict[int, str] = {
    PointField.INT8: "i1",
    PointField.UINT8: "u1",
    PointField.INT16: "i2",
    PointField.UINT16: "u2",
    PointField.INT32: "i4",
    PointField.UINT32: "u4",
    PointField.FLOAT32: "f4",
    PointField.FLOAT64: "f8",
}
_REQUIRED_FIELDS: dict[str, int] = {
    "x": PointField.FLOAT64,
    "y": PointField.FLOAT64,
    "z": PointField.FLOAT64,
    "id": PointField.UINT32,
}


def _points_dtype(endian: str, offsets: Mapping[str, int], point_step: int) -> np.dtype[Any]:
    """Structured dtype of one point: the required fields at ``offsets``, ``point_step`` bytes in all."""
    return _points_dtype_cached(endian, tuple(offsets[n] for n in _REQUIRED_FIELDS), point_step)


@functools.lru_cache(maxsize=64)
def _points_dtype_cached(endian: str, offsets: tuple[int, ...], point_step: int) -> np.dtype[Any]:
    names = list(_REQUIRED_FIELDS)
    return np.dtype(
        {
            "names": names,
            "formats": [endian + _POINTFIELD_DTYPE[_REQUIRED_FIELDS[n]] for n in names],
            "offsets": list(offsets),
            "itemsize": point_step,
        }
    )


_CLOUD_DTYPE = _points_dtype("<", {n: o for n, o, _ in CLOUD_FIELDS}, CLOUD_POINT_STEP)
_CLOUD_LAYOUT = tuple((n, o, d, 1) for n, o, d in CLOUD_FIELDS)  # (name, offset, datatype, count) per field
_NATIVE_LITTLE = sys.byteorder == "little"


def points_to_cloud(
    stamp_ns: SupportsIndex,
    frame_id: str,
    ids: npt.ArrayLike,
    xyz: npt.ArrayLike,
) -> PointCloud2:
    """Stereo detections -> unorganized ``sensor_msgs/PointCloud2`` (height 1, width k, little endian).

    ``ids`` (k,) detected robot ids (0..2**32-1); ``xyz`` (k, 3) float64 p_j - p_i [m] in ``frame_id``
    (``robot{i}/base_link``). k may be 0. Values are copied bit-exactly (NaN payloads included).
    """
    msg = PointCloud2()
    msg.fields = [PointField(name=n, offset=o, datatype=d, count=1) for n, o, d in CLOUD_FIELDS]
    msg.is_bigendian = False
    msg.point_step = CLOUD_POINT_STEP
    return fill_cloud(msg, stamp_ns, frame_id, ids, xyz)


def cloud_rows(ids: npt.ArrayLike, xyz: npt.ArrayLike) -> tuple[np.ndarray, bool]:
    """The points of a stereo cloud as its data rows (k,) in the wire layout (``CLOUD_FIELDS``, ``CLOUD_POINT_STEP``
    bytes each), and the cloud's ``is_dense`` (every coordinate finite); ``ids`` (k,) uint32-range integers, ``xyz``
    (k, 3) metres. ValueError names what is wrong."""
    ids_a = np.asarray(ids)
    xyz_a = np.asarray(xyz, dtype=np.float64)
    if ids_a.ndim != 1:
        raise ValueError(f"ids must have shape (k,), got {ids_a.shape}")
    k = ids_a.shape[0]
    if xyz_a.shape != (k, 3):
        raise ValueError(f"xyz must have shape ({k}, 3) to match ids, got {xyz_a.shape}")
    # (plain Python on the dtype kind and the id list: the sim encodes a few-point cloud per robot and sample, and
    # np.issubdtype with two reductions cost more than the rest of the encoding)
    if k and ids_a.dtype.kind not in "iu":
        raise ValueError(f"ids must be integers, got dtype {ids_a.dtype}")
    id_list = ids_a.tolist()
    if k and (min(id_list) < 0 or max(id_list) > _UINT32_MAX):
        raise ValueError("ids must fit uint32")
    arr = np.zeros(k, dtype=_CLOUD_DTYPE)
    arr["x"], arr["y"], arr["z"] = xyz_a[:, 0], xyz_a[:, 1], xyz_a[:, 2]
    arr["id"] = ids_a
    return arr, bool(np.isfinite(xyz_a).all())  # the rows hold these very values (copied bit-exactly)


def fill_cloud(
    msg: PointCloud2,
    stamp_ns: SupportsIndex,
    frame_id: str,
    ids: npt.ArrayLike,
    xyz: npt.ArrayLike,
) -> PointCloud2:
    """:func:`points_to_cloud` into ``msg``, a cloud that function built (its fields are kept); returns ``msg``.

    For a publisher that sends a cloud every sample: one message is reused, so a sample costs no PointField and
    message constructors (rclpy serializes in ``publish``: the message may be filled again right after it). The sim
    goes one step further and writes the same bytes directly (``amphi_msgs_py.rawcdr.encode_cloud``).
    """
    arr, dense = cloud_rows(ids, xyz)
    k = len(arr)
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.height, msg.width = 1, k
    msg.row_step = CLOUD_POINT_STEP * k
    msg.data = arr.tobytes()
    msg.is_dense = dense
    return msg


def cloud_layout_error(msg: PointCloud2) -> str | None:
    """None if ``msg`` has the contract's fields and a consistent size, else a human-readable reason.

    Required: fields x, y, z FLOAT64 and id UINT32, each count 1, inside point_step, not overlapping;
    extra fields, any offsets, padding and ``is_bigendian`` are accepted. len(data) == height * row_step.
    """
    found: dict[str, Any] = {}
    for f in msg.fields:
        if f.name in _REQUIRED_FIELDS:
            if f.name in found:
                return f"field {f.name!r} appears twice"
            found[f.name] = f
    spans = []
    for name, datatype in _REQUIRED_FIELDS.items():
        f = found.get(name)
        if f is None:
            return f"missing field {name!r}"
        if f.datatype != datatype or f.count != 1:
            return f"field {name!r} has datatype {f.datatype} count {f.count}, expected {datatype} count 1"
        size = np.dtype(_POINTFIELD_DTYPE[datatype]).itemsize
        if f.offset + size > msg.point_step:
            return f"field {name!r} at offset {f.offset} exceeds point_step {msg.point_step}"
        spans.append((f.offset, f.offset + size))
    spans.sort()
    if any(a_end > b_start for (_, a_end), (b_start, _) in itertools.pairwise(spans)):
        return "fields x, y, z, id overlap"
    if msg.row_step < msg.width * msg.point_step:
        return f"row_step {msg.row_step} < width {msg.width} * point_step {msg.point_step}"
    if len(msg.data) != msg.height * msg.row_step:
        return f"data has {len(msg.data)} bytes, expected height {msg.height} * row_step {msg.row_step}"
    return None


def cloud_to_points(msg: PointCloud2) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """``PointCloud2`` -> (ids (k,) int64, xyz (k, 3) float64 [m]), k = height * width, row-major.

    Reads any layout accepted by :func:`cloud_layout_error` (raises ValueError otherwise), bit-exactly.
    """
    w = msg.width
    if (_NATIVE_LITTLE and msg.height == 1 and not msg.is_bigendian and msg.point_step == CLOUD_POINT_STEP
            and msg.row_step == CLOUD_POINT_STEP * w and len(msg.data) == msg.row_step
            and tuple((f.name, f.offset, f.datatype, f.count) for f in msg.fields) == _CLOUD_LAYOUT):
        # the layout points_to_cloud writes (every robot's cloud at every sample): two views, no dtype work
        rows = np.frombuffer(msg.data, dtype=np.float64).reshape(w, CLOUD_POINT_STEP // 8)
        return rows[:, 3:].view(np.uint32)[:, 0].astype(np.int64), rows[:, :3].copy()
    reason = cloud_layout_error(msg)
    if reason is not None:
        raise ValueError(f"bad PointCloud2 layout: {reason}")
    endian = ">" if msg.is_bigendian else "<"
    offsets = {f.name: int(f.offset) for f in msg.fields if f.name in _REQUIRED_FIELDS}
    dtype = _points_dtype(endian, offsets, int(msg.point_step))
    h, w = int(msg.height), int(msg.width)
    if h * w == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3), dtype=np.float64)
    buf = memoryview(msg.data).cast("B")
    grid = np.ndarray(shape=(h, w), dtype=dtype, buffer=buf, strides=(msg.row_step, msg.point_step))
    pts = grid.reshape(-1)
    xyz = np.empty((pts.shape[0], 3), dtype=np.float64)
    xyz[:, 0], xyz[:, 1], xyz[:, 2] = pts["x"], pts["y"], pts["z"]
    return pts["id"].astype(np.int64), xyz


# --------------------------------------------------------------------------------------- diagnostics

_LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def _level_byte(level: SupportsIndex | bytes) -> bytes:
    if isinstance(level, bytes):
        value = level[0] if len(level) == 1 else -1
    else:
        try:
            value = operator.index(level)
        except TypeError:
            value = -1
    if value not in _LEVELS:
        raise ValueError(f"diagnostic level must be 0..3 (OK, WARN, ERROR, STALE), got {level!r}")
    # rclpy 7.1.6 mis-serializes an int assigned to an octet field (2 -> 0x92): always store bytes.
    return bytes([value])


def diagnostic_status(
    name: str,
    hardware_id: str,
    level: SupportsIndex | bytes,
    values: Mapping[str, object],
    message: str = "",
) -> DiagnosticStatus:
    """``diagnostic_msgs/DiagnosticStatus``; ``level`` 0..3 or ``DiagnosticStatus.OK`` etc.

    ``values`` become KeyValue pairs in mapping order, each value ``str()``-ed (floats round-trip exactly).
    ``message`` defaults to the level's name.
    """
    lvl = _level_byte(level)
    return DiagnosticStatus(
        level=lvl,
        name=name,
        message=message or _LEVELS[lvl[0]],
        hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
    )


def diagnostic_array(stamp_ns: SupportsIndex, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    """``diagnostic_msgs/DiagnosticArray`` for ``/diagnostics`` stamped ``stamp_ns``."""
    return DiagnosticArray(header=_header(stamp_ns, ""), status=list(statuses))
