"""The stereo rig model (amphi_formation.sensing.rigs) and the fake stereo sensor (amphi_sim.sensing.stereo)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from amphi_formation.sensing.rigs import (
    DEFAULT_RIG_PARAMS,
    EIGHT_EYE_RIG_PARAMS,
    StereoRig,
    depth_std,
    eight_eye_rigs,
    two_eye_rigs,
)
from amphi_sim.sensing.stereo import ideal_observe, stereo_observe

EXACT = {"pixel_noise": 0.0, "quantization": 0.0}
HFOV2 = float(DEFAULT_RIG_PARAMS["hfov"]) / 2.0
VFOV2 = float(DEFAULT_RIG_PARAMS["vfov"]) / 2.0
HFOV8 = float(EIGHT_EYE_RIG_PARAMS["hfov"]) / 2.0
BASELINE = float(DEFAULT_RIG_PARAMS["baseline"])


def spherical(r: float, az: float, el: float = 0.0) -> NDArray[np.float64]:
    """Body-frame point at range r (m), azimuth az (rad, +left) and elevation el (rad, +up), shape (3,)."""
    return np.array([r * math.cos(el) * math.cos(az), r * math.cos(el) * math.sin(az), r * math.sin(el)])


def observe1(p: NDArray[np.float64], rigs: tuple[StereoRig, ...], seed: int = 0) -> bool:
    """Whether a single point is visible."""
    _, vis = stereo_observe(p.reshape(1, 3), rigs, np.random.default_rng(seed))
    return bool(vis[0])


def baseline_margin(r: float) -> float:
    """Angular shift (rad) of the FOV edge caused by the outer camera sitting baseline/2 off-axis."""
    return math.atan2(BASELINE / 2.0, r) + math.radians(0.5)


# --------------------------------------------------------------------------- exactness


@settings(max_examples=60, deadline=None)
@given(
    rig_index=st.integers(0, 3),
    r=st.floats(0.5, 9.5),
    az=st.floats(-0.8, 0.8),  # fraction of the half-FOV
    el=st.floats(-0.8, 0.8),
)
def test_zero_noise_roundtrip_exact(rig_index: int, r: float, az: float, el: float) -> None:
    rigs = eight_eye_rigs(**EXACT)
    yaw = rigs[rig_index].yaw_offset
    p = spherical(r, yaw + az * HFOV8, el * VFOV2)
    meas, vis = stereo_observe(p.reshape(1, 3), rigs, np.random.default_rng(0))
    assert vis[0]
    np.testing.assert_allclose(meas[0], p, rtol=0.0, atol=1e-9)


def test_zero_noise_batch_roundtrip() -> None:
    rng = np.random.default_rng(5)
    pts = rng.uniform(-9.0, 9.0, size=(500, 3))
    pts[:, 2] *= 0.1
    meas, vis = stereo_observe(pts, eight_eye_rigs(**EXACT), rng)
    assert meas.shape == (500, 3) and vis.shape == (500,) and vis.dtype == np.bool_
    assert vis.mean() > 0.5
    np.testing.assert_allclose(meas[vis], pts[vis], rtol=0.0, atol=1e-9)
    assert np.isnan(meas[~vis]).all()


def test_ideal_observe() -> None:
    pts = np.array([[1.0, 2.0, 3.0], [-50.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    meas, vis = ideal_observe(pts)
    assert meas is not pts and np.array_equal(meas, pts) and meas.dtype == np.float64
    assert vis.dtype == np.bool_ and vis.all() and vis.shape == (3,)
    with pytest.raises(ValueError, match="rel_body"):
        ideal_observe(np.zeros((3, 2)))


# --------------------------------------------------------------------------- visibility


@pytest.mark.parametrize(
    ("point", "why"),
    [
        (spherical(2.0, math.pi), "behind"),
        (spherical(2.0, HFOV2 + 0.05), "left of the FOV"),
        (spherical(2.0, -HFOV2 - 0.05), "right of the FOV"),
        (spherical(2.0, 0.0, VFOV2 + 0.02), "above the FOV"),
        (spherical(2.0, 0.0, -VFOV2 - 0.02), "below the FOV"),
        (spherical(10.5, 0.0), "beyond max_range"),
        (spherical(0.04, 0.0), "inside min_range"),
        (np.array([0.0, 0.0, 0.0]), "at the origin"),
        (np.array([np.nan, 0.0, 0.0]), "non-finite"),
        (np.array([np.inf, 0.0, 0.0]), "infinite"),
    ],
)
def test_invisible(point: NDArray[np.float64], why: str) -> None:
    rigs = two_eye_rigs(**EXACT)
    pts = np.stack([point, spherical(3.0, 0.1)])  # a visible companion must be unaffected
    meas, vis = stereo_observe(pts, rigs, np.random.default_rng(0))
    assert not vis[0], why
    assert np.isnan(meas[0]).all()
    assert vis[1]
    np.testing.assert_allclose(meas[1], pts[1], atol=1e-9)


def test_range_limits_inclusive_and_exclusive() -> None:
    rigs = two_eye_rigs(**EXACT, max_range=5.0)
    assert observe1(spherical(4.99, 0.0), rigs)
    assert not observe1(spherical(5.01, 0.0), rigs)


@settings(max_examples=150, deadline=None)
@given(r=st.floats(1.0, 9.5), az=st.floats(-math.pi, math.pi), el=st.floats(-0.8, 0.8))
def test_two_eye_sees_only_ahead(r: float, az: float, el: float) -> None:
    rigs = two_eye_rigs(**EXACT)
    p = spherical(r, az, el)
    # horizontally the image coordinate only depends on the azimuth (x/z = -tan az), but the outer
    # camera of the pair narrows the stereo overlap by ~atan(baseline/2 / r); vertically
    # y/z = -tan(el)/cos(az), identical in both cameras
    inside_h = abs(az) < HFOV2 - baseline_margin(r)
    inside_v = math.cos(az) > 0 and math.tan(abs(el)) / math.cos(az) < math.tan(VFOV2 - math.radians(0.5))
    if inside_h and inside_v:
        assert observe1(p, rigs)
    if abs(az) > HFOV2 + math.radians(0.5) or abs(el) > VFOV2 + math.radians(0.5):
        assert not observe1(p, rigs)


@pytest.mark.parametrize("r", [0.5, 1.0, 3.0, 9.9])
def test_eight_eye_sees_all_around(r: float) -> None:
    rigs = eight_eye_rigs(**EXACT)
    az = np.radians(np.arange(0.0, 360.0, 0.25))
    for el in (0.0, VFOV2 * 0.5, -VFOV2 * 0.5):
        pts = np.stack([spherical(r, a, el) for a in az])
        meas, vis = stereo_observe(pts, rigs, np.random.default_rng(0))
        assert vis.all(), f"blind at r={r} el={el}: az={np.degrees(az[~vis])}"
        np.testing.assert_allclose(meas, pts, atol=1e-9)


def test_fov_edges_two_eye() -> None:
    """Sweep across the horizontal and vertical FOV edges (± a small margin)."""
    rigs = two_eye_rigs(**EXACT)
    r = 4.0
    m = baseline_margin(r)
    for sign in (1.0, -1.0):
        assert observe1(spherical(r, sign * (HFOV2 - m)), rigs)
        assert not observe1(spherical(r, sign * (HFOV2 + math.radians(0.5))), rigs)
        # vertical edge: both cameras share v, so there is no baseline shift
        assert observe1(spherical(r, 0.0, sign * (VFOV2 - math.radians(0.5))), rigs)
        assert not observe1(spherical(r, 0.0, sign * (VFOV2 + math.radians(0.5))), rigs)


def test_eight_eye_vertical_limit() -> None:
    rigs = eight_eye_rigs(**EXACT)
    for az in np.radians([0.0, 45.0, 90.0, 180.0, 270.0]):
        assert not observe1(spherical(3.0, float(az), VFOV2 + math.radians(1.0)), rigs)
    assert not observe1(np.array([0.0, 0.0, 3.0]), rigs)  # straight up


# --------------------------------------------------------------------------- yaw offsets and rig choice


def test_yaw_offset_left_rig_sees_left_point() -> None:
    front, left, back, right = eight_eye_rigs(**EXACT)
    assert left.yaw_offset == pytest.approx(math.pi / 2)
    p_left = np.array([0.0, 3.0, 0.2])
    assert observe1(p_left, (left,))
    assert not observe1(p_left, (front,))
    assert not observe1(p_left, (right,))
    assert not observe1(p_left, (back,))
    meas, _ = stereo_observe(p_left.reshape(1, 3), (left,), np.random.default_rng(0))
    np.testing.assert_allclose(meas[0], p_left, atol=1e-9)
    p_right = np.array([0.5, -3.0, -0.1])
    assert observe1(p_right, (right,)) and not observe1(p_right, (left,))
    p_back = np.array([-3.0, 0.4, 0.0])
    assert observe1(p_back, (back,)) and not observe1(p_back, (front,))


def test_two_eye_yaw_override() -> None:
    rigs = two_eye_rigs(yaw_offset=math.pi / 2, **EXACT)
    assert observe1(np.array([0.0, 3.0, 0.0]), rigs)
    assert not observe1(np.array([3.0, 0.0, 0.0]), rigs)


def test_eight_eye_yaw_override_rotates_the_set() -> None:
    rigs = eight_eye_rigs(yaw_offset=0.1)
    assert [r.yaw_offset for r in rigs] == pytest.approx([0.1 + k * math.pi / 2 for k in range(4)])


def test_noise_direction_follows_the_rig_axis() -> None:
    """Depth noise of a side rig shows up along body y, not x."""
    (left,) = two_eye_rigs(yaw_offset=math.pi / 2, quantization=0.0)
    pts = np.tile([0.0, 3.0, 0.0], (4000, 1))
    meas, vis = stereo_observe(pts, (left,), np.random.default_rng(2))
    assert vis.all()
    std = meas.std(axis=0)
    assert std[1] > 5.0 * std[0] and std[1] > 5.0 * std[2]


def test_overlapping_rigs_report_from_the_closest_axis() -> None:
    """A point in the overlap of two rigs is reported by the rig whose axis is closer."""
    front, left, _, _ = eight_eye_rigs(**EXACT)
    noisy_front = replace(front, pixel_noise=3.0)
    noisy_left = replace(left, pixel_noise=3.0)
    p = spherical(5.0, math.radians(48.0))  # 48 deg off the front axis, 42 deg off the left axis
    assert observe1(p, (front,)) and observe1(p, (left,))
    for rigs, exact in (((noisy_front, left), True), ((front, noisy_left), False)):
        meas, vis = stereo_observe(p.reshape(1, 3), rigs, np.random.default_rng(3))
        assert vis[0]
        err = float(np.abs(meas[0] - p).max())
        assert (err < 1e-9) == exact, (rigs, err)


# --------------------------------------------------------------------------- noise model


def empirical_depth_std(r: float, rig: StereoRig, n: int = 20000, seed: int = 1) -> float:
    pts = np.tile([r, 0.0, 0.0], (n, 1))
    meas, vis = stereo_observe(pts, (rig,), np.random.default_rng(seed))
    assert vis.all()
    return float(meas[:, 0].std())


def test_depth_std_matches_empirical_and_grows_with_range_squared() -> None:
    (rig,) = two_eye_rigs(quantization=0.0)
    s2, s4 = empirical_depth_std(2.0, rig), empirical_depth_std(4.0, rig)
    assert s2 == pytest.approx(depth_std(2.0, rig), rel=0.2)
    assert s4 == pytest.approx(depth_std(4.0, rig), rel=0.2)
    assert s4 / s2 == pytest.approx(4.0, rel=0.2)
    assert depth_std(4.0, rig) / depth_std(2.0, rig) == pytest.approx(4.0)
    # sigma_z = z^2 sqrt(2) sigma_px / (fx b) with fx = 320 px, b = 0.1 m
    assert depth_std(2.0, rig) == pytest.approx(4.0 * math.sqrt(2.0) * 0.5 / (320.0 * 0.1))


def test_depth_std_with_quantization() -> None:
    (rig,) = two_eye_rigs()  # 0.5 px noise, 1 px quantization
    assert depth_std(3.0, rig, include_quantization=True) > depth_std(3.0, rig)
    assert empirical_depth_std(3.0, rig) == pytest.approx(depth_std(3.0, rig, include_quantization=True), rel=0.2)


@pytest.mark.parametrize("name", ["pixel_noise", "quantization"])
def test_a_pixel_figure_beyond_any_image_is_refused(name: str) -> None:
    """Both are squared in depth_std: 1e300 px overflowed there (the fuzz test's find) instead of a clear error."""
    with pytest.raises(ValueError, match=f"^{name}: must be at most 100000 px"):
        two_eye_rigs(**{name: 1e300})
    (rig,) = two_eye_rigs(**{name: 100_000.0})  # the bound itself is a valid (if useless) rig
    assert math.isfinite(depth_std(1.0, rig, include_quantization=True))


def test_quantization_rounds_pixels() -> None:
    """With quantization and no noise the error is that of rounding, bounded and non-zero."""
    (rig,) = two_eye_rigs(pixel_noise=0.0, quantization=1.0)
    p = np.array([[3.0, 0.123, 0.0456]])
    meas, vis = stereo_observe(p, (rig,), np.random.default_rng(0))
    assert vis[0]
    err = np.abs(meas[0] - p[0])
    assert err.max() > 1e-6
    assert err[0] < 3.0 * depth_std(3.0, rig, include_quantization=True)


# --------------------------------------------------------------------------- determinism and RNG use


def test_same_seed_same_output() -> None:
    rng = np.random.default_rng(11)
    pts = rng.uniform(-8.0, 8.0, size=(40, 3))
    rigs = eight_eye_rigs()
    a = stereo_observe(pts, rigs, np.random.default_rng(42))
    b = stereo_observe(pts, list(rigs), np.random.default_rng(42))
    assert a[0].tobytes() == b[0].tobytes()
    assert np.array_equal(a[1], b[1])
    c = stereo_observe(pts, rigs, np.random.default_rng(43))
    assert not np.array_equal(a[0], c[0], equal_nan=True)


@settings(max_examples=40, deadline=None)
@given(
    n_rigs=st.sampled_from([0, 1, 4]),
    pts=st.lists(st.tuples(*[st.floats(-20.0, 20.0)] * 3), min_size=0, max_size=12),
    seed=st.integers(0, 2**32 - 1),
)
def test_rng_consumption_depends_only_on_shape(n_rigs: int, pts: list[tuple[float, float, float]], seed: int) -> None:
    rigs = {0: (), 1: two_eye_rigs(), 4: eight_eye_rigs()}[n_rigs]
    arr = np.array(pts, dtype=np.float64).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    stereo_observe(arr, rigs, rng)
    ref = np.random.default_rng(seed)
    ref.normal(size=(n_rigs, arr.shape[0], 4))
    assert rng.bit_generator.state == ref.bit_generator.state


def test_rng_consumption_independent_of_visibility() -> None:
    rigs = eight_eye_rigs()
    visible_pts = np.tile([2.0, 0.0, 0.0], (5, 1))
    invisible_pts = np.tile([0.0, 0.0, 50.0], (5, 1))
    after = []
    for pts, expect in ((visible_pts, True), (invisible_pts, False)):
        rng = np.random.default_rng(7)
        _, vis = stereo_observe(pts, rigs, rng)
        assert vis.all() == expect and vis.any() == expect
        after.append(rng.normal(size=8))
    assert np.array_equal(after[0], after[1])


def test_noise_of_a_point_does_not_depend_on_the_others() -> None:
    """A visible point's measurement only depends on its own noise slot, not on other points' fate."""
    rigs = eight_eye_rigs()
    a = np.array([[2.0, 0.5, 0.1], [0.0, 0.0, 50.0]])
    b = np.array([[2.0, 0.5, 0.1], [0.0, 3.0, 0.0]])
    ma, va = stereo_observe(a, rigs, np.random.default_rng(9))
    mb, vb = stereo_observe(b, rigs, np.random.default_rng(9))
    assert va[0] and vb[0] and not va[1] and vb[1]
    assert ma[0].tobytes() == mb[0].tobytes()


def test_empty_inputs() -> None:
    meas, vis = stereo_observe(np.zeros((0, 3)), eight_eye_rigs(), np.random.default_rng(0))
    assert meas.shape == (0, 3) and vis.shape == (0,)
    meas, vis = stereo_observe(np.ones((2, 3)), (), np.random.default_rng(0))
    assert np.isnan(meas).all() and not vis.any()
    with pytest.raises(ValueError, match="rel_body"):
        stereo_observe(np.zeros(3), eight_eye_rigs(), np.random.default_rng(0))


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("hfov", 0.0),
        ("hfov", -0.1),
        ("hfov", math.pi),
        ("vfov", 0.0),
        ("vfov", 4.0),
        ("baseline", 0.0),
        ("baseline", -0.1),
        ("width", 0),
        ("width", -640),
        ("width", 640.5),
        ("height", 0),
        ("pixel_noise", -0.1),
        ("quantization", -1.0),
        ("min_range", -0.1),
        ("max_range", 0.05),
        ("max_range", 0.01),
        ("yaw_offset", math.nan),
        ("max_range", math.inf),
        ("baseline", "0.1"),
    ],
)
def test_validate_rejects_bad_rigs(field: str, value: object) -> None:
    (good,) = two_eye_rigs()
    good.validate()
    bad = replace(good, **{field: value})
    with pytest.raises(ValueError, match=rf"^{field}: "):
        bad.validate()
    with pytest.raises(ValueError, match=rf"^{field}: "):
        stereo_observe(np.ones((1, 3)), (bad,), np.random.default_rng(0))


def test_helpers_validate_overrides() -> None:
    with pytest.raises(ValueError, match=r"^baseline: "):
        eight_eye_rigs(baseline=-1.0)
    with pytest.raises(ValueError, match=r"^hfov: "):
        two_eye_rigs(hfov=3.5)
    with pytest.raises(TypeError):
        two_eye_rigs(focal_length=300.0)


def test_default_rigs() -> None:
    (two,) = two_eye_rigs()
    assert (two.width, two.height, two.baseline, two.pixel_noise, two.max_range) == (640, 480, 0.1, 0.5, 10.0)
    assert two.fx == pytest.approx(320.0) and two.fy == pytest.approx(320.0)
    eight = eight_eye_rigs()
    assert len(eight) == 4
    assert eight[0].hfov == pytest.approx(math.radians(100.0))
    assert all(r.vfov == two.vfov for r in eight)


def test_optical_frame_is_opencv_convention() -> None:
    """Body -> optical rotation is proper; body left maps to optical -x, body up to optical -y."""
    from amphi_sim.sensing.stereo import _geometry

    for rig in eight_eye_rigs():
        R = _geometry(rig).R
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[2], rig.axis, atol=1e-15)
        np.testing.assert_allclose(R @ [0.0, 0.0, 1.0], [0.0, -1.0, 0.0], atol=1e-15)
    R = _geometry(two_eye_rigs()[0]).R
    np.testing.assert_allclose(R @ [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-15)
