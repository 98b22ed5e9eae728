"""Stereo rig model (docs/design.md §8): geometry, fields of view and depth noise of a robot's binocular cameras.

ROS-free and numpy only: the robot side needs it (which detections a rig can have produced, the noise floor of the
stereo triggers) as much as the simulator (whose fake stereo projects and triangulates with it).

Frames
------
* body: x forward, y left, z up.
* rig optical frame (OpenCV): z along the rig's optical axis, x right, y down. A rig with ``yaw_offset = psi``
  looks along body direction ``(cos psi, sin psi, 0)``. The rig origin is the body origin; the left camera sits at
  ``-baseline/2`` and the right camera at ``+baseline/2`` along optical x (rectified pair, identical intrinsics,
  principal point at the image centre).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DEFAULT_RIG_PARAMS",
    "EIGHT_EYE_RIG_PARAMS",
    "RIG_FACTORIES",
    "StereoRig",
    "depth_std",
    "eight_eye_rigs",
    "sees_all_around",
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
            _check_real(f.name, getattr(self, f.name))
        for name in ("hfov", "vfov"):
            value = getattr(self, name)
            if not 0.0 < value < math.pi:
                raise ValueError(f"{name}: must be in (0, pi) rad, got {value!r}")
        if self.baseline <= 0.0:
            raise ValueError(f"baseline: must be > 0 m, got {self.baseline!r}")
        for name in ("width", "height"):
            _check_pixels(name, getattr(self, name))
        for name, unit in (("pixel_noise", "px"), ("quantization", "px"), ("min_range", "m")):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name}: must be >= 0 {unit}, got {getattr(self, name)!r}")
        for name in ("pixel_noise", "quantization"):  # squared in depth_std: 1e300 px would overflow
            if getattr(self, name) > MAX_IMAGE_PX:
                raise ValueError(f"{name}: must be at most {MAX_IMAGE_PX} px (the bound on an image side), "
                                 f"got {getattr(self, name)!r}")
        if self.max_range <= self.min_range:
            raise ValueError(f"max_range: must be > min_range ({self.min_range!r} m), got {self.max_range!r}")


MAX_IMAGE_PX = 100_000  # px: a bound on an image side (a 400-digit width is a typo, not a camera)


def _check_real(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: must be a real number, got {value!r}")
    if isinstance(value, int) and abs(value) > 2**53:
        raise ValueError(f"{name}: must be finite, got an integer of {len(str(abs(value)))} digits")
    if not math.isfinite(value):
        raise ValueError(f"{name}: must be finite, got {value!r}")


def _check_pixels(name: str, value: float) -> None:
    if isinstance(value, (float, np.floating)) and not float(value).is_integer():
        raise ValueError(f"{name}: must be an integer number of pixels, got {value!r}")
    if not 0 < value <= MAX_IMAGE_PX:
        raise ValueError(f"{name}: must be in 1..{MAX_IMAGE_PX} px, got {value!r}")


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


def sees_all_around(rigs: tuple[StereoRig, ...]) -> bool:
    """Whether the rigs' horizontal fields of view together cover every azimuth (an empty set does not).

    Azimuths only: the intervals [ψ_r - hfov/2, ψ_r + hfov/2] of the rigs' axes (closed, so rigs that just touch
    count as covering). The heading law (docs/design.md §16) turns only robots for which this is false.
    """
    if not rigs:
        return False
    two_pi = 2.0 * math.pi
    spans = sorted(((r.yaw_offset - r.hfov / 2.0) % two_pi, r.hfov) for r in rigs)
    start, width = spans[0]
    reach = start + width  # covered without a gap from ``start`` up to here
    for lo, w in spans[1:]:
        if lo > reach + 1e-12:
            return False
        reach = max(reach, lo + w)
    return reach + 1e-12 >= start + two_pi


RIG_FACTORIES: Mapping[str, Callable[..., tuple[StereoRig, ...]]] = MappingProxyType({
    "eye2": two_eye_rigs,
    "eye8": eight_eye_rigs,
})
"""The built-in robot types (``robot_types.<name>.base``): their rig sets, keyword overrides applied to each rig."""
