"""Who sent a message: the DDS writer GID of each message taken, and the GID of a node's own publishers.

rclpy 7.1.6 drops the publisher of a taken message (its message info has timestamps and sequence numbers, no
``publisher_gid``), but rcl has it: ``rcl_take_serialized_message`` fills ``rmw_message_info_t.publisher_gid``. This
module calls that function directly (ctypes, into the ``librcl`` rclpy has already loaded; rmw symbols resolve
through librcl's own dependencies, so it works with the PyPI wheels, which link rmw_fastrtps directly, and with a
system ROS, which links rmw_implementation). The bytes taken are the message's CDR, exactly what a raw rclpy
subscription hands its callback.

Identity in amphi is the DDS *participant* of the writer: the first ``PREFIX_SIZE`` bytes of a 16-byte GID are its
participant's GUID prefix, shared by every endpoint of the process's ROS context (docs/reliability.md, "Publisher
identity"). Fast DDS puts its vendor id in bytes 0-1, a host id in bytes 2-3 and the low 16 bits of the process id
(little endian) in bytes 4-5 — which is how the orchestrator tells its own children from a node that only took
their names (:func:`prefix_pid16`).

Layout (Jazzy headers ``rmw/types.h``, ``rcutils/types/uint8_array.h``): ``RMW_GID_STORAGE_SIZE`` 16. If the
library cannot be found or a call fails, :func:`available` is False and the callers fall back to the per-topic
check on the ROS graph (amphi_ros.guard). ``AMPHI_MESSAGE_GIDS=0`` forces that fallback (tests).

Thread use: the take uses a per-thread buffer; rclpy's executors are not involved (only
:class:`amphi_ros.executor.LeanExecutor` calls :func:`take`), and the calls keep the GIL (``ctypes.PyDLL``), as
rclpy's own do.
"""

from __future__ import annotations

import ctypes
import os
import threading
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.node import Node

GID_SIZE = 16  # RMW_GID_STORAGE_SIZE in Jazzy
PREFIX_SIZE = 12  # DDS GUID prefix: the participant
RCL_RET_OK = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401
ENV = "AMPHI_MESSAGE_GIDS"
INITIAL_CAPACITY = 4096  # bytes of the take buffer; rmw grows it for larger messages


class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p), ("reallocate", ctypes.c_void_p),
                ("zero_allocate", ctypes.c_void_p), ("state", ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):  # rcutils_uint8_array_t = rcl_serialized_message_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):  # rmw_gid_t
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64), ("reception_sequence_number", ctypes.c_uint64),
                ("publisher_gid", _Gid), ("from_intra_process", ctypes.c_bool)]


def loaded_library(stem: str) -> str | None:
    """The path of the already loaded shared library ``<stem>.so`` (from /proc/self/maps), or None."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            for line in maps:
                path = line.rsplit(None, 1)[-1]
                if os.path.basename(path) == f"{stem}.so":
                    return path
    except OSError:
        return None
    return None


class _Rcl:
    """The few rcl/rmw functions this module calls, bound once."""

    def __init__(self) -> None:
        import rclpy.impl.implementation_singleton  # noqa: F401  # loads librcl into the process

        path = loaded_library("librcl")
        if path is None:
            raise OSError("librcl.so is not loaded")
        lib = ctypes.PyDLL(path)  # keeps the GIL, like rclpy's own calls
        self.take = lib.rcl_take_serialized_message
        self.take.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Uint8Array), ctypes.POINTER(_MessageInfo),
                              ctypes.c_void_p]
        self.take.restype = ctypes.c_int
        self.reset_error = lib.rcutils_reset_error
        self.reset_error.argtypes = []
        self.reset_error.restype = None
        allocator = lib.rcutils_get_default_allocator
        allocator.restype = _Allocator
        self.allocator = allocator()
        self.array_init = lib.rcutils_uint8_array_init
        self.array_init.argtypes = [ctypes.POINTER(_Uint8Array), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
        self.array_init.restype = ctypes.c_int
        self.rmw_handle = lib.rcl_publisher_get_rmw_handle
        self.rmw_handle.argtypes = [ctypes.c_void_p]
        self.rmw_handle.restype = ctypes.c_void_p
        self.publisher_gid = lib.rmw_get_gid_for_publisher  # resolved through librcl's dependencies
        self.publisher_gid.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Gid)]
        self.publisher_gid.restype = ctypes.c_int


class _Buffers(threading.local):
    def __init__(self) -> None:
        self.array: _Uint8Array | None = None
        self.info = _MessageInfo()


_rcl: _Rcl | None = None
_failed = False
_buffers = _Buffers()


def _lib() -> _Rcl | None:
    global _rcl, _failed
    if _rcl is None and not _failed:
        if os.environ.get(ENV, "1") == "0":
            _failed = True
            return None
        try:
            _rcl = _Rcl()
        except (OSError, AttributeError):
            _failed = True
    return _rcl


def available() -> bool:
    """Whether per-message publisher GIDs can be read here (else: the per-topic fallback)."""
    return _lib() is not None


def take(handle: Any) -> tuple[bytes, bytes] | None:
    """Take one message from the rclpy subscription ``handle`` (``Subscription.handle``, used inside ``with
    handle:``): its CDR bytes and its writer's 16-byte GID; None when the queue is empty (or the take failed)."""
    lib = _lib()
    if lib is None:
        return None
    buf = _buffers
    if buf.array is None:
        array = _Uint8Array()
        if lib.array_init(ctypes.byref(array), INITIAL_CAPACITY, ctypes.byref(lib.allocator)) != RCL_RET_OK:
            lib.reset_error()
            return None
        buf.array = array
    array, info = buf.array, buf.info
    rc = lib.take(handle.pointer, ctypes.byref(array), ctypes.byref(info), None)
    if rc != RCL_RET_OK:
        lib.reset_error()
        return None
    return ctypes.string_at(array.buffer, array.buffer_length), bytes(info.publisher_gid.data)


def publisher_gid(publisher: Any) -> bytes | None:
    """The 16-byte GID of one of this process's rclpy publishers (as its subscribers see it), or None."""
    lib = _lib()
    if lib is None:
        return None
    gid = _Gid()
    with publisher.handle:
        rmw = lib.rmw_handle(publisher.handle.pointer)
        if not rmw or lib.publisher_gid(rmw, ctypes.byref(gid)) != RCL_RET_OK:
            lib.reset_error()
            return None
    return bytes(gid.data)


def graph_publishers(node: Node, topic: str) -> list[tuple[bytes, str, str]]:
    """Every publisher the ROS graph lists on ``topic``, a resolved name (``Subscription.topic_name``): (participant,
    node namespace, node name; ``""`` or ``_NODE_NAME_UNKNOWN_`` until its discovery info arrives).

    The same entries as ``Node.get_publishers_info_by_topic``, read from rclpy's C call: that method also wraps
    each entry in a TopicEndpointInfo whose QoSProfile it builds and validates in Python, most of its cost, which the
    guards never read (each node's status tick reads 4 topics: amphi_ros.guard.GuardRotation). A realtime robot's
    CPU did not change measurably with it (scripts/bench/results/bench_ab_graph_read.json)."""
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.node import Node  # imported here: the orchestrator's use of this module needs no rclpy.node

    read = getattr(rclpy_implementation, "rclpy_get_publishers_info_by_topic", None)
    if read is None or not isinstance(node, Node):  # another rclpy, or a stand-in node: the public call
        return [(participant(i.endpoint_gid), i.node_namespace, i.node_name)
                for i in node.get_publishers_info_by_topic(topic)]
    with node.handle:
        infos = read(node.handle, topic, False)
    return [(participant(x["endpoint_gid"]), x["node_namespace"], x["node_name"]) for x in infos]


def participant(gid: bytes | list[int]) -> bytes:
    """The participant (GUID prefix, ``PREFIX_SIZE`` bytes) of an endpoint GID (bytes or the graph's int list)."""
    return bytes(gid[:PREFIX_SIZE])


def prefix_pid16(prefix: bytes) -> int:
    """Fast DDS: the low 16 bits of the process id in a participant's GUID prefix (bytes 4-5, little endian)."""
    return int.from_bytes(prefix[4:6], "little")


def prefix_host(prefix: bytes) -> bytes:
    """Fast DDS: the host id of a participant's GUID prefix (bytes 2-3)."""
    return prefix[2:4]


def is_fastdds(prefix: bytes) -> bool:
    """Whether the prefix carries eProsima's vendor id (0x010f): only then are host and pid bytes meaningful."""
    return prefix[:2] == b"\x01\x0f"
