"""The safety filter (amphi_formation.safety): the per-robot projection, the tracks of robots out of view, and the
filter in runs: event-aware, the barrier kept between robots and from obstacles, memory for 2-eye robots."""

from __future__ import annotations

from itertools import pairwise
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from amphi_formation.safety import SafetyFilter, SafetyParams, parse_safety
from amphi_formation.safety.projection import _half_space, _solve, project
from amphi_formation.safety.tracks import NeighbourTracks
from amphi_formation.scenario import ScenarioError, load_scenario
from amphi_sim.engine import run_batch
from conftest import CONFIG

# ---- the projection ---------------------------------------------------------------------------------

vec = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).map(np.array)


def unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-9)


@given(u=vec, a=vec, b=st.floats(-0.5, 0.5))
def test_one_row_closed_form_is_the_qp(u: np.ndarray, a: np.ndarray, b: float) -> None:
    a = unit(a)
    if np.linalg.norm(a) < 0.5 or a @ u <= b:
        return
    closed = _half_space(u, a, b, None)
    np.testing.assert_allclose(closed, _solve(u, a[None], np.array([b])), atol=1e-12)
    assert a @ closed == pytest.approx(b, abs=1e-12)


@given(u=vec, rows=st.lists(st.tuples(vec, st.floats(0.0, 0.4)), min_size=1, max_size=5))
def test_projection_is_optimal_and_keeps_the_speed_limit(u: np.ndarray, rows: list[tuple[Any, float]]) -> None:
    """Every b ≥ 0: the answer is feasible, inside the ball, and no sampled feasible point is closer to u_n."""
    u_max = 0.6
    u = u * min(1.0, u_max / max(float(np.linalg.norm(u)), 1e-12))  # the nominal comes saturated
    A = np.array([unit(a) for a, _ in rows])
    b = np.array([b for _, b in rows])
    if (A @ u <= b).all() or (np.linalg.norm(A, axis=1) < 0.5).any():
        return
    x = project(u, A, b, u_max)
    assert (A @ x <= b + 1e-9).all() and np.linalg.norm(x) <= u_max + 1e-12
    cand = np.random.default_rng(0).uniform(-u_max, u_max, size=(4000, 3))
    ok = ((cand @ A.T) <= b).all(axis=1) & (np.linalg.norm(cand, axis=1) <= u_max)
    assert (np.linalg.norm(cand[ok] - u, axis=1) >= np.linalg.norm(x - u) - 1e-9).all()


def test_negative_rows_stay_in_the_ball_and_contradictions_are_relaxed() -> None:
    # one row that must push back harder than u_max allows: the least violation, at full speed
    x = _half_space(np.array([0.5, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), -0.8, 0.6)
    np.testing.assert_allclose(x, [-0.6, 0.0, 0.0])
    # a row with b < 0 and a second one: the tangent cuts bring the answer back into the ball
    A = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    x = project(np.array([0.0, 0.6, 0.0]), A, np.array([-0.35, -0.35]), 0.6)
    assert np.linalg.norm(x) <= 0.6 + 1e-3 and (A @ x <= -0.35 + 1e-9).all()
    # u_x ≥ 0.3 and u_x ≤ -0.3 cannot both hold: the priced slack splits the difference
    x = project(np.array([0.2, 0.1, 0.0]), np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), np.array([-0.3, -0.3]),
                0.6)
    assert abs(x[0]) < 1e-3 and x[1] == pytest.approx(0.1, abs=1e-3)


# ---- tracks -----------------------------------------------------------------------------------------


def test_a_robot_out_of_view_is_predicted_forward_then_forgotten() -> None:
    dt, v = 0.05, np.array([0.3, -0.1, 0.0])
    tracks = NeighbourTracks(1, 2, dt, tau=0.25, memory=1.0, reacquire=0.5)
    seen = np.array([[False, True]])
    for k in range(80):  # seen for 4 s at constant velocity: the estimate converges
        z = np.zeros((1, 2, 3))
        z[0, 1] = [1.0, 2.0, 0.0] + k * dt * v
        tracks.update(k, z, seen)
    np.testing.assert_allclose(tracks.v[0, 1], v, atol=1e-4)
    for k in range(80, 100):  # 1 s out of view: predicted at that velocity
        tracks.update(k, np.full((1, 2, 3), np.nan), np.zeros((1, 2), dtype=bool))
        assert tracks.live[0, 1]
        np.testing.assert_allclose(tracks.predicted(k)[0, 1], [1.0, 2.0, 0.0] + k * dt * v, atol=1e-3)
    tracks.update(101, np.full((1, 2, 3), np.nan), np.zeros((1, 2), dtype=bool))
    assert not tracks.live[0, 1] and not tracks.live[0, 0]  # forgotten after ``memory``; never seen: no track


def _turned_out_of_view(reacquire: float) -> tuple[list[float], bool]:
    """Seen 4 s at v1, 2 s out of view while it moves at v2, then seen 0.5 s: the errors |v̂ - v2| of the 10
    samples from the sighting on, and whether at the sighting the position is the measurement and v̂ is v1."""
    dt, v1, v2 = 0.05, np.array([0.5, 0.0, 0.0]), np.array([0.1, -0.4, 0.0])
    tracks = NeighbourTracks(1, 2, dt, tau=0.25, memory=4.0, reacquire=reacquire)
    seen, unseen = np.array([[False, True]]), np.zeros((1, 2), dtype=bool)
    pos, z = np.zeros(3), np.zeros((1, 2, 3))
    for k in range(80):
        z[0, 1] = pos
        tracks.update(k, z, seen)
        pos = pos + dt * v1
    np.testing.assert_allclose(tracks.v[0, 1], v1, atol=1e-4)
    v_before = tracks.v[0, 1].copy()
    for k in range(80, 120):
        tracks.update(k, np.full((1, 2, 3), np.nan), unseen)
        pos = pos + dt * v2
    errors: list[float] = []
    for k in range(120, 130):
        z[0, 1] = pos
        tracks.update(k, z, seen)
        if k == 120:
            anchored = bool(np.array_equal(tracks.q[0, 1], pos) and np.array_equal(tracks.v[0, 1], v_before))
        errors.append(float(np.linalg.norm(tracks.v[0, 1] - v2)))
        pos = pos + dt * v2
    return errors, anchored


def test_a_robot_seen_again_after_a_gap_is_re_anchored_and_its_velocity_estimate_settles() -> None:
    """Safety study selection seed 176: an α-β step over a 3.6 s gap moved the position by α of a residual that was
    the prediction's error, and the rest drove v̂ 0.4 m/s off; the observer then predicted its neighbour 0.5 m from
    where it drove into it. Re-anchored, the error of v̂ only shrinks after the sighting."""
    errors, anchored = _turned_out_of_view(reacquire=0.5)
    assert anchored and all(b <= a + 1e-12 for a, b in pairwise(errors)) and errors[-1] < 0.25
    old, anchored = _turned_out_of_view(reacquire=4.0)  # never re-anchored (reacquire = memory): the old update
    assert not anchored and max(old) > 0.7 > errors[0]


# ---- the filter -------------------------------------------------------------------------------------


def test_nothing_near_gives_the_nominal_back_bit_for_bit() -> None:
    flt = SafetyFilter(SafetyParams(filter="cbf"), 2, np.array([[0.0, 0.0, 0.0]]), 0.15, 0.05, 0.6)
    rel = np.array([[[np.nan] * 3, [5.0, 0.0, 0.0]]])
    flt.observe(0, rel, np.array([[False, True]]))
    u = np.array([[0.7, 0.1, 0.0]])  # above u_max: the caller saturates
    out, changed = flt.apply(u)
    assert out.tobytes() == u.tobytes() and not changed.any() and flt.interventions.tolist() == [0]
    flt.commanded(u)
    flt.observe(1, np.array([[[np.nan] * 3, [0.4, 0.0, 0.0]]]), np.array([[False, True]]))  # now 0.4 m ahead
    out, changed = flt.apply(u)
    assert changed.tolist() == [True] and out[0, 0] < 0.0 + 2.0 * (0.4 - 0.35) + 1e-12  # n·u ≥ -γh
    assert flt.interventions.tolist() == [1]


def test_the_filter_changes_nothing_before_its_first_intervention() -> None:
    plain = run_batch(load_scenario(CONFIG / "crossing.yaml", {"duration": 6.0}))
    safe = run_batch(load_scenario(CONFIG / "crossing.yaml", {"duration": 6.0, "safety.filter": "cbf"}))
    assert safe.filtered is not None and plain.filtered is None
    first = int(np.flatnonzero(safe.filtered.any(axis=1))[0])
    assert first > 10
    assert safe.commands[:first].tobytes() == plain.commands[:first].tobytes()
    assert not np.array_equal(safe.commands[first], plain.commands[first])


def two_robots_head_on(**safety: Any) -> dict[str, Any]:
    """Robots 1 and 2 swap places along x, 2 cm apart laterally, each tied only to a static anchor (robot 3)."""
    links = [{"parent": 3, "child": c, "beta": float(np.hypot(x, y)), "alpha": float(np.arctan2(abs(x), -y)),
              "side": float(np.sign(x))} for c, (x, y) in ((1, (1.5, -3.0)), (2, (-1.5, -2.98)))]
    return {"duration": 12.0, "dt": 0.05, "omega": 0.9, "u_max": 0.6,
            "trigger": {"policy": "exponential", "sigma": 0.5, "gamma": 0.15},
            "apf": {"variant": "off", "r": 0.15}, "safety": {"filter": "cbf", **safety},
            "robots": [{"id": 1, "position": [-1.5, 0.0, 0.0]}, {"id": 2, "position": [1.5, 0.02, 0.0]},
                       {"id": 3, "position": [0.0, 3.0, 0.0], "controlled": False}],
            "edges": [{"head": 1, "tail": 3}, {"head": 2, "tail": 3}],
            "formation": {"main_joint": 3, "links": links}}


def test_head_on_robots_keep_the_barrier() -> None:
    from amphi_formation.scenario import from_dict

    res = run_batch(from_dict(two_robots_head_on()))
    assert res.summary.min_distance_m >= 0.35 - 1e-3  # 2r + margin, up to the lag of the velocity estimates
    without = run_batch(from_dict({**two_robots_head_on(), "safety": {"filter": "none"}}))
    assert without.summary.min_distance_m < 0.1  # the APF is off: they would meet


def test_obstacles_are_kept_at_r_plus_margin_and_apf_ignores_them() -> None:
    from amphi_formation.scenario import from_dict

    doc = two_robots_head_on()  # robot 1 drives from (-1.5, 0) to (1.5, 0) past a buoy and along a wall
    doc["robots"][1]["position"] = [1.5, 1.0, 0.0]
    doc["formation"]["links"][1] = {"parent": 3, "child": 2, "beta": 2.0, "alpha": 0.0}
    doc["obstacles"] = [{"kind": "circle", "center": [0.0, -0.04, 0.0], "radius": 0.3},
                        {"kind": "wall", "from": [-2.0, -0.5, 0.0], "to": [2.0, -0.5, 0.0], "thickness": 0.1}]
    safe = run_batch(from_dict(doc)).summary.obstacle_clearance
    assert safe is not None and safe.clearance_m >= 0.05 - 1e-9  # exact dead reckoning: the discrete barrier holds
    plain = run_batch(from_dict({**doc, "safety": {"filter": "none"}})).summary.obstacle_clearance
    assert plain is not None and plain.clearance_m < -0.4 and plain.obstacle == 0


def test_a_2_eye_robot_remembers_a_robot_that_left_its_view() -> None:
    """In the 2-eye crossing robot 3 sees robot 2 only part of the way: without memory they touch."""
    def pair_min(memory: float) -> float:
        res = run_batch(load_scenario(CONFIG / "crossing_eye2.yaml", {"duration": 8.0, "safety.filter": "cbf",
                                                                      "safety.memory": memory}))
        i, j = res.scenario.index(2), res.scenario.index(3)
        return float(np.linalg.norm(res.positions[:, i] - res.positions[:, j], axis=1).min())
    assert pair_min(0.0) < 0.3 < 0.35 < pair_min(2.0)


@pytest.mark.parametrize(("sets", "field", "words"), [
    ({"filter": "qp"}, "safety.filter", "one of none, cbf"),
    ({"gamma": 30.0}, "safety.gamma", "at most 1/dt = 20"),
    ({"range": 0.3}, "safety.range", "exceed 2r + margin"),
    ({"tau": 0.01}, "safety.tau", ">= 0.05"),
    ({"memory": -1}, "safety.memory", ">= 0"),
    ({"reacquire": 0.0}, "safety.reacquire", ">= 0.05"),
    ({"radius": 1}, "safety.radius", "unknown key"),
])
def test_bad_safety_keys_name_the_field(sets: dict[str, Any], field: str, words: str) -> None:
    with pytest.raises(ScenarioError) as exc:
        parse_safety({"safety": sets}, 0.05, 0.15)
    assert exc.value.field == field and words in exc.value.reason
    assert parse_safety({}, 0.05, 0.15) == SafetyParams() and not SafetyParams().enabled
    assert parse_safety({"safety": {"filter": False}}, 0.05, 0.15).filter == "none"  # a bare YAML `no`


def test_a_robot_that_starts_late_drops_its_obstacle_rows() -> None:
    """A restarted robot node (first sample > 0) is no longer at its scenario start: no dead reckoning, no map."""
    from amphi_formation.obstacles import parse_obstacles

    buoy = parse_obstacles({"obstacles": [{"kind": "circle", "center": [0.5, 0.0, 0.0], "radius": 0.2}]})
    rel, valid = np.full((1, 1, 3), np.nan), np.zeros((1, 1), dtype=bool)
    on_time = SafetyFilter(SafetyParams(filter="cbf"), 1, np.zeros((1, 3)), 0.15, 0.05, 0.6, buoy)
    on_time.observe(0, rel, valid)
    assert on_time.position_known and on_time.rows[0, 1]
    late = SafetyFilter(SafetyParams(filter="cbf"), 1, np.zeros((1, 3)), 0.15, 0.05, 0.6, buoy)
    late.observe(7, rel, valid)
    assert not late.position_known and not late.rows[0, 1]
    assert not late.apply(np.array([[0.6, 0.0, 0.0]]))[1].any()


def test_with_a_deadband_the_filter_dead_reckons_the_command_in_force() -> None:
    """docs/design.md §21.1: the filter's own position is the integral of what the robot drives, which with a deadband
    is the held command, not the one just computed."""
    from amphi_formation.assembly import make_controller
    from amphi_formation.frames import measurements_to_world
    from amphi_sim.sensing import make_sensing

    sc = load_scenario(CONFIG / "crossing.yaml", {"safety.filter": "cbf", "actuation.deadband": 0.05})
    ctrl = make_controller(sc, sc.controlled)
    sensing = make_sensing(sc)
    p, yaw = sc.initial_positions(), sc.yaws()[sc.controlled]
    held, prev = 0, None
    for k in range(200):
        rel, valid = sensing.measure(p, yaw)
        out = ctrl.step(k, measurements_to_world(rel, yaw), valid, yaw)
        assert ctrl.safety is not None and ctrl.safety.last_command.tobytes() == out.u.tobytes(), k
        p = p.copy()
        p[sc.controlled] += sc.dt * out.u
        held += out.u is prev
        prev = out.u
    assert held > 0  # the deadband did hold commands
