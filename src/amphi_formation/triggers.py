"""Edge event triggers (paper eqs. 6-7, corrected per DESIGN §2), vectorized over a set of edges.

Every policy answers one question per sample k: which edges fire now? Inputs are the norms of
δ_l = Δê_l - Δe_l (distance from the value sent at the last event) and of Δe_l itself. Every edge fires at
its first sample (there is no last value yet), which the caller signals with ``first``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

POLICIES = ("exponential", "mixed", "periodic", "dynamic")


@dataclass
class TriggerParams:
    """Per-edge trigger parameters, shape (m,) each; scalars in a scenario are broadcast."""

    policy: str
    sigma: NDArray[np.float64]  # m, threshold amplitude σ_l
    gamma: float  # 1/s, decay rate γ
    c0: NDArray[np.float64]  # m, constant floor (mixed, dynamic)
    # dynamic (Girard 2015): internal variable η_l ≥ 0 with  η̇ = -λ_η η + κ (c0² + σ² e^{-2γt} - ‖δ‖²),
    # fire when η + θ (c0² + σ² e^{-2γt} - ‖δ‖²) < 0.
    theta: float = 1.0
    eta_decay: float = 1.0  # 1/s, λ_η
    eta0: float = 0.0  # m², η_l(0)

    def subset(self, edges: Sequence[int]) -> TriggerParams:
        """Parameters of a subset of edges (the edges one robot senses), in the given order."""
        idx = list(edges)
        return TriggerParams(self.policy, self.sigma[idx], self.gamma, self.c0[idx], self.theta,
                             self.eta_decay, self.eta0)


@dataclass
class EdgeTrigger:
    """Stateful trigger over a set of edges; one instance per robot (its sensed edges) or per fleet."""

    params: TriggerParams
    dt: float  # s, sample period
    eta: NDArray[np.float64] = field(init=False)  # dynamic policy state, m²

    def __post_init__(self) -> None:
        if self.params.policy not in POLICIES:
            raise ValueError(f"policy: unknown trigger policy {self.params.policy!r}")
        self.eta = np.full(self.params.sigma.shape, self.params.eta0)

    def threshold(self, k: int) -> NDArray[np.float64]:
        """Static part of the threshold at sample k, shape (m,), metres (t - t0 = k·dt)."""
        p = self.params
        decay = p.sigma * np.exp(-p.gamma * (k * self.dt))
        if p.policy == "exponential":
            return decay
        if p.policy in ("mixed", "dynamic"):
            return p.c0 + decay
        return np.zeros_like(p.sigma)  # periodic

    def fires(self, k: int, delta_norm: NDArray[np.float64], first: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Which edges fire at sample k, shape (m,); advances the dynamic state by one sample."""
        p = self.params
        if p.policy == "periodic":
            return np.ones(delta_norm.shape, dtype=bool)
        thr = self.threshold(k)
        if p.policy != "dynamic":
            return (delta_norm >= thr) | first
        # Dynamic trigger: the margin thr² - ‖δ‖² is integrated into η, so short excursions above the
        # static threshold (e.g. stereo noise spikes) are absorbed while η lasts.
        margin = thr * thr - delta_norm * delta_norm
        fire = (self.eta + p.theta * margin < 0.0) | first
        # After an event δ = 0, so the margin is the full thr².
        margin = np.where(fire, thr * thr, margin)
        self.eta = np.maximum(self.eta + self.dt * (-p.eta_decay * self.eta + margin), 0.0)
        return fire
