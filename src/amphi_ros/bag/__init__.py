"""Storage layer of the amphi rosbag recorder (ROS-free; rosbags writes rosbag2 bags in MCAP storage).

* :class:`BagWriter` writes already serialized CDR messages, closing a storage file every
  ``split_seconds`` so that a killed recorder loses at most about that much;
* :func:`bag_info` / :func:`format_bag_info` summarize a bag like ``ros2 bag info``;
* :func:`repair` salvages a bag whose writer crashed and rebuilds its metadata.yaml;
* :func:`read_messages` yields decoded messages.
"""

from .info import BagInfo, StorageFileInfo, TopicInfo, bag_info, format_bag_info
from .metadata import FileStats, MetadataError
from .read import BagMessage, read_messages, storage_files
from .repair import FileRepair, RepairReport, repair
from .topics import QOS_BEST_EFFORT, QOS_LATCHED, QOS_RELIABLE, TopicSpec, qos_yaml
from .writer import BagWriteError, BagWriter

__all__ = [
    "QOS_BEST_EFFORT",
    "QOS_LATCHED",
    "QOS_RELIABLE",
    "BagInfo",
    "BagMessage",
    "BagWriteError",
    "BagWriter",
    "FileRepair",
    "FileStats",
    "MetadataError",
    "RepairReport",
    "StorageFileInfo",
    "TopicInfo",
    "TopicSpec",
    "bag_info",
    "format_bag_info",
    "qos_yaml",
    "read_messages",
    "repair",
    "storage_files",
]
