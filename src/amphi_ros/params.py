"""Per-node ROS parameters of a run, generated from the scenario (docs/ros_protocol.md "Per-node parameters").

Nodes receive them with ``--ros-args --params-file <file>``; rclpy parses the file, so only a writer lives here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from amphi_ros.modes import MODES  # re-exported: parsers take it from the light module

ANY_NODE = "/**"  # params-file key that matches every node of the process


def wall_clock(mode: str, realtime_factor: float = 1.0) -> bool:
    """Whether a run's clock is the system clock: realtime at 1x, as on the robots. Then t0 is the system time at
    the start and every node reads the system clock (no ``/clock`` wake-up per sample); lockstep runs and realtime
    runs at another speed are on sim time from t0 = 0, driven by the sim's ``/clock``."""
    return mode == "realtime" and realtime_factor == 1.0


START_LEAD_NS = 250_000_000  # on the system clock t0 is this far ahead of the start: every node has it by then


def start_time_ns(mode: str, realtime_factor: float, now_ns: int) -> int:
    """t0 of a run started at system time ``now_ns``: on the system clock (:func:`wall_clock`) ``START_LEAD_NS``
    later, else 0. The lead lets every node take the start before sample 0 is due (the sim waits for a t0 ahead),
    so a robot whose start arrives a little after the sim's misses no sample; on sim time the sim's clock waits for
    the robots instead (amphi_ros.sim_node)."""
    return int(now_ns) + START_LEAD_NS if wall_clock(mode, realtime_factor) else 0


def node_params(scenario_file: str | Path, robot_id: int | None, mode: str, run_dir: str | Path,
                realtime_factor: float = 1.0) -> dict[str, Any]:
    """Parameters of one node: a robot node if ``robot_id`` is given, else the sim node.

    Paths are made absolute (nodes may run in another working directory).
    """
    if mode not in MODES:
        raise ValueError(f"mode: must be one of {', '.join(MODES)}, got {mode!r}")
    params: dict[str, Any] = {"scenario_file": str(Path(scenario_file).resolve()), "mode": mode,
                              "run_dir": str(Path(run_dir).resolve())}
    if robot_id is None:
        params["use_sim_time"] = False  # the sim is the clock
        params["realtime_factor"] = float(realtime_factor)
    else:
        if isinstance(robot_id, bool) or not isinstance(robot_id, int) or robot_id < 1:
            raise ValueError(f"robot_id: expected a positive integer, got {robot_id!r}")
        params["robot_id"] = robot_id
        # Realtime at another speed than 1x: the robots' clock is the sim's /clock. At 1x: the system clock, as on
        # hardware. Lockstep: the sample stamps are the clock. Not subscribing /clock halves the wake-ups.
        params["use_sim_time"] = mode == "realtime" and not wall_clock(mode, realtime_factor)
    return params


def write_params(path: str | Path, node_name: str, params: dict[str, Any]) -> Path:
    """Write ``{node_name: {ros__parameters: params}}`` as ROS params YAML; returns the path.

    ``node_name`` is the node's fully qualified name (``/robot1/robot``, ``/sim``) or ``/**`` for any node.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(yaml.safe_dump({node_name: {"ros__parameters": dict(params)}}, sort_keys=False))
    return p


def perception_params(scenario_file: str | Path, robot_id: int, mode: str, run_dir: str | Path,
                      realtime_factor: float = 1.0, calibration_dir: str | Path | None = None) -> dict[str, Any]:
    """Parameters of robot ``robot_id``'s perception node (image sensing): the robot node's clock rules, and where its
    rigs' camera_info YAML files are (None: the scenario's rigs)."""
    params = node_params(scenario_file, robot_id, mode, run_dir, realtime_factor)
    if calibration_dir is not None:
        params["calibration_dir"] = str(Path(calibration_dir).resolve())
    return params

