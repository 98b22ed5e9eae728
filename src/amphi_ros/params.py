"""Per-node ROS parameters of a run, generated from the scenario (docs/ros_protocol.md "Per-node parameters").

Nodes receive them with ``--ros-args --params-file <file>``; rclpy parses the file, so only a writer lives here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

MODES = ("lockstep", "realtime")
ANY_NODE = "/**"  # params-file key that matches every node of the process


def node_params(scenario_file: str | Path, robot_id: int | None, mode: str, run_dir: str | Path) -> dict[str, Any]:
    """Parameters of one node: a robot node if ``robot_id`` is given, else the sim node.

    Paths are made absolute (nodes may run in another working directory).
    """
    if mode not in MODES:
        raise ValueError(f"mode: must be one of {', '.join(MODES)}, got {mode!r}")
    params: dict[str, Any] = {"scenario_file": str(Path(scenario_file).resolve()), "mode": mode,
                              "run_dir": str(Path(run_dir).resolve())}
    if robot_id is None:
        params["use_sim_time"] = False  # the sim is the clock
        params["realtime_factor"] = 1.0
    else:
        if isinstance(robot_id, bool) or not isinstance(robot_id, int) or robot_id < 1:
            raise ValueError(f"robot_id: expected a positive integer, got {robot_id!r}")
        params["robot_id"] = robot_id
        # Realtime: the robots' clock is the sim's /clock. Lockstep: the sample stamps are the clock, and not
        # subscribing /clock halves the robots' executor wake-ups.
        params["use_sim_time"] = mode == "realtime"
    return params


def write_params(path: str | Path, node_name: str, params: dict[str, Any]) -> Path:
    """Write ``{node_name: {ros__parameters: params}}`` as ROS params YAML; returns the path.

    ``node_name`` is the node's fully qualified name (``/robot1/robot``, ``/sim``) or ``/**`` for any node.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(yaml.safe_dump({node_name: {"ros__parameters": dict(params)}}, sort_keys=False))
    return p
