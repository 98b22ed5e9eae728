"""The perception node's loop without ROS (amphi_perception.loop): frames in, one cloud per control sample out,
held between frames, equal to the batch engine's image sensing; bad inputs rejected by reason, never a crash."""

from __future__ import annotations

import numpy as np
import pytest

from amphi_formation.frames import world_to_body
from amphi_formation.scenario import Scenario, load_scenario
from amphi_msgs_py import topics
from amphi_msgs_py.camera import (
    BAD_ENCODING,
    CAMERA_INFO_MISMATCH,
    CORRUPT_IMAGE,
    IMAGE_BAD_FRAME,
    WRONG_SIZE,
    camera_info_arrays,
    camera_info_msg,
    image_msg,
)
from amphi_msgs_py.convert import sample_time_ns
from amphi_perception.loop import DONE, EARLY_FRAMES, RUNNING, PerceptionLoop
from amphi_perception.perceiver import scenario_calibrations
from amphi_sim.sensing.images import ImageSensing
from conftest import CONFIG

ROBOT = 2  # one forward rig; sees robot 1 from the start


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return load_scenario(CONFIG / "images_triangle.yaml", {"duration": 0.25})  # 10 samples, frames at 0, 2, 4, ...


def feed(loop: PerceptionLoop, sc: Scenario, frames: dict[int, list], k: int) -> list:
    """What the sim sends at sample k: /clock, then (at a frame) the robot's images; the clouds that come back."""
    out = loop.clock(sample_time_ns(k, 0, sc.dt))
    b = sc.controlled.index(sc.index(ROBOT))
    for rig, (left, right) in enumerate(frames.get(k, [[]] * len(sc.controlled))[b] if k in frames else []):
        for side, img in zip(topics.CAMERA_SIDES, (left, right), strict=True):
            msg = image_msg(sample_time_ns(k, 0, sc.dt), topics.optical_frame(ROBOT, rig, side), img, "mono8")
            out += loop.image(rig, topics.CAMERA_SIDES.index(side), sample_time_ns(k, 0, sc.dt), msg)
    return out


@pytest.fixture(scope="module")
def rendered(scenario: Scenario) -> tuple[dict[int, list], list[tuple[np.ndarray, np.ndarray]]]:
    """The sim's frames of a run standing still at the start, and the batch engine's measurements of each sample."""
    sim, batch = ImageSensing(scenario), ImageSensing(scenario)
    p = scenario.initial_positions()
    frames = {k: imgs for k in range(scenario.samples) if (imgs := sim.render(p, k)) is not None}
    return frames, [batch.measure(p) for _ in range(scenario.samples)]


Rendered = tuple[dict[int, list], list[tuple[np.ndarray, np.ndarray]]]


def test_one_cloud_per_sample_held_between_frames_equal_to_the_batch_engine(scenario: Scenario,
                                                                          rendered: Rendered) -> None:
    sc = scenario
    frames, measured = rendered
    assert sorted(frames) == [0, 2, 4, 6, 8]  # 20 Hz camera, 40 Hz control
    loop = PerceptionLoop(sc, ROBOT, "lockstep", scenario_calibrations(sc, ROBOT))
    assert loop.start(0, sc.name) and loop.state == RUNNING
    b = sc.controlled.index(sc.index(ROBOT))
    for k in range(sc.samples):
        clouds = feed(loop, sc, frames, k)
        assert [c.k for c in clouds] == [k] and clouds[0].held == (k not in frames)
        rel, valid = measured[k]
        assert clouds[0].ids.tolist() == [sc.ids[j] for j in np.flatnonzero(valid[b])]
        assert np.array_equal(clouds[0].xyz, rel[b, valid[b]])  # bit for bit: the same pipeline, the same bytes
    assert loop.state == DONE and loop.counters.held_clouds == 5 and loop.counters.frames == 5
    truth = world_to_body(sc.initial_positions()[sc.index(1)] - sc.initial_positions()[sc.index(ROBOT)],
                          sc.yaws()[sc.index(ROBOT)])
    assert clouds[0].ids.tolist() == [1] and np.linalg.norm(clouds[0].xyz[0] - truth) < 0.06  # 1.2 m away


def test_bad_images_and_camera_info_are_rejected_by_reason(scenario: Scenario, rendered: Rendered) -> None:
    sc = scenario
    frames, _ = rendered
    cals = scenario_calibrations(sc, ROBOT)
    loop = PerceptionLoop(sc, ROBOT, "lockstep", cals)
    loop.start(0, sc.name)
    left = topics.optical_frame(ROBOT, 0, "left")
    img = frames[0][sc.controlled.index(sc.index(ROBOT))][0][0]
    bad = [image_msg(0, left, img[:, :320].copy(), "mono8"),  # wrong size
           image_msg(0, "robot2/base_link", img, "mono8")]  # wrong frame
    enc = image_msg(0, left, img, "mono8")
    enc.encoding = "16UC1"
    short = image_msg(0, left, img, "mono8")
    short.data = short.data[:1000]
    reasons = []
    for msg in [*bad, enc, short]:
        fresh = PerceptionLoop(sc, ROBOT, "lockstep", cals)
        fresh.start(0, sc.name)
        assert fresh.image(0, 0, 0, msg) == []  # no cloud: the right image is missing too
        reasons += list(fresh.rejects.as_dict())
    assert reasons == [WRONG_SIZE, IMAGE_BAD_FRAME, BAD_ENCODING, CORRUPT_IMAGE]
    # a camera_info that does not match the calibration: that camera's images are rejected until one matches
    cam = cals[0].left
    wrong = camera_info_arrays(camera_info_msg(0, left, 640, 480, "plumb_bob", cam.K * 1.01, cam.D, cam.R, cam.P))
    loop.camera_info(0, 0, wrong)
    right = topics.optical_frame(ROBOT, 0, "right")
    pair = frames[0][sc.controlled.index(sc.index(ROBOT))][0]
    assert loop.image(0, 0, 0, image_msg(0, left, pair[0], "mono8")) == []
    clouds = loop.image(0, 1, 0, image_msg(0, right, pair[1], "mono8"))
    assert len(clouds) == 1 and clouds[0].ids.tolist() == []  # the frame goes out, without that rig's pair
    assert loop.rejects[CAMERA_INFO_MISMATCH] == 2  # the camera_info and the image it condemned
    good = camera_info_arrays(camera_info_msg(0, left, 640, 480, "plumb_bob", cam.K, cam.D, cam.R, cam.P))
    loop.camera_info(0, 0, good)
    assert loop.info_ok[0][0]


def test_images_outside_the_run_and_duplicates_are_stale_or_future(scenario: Scenario, rendered: Rendered) -> None:
    sc = scenario
    frames, _ = rendered
    loop = PerceptionLoop(sc, ROBOT, "lockstep", scenario_calibrations(sc, ROBOT))
    pair = frames[0][sc.controlled.index(sc.index(ROBOT))][0]
    left = image_msg(0, topics.optical_frame(ROBOT, 0, "left"), pair[0], "mono8")
    loop.start(0, sc.name)
    assert loop.image(0, 0, sample_time_ns(1, 0, sc.dt), left) == []  # sample 1 is not a frame
    assert loop.image(0, 0, sample_time_ns(99, 0, sc.dt), left) == []  # past the end
    assert loop.image(0, 0, 0, left) == [] and loop.image(0, 0, 0, left) == []  # the second is a duplicate
    assert loop.rejects.as_dict() == {"future": 1, "stale": 2}


def test_images_that_overtake_the_start_are_kept_and_perceived_at_the_start(scenario: Scenario,
                                                                            rendered: Rendered) -> None:
    """The sim sends sample 0's images once it has the start; ours may come later (its guard held it): dropped, sample
    0's cloud never came and a lockstep run stalled (images_underwater, "no cmd_vel from robots [1] for 30 s")."""
    sc = scenario
    frames, _ = rendered
    pair = frames[0][sc.controlled.index(sc.index(ROBOT))][0]
    msgs = [image_msg(0, topics.optical_frame(ROBOT, 0, side), img, "mono8")
            for side, img in zip(topics.CAMERA_SIDES, pair, strict=True)]
    loop = PerceptionLoop(sc, ROBOT, "lockstep", scenario_calibrations(sc, ROBOT))
    assert [loop.image(0, side, 0, msg) for side, msg in enumerate(msgs)] == [[], []]
    assert loop.start(0, sc.name)
    clouds = loop.take_early()
    assert [(c.k, c.held) for c in clouds] == [(0, False)] and clouds[0].ids.tolist() == [1]
    on_time = PerceptionLoop(sc, ROBOT, "lockstep", scenario_calibrations(sc, ROBOT))
    on_time.start(0, sc.name)
    (expected,) = [c for side, msg in enumerate(msgs) for c in on_time.image(0, side, 0, msg)]
    assert np.array_equal(clouds[0].xyz, expected.xyz) and loop.rejects.as_dict() == on_time.rejects.as_dict()
    assert loop.take_early() == []  # taken once
    # at most EARLY_FRAMES frames' worth are kept before a start (what the image topics' queues hold): the oldest go
    from amphi_msgs_py.qos import IMAGE_DEPTH  # rclpy: kept out of the loop module itself

    assert EARLY_FRAMES == IMAGE_DEPTH
    late = PerceptionLoop(sc, ROBOT, "lockstep", scenario_calibrations(sc, ROBOT))
    left = image_msg(0, topics.optical_frame(ROBOT, 0, "left"), pair[0], "mono8")
    for _ in range(EARLY_FRAMES * 2 + 3):
        late.image(0, 0, 0, left)
    assert len(late.early) == EARLY_FRAMES * 2


def test_realtime_holds_at_most_max_hold(scenario: Scenario, rendered: Rendered) -> None:
    sc = scenario
    frames, _ = rendered
    loop = PerceptionLoop(sc, ROBOT, "realtime", scenario_calibrations(sc, ROBOT), max_hold_s=0.05)  # 2 samples
    loop.start(0, sc.name)
    assert loop.realtime_tick(0) == []  # no frame yet: nothing to hold
    clouds = feed(loop, sc, {0: frames[0]}, 0)
    assert [c.k for c in clouds] == [0]
    assert [c.k for c in loop.realtime_tick(sample_time_ns(1, 0, sc.dt))] == [1]
    assert loop.realtime_tick(sample_time_ns(2, 0, sc.dt)) == []  # a frame is due: its images bring the cloud
    assert loop.realtime_tick(sample_time_ns(3, 0, sc.dt)) == []  # frame 2 never came: held 3 samples > 2
    assert loop.counters.held_clouds == 1
