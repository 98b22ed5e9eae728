"""Message definitions and type hashes, from rosbags' Jazzy typestore (no ROS installation needed)."""

from __future__ import annotations

from functools import cache

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore


@cache
def jazzy_typestore() -> Typestore:
    """The shared ROS 2 Jazzy typestore (standard messages: geometry_msgs, sensor_msgs, ...)."""
    return get_typestore(Stores.ROS2_JAZZY)


@cache
def message_definition(msgtype: str) -> tuple[str, str]:
    """``(ros2msg definition with dependencies, RIHS01 hash)`` of a Jazzy message type.

    Raises:
        ValueError: The type is not in the Jazzy typestore.
    """
    store = jazzy_typestore()
    if msgtype not in store.fielddefs:
        msg = f"message type {msgtype!r} is not a standard ROS 2 Jazzy message type"
        raise ValueError(msg)
    msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
    return msgdef, store.hash_rihs01(msgtype)


def type_hash(msgtype: str, msgdef: str) -> str:
    """RIHS01 hash of ``msgtype``: from the Jazzy typestore, else computed from its ros2msg ``msgdef``."""
    if msgtype in jazzy_typestore().fielddefs:
        return message_definition(msgtype)[1]
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(msgdef, msgtype))
    return store.hash_rihs01(msgtype)


def typestore_for(definitions: dict[str, str]) -> Typestore:
    """The Jazzy typestore, or a copy extended by the non-standard types among ``{msgtype: msgdef}``."""
    store = jazzy_typestore()
    extra = {name: text for name, text in definitions.items() if name not in store.fielddefs and text}
    if not extra:
        return store
    store = get_typestore(Stores.ROS2_JAZZY)
    for name, text in extra.items():
        store.register(get_types_from_msg(text, name))
    return store
