"""Formation control (eq. 8), APF collision avoidance (eqs. 9-10), combination and saturation (eq. 2).

All functions are shape-generic over a leading batch of robots and are written so that the same robot
gets bit-identical results whether it is computed alone (robot node) or in a batch (batch engine): sums
run in a fixed order with explicit loops over the summed axis, and norms are spelled out instead of
delegated to BLAS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

APF_VARIANTS = ("printed", "continuous", "off")
DISTANCE_CLAMP = 1e-3  # m: (d - r) is clamped here so the printed potential stays finite


def norm3(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Euclidean norm over the last axis (length 3), shape (...)."""
    return np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2])


def rotate_z(v: NDArray[np.float64], yaw: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Rotate vectors (..., 3) by ``yaw`` (rad) about +z; ``yaw`` broadcasts against v[..., 0]."""
    c = np.cos(yaw)
    s = np.sin(yaw)
    x, y = v[..., 0], v[..., 1]
    z = np.broadcast_to(v[..., 2], np.broadcast(x, c).shape)
    return np.stack((c * x - s * y, s * x + c * y, z), axis=-1)


def body_to_world(v_body: NDArray[np.float64], yaw: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Vectors in ``robot/base_link`` (x forward, y left, z up) to the world frame."""
    return rotate_z(v_body, yaw)


def world_to_body(v_world: NDArray[np.float64], yaw: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Vectors in the world frame to ``robot/base_link``."""
    return rotate_z(v_world, -np.asarray(yaw))


@dataclass(frozen=True)
class ApfParams:
    """Artificial potential field parameters (eq. 10)."""

    variant: str  # printed | continuous | off
    eta: float  # m³/s, repulsion coefficient η
    r: float  # m, robot radius
    d0: float  # m, protection distance (centre distance where the field starts)


def apf_velocity(rel: NDArray[np.float64], valid: NDArray[np.bool_], apf: ApfParams) -> NDArray[np.float64]:
    """Repulsive velocity u^a_i of each robot from the robots it perceives, shape (B, 3), m/s.

    ``rel`` (B, n, 3): perceived p_j - p_i (world frame, metres) for every slot j; ``valid`` (B, n) says
    which slots hold a perceived robot (false for the robot itself and for robots out of view).
    """
    B, n, _ = rel.shape
    u = np.zeros((B, 3))
    if apf.variant == "off":
        return u
    rel = np.where(valid[..., None], rel, 0.0)  # unmeasured slots may hold NaN
    d = norm3(rel)  # (B, n)
    gap = np.maximum(d - apf.r, DISTANCE_CLAMP)
    inside = valid & (d <= apf.d0) & (d > 0.0)
    if apf.variant == "printed":
        gain = apf.eta / (gap * gap)
    else:  # continuous: fades to zero at d0
        gain = apf.eta * (1.0 / gap - 1.0 / max(apf.d0 - apf.r, DISTANCE_CLAMP)) / (gap * gap)
    coef = np.where(inside, gain / np.where(d > 0.0, d, 1.0), 0.0)  # (B, n)
    for j in range(n):  # fixed summation order j = 0..n-1
        u -= coef[:, j, None] * rel[:, j, :]  # (p_i - p_j)/d = -rel/d
    return u


def combine(u_formation: NDArray[np.float64], u_apf: NDArray[np.float64], omega: float,
            u_max: float | None) -> NDArray[np.float64]:
    """u = ω u^f + (1 - ω) u^a, then saturated to ‖u‖ ≤ u_max (if set), shape (B, 3), m/s."""
    u = omega * u_formation + (1.0 - omega) * u_apf
    if u_max is None:
        return u
    speed = norm3(u)
    scale = np.where(speed > u_max, u_max / np.where(speed > 0.0, speed, 1.0), 1.0)
    return u * scale[:, None]
