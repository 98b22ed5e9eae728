"""What each robot remembers of the other robots (docs/design.md §18.2): a track per (observer, robot) pair.

A robot i measures p_j - p_i; with its dead-reckoned displacement D_i = Σ dt·u_i (its own commands), z = D_i +
(p_j - p_i) = p_j - p_i(0) is robot j's position in i's own start-anchored frame, which does not move when i does. A
critically damped α-β filter (θ = e^{-dt/τ}: α = 1 - θ², β = (1 - θ)², the feed-forward's filter of docs/design.md
§6.4) tracks z and its rate, the estimate v̂_j of j's velocity. While j is out of view its track is predicted
forward at v̂_j from where it was last seen, for ``memory`` seconds; then it is forgotten, and a robot seen again
starts a fresh track (v̂ = 0). A robot seen again after more than ``reacquire`` seconds but within ``memory`` is
re-anchored: its position restarts at the measurement and v̂_j is kept. An α-β step over a long gap would move the
position only by α of a residual that is mostly the prediction's accumulated error, and the rest would bleed into v̂_j
over the next samples (selection seed 176 of the safety study: v̂ 0.4 m/s off; out of view again, the neighbour was
predicted 0.5 m from where it was when its observer drove into it).

All arrays are (B, n, ...) over the controller's robots and every slot; the update is elementwise, so a robot gets
the same bits alone (robot node) and in a batch (batch engine).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


class NeighbourTracks:
    """α-β tracks of every slot j for each of B observers."""

    def __init__(self, B: int, n: int, dt: float, tau: float, memory: float, reacquire: float) -> None:
        self.dt = dt
        theta = math.exp(-dt / tau)
        self.alpha, self.beta = 1.0 - theta * theta, (1.0 - theta) ** 2
        self.memory_samples = math.floor(memory / dt + 1e-9)  # a track unseen for more samples is forgotten
        self.reacquire_samples = math.floor(reacquire / dt + 1e-9)  # seen again after more: re-anchored
        self.q = np.zeros((B, n, 3))  # m: filtered position of j at its last sighting (start-anchored frame)
        self.v = np.zeros((B, n, 3))  # m/s: estimated velocity of j (world axes)
        self.seen_k = np.full((B, n), -1, dtype=np.int64)  # sample of the last sighting
        self.live = np.zeros((B, n), dtype=bool)  # the track exists (seen within ``memory``)

    def update(self, k: int, z: NDArray[np.float64], seen: NDArray[np.bool_]) -> None:
        """Sample k: ``z`` (B, n, 3) the measured positions D_i + (p_j - p_i) where ``seen`` (B, n)."""
        age = k - self.seen_k  # samples since the last sighting (k + 1 for a slot never seen)
        self.live &= age <= self.memory_samples
        fresh = seen & ~self.live
        anchor = seen & self.live & (age > self.reacquire_samples)  # position from the measurement, v̂ kept
        upd = seen & self.live & ~anchor
        span = (age * self.dt)[..., None]  # s since the last sighting
        pred = self.q + span * self.v
        resid = np.where(seen[..., None], z, 0.0) - pred
        gain = self.beta / np.where(upd, age * self.dt, 1.0)[..., None]
        self.q = np.where(upd[..., None], pred + self.alpha * resid, np.where((fresh | anchor)[..., None], z, self.q))
        self.v = np.where(upd[..., None], self.v + gain * resid, np.where(fresh[..., None], 0.0, self.v))
        self.seen_k = np.where(seen, k, self.seen_k)
        self.live |= seen

    def predicted(self, k: int) -> NDArray[np.float64]:
        """Every track's position at sample k, predicted at its velocity from the last sighting, (B, n, 3) m."""
        span = ((k - self.seen_k) * self.dt)[..., None]
        out: NDArray[np.float64] = self.q + span * self.v
        return out
