"""The ROS network a command joins: the domain ids and discovery ranges its command line accepts.

Stdlib only: ``--discovery-range``'s choices come from here without rclpy (``amphi <command> --help``);
``amphi_cli.orchestrator.dds`` re-exports them.
"""

from __future__ import annotations

DOMAIN_MIN, DOMAIN_MAX = 1, 232  # 7400 + 250 * 232 + participant offsets still fits in a 16-bit port
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")
DOMAIN_HELP = "ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else 0)"


def domain_id_error(domain_id: int | None) -> str | None:
    """What is wrong with a ``--domain-id`` of a node or tool (None: nothing; None given: $ROS_DOMAIN_ID's)."""
    if domain_id is not None and not 0 <= domain_id <= DOMAIN_MAX:
        return f"--domain-id: expected 0..{DOMAIN_MAX}, got {domain_id}"
    return None
