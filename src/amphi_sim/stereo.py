"""Fake stereo sensing (DESIGN.md §3 "Fake stereo"), ROS-free: numpy + OpenCV.

A robot carries one or more binocular *rigs*. For each observed robot centre (given in the
observer's body frame: x forward, y left, z up, metres) every rig projects the point into its
left and right cameras with ``cv2.projectPoints`` (pinhole, no distortion), adds Gaussian pixel
noise, quantizes the image coordinates, drops what is behind the rig, outside either image or
outside ``[min_range, max_range]``, and triangulates the noisy pixel pair with
``cv2.triangulatePoints`` back to a body-frame position. Depth error therefore grows with range²
(see :func:`depth_std`), as on the real robot.

Frames
------
* body: x forward, y left, z up.
* rig optical frame (OpenCV): z along the rig's optical axis, x right, y down. A rig with
  ``yaw_offset = psi`` looks along body direction ``(cos psi, sin psi, 0)``. The rig origin is the
  body origin; the left camera sits at ``-baseline/2`` and the right camera at ``+baseline/2``
  along optical x (rectified pair, identical intrinsics, principal point at the image centre).

Determinism
-----------
:func:`stereo_observe` draws its noise as exactly one ``rng.normal(size=(len(rigs), P, 4))`` per
call, whatever is visible, so the RNG stream only depends on ``(len(rigs), P)`` and two engines
fed the same seed and the same inputs get bit-identical results.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from functools import lru_cache
from types import MappingProxyType
from typing import Any, NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DEFAULT_RIG_PARAMS",
    "EIGHT_EYE_RIG_PARAMS",
    "StereoRig",
    "depth_std",
    "eight_eye_rigs",
    "ideal_observe",
    "stereo_observe",
    "two_eye_rigs",
]


@dataclass(frozen=True)
class StereoRig:
    """One binocular camera rig rigidly mounted at the robot's body origin.

    Focal lengths follow from the image size and field of view:
    ``fx = (width/2) / tan(hfov/2)``, ``fy = (height/2) / tan(vfov/2)`` (px); the principal point
    is the image centre ``(width/2, height/2)``. A pixel coordinate ``u`` is inside the image when
    ``0 <= u < width`` (likewise ``v`` with ``height``), so ``hfov``/``vfov`` are exactly the
    angular extent of the image.

    Attributes:
        yaw_offset: rad, yaw of the rig optical axis relative to body +x (0 = forward, pi/2 = left).
        hfov: rad, horizontal field of view, in (0, pi).
        vfov: rad, vertical field of view, in (0, pi).
        baseline: m, distance between the left and right optical centres, > 0.
        width: px, image width, integer > 0.
        height: px, image height, integer > 0.
        pixel_noise: px, standard deviation of the Gaussian noise added independently to each
            image coordinate (u and v, left and right camera), >= 0.
        max_range: m, detections whose true centre distance exceeds this are dropped.
        min_range: m, detections whose true centre distance is below this are dropped, >= 0.
        quantization: px, noisy image coordinates are rounded to multiples of this
            (0 = no quantization), >= 0.
    """

    yaw_offset: float
    hfov: float
    vfov: float
    baseline: float
    width: int
    height: int
    pixel_noise: float
    max_range: float
    min_range: float = 0.05
    quantization: float = 1.0

    @property
    def fx(self) -> float:
        """Horizontal focal length, px."""
        return (self.width / 2.0) / math.tan(self.hfov / 2.0)

    @property
    def fy(self) -> float:
        """Vertical focal length, px."""
        return (self.height / 2.0) / math.tan(self.vfov / 2.0)

    @property
    def axis(self) -> NDArray[np.float64]:
        """Unit optical axis in the body frame, shape (3,)."""
        return np.array([math.cos(self.yaw_offset), math.sin(self.yaw_offset), 0.0])

    def validate(self) -> None:
        """Raise ``ValueError("<field>: <reason>")`` if the rig is physically impossible."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"{f.name}: must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{f.name}: must be finite, got {value!r}")
        for name in ("hfov", "vfov"):
            value = getattr(self, name)
            if not 0.0 < value < math.pi:
                raise ValueError(f"{name}: must be in (0, pi) rad, got {value!r}")
        if self.baseline <= 0.0:
            raise ValueError(f"baseline: must be > 0 m, got {self.baseline!r}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, (float, np.floating)) and not float(value).is_integer():
                raise ValueError(f"{name}: must be an integer number of pixels, got {value!r}")
            if value <= 0:
                raise ValueError(f"{name}: must be > 0 px, got {value!r}")
        if self.pixel_noise < 0.0:
            raise ValueError(f"pixel_noise: must be >= 0 px, got {self.pixel_noise!r}")
        if self.quantization < 0.0:
            raise ValueError(f"quantization: must be >= 0 px, got {self.quantization!r}")
        if self.min_range < 0.0:
            raise ValueError(f"min_range: must be >= 0 m, got {self.min_range!r}")
        if self.max_range <= self.min_range:
            raise ValueError(f"max_range: must be > min_range ({self.min_range!r} m), got {self.max_range!r}")


#: Defaults of :func:`two_eye_rigs` (everything except ``yaw_offset``), plausible for a small
#: robot with a 10 cm stereo baseline:
#:
#: * 640 x 480 px images, hfov = 90 deg (fx = 320 px);
#: * vfov = 2 atan(240/320) ~= 73.74 deg, i.e. square pixels (fy = fx = 320 px);
#: * baseline 0.10 m, pixel_noise 0.5 px, quantization 1 px (integer pixels);
#: * min_range 0.05 m, max_range 10 m.
#:
#: With these values :func:`depth_std` (Gaussian part) is ~0.088 m at 2 m, ~0.35 m at 4 m and
#: ~2.2 m at 10 m.
DEFAULT_RIG_PARAMS: Mapping[str, float | int] = MappingProxyType(
    {
        "hfov": math.radians(90.0),
        "vfov": 2.0 * math.atan(240.0 / 320.0),
        "baseline": 0.10,
        "width": 640,
        "height": 480,
        "pixel_noise": 0.5,
        "max_range": 10.0,
        "min_range": 0.05,
        "quantization": 1.0,
    }
)

#: Defaults of :func:`eight_eye_rigs`: :data:`DEFAULT_RIG_PARAMS` with a wider hfov of 100 deg
#: (fx ~= 268.5 px; vfov unchanged, so fy = 320 px). Neighbouring rigs then overlap by 10 deg:
#: with exactly 90 deg the baseline leaves blind slivers on the diagonals (at 45 deg and 3 m a
#: point falls outside the outer camera of both neighbouring rigs). With 100 deg the four rigs
#: see every azimuth from about 0.4 m outwards.
EIGHT_EYE_RIG_PARAMS: Mapping[str, float | int] = MappingProxyType({**DEFAULT_RIG_PARAMS, "hfov": math.radians(100.0)})


def two_eye_rigs(**overrides: Any) -> tuple[StereoRig, ...]:
    """The paper's 2-eye robot: one forward rig (``yaw_offset = 0``) with :data:`DEFAULT_RIG_PARAMS`.

    Any :class:`StereoRig` field may be overridden by keyword (including ``yaw_offset``).
    The rig is validated (``ValueError``); unknown keywords raise ``TypeError``.
    """
    params: dict[str, Any] = {"yaw_offset": 0.0, **DEFAULT_RIG_PARAMS, **overrides}
    rig = StereoRig(**params)
    rig.validate()
    return (rig,)


def eight_eye_rigs(**overrides: Any) -> tuple[StereoRig, ...]:
    """The 8-eye robot: four rigs at yaw 0, pi/2, pi, 3pi/2 (front, left, back, right).

    Defaults are :data:`EIGHT_EYE_RIG_PARAMS`. Keyword overrides apply to all four rigs; an
    overridden ``yaw_offset`` rotates the whole set (rigs at ``yaw_offset + k*pi/2``). The rigs
    are validated (``ValueError``); unknown keywords raise ``TypeError``.
    """
    params: dict[str, Any] = {"yaw_offset": 0.0, **EIGHT_EYE_RIG_PARAMS, **overrides}
    base = float(params.pop("yaw_offset"))
    rigs = tuple(StereoRig(yaw_offset=base + k * (math.pi / 2.0), **params) for k in range(4))
    for rig in rigs:
        rig.validate()
    return rigs


def depth_std(range_m: float, rig: StereoRig, *, include_quantization: bool = False) -> float:
    """First-order depth noise std (m) of ``rig`` for a point at depth ``range_m`` (m).

    ``sigma_z = z**2 * sigma_d / (fx * baseline)`` with the disparity noise
    ``sigma_d = sqrt(2) * pixel_noise`` (two independent u measurements). With
    ``include_quantization=True`` the rounding error of each u coordinate is added as an
    independent uniform error of variance ``quantization**2 / 12`` px², i.e.
    ``sigma_d = sqrt(2 * (pixel_noise**2 + quantization**2 / 12))`` — a fair approximation when
    ``pixel_noise`` is at least about half the quantization step. Useful as a noise floor.
    """
    var_px = rig.pixel_noise**2
    if include_quantization:
        var_px += rig.quantization**2 / 12.0
    sigma_d = math.sqrt(2.0 * var_px)
    return float(range_m) ** 2 * sigma_d / (rig.fx * rig.baseline)


def _as_points(rel_body: NDArray[np.float64]) -> NDArray[np.float64]:
    pts = np.asarray(rel_body, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"rel_body: expected shape (P, 3), got {pts.shape}")
    return pts


def ideal_observe(rel_body: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Idealized sensing of the paper: exact positions, everything visible (360 deg, no range limit).

    Args:
        rel_body: (P, 3) observed robot centres in the observer's body frame, m.

    Returns:
        ``(measured, visible)``: a (P, 3) float64 copy of ``rel_body`` (m) and a (P,) all-True mask.
    """
    pts = _as_points(rel_body)
    return pts.copy(), np.ones(pts.shape[0], dtype=np.bool_)


class _RigGeometry(NamedTuple):
    R: NDArray[np.float64]  # (3, 3) body -> optical rotation
    K: NDArray[np.float64]  # (3, 3) intrinsics
    t_left: NDArray[np.float64]  # (3,) tvec of the left camera (optical -> left camera)
    t_right: NDArray[np.float64]  # (3,) tvec of the right camera
    P_left: NDArray[np.float64]  # (3, 4) projection matrix K [I | t_left]
    P_right: NDArray[np.float64]  # (3, 4) projection matrix K [I | t_right]


class _RigSet(NamedTuple):
    geos: tuple[_RigGeometry, ...]
    R_all: NDArray[np.float64]  # (3R, 3) stacked body -> optical rotations
    min_range: NDArray[np.float64]  # (R, 1)
    max_range: NDArray[np.float64]  # (R, 1)
    sigma: NDArray[np.float64]  # (R, 1, 1) pixel noise, px
    quant: NDArray[np.float64]  # (R, 1, 1) quantization step, px (1 where there is none)
    quantized: NDArray[np.bool_]  # (R, 1, 1) whether the rig quantizes
    size: NDArray[np.float64]  # (R, 1, 4) image (width, height, width, height), px


_ZERO_RVEC = np.zeros(3)
_ZERO_RVEC.flags.writeable = False


def _frozen(arr: NDArray[Any]) -> NDArray[Any]:
    arr.flags.writeable = False
    return arr


@lru_cache(maxsize=256)
def _geometry(rig: StereoRig) -> _RigGeometry:
    """Validated, cached camera matrices of ``rig`` (validation is paid once per distinct rig)."""
    rig.validate()
    c, s = math.cos(rig.yaw_offset), math.sin(rig.yaw_offset)
    # rows: optical x (right), optical y (down), optical z (axis), expressed in body coordinates
    R = np.array([[s, -c, 0.0], [0.0, 0.0, -1.0], [c, s, 0.0]])
    K = np.array([[rig.fx, 0.0, rig.width / 2.0], [0.0, rig.fy, rig.height / 2.0], [0.0, 0.0, 1.0]])
    half = rig.baseline / 2.0
    # camera centre C in the optical frame -> tvec = -C (no rotation)
    t_left = np.array([half, 0.0, 0.0])
    t_right = np.array([-half, 0.0, 0.0])
    P_left = K @ np.column_stack([np.eye(3), t_left])
    P_right = K @ np.column_stack([np.eye(3), t_right])
    return _RigGeometry(*(_frozen(a) for a in (R, K, t_left, t_right, P_left, P_right)))


@lru_cache(maxsize=256)
def _rig_set(rigs: tuple[StereoRig, ...]) -> _RigSet:
    """Cached per-rig-set arrays so that :func:`stereo_observe` can mask all rigs at once."""
    geos = tuple(_geometry(rig) for rig in rigs)
    col = np.array
    return _RigSet(
        geos=geos,
        R_all=_frozen(np.concatenate([g.R for g in geos], axis=0)),
        min_range=_frozen(col([[r.min_range] for r in rigs], dtype=np.float64)),
        max_range=_frozen(col([[r.max_range] for r in rigs], dtype=np.float64)),
        sigma=_frozen(col([[[r.pixel_noise]] for r in rigs], dtype=np.float64)),
        quant=_frozen(col([[[r.quantization if r.quantization > 0 else 1.0]] for r in rigs], dtype=np.float64)),
        quantized=_frozen(col([[[r.quantization > 0]] for r in rigs], dtype=np.bool_)),
        size=_frozen(col([[[r.width, r.height, r.width, r.height]] for r in rigs], dtype=np.float64)),
    )


def stereo_observe(
    rel_body: NDArray[np.float64], rigs: Sequence[StereoRig], rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Simulated stereo measurement of ``P`` robot centres by a set of rigs.

    For every rig: rotate into the rig optical frame, project into both cameras
    (``cv2.projectPoints``), add ``pixel_noise`` Gaussian noise to (u, v) of each camera and
    quantize. The rig *sees* a point when it is in front of the rig (optical z > 0), its true
    centre distance is within ``[min_range, max_range]``, its noisy pixel lies inside both images
    (``0 <= u < width``, ``0 <= v < height``) and its noisy disparity ``u_left - u_right`` is
    positive (what a stereo matcher accepts). Each point seen by at least one rig is reported by
    the rig whose optical axis is closest to the point's true direction (ties: the first such rig
    in ``rigs``), triangulated from that rig's noisy pixel pair (``cv2.triangulatePoints``, at
    most one call per rig) and rotated back to the body frame. Non-finite input rows are never
    visible.

    RNG: exactly one ``rng.normal(size=(len(rigs), P, 4))`` is drawn per call (columns: left u,
    left v, right u, right v), regardless of visibility or ``pixel_noise``.

    Args:
        rel_body: (P, 3) observed robot centres in the observer's body frame (x forward, y left,
            z up), m.
        rigs: the observer's rigs (validated on first use, then cached).
        rng: noise source.

    Returns:
        ``(measured, visible)``: (P, 3) float64 measured positions in the body frame, m (rows of
        invisible points are NaN), and the (P,) bool visibility mask.
    """
    pts = _as_points(rel_body)
    n_pts = pts.shape[0]
    n_rigs = len(rigs)
    noise = rng.normal(size=(n_rigs, n_pts, 4))
    measured = np.full((n_pts, 3), np.nan)
    visible = np.zeros(n_pts, dtype=np.bool_)
    if n_pts == 0 or n_rigs == 0:
        return measured, visible

    rs = _rig_set(tuple(rigs))
    finite = np.isfinite(pts).all(axis=1)
    pts = np.where(finite[:, None], pts, 0.0)  # keep NaN/inf away from OpenCV
    dist = np.linalg.norm(pts, axis=1)
    p_opt = (pts @ rs.R_all.T).reshape(n_pts, n_rigs, 3).transpose(1, 0, 2).copy()  # (R, P, 3)
    z = p_opt[:, :, 2]  # (R, P) = |p| cos(angle between the point and the rig axis)

    uv = np.empty((n_rigs, n_pts, 4))  # left u, left v, right u, right v
    for k, geo in enumerate(rs.geos):
        obj = p_opt[k]
        uv[k, :, 0:2] = cv2.projectPoints(obj, _ZERO_RVEC, geo.t_left, geo.K, None)[0].reshape(-1, 2)
        uv[k, :, 2:4] = cv2.projectPoints(obj, _ZERO_RVEC, geo.t_right, geo.K, None)[0].reshape(-1, 2)
    uv += rs.sigma * noise
    uv = np.where(rs.quantized, np.round(uv / rs.quant) * rs.quant, uv)

    seen = (z > 0.0) & finite & (dist >= rs.min_range) & (dist <= rs.max_range)  # (R, P)
    seen &= ((uv >= 0.0) & (uv < rs.size)).all(axis=2) & (uv[:, :, 0] > uv[:, :, 2])
    score = np.where(seen, z, -np.inf)
    owner = np.where(seen.any(axis=0), np.argmax(score, axis=0), -1)  # (P,), first rig on ties

    for k, geo in enumerate(rs.geos):
        idx = np.flatnonzero(owner == k)
        if idx.size == 0:
            continue
        px = uv[k, idx]  # (n, 4)
        hom = cv2.triangulatePoints(
            geo.P_left, geo.P_right, np.ascontiguousarray(px[:, 0:2].T), np.ascontiguousarray(px[:, 2:4].T)
        )  # (4, n) homogeneous, optical frame
        with np.errstate(divide="ignore", invalid="ignore"):
            tri = (hom[:3] / hom[3]).T  # (n, 3)
        ok = np.isfinite(tri).all(axis=1) & (tri[:, 2] > 0.0)  # safety net; disparity is > 0
        idx = idx[ok]
        measured[idx] = tri[ok] @ geo.R  # optical -> body: R^T p
        visible[idx] = True
    return measured, visible
