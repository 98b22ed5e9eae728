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
from scipy.spatial import cKDTree

from amphi_formation.control import body_to_world, world_to_body
from amphi_formation.scenario import Scenario, ScenarioError
from amphi_sim.stereo import StereoRig, eight_eye_rigs, stereo_observe, two_eye_rigs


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
        by_type = {t: rigs_for(sc, t) for t in dict.fromkeys(sc.robots[i].type for i in self.observers)}
        self.rigs = [by_type[sc.robots[i].type] for i in self.observers]
        self.yaws = sc.yaws()
        self._obs = np.array(self.observers, dtype=np.int64)
        self._obs_yaw = self.yaws[self._obs]
        self._rows = np.arange(len(self._obs))
        self._others: dict[int, NDArray[np.int64]] = {}
        self._valid: dict[int, NDArray[np.bool_]] = {}

    def measure(self, positions: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Body-frame measurements p_j - p_i for each observer, (B, n, 3) metres, and visibility (B, n)."""
        n = positions.shape[0]
        if self.scenario.sensing == "ideal":
            # ideal_observe (exact, all in view) for every observer at once; elementwise the same arithmetic.
            out = world_to_body(positions[None, :, :] - positions[self._obs, None, :], self._obs_yaw[:, None])
            out[self._rows, self._obs] = np.nan
            valid = self._valid.get(n)
            if valid is None:
                valid = self._valid[n] = np.ones((len(self._obs), n), dtype=bool)
                valid[self._rows, self._obs] = False
            return out, valid.copy()
        out = np.full((len(self.observers), n, 3), np.nan)
        valid = np.zeros((len(self.observers), n), dtype=bool)
        for b, i in enumerate(self.observers):  # one RNG draw per observer, in observer order
            others = self._others.get(n)
            if others is None:
                others = self._others[n] = np.array([[j for j in range(n) if j != o] for o in self.observers],
                                                    dtype=np.int64).reshape(len(self.observers), n - 1)
            rel_body = world_to_body(positions[others[b]] - positions[i], self.yaws[i])
            meas, seen = stereo_observe(rel_body, self.rigs[b], self.rng)
            out[b, others[b]] = meas
            valid[b, others[b]] = seen
        return out, valid

    def measure_pairs(self, positions: NDArray[np.float64], rows: NDArray[np.int64], cols: NDArray[np.int64]
                      ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """``measure`` for selected pairs only (ideal sensing): observer ``rows`` (index into ``observers``),
        observed robot ``cols``; body-frame (P, 3) metres and visibility (P,), elementwise equal to ``measure``.
        """
        if self.scenario.sensing != "ideal":
            raise ValueError("measure_pairs: only ideal sensing (stereo draws noise for every robot in view)")
        obs = self._obs[rows]
        out = world_to_body(positions[cols] - positions[obs], self._obs_yaw[rows])
        valid = cols != obs
        out[~valid] = np.nan
        return out, valid


def neighbour_pairs(positions: NDArray[np.float64], observers: Sequence[int], radius: float
                    ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Every (observer row, robot) pair with a centre distance ≤ ``radius``, sorted by (row, robot).

    ``observers``: robot indices; a row is the position in that list. A k-d tree (``scipy.spatial.cKDTree``)
    finds the pairs in O(n log n) instead of looking at all n² pairs.
    """
    n = positions.shape[0]
    pairs = cKDTree(positions).query_pairs(radius, output_type="ndarray")  # (Q, 2), a < b
    row_of = np.full(n, -1, dtype=np.int64)
    row_of[np.asarray(observers, dtype=np.int64)] = np.arange(len(observers))
    first = np.concatenate((pairs[:, 0], pairs[:, 1])).astype(np.int64)
    second = np.concatenate((pairs[:, 1], pairs[:, 0])).astype(np.int64)
    keep = row_of[first] >= 0
    rows, cols = row_of[first[keep]], second[keep]
    order = np.lexsort((cols, rows))
    return rows[order], cols[order]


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
    nxt[controlled] = positions[controlled] + scenario.dt * body_to_world(cmd_body, yaw)
    for j in scripted:
        robot = scenario.robots[j]
        if robot.path.get("kind", "static") == "static":
            nxt[j] = robot.position
        else:
            nxt[j] = scripted_position(robot.path, np.array(robot.position, dtype=float), t_next)
    return nxt
