"""World model shared by the simulator node and the batch engine: scripted paths, sensing, integration.

Both callers use these functions in the same order with the same RNG stream, which is what makes a
lockstep ROS run and the batch engine agree bit for bit.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from amphi_formation.control import body_to_world, world_to_body
from amphi_formation.scenario import Scenario, ScenarioError
from amphi_sim.stereo import StereoRig, eight_eye_rigs, ideal_observe, stereo_observe, two_eye_rigs


def scripted_position(path: Mapping[str, Any], start: NDArray[np.float64], t: float) -> NDArray[np.float64]:
    """Position (3,) of a scripted robot at time t (s) on its path, starting at ``start``."""
    kind = path.get("kind", "static")
    if kind == "static":
        return start.copy()
    tau = max(0.0, t - float(path.get("start_time", 0.0)))
    if kind == "linear":
        return start + tau * np.asarray(path["velocity"], dtype=float)
    centre = np.asarray(path["center"], dtype=float)
    radial = start - centre
    angle = float(path["angular_speed"]) * tau
    c, s = np.cos(angle), np.sin(angle)
    return centre + np.array([c * radial[0] - s * radial[1], s * radial[0] + c * radial[1], radial[2]])


def rigs_for(scenario: Scenario, type_name: str) -> tuple[StereoRig, ...]:
    """The stereo rigs of a robot type (built-in eye2/eye8, with the scenario's overrides)."""
    spec = scenario.robot_types[type_name]
    make = eight_eye_rigs if spec["base"] == "eye8" else two_eye_rigs
    try:
        rigs = make(**spec.get("rig", {}))
        for rig in rigs:
            rig.validate()
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"robot_types.{type_name}.rig", str(exc)) from exc
    return rigs


@dataclass
class SensingModel:
    """Fakes every controlled robot's stereo (or ideal) measurements of all other robots."""

    scenario: Scenario
    rng: np.random.Generator = field(init=False)
    observers: list[int] = field(init=False)
    rigs: list[tuple[StereoRig, ...]] = field(init=False)

    def __post_init__(self) -> None:
        sc = self.scenario
        self.rng = np.random.default_rng(sc.seed)
        self.observers = sc.controlled
        self.rigs = [rigs_for(sc, sc.robots[i].type) for i in self.observers]
        self.yaws = sc.yaws()

    def measure(self, positions: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Body-frame measurements p_j - p_i for each observer, (B, n, 3) metres, and visibility (B, n)."""
        n = positions.shape[0]
        out = np.full((len(self.observers), n, 3), np.nan)
        valid = np.zeros((len(self.observers), n), dtype=bool)
        for b, i in enumerate(self.observers):
            others = np.array([j for j in range(n) if j != i])
            rel_body = world_to_body(positions[others] - positions[i], self.yaws[i])
            if self.scenario.sensing == "ideal":
                meas, seen = ideal_observe(rel_body)
            else:
                meas, seen = stereo_observe(rel_body, self.rigs[b], self.rng)
            out[b, others] = meas
            valid[b, others] = seen
        return out, valid


def measurements_to_world(rel_body: NDArray[np.float64], yaw: NDArray[np.float64]) -> NDArray[np.float64]:
    """The robot side: body-frame measurements (B, n, 3) of robots with heading ``yaw`` (B,) to world."""
    return body_to_world(rel_body, np.asarray(yaw)[:, None])


def command_to_body(u_world: NDArray[np.float64], yaw: NDArray[np.float64]) -> NDArray[np.float64]:
    """The robot side: world-frame velocity (B, 3) to the ``cmd_vel`` body frame."""
    return world_to_body(u_world, yaw)


def integrate(positions: NDArray[np.float64], controlled: Sequence[int], cmd_body: NDArray[np.float64],
              yaw: NDArray[np.float64], scripted: Sequence[int], scenario: Scenario,
              t_next: float) -> NDArray[np.float64]:
    """Zero-order hold over one sample: p_{k+1} = p_k + dt·u_k (controlled), path(t_{k+1}) (scripted)."""
    nxt = positions.copy()
    nxt[list(controlled)] = positions[list(controlled)] + scenario.dt * body_to_world(cmd_body, yaw)
    start = scenario.initial_positions()
    for j in scripted:
        nxt[j] = scripted_position(scenario.robots[j].path, start[j], t_next)
    return nxt
