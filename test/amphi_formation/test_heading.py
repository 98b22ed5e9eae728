"""The turn law (amphi_formation.heading, docs/design.md §16): hold while the required robots are inside the view,
turn at the rate limit to centre them, land on the centring heading, search when nothing is remembered; robots that
see all around never turn; yaw and quaternion conversions; the ``heading`` and ``lost_edges`` keys are validated."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from amphi_cli.main import main
from amphi_formation.frames import advance_yaw, quaternion_to_yaw, wrap_angle, yaw_to_quaternion
from amphi_formation.heading import DEADBAND, HeadingSpec, TurnLaw, enclosing_arc
from amphi_formation.scenario import ScenarioError, load_scenario
from amphi_formation.sensing.rigs import eight_eye_rigs, sees_all_around, two_eye_rigs
from amphi_sim.engine import run_batch
from conftest import CONFIG

DT = 0.05
SPEC = HeadingSpec(control=True, max_rate=0.5, margin=math.radians(10.0), search_after=1.0)


def law(rigs: tuple = two_eye_rigs()) -> TurnLaw:
    """One robot (slot 0) that must measure robot 1 (of n = 2)."""
    return TurnLaw(SPEC, DT, [np.array([1])], [rigs])


def see(bearing: float | None, r: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    rel = np.full((1, 2, 3), np.nan)
    valid = np.zeros((1, 2), dtype=bool)
    if bearing is not None:
        rel[0, 1] = [r * math.cos(bearing), r * math.sin(bearing), 0.0]
        valid[0, 1] = True
    return rel, valid


STILL = np.zeros((1, 3))


def test_enclosing_arc_and_all_around() -> None:
    assert enclosing_arc([0.3]) == pytest.approx(0.3)
    assert enclosing_arc([math.pi - 0.1, -math.pi + 0.1]) == pytest.approx(-math.pi)  # across ±π
    assert enclosing_arc([0.0, 1.0, 0.5]) == pytest.approx(0.5)
    assert enclosing_arc([-1.0, 1.0, 3.0]) == pytest.approx(1.0)  # the largest gap (3 -> -1 across ±π) is left out
    assert sees_all_around(eight_eye_rigs()) and not sees_all_around(two_eye_rigs()) and not sees_all_around(())
    assert not sees_all_around(eight_eye_rigs(hfov=math.radians(80.0)))


def test_hold_inside_the_view_turn_at_the_limit_then_land() -> None:
    t = law()
    yaw = np.zeros(1)
    assert t.step(0, *see(0.3), yaw, STILL)[0] == 0.0  # 17° off axis: inside 45° - 10°, hold
    bearing = 1.2  # 69°: outside the view
    rates = []
    for k in range(1, 60):
        r = t.step(k, *see(bearing), yaw, STILL)[0]  # the world bearing stays, the robot turns
        rates.append(r)
        yaw = advance_yaw(yaw, np.array([r]), DT)
    turning = [r for r in rates if r != 0.0]
    assert turning[:-1] == [0.5] * (len(turning) - 1)  # at the rate limit, then the landing step
    assert 0.0 < turning[-1] <= 0.5
    assert wrap_angle(float(yaw[0]) - bearing) == pytest.approx(0.0, abs=1e-12)  # centred exactly
    assert rates[-1] == 0.0 and not t.searching()[0]


def test_search_until_seen_and_remember_with_own_motion() -> None:
    t = law()
    yaw = np.zeros(1)
    assert t.step(0, *see(None), yaw, STILL)[0] == 0.5 and t.searching() == [True]
    t.step(1, *see(-2.0), yaw, STILL)  # seen far to the right: turns negative
    assert t.rate[0] == -0.5 and t.searching() == [False]
    # unseen for up to search_after: the estimate is moved by the robot's own motion, then forgotten
    u = np.array([[0.0, 1.0, 0.0]])  # the robot moves +y at 1 m/s
    est0 = t.robots[0].estimate.copy()  # type: ignore[union-attr]
    t.step(2, *see(None), yaw, u)
    np.testing.assert_allclose(t.robots[0].estimate, est0 - DT * u)  # type: ignore[union-attr]
    for k in range(3, 3 + round(SPEC.search_after / DT)):
        t.step(k, *see(None), yaw, STILL)
    assert t.searching() == [True] and t.rate[0] == -0.5  # searches on in the direction it last turned


def test_a_spread_wider_than_the_view_holds_once_centred() -> None:
    t = TurnLaw(SPEC, DT, [np.array([1, 2])], [two_eye_rigs()])
    rel = np.full((1, 3, 3), np.nan)
    rel[0, 1], rel[0, 2] = [1.0, 2.0, 0.0], [1.0, -2.0, 0.0]  # ±63°: no heading shows both inside the margin
    valid = np.array([[False, True, True]])
    assert abs(t.step(0, rel, valid, np.zeros(1), STILL)[0]) <= DEADBAND / DT  # already centred: at most a nudge
    assert t.step(1, rel, valid, np.zeros(1), STILL)[0] == 0.0


def test_look_ahead_keeps_the_direction_of_travel_in_view() -> None:
    ahead = TurnLaw(dataclasses.replace(SPEC, look_ahead=True), DT, [np.array([1])], [two_eye_rigs()])
    plain = law()
    u = 0.3 * np.array([[math.cos(-1.0), math.sin(-1.0), 0.0]])  # driving at -57°, the required robot at +30°
    assert plain.step(0, *see(math.radians(30.0)), np.zeros(1), u)[0] == 0.0  # it is in view: hold
    assert ahead.step(0, *see(math.radians(30.0)), np.zeros(1), u)[0] == -0.5  # the way ahead is not: turn
    yaw = np.zeros(1)
    for k in range(1, 40):
        yaw = advance_yaw(yaw, ahead.step(k, *see(math.radians(30.0)), yaw, u), DT)
    centre = 0.5 * (math.radians(30.0) - 1.0)
    assert float(yaw[0]) == pytest.approx(centre, abs=1e-12)  # centred between the two, then held
    slow = TurnLaw(dataclasses.replace(SPEC, look_ahead=True), DT, [np.array([1])], [two_eye_rigs()])
    assert slow.step(0, *see(math.radians(30.0)), np.zeros(1), 0.1 * u)[0] == 0.0  # below 0.05 m/s: no direction


def test_2_eye_crossing_with_look_ahead_and_the_filter_keeps_every_pair_apart() -> None:
    """The 2-eye crossing's robots 1 and 2 never see each other while they face their anchor (docs/design.md §18.6);
    looking where they drive as well, the safety filter keeps every pair 2r apart (noise-free stereo)."""
    keys = {"safety": {"filter": "cbf"}, "heading": {"control": True, "look_ahead": True}}
    summary = run_batch(load_scenario(CONFIG / "crossing_eye2.yaml", keys)).summary
    assert summary.min_distance_m > 2 * 0.15, summary.min_distance_m
    assert max(e.final_error_m for e in summary.edges) < 0.01


def test_noisy_2_eye_crossing_with_the_selected_turn_and_memory_keeps_pairs_apart_on_a_report_seed() -> None:
    """Under pixel noise, the study's selected setting (docs/study/safety.md, chosen on seeds 100-399) keeps every pair
    2r apart on report seed 0 (0.368 m) and forms; with the default turn rate, memory and lost edges it does not
    (0.239 m). It is a rate, not a bound (0 of the 300 selection seeds within 2r, worst 0.342 m)."""
    keys = {"safety": {"filter": "cbf"}, "heading": {"control": True, "look_ahead": True}}
    selected = {"heading.max_rate": 2.0, "safety.memory": 4.0, "lost_edges.after": 0.05}
    base = run_batch(load_scenario(CONFIG / "crossing_eye2_noisy.yaml", keys)).summary
    summary = run_batch(load_scenario(CONFIG / "crossing_eye2_noisy.yaml", {**keys, **selected})).summary
    assert base.min_distance_m <= 2 * 0.15 < summary.min_distance_m, (base.min_distance_m, summary.min_distance_m)
    assert max(e.final_error_m for e in summary.edges) < 0.5


def test_a_track_re_anchored_after_a_gap_keeps_selection_seed_176_apart() -> None:
    """The one selection seed of session 7 that still came within 2r (0.250 m, pair 1-2 at 8.25 s): robot 2 saw robot
    1 again after 3.6 s, and the α-β step over that gap drove its velocity estimate 0.4 m/s off; robot 2 then drove
    blind into where robot 1 really was. With the track re-anchored at the sighting (``safety.reacquire``, 0.5 s) the
    pair stays apart; with re-anchoring off (reacquire = memory) it does not."""
    keys = {"safety": {"filter": "cbf"}, "heading": {"control": True, "look_ahead": True}, "seed": 176,
            "heading.max_rate": 2.0, "safety.memory": 4.0, "lost_edges.after": 0.05}
    fixed = run_batch(load_scenario(CONFIG / "crossing_eye2_noisy.yaml", keys)).summary
    old = run_batch(load_scenario(CONFIG / "crossing_eye2_noisy.yaml", {**keys, "safety.reacquire": 4.0})).summary
    assert old.min_distance_m <= 2 * 0.15 < fixed.min_distance_m, (old.min_distance_m, fixed.min_distance_m)


def test_robots_that_see_all_around_hold_their_heading() -> None:
    t = law(eight_eye_rigs())
    assert not t.active
    sc = load_scenario(CONFIG / "stereo_triangle.yaml", {"heading": {"control": True}, "robots[2].yaw": 0.0,
                                                            "duration": 6.0})
    yaws = run_batch(sc).yaws
    assert yaws is not None
    assert (yaws[:, 0] == yaws[0, 0]).all()  # robot 1 is 8-eye
    assert (yaws[:, 2] != yaws[0, 2]).any()  # robot 3 (2-eye, facing away from robot 2) turns


def test_yaw_quaternion_round_trip_and_rolled_imu() -> None:
    yaw = np.linspace(-math.pi + 1e-9, math.pi, 101)
    np.testing.assert_allclose(quaternion_to_yaw(yaw_to_quaternion(yaw)), yaw, atol=1e-12)
    roll = np.array([math.sin(0.2), 0.0, 0.0, math.cos(0.2)])  # 0.4 rad about x, then 0.7 about z
    qz = yaw_to_quaternion(0.7)
    x1, y1, z1, w1 = qz
    x2, y2, z2, w2 = roll
    q = np.array([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                  w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2])
    assert float(quaternion_to_yaw(q)) == pytest.approx(0.7, abs=1e-12)
    assert advance_yaw(np.array([-0.0]), np.array([0.0]), DT).tobytes() == np.array([-0.0]).tobytes()


@pytest.mark.parametrize(("keys", "field"), [
    ({"heading": {"source": "compass"}}, "heading.source"),
    ({"heading": {"max_rate": 0}}, "heading.max_rate"),
    ({"heading": {"imu": {"bias": [0.1]}}}, "heading.imu.bias"),
    ({"heading": {"imu": {"noise": -1}}}, "heading.imu.noise"),
    ({"heading": {"control": "yes"}}, "heading.control"),
    ({"heading": {"look_ahead": 1}}, "heading.look_ahead"),
    ({"heading": {"control": True, "margin": 0.9}}, "heading.margin"),  # half the 90° view is 0.785 rad
    ({"lost_edges": {"after": 0.01}}, "lost_edges.after"),  # below dt
    ({"lost_edges": {"when": 1}}, "lost_edges.when"),
])
def test_heading_and_lost_edge_keys_are_validated(keys: dict[str, object], field: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario(CONFIG / "stereo_triangle.yaml", keys)
    assert err.value.field == field


def test_a_bad_key_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", str(CONFIG / "stereo_triangle.yaml"), "--set", "lost_edges.after=-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "lost_edges.after" in err[0] and "Traceback" not in err[0]
