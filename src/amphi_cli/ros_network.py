"""The ROS network a command joins: the domain ids and discovery ranges its command line accepts.

Stdlib only: ``--discovery-range``'s choices come from here without rclpy (``amphi <command> --help``);
``amphi_cli.orchestrator.dds`` re-exports them.
"""

from __future__ import annotations

DOMAIN_MIN, DOMAIN_MAX = 1, 232  # 7400 + 250 * 232 + participant offsets still fits in a 16-bit port
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")
