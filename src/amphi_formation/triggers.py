"""Edge event triggers (paper eqs. 6-7, corrected per DESIGN §2), vectorized over a set of edges.

Every policy answers one question per sample k: which edges fire now? Inputs are the norms of
δ_l = Δê_l - Δe_l (distance from the value sent at the last event) and, for the noise-aware policy, the
sensing robot's measured range² of the edge. Every edge fires at its first sample (there is no last value
yet), which the caller signals with ``first``. t - t0 = k·dt.

Policies (rule, parameters):

* ``exponential`` — the paper's rule: fire when ‖δ_l‖ ≥ σ_l e^{-γ(t-t0)}. Parameters σ_l (m), γ (1/s).
* ``mixed`` — Seyboth et al. 2013: ‖δ_l‖ ≥ c0_l + σ_l e^{-γ(t-t0)}. Adds the floor c0_l (m), so that
  measurement noise alone does not fire once the exponential part has decayed.
* ``periodic`` — fires every sample (the time-driven baseline). No parameters.
* ``dynamic`` — Girard 2015 over the mixed threshold s_l(t) = c0_l + σ_l e^{-γ(t-t0)}: an internal
  variable η_l ≥ 0 (m²) integrates the margin μ_l = s_l² - ‖δ_l‖², η_{k+1} = max(η_k + dt(-λ_η η_k + μ_l), 0)
  (μ_l = s_l² on the sample of an event, where δ_l becomes 0), and the edge fires when η_l + θ μ_l < 0.
  Parameters c0, σ, γ as mixed, θ > 0 (large θ → the static mixed rule), λ_η = ``eta_decay`` (1/s),
  η_l(0) = ``eta0`` (m²). Short excursions of ‖δ_l‖ above s_l (noise spikes) are paid from η instead of
  firing; η is bounded by s_l²/λ_η, which bounds how long a real excursion can be absorbed.
* ``stereo`` — the mixed rule with a floor that follows the stereo error model:
  ‖δ_l‖ ≥ c0_l + k·√2·κ_l·ρ_l + σ_l e^{-γ(t-t0)}. κ_l (1/m) is the depth noise of the sensing robot's rig at
  1 m (``amphi_sim.stereo.depth_std(1, rig, include_quantization=True)``, so depth std = κ r²), ρ_l (m²)
  the effective squared range of the edge as that robot measures it, ρ_l = √(r_head⁴ + r_tail⁴) with
  r = 0 for the sensing robot itself (so ρ_l = ‖e_l‖² when the head senses the edge), and √2 because δ_l is
  the difference of two independent measurements. Parameters c0, σ, γ as mixed, k = ``noise_k``
  (dimensionless, default 3) and κ_l (derived from the rig by the scenario; 0 under ideal sensing, where
  the rule is mixed).
* ``stereo_dynamic`` — the dynamic rule (η, θ, λ_η, η0 as ``dynamic``) over the stereo threshold
  s_l(t) = c0_l + k·√2·κ_l·ρ_l + σ_l e^{-γ(t-t0)}: the range-dependent floor sets the level, η absorbs the
  noise spikes that still cross it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

POLICIES = ("exponential", "mixed", "periodic", "dynamic", "stereo", "stereo_dynamic")
RANGE_POLICIES = ("stereo", "stereo_dynamic")  # policies that need the measured range² of each edge
SQRT2 = float(np.sqrt(2.0))


@dataclass
class TriggerParams:
    """Per-edge trigger parameters, shape (m,) each; scalars in a scenario are broadcast."""

    policy: str
    sigma: NDArray[np.float64]  # m, threshold amplitude σ_l
    gamma: float  # 1/s, decay rate γ
    c0: NDArray[np.float64]  # m, constant floor (mixed, dynamic, stereo, stereo_dynamic)
    # dynamic, stereo_dynamic (Girard 2015): with the static threshold s_l and the margin μ = s_l² - ‖δ_l‖²,
    # η̇ = -λ_η η + μ (η ≥ 0), fire when η + θ μ ≤ 0.
    theta: float = 1.0  # dimensionless θ > 0
    eta_decay: float = 1.0  # 1/s, λ_η
    eta0: float = 0.0  # m², η_l(0)
    # stereo: floor c0 + noise_k·√2·depth_coeff_l·ρ_l (ρ_l: measured range², m²)
    noise_k: float = 3.0  # dimensionless multiplier of the δ noise std
    depth_coeff: NDArray[np.float64] | None = None  # (m,) 1/m, depth noise std at 1 m of the sensing rig

    @property
    def uses_range(self) -> bool:
        """Whether ``EdgeTrigger.fires`` needs the measured range² of each edge."""
        return self.policy in RANGE_POLICIES

    def subset(self, edges: Sequence[int]) -> TriggerParams:
        """Parameters of a subset of edges (the edges one robot senses), in the given order."""
        idx = list(edges)
        coeff = None if self.depth_coeff is None else self.depth_coeff[idx]
        return TriggerParams(self.policy, self.sigma[idx], self.gamma, self.c0[idx], self.theta,
                             self.eta_decay, self.eta0, self.noise_k, coeff)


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

    def noise_floor(self, range2: NDArray[np.float64] | None) -> NDArray[np.float64]:
        """Stereo noise part k·√2·κ_l·ρ_l of the threshold, shape (m,), metres (0 without κ or ρ)."""
        p = self.params
        if p.depth_coeff is None or range2 is None:
            return np.zeros_like(p.sigma)
        return p.noise_k * SQRT2 * p.depth_coeff * np.asarray(range2, dtype=float)

    def threshold(self, k: int, range2: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Static part of the threshold at sample k, shape (m,), metres (t - t0 = k·dt).

        ``range2`` (m,): the effective measured range² ρ_l of each edge (m²), used by the stereo policies.
        """
        p = self.params
        decay = p.sigma * np.exp(-p.gamma * (k * self.dt))
        if p.policy == "exponential":
            return decay
        if p.policy in ("mixed", "dynamic"):
            return p.c0 + decay
        if p.policy in ("stereo", "stereo_dynamic"):
            return p.c0 + self.noise_floor(range2) + decay
        return np.zeros_like(p.sigma)  # periodic

    def fires(self, k: int, delta_norm: NDArray[np.float64], first: NDArray[np.bool_],
              range2: NDArray[np.float64] | None = None) -> NDArray[np.bool_]:
        """Which edges fire at sample k, shape (m,); advances the dynamic state by one sample.

        ``range2`` (m,): measured range² ρ_l per edge (m²), needed by the policies in ``RANGE_POLICIES``.
        """
        p = self.params
        if p.policy == "periodic":
            return np.ones(delta_norm.shape, dtype=bool)
        thr = self.threshold(k, range2)
        if p.policy not in ("dynamic", "stereo_dynamic"):
            return (delta_norm >= thr) | first
        # Dynamic trigger: the margin thr² - ‖δ‖² is integrated into η, so short excursions above the
        # static threshold (e.g. stereo noise spikes) are absorbed while η lasts.
        margin = thr * thr - delta_norm * delta_norm
        fire = (self.eta + p.theta * margin <= 0.0) | first  # Girard: η + θ μ ≤ 0 (θ → ∞: ‖δ‖ ≥ s)
        # After an event δ = 0, so the margin is the full thr².
        margin = np.where(fire, thr * thr, margin)
        self.eta = np.maximum(self.eta + self.dt * (-p.eta_decay * self.eta + margin), 0.0)
        return fire
