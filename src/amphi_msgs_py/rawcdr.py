"""Hand-coded CDR for the messages of every control sample (stereo clouds, commands, events, the clock).

rclpy converts each message it takes into Python objects (a PointCloud2 is a Header, a Time and four PointFields,
each built through its generated ``__init__``) and each message it publishes back out of them. On a robot computer
at 50 Hz that conversion is a third of the node's CPU (scripts/bench/bench_robot_loop.py). The nodes therefore
take these topics raw (``raw=True``: the serialized bytes) and read them here, and publish bytes built here; the
bytes on the wire are exactly what rclpy would send (same type, same CDR), so every other tool sees the same
messages.

Decoders return light *views* with the attributes the nodes and :mod:`amphi_msgs_py.convert` read
(``view.header.stamp`` is a real ``builtin_interfaces/Time``, so it may be copied into an outgoing message).
A message these fast paths do not handle (big-endian CDR, a cloud with another layout, a malformed buffer) is
deserialized by rclpy instead, so validation sees every message as before. Encoders write little-endian CDR with
zeroed padding. The layouts follow the OMG CDR rules as ROS 2 uses them: 4-byte encapsulation header, then the
fields aligned to their size relative to the end of that header.
"""

from __future__ import annotations

import struct
from typing import Any, NamedTuple

import numpy.typing as npt
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TwistStamped, Vector3Stamped
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, PointCloud2

from amphi_msgs_py.convert import CLOUD_FIELDS, CLOUD_POINT_STEP, NS_PER_S, cloud_rows

CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: plain CDR, little endian (then 2 bytes of options)
_HEAD = struct.Struct("<iII")  # stamp.sec, stamp.nanosec, frame_id length (with its NUL)
_U32 = struct.Struct("<I")
_U32x2 = struct.Struct("<II")
_U32x3 = struct.Struct("<III")
_VEC3 = struct.Struct("<3d")
_VEC6 = struct.Struct("<6d")
_IMU = struct.Struct("<37d")  # orientation (4), its covariance (9), angular velocity (3) + (9), linear accel (3) + (9)


class Header(NamedTuple):
    stamp: Time
    frame_id: str


class Vector3(NamedTuple):
    x: float
    y: float
    z: float


class Twist(NamedTuple):
    linear: Vector3
    angular: Vector3


class TwistStampedView(NamedTuple):
    """What :func:`decode_twist_stamped` returns: ``msg.header.stamp``, ``msg.twist.linear.x`` ..."""

    header: Header
    twist: Twist


class Quaternion(NamedTuple):
    x: float
    y: float
    z: float
    w: float


class ImuView(NamedTuple):
    """What :func:`decode_imu` returns: ``msg.header``, ``msg.orientation`` (the rest is not read by the nodes)."""

    header: Header
    orientation: Quaternion


class Vector3StampedView(NamedTuple):
    header: Header
    vector: Vector3


class PointFieldView(NamedTuple):
    name: str
    offset: int
    datatype: int
    count: int  # type: ignore[assignment]  # shadows tuple.count: the PointField field has this name


class CloudView(NamedTuple):
    """A PointCloud2 as :func:`amphi_msgs_py.convert.cloud_to_points` and the validators read it."""

    header: Header
    height: int
    width: int
    fields: tuple[PointFieldView, ...]
    is_bigendian: bool
    point_step: int
    row_step: int
    data: memoryview
    is_dense: bool


def _little(buf: bytes) -> bool:
    """The encapsulation says plain little-endian CDR (the options bytes, e.g. a padding count, do not matter)."""
    return buf[:2] == CDR_LE[:2]


def _ends_at(buf: bytes, end: int) -> bool:
    """The message ends at ``end``, up to the 0-3 bytes that pad a serialized payload to a multiple of 4 (Fast DDS
    adds them between processes, not within one)."""
    return 0 <= len(buf) - end <= 3


def _align(pos: int, n: int) -> int:
    """``pos`` counted from the start of the buffer (4-byte encapsulation header first), aligned to n."""
    return 4 + (pos - 4 + n - 1) // n * n


def _header(buf: bytes) -> tuple[Header, int]:
    sec, nanosec, n = _HEAD.unpack_from(buf, 4)
    end = 16 + n
    if n < 1 or end > len(buf) or buf[end - 1] != 0:
        raise ValueError("bad frame_id")
    return Header(Time(sec=sec, nanosec=nanosec), buf[16:end - 1].decode()), end


def _encode_head(stamp_ns: int, frame_id: str) -> bytes:
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    name = frame_id.encode() + b"\x00"
    return CDR_LE + _HEAD.pack(sec, nanosec, len(name)) + name


def _pad(out: bytes, n: int) -> bytes:
    return out + b"\x00" * (_align(len(out), n) - len(out))


# ------------------------------------------------------------------------------------------------ decoders


def decode_twist_stamped(buf: bytes) -> TwistStampedView | TwistStamped:
    """Serialized ``geometry_msgs/TwistStamped`` -> a view (rclpy's message if not little-endian CDR)."""
    try:
        if not _little(buf):
            raise ValueError("not CDR_LE")
        header, pos = _header(buf)
        pos = _align(pos, 8)
        lx, ly, lz, ax, ay, az = _VEC6.unpack_from(buf, pos)
        if not _ends_at(buf, pos + 48):
            raise ValueError("size")
    except (ValueError, struct.error, UnicodeDecodeError):
        return deserialize_message(buf, TwistStamped)
    return TwistStampedView(header, Twist(Vector3(lx, ly, lz), Vector3(ax, ay, az)))


def decode_vector3_stamped(buf: bytes) -> Vector3StampedView | Vector3Stamped:
    """Serialized ``geometry_msgs/Vector3Stamped`` -> a view (rclpy's message if not little-endian CDR)."""
    try:
        if not _little(buf):
            raise ValueError("not CDR_LE")
        header, pos = _header(buf)
        pos = _align(pos, 8)
        x, y, z = _VEC3.unpack_from(buf, pos)
        if not _ends_at(buf, pos + 24):
            raise ValueError("size")
    except (ValueError, struct.error, UnicodeDecodeError):
        return deserialize_message(buf, Vector3Stamped)
    return Vector3StampedView(header, Vector3(x, y, z))


def decode_imu(buf: bytes) -> ImuView | Imu:
    """Serialized ``sensor_msgs/Imu`` -> a view of its header and orientation (rclpy's message if not little-endian
    CDR)."""
    try:
        if not _little(buf):
            raise ValueError("not CDR_LE")
        header, pos = _header(buf)
        pos = _align(pos, 8)
        x, y, z, w = struct.unpack_from("<4d", buf, pos)
        if not _ends_at(buf, pos + _IMU.size):
            raise ValueError("size")
    except (ValueError, struct.error, UnicodeDecodeError):
        return deserialize_message(buf, Imu)
    return ImuView(header, Quaternion(x, y, z, w))


def decode_clock_ns(buf: bytes) -> int:
    """Serialized ``rosgraph_msgs/Clock`` -> its time in integer nanoseconds."""
    if _little(buf) and _ends_at(buf, 12):
        sec, nanosec = struct.unpack_from("<iI", buf, 4)
    else:
        stamp = deserialize_message(buf, Clock).clock
        sec, nanosec = stamp.sec, stamp.nanosec
    return int(sec) * NS_PER_S + int(nanosec)


def decode_cloud(buf: bytes) -> CloudView | PointCloud2:
    """Serialized ``sensor_msgs/PointCloud2`` -> a view whose ``data`` is a memoryview into ``buf`` (rclpy's
    message if not little-endian CDR or malformed; any field layout is read, the validators judge it)."""
    try:
        if not _little(buf):
            raise ValueError("not CDR_LE")
        header, pos = _header(buf)
        pos = _align(pos, 4)
        height, width, nfields = struct.unpack_from("<III", buf, pos)
        pos += 12
        if nfields > 64:
            raise ValueError("fields")
        fields = []
        for _ in range(nfields):
            (n,) = _U32.unpack_from(buf, pos)
            end = pos + 4 + n
            if n < 1 or end > len(buf) or buf[end - 1] != 0:
                raise ValueError("bad field name")
            name = buf[pos + 4:end - 1].decode()
            pos = _align(end, 4)
            (offset,) = _U32.unpack_from(buf, pos)
            datatype = buf[pos + 4]
            pos = _align(pos + 5, 4)
            (count,) = _U32.unpack_from(buf, pos)
            pos += 4
            fields.append(PointFieldView(name, offset, datatype, count))
        is_bigendian = buf[pos] != 0
        pos = _align(pos + 1, 4)
        point_step, row_step, ndata = struct.unpack_from("<III", buf, pos)
        pos += 12
        if not _ends_at(buf, pos + ndata + 1):
            raise ValueError("size")
        data = memoryview(buf)[pos:pos + ndata]
        is_dense = buf[pos + ndata] != 0
    except (ValueError, struct.error, UnicodeDecodeError, IndexError):
        return deserialize_message(buf, PointCloud2)
    return CloudView(header, height, width, tuple(fields), is_bigendian, point_step, row_step, data, is_dense)


# ------------------------------------------------------------------------------------------------ encoders


def encode_twist_stamped(stamp: Time | int, frame_id: str, linear: Any, angular_z: float = 0.0) -> bytes:
    """``geometry_msgs/TwistStamped`` (angular velocity (0, 0, ``angular_z``)) as rclpy would serialize it; ``stamp``
    a Time or ns."""
    ns = stamp if isinstance(stamp, int) else int(stamp.sec) * NS_PER_S + int(stamp.nanosec)
    x, y, z = (float(v) for v in linear)
    return _pad(_encode_head(ns, frame_id), 8) + _VEC6.pack(x, y, z, 0.0, 0.0, float(angular_z))


def encode_imu(stamp: Time | int, frame_id: str, q: Any, yaw_variance: float = 0.0) -> bytes:
    """The bytes of :func:`amphi_msgs_py.convert.imu_msg` (orientation only, the other parts marked absent)."""
    ns = stamp if isinstance(stamp, int) else int(stamp.sec) * NS_PER_S + int(stamp.nanosec)
    x, y, z, w = (float(c) for c in q)
    v = float(yaw_variance)
    absent = (-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return _pad(_encode_head(ns, frame_id), 8) + _IMU.pack(x, y, z, w, v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, v,
                                                           0.0, 0.0, 0.0, *absent, 0.0, 0.0, 0.0, *absent)


def encode_vector3_stamped(stamp: Time | int, frame_id: str, v: Any) -> bytes:
    """``geometry_msgs/Vector3Stamped`` as rclpy would serialize it; ``stamp`` a Time or integer ns."""
    ns = stamp if isinstance(stamp, int) else int(stamp.sec) * NS_PER_S + int(stamp.nanosec)
    x, y, z = (float(c) for c in v)
    return _pad(_encode_head(ns, frame_id), 8) + _VEC3.pack(x, y, z)


def _fields_cdr() -> bytes:
    out = b""
    pos = 0  # relative to a 4-aligned start
    for name, offset, datatype in CLOUD_FIELDS:
        raw = name.encode() + b"\x00"
        chunk = _U32.pack(len(raw)) + raw
        chunk += b"\x00" * (-(pos + len(chunk)) % 4)
        chunk += _U32.pack(offset) + bytes([datatype]) + b"\x00\x00\x00" + _U32.pack(1)
        out += chunk
        pos += len(chunk)
    return _U32.pack(len(CLOUD_FIELDS)) + out


_CLOUD_FIELDS_CDR = _fields_cdr()  # 4-aligned in length: the fields block of every cloud points_to_cloud writes


def encode_cloud(stamp_ns: int, frame_id: str, ids: npt.ArrayLike, xyz: npt.ArrayLike) -> bytes:
    """The bytes of :func:`amphi_msgs_py.convert.points_to_cloud` (same checks, same layout, bit-exact values)."""
    rows, dense = cloud_rows(ids, xyz)
    k = len(rows)
    head = _pad(_encode_head(stamp_ns, frame_id), 4)
    size = CLOUD_POINT_STEP * k
    return b"".join((head, _U32x2.pack(1, k), _CLOUD_FIELDS_CDR, b"\x00\x00\x00\x00",  # is_bigendian + pad
                     _U32x3.pack(CLOUD_POINT_STEP, size, size), rows.tobytes(),
                     b"\x01" if dense else b"\x00"))


# ------------------------------------------------------------------------------------------------ observers
# For the live view (amphi_live): the stamp of any message that starts with one, ground-truth poses, and /tf, whose
# type (tf2_msgs/TFMessage) has no rclpy package here, so its bytes are built by hand (checked against rosbags).

STAMP_FIRST_TYPES = frozenset({
    "rosgraph_msgs/msg/Clock", "std_msgs/msg/Header", "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Vector3Stamped", "sensor_msgs/msg/PointCloud2",
    "diagnostic_msgs/msg/DiagnosticArray"})
"""Types whose CDR begins with a ``builtin_interfaces/Time`` (a Header's stamp, or the Clock's time)."""
STAMP_IN_FIRST_ITEM_TYPES = frozenset({"visualization_msgs/msg/MarkerArray", "tf2_msgs/msg/TFMessage"})
"""Types that are a sequence of stamped messages: the stamp of the first item (after the u32 count)."""

_POSE7 = struct.Struct("<7d")


def message_stamp_ns(type_name: str, buf: bytes) -> int | None:
    """The stamp in ns of a serialized message: its leading stamp (:data:`STAMP_FIRST_TYPES`) or its first item's
    (:data:`STAMP_IN_FIRST_ITEM_TYPES`); None for other types, an empty sequence, or not little-endian CDR."""
    if type_name in STAMP_FIRST_TYPES:
        at = 4
    elif type_name in STAMP_IN_FIRST_ITEM_TYPES and len(buf) >= 8 and _U32.unpack_from(buf, 4)[0] > 0:
        at = 8
    else:
        return None
    if len(buf) < at + 8 or not _little(buf):
        return None
    sec, nanosec = struct.unpack_from("<iI", buf, at)
    return int(sec) * NS_PER_S + int(nanosec)


def decode_pose_stamped(buf: bytes) -> tuple[int, str, tuple[float, ...]]:
    """Serialized ``geometry_msgs/PoseStamped`` -> (stamp ns, frame_id, (x, y, z, qx, qy, qz, qw)); ValueError if
    it is not little-endian CDR of that type."""
    try:
        if not _little(buf):
            raise ValueError("not CDR_LE")
        header, pos = _header(buf)
        pos = _align(pos, 8)
        values = _POSE7.unpack_from(buf, pos)
        if not _ends_at(buf, pos + 56):
            raise ValueError("size")
    except (struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f"not a PoseStamped: {exc}") from None
    return int(header.stamp.sec) * NS_PER_S + int(header.stamp.nanosec), header.frame_id, values


def encode_tf_message(transforms: list[tuple[int, str, str, tuple[float, ...]]]) -> bytes:
    """``tf2_msgs/TFMessage`` of (stamp ns, parent frame, child frame, (x, y, z, qx, qy, qz, qw)) transforms."""
    out = CDR_LE + _U32.pack(len(transforms))
    for stamp_ns, parent, child, pose in transforms:
        sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
        out = _pad(out, 4)
        p, c = parent.encode() + b"\x00", child.encode() + b"\x00"
        out += struct.pack("<iII", sec, nanosec, len(p)) + p
        out = _pad(out, 4) + _U32.pack(len(c)) + c
        out = _pad(out, 8) + _POSE7.pack(*(float(v) for v in pose))
    return out
