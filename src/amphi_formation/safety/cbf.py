"""The control-barrier-function safety filter (docs/design.md §18): what the ``FleetController`` calls between the
formation command and the saturation.

Per robot i and sample k (distances are centre distances, metres; γ, margin, memory, τ, range: ``SafetyParams``):

- **Robots.** For each robot j that i knows about — measured now, or measured within ``memory`` and predicted
  forward (``tracks``) — closer than ``range``: d = ‖p_j - p_i‖, n̂ = (p_i - p_j)/d, h = d - (2r + margin) -
  spread·a_j (a_j: seconds since j was last seen, 0 when seen now), and

      n̂·u_i ≥ max(0, n̂·v̂_j) - γ h          (A row -n̂, b = γ h - max(0, n̂·v̂_j))

  i.e. i keeps the barrier from shrinking faster than γh on its own, after making up for j's estimated approach
  (no credit is taken for a robot moving away, nor for j's own avoidance: j may not see i).
- **Obstacles.** With i's dead-reckoned position P_i = p_i(0) + D_i and the obstacle's surface distance s and
  outward normal n̂ (``amphi_formation.obstacles``), h = s - (r + margin), within ``range``: n̂·u_i ≥ -γ h.

The distance to a point or to a segment is convex in p_i, so over a sample of length dt with the command held,
h_{k+1} ≥ h_k + dt·(n̂·(u_i - u_j)) ≥ (1 - γ dt) h_k whenever the row holds (and j's approach is as estimated): a row
that holds keeps its barrier positive from sample to sample, not only in the continuous-time limit.

The filter is event-aware: a robot whose (saturated) nominal command already satisfies every row gets that command
back unchanged, bit for bit; only a robot with a violated row is projected (``projection.project``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from amphi_formation.obstacles import Obstacle, ObstacleArrays, surface_distance
from amphi_formation.safety.params import SafetyParams
from amphi_formation.safety.projection import project
from amphi_formation.safety.tracks import NeighbourTracks


def _norm(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2])


def _dot(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def saturate(u: NDArray[np.float64], u_max: float | None) -> NDArray[np.float64]:
    """u·min(1, u_max/‖u‖) per row (B, 3), m/s: the saturation of docs/design.md §6.3, the same arithmetic."""
    if u_max is None:
        return u
    speed = _norm(u)
    scale = np.where(speed > u_max, u_max / np.where(speed > 0.0, speed, 1.0), 1.0)
    out: NDArray[np.float64] = u * scale[:, None]
    return out


class SafetyFilter:
    """The filter's state for B robots of n slots: their tracks, their dead reckoning, this sample's rows."""

    def __init__(self, params: SafetyParams, n: int, start: NDArray[np.float64], radius: float, dt: float,
                 u_max: float | None, obstacles: Sequence[Obstacle] = ()) -> None:
        """``start`` (B, 3): the robots' start positions (m, from the scenario), the origin of their dead reckoning."""
        self.params, self.dt, self.u_max = params, dt, u_max
        B = start.shape[0]
        self.start = np.array(start, dtype=float).reshape(B, 3)
        self.pair_distance = 2.0 * radius + params.margin  # m, kept between centres
        self.obstacle_distance = radius + params.margin  # m, kept from an obstacle's surface
        self.obstacles = ObstacleArrays.of(obstacles)
        self.tracks = NeighbourTracks(B, n, dt, params.tau, params.memory, params.reacquire)
        self.displacement = np.zeros((B, 3))  # D_i = Σ dt·u_i, m (own dead reckoning)
        self.last_command = np.zeros((B, 3))  # the command in force since the last sample, m/s
        self.last_k = -1
        self.position_known = True  # False when the first sample run is not sample 0 (a restarted robot node)
        self.interventions = np.zeros(B, dtype=np.int64)  # samples at which the filter changed the command
        K = n + len(self.obstacles)
        self.A = np.zeros((B, K, 3))  # this sample's rows: A u ≤ b where ``rows``
        self.b = np.zeros((B, K))
        self.rows = np.zeros((B, K), dtype=bool)
        self._counted = np.zeros(B, dtype=bool)  # counted in ``interventions`` this sample (a re-drive counts once)

    def observe(self, k: int, rel: NDArray[np.float64], valid: NDArray[np.bool_]) -> None:
        """Sample k's perception: ``rel`` (B, n, 3) measured p_j - p_i in world axes (m), ``valid`` (B, n)."""
        if self.last_k >= 0:  # the last command was in force since the last sample (held samples included)
            self.displacement = self.displacement + ((k - self.last_k) * self.dt) * self.last_command
        elif k > 0:  # started late (a restart): the robot is no longer at its scenario start, its position unknown
            self.position_known = False
        self.last_k = k
        self._counted[:] = False
        p = self.params
        self.tracks.update(k, self.displacement[:, None, :] + rel, valid)
        known = self.tracks.live  # seen now, or within ``memory``
        here = np.where(valid[..., None], rel, self.tracks.predicted(k) - self.displacement[:, None, :])
        here = np.where(known[..., None], here, 0.0)
        d = _norm(here)
        near = known & (d <= p.range) & (d > 0.0)
        n_hat = -here / np.where(near, d, 1.0)[..., None]  # from j towards i
        approach = np.maximum(0.0, _dot(n_hat, self.tracks.v))
        # out of view: j may have turned since; keep spread·(time unseen) more (0 for the robots seen now)
        unseen_s = np.where(valid, 0.0, (k - self.tracks.seen_k) * self.dt)
        n = rel.shape[1]
        self.A[:, :n] = -n_hat
        self.b[:, :n] = p.gamma * (d - self.pair_distance - p.spread * unseen_s) - approach
        self.rows[:, :n] = near
        if len(self.obstacles) and self.position_known:
            surface, normal = surface_distance(self.start + self.displacement, self.obstacles)  # (B, K), (B, K, 3)
            self.A[:, n:] = -normal
            self.b[:, n:] = p.gamma * (surface - self.obstacle_distance)
            self.rows[:, n:] = surface <= p.range

    def apply(self, u_nom: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """The filtered command (B, 3) m/s for the unsaturated nominal ``u_nom`` and which robots it changed (B,).

        A robot whose saturated nominal meets every row gets ``u_nom`` back (the saturation follows in the caller);
        one that does not gets the projection of its saturated nominal (already within u_max).
        """
        u_sat = saturate(u_nom, self.u_max)
        violated = self.rows & (_dot(self.A, u_sat[:, None, :]) > self.b)
        changed: NDArray[np.bool_] = np.asarray(violated.any(axis=1))
        u = u_nom.copy()
        for b in np.flatnonzero(changed).tolist():
            rows = self.rows[b]
            u[b] = project(u_sat[b], self.A[b, rows], self.b[b, rows], self.u_max)
        self.interventions += changed & ~self._counted
        self._counted |= changed
        return u, changed

    def commanded(self, u: NDArray[np.float64]) -> None:
        """The command (B, 3) m/s now in force (the last one of a sample counts, re-drives included)."""
        self.last_command = u
