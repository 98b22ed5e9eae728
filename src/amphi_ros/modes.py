"""A run's modes: ``lockstep`` (deterministic, as fast as possible) and ``realtime`` (wall-clock steps).

Stdlib only: the ``--mode`` choices of ``amphi run``/``robot``/``sim``/``record`` come from here without yaml or
rclpy (``amphi <command> --help``); ``amphi_ros.params`` re-exports ``MODES``.
"""

from __future__ import annotations

MODES = ("lockstep", "realtime")
