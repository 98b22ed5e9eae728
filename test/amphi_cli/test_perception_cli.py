"""``amphi perception`` offline: over a folder of stereo pairs and over a bag of image topics, the measurements it
writes are the robot's pipeline's on those images; calibration from camera_info YAML files; bad input is one line
and exit status 2."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from rclpy.serialization import serialize_message

from amphi_cli.main import main
from amphi_formation.scenario import Scenario, load_scenario
from amphi_msgs_py import topics
from amphi_msgs_py.camera import camera_info_msg, encode_image
from amphi_perception.calibration import write_stereo_calibration
from amphi_perception.perceiver import make_perceiver, scenario_calibrations
from amphi_ros.bag import BagWriter, TopicSpec
from amphi_sim.sensing.images import ImageSensing
from conftest import CONFIG

TRIANGLE = str(CONFIG / "images_triangle.yaml")


@pytest.fixture(scope="module")
def frames() -> tuple[Scenario, dict[int, list]]:
    """Two camera frames of images_triangle at its start (samples 0 and 2)."""
    sc = load_scenario(TRIANGLE, {"duration": 0.1})
    sim = ImageSensing(sc)
    p = sc.initial_positions()
    return sc, {k: imgs for k in range(sc.samples) if (imgs := sim.render(p, k)) is not None}


def expected(sc: Scenario, rid: int, frames: dict[int, list]) -> list[tuple[int, list[float]]]:
    """(id, xyz) of each detection of robot ``rid`` over the frames, from its pipeline directly."""
    perceiver = make_perceiver(sc, rid)
    b = sc.controlled.index(sc.index(rid))
    out = []
    for k in sorted(frames):
        seen = perceiver.perceive(frames[k][b])
        out += [(int(i), xyz) for i, xyz in zip(seen.ids.tolist(), seen.xyz.tolist(), strict=True)]
    return out


def read_csv(path: Path) -> list[tuple[int, list[float]]]:
    with path.open() as f:
        return [(int(r["id"]), [float(r["x"]), float(r["y"]), float(r["z"])]) for r in csv.DictReader(f)]


def test_folder_of_pairs_gives_the_pipelines_measurements(tmp_path: Path, frames: tuple[Scenario, dict]) -> None:
    sc, imgs = frames
    rid = 1  # eight-eye: four rigs
    b = sc.controlled.index(sc.index(rid))
    for k, frame in imgs.items():
        for rig, pair in enumerate(frame[b]):
            for side, img in zip(("left", "right"), pair, strict=True):
                d = tmp_path / "pairs" / f"stereo{rig}" / side
                d.mkdir(parents=True, exist_ok=True)
                assert cv2.imwrite(str(d / f"{k * 25_000_000}.png"), img)  # the name is the stamp in ns
    cal_dir = tmp_path / "cal"
    for k, cal in enumerate(scenario_calibrations(sc, rid)):
        write_stereo_calibration(cal_dir, k, cal)
    out = tmp_path / "det.csv"
    assert main(["perception", "--scenario", TRIANGLE, "--id", str(rid), "--images", str(tmp_path / "pairs"),
                 "--calibration", str(cal_dir), "--out", str(out)]) == 0
    rows = read_csv(out)
    want = expected(sc, rid, imgs)
    assert rows == want and {i for i, _ in rows} == {2, 3, 4}  # bit for bit: PNG is lossless
    js = tmp_path / "det.json"
    assert main(["perception", "--scenario", TRIANGLE, "--id", str(rid), "--images", str(tmp_path / "pairs"),
                 "--out", str(js)]) == 0
    data = json.loads(js.read_text())
    assert data["frames"] == 2 and len(data["detections"]) == len(want)


def test_bag_of_image_topics_gives_the_pipelines_measurements(tmp_path: Path, frames: tuple[Scenario, dict]) -> None:
    sc, imgs = frames
    rid = 2  # one rig
    b = sc.controlled.index(sc.index(rid))
    cal = scenario_calibrations(sc, rid)[0]
    specs = [TopicSpec(t, "sensor_msgs/msg/Image") for t in (topics.image_topic(rid, 0, "left"),
                                                              topics.image_topic(rid, 0, "right"))]
    specs += [TopicSpec(t, "sensor_msgs/msg/CameraInfo") for t in (topics.camera_info_topic(rid, 0, "left"),
                                                                   topics.camera_info_topic(rid, 0, "right"))]
    bag = tmp_path / "bag"
    with BagWriter(bag, specs, {}) as w:
        for k, frame in sorted(imgs.items()):
            stamp = k * 25_000_000
            for side, img, cam in zip(("left", "right"), frame[b][0], (cal.left, cal.right), strict=True):
                frame_id = topics.optical_frame(rid, 0, side)
                info = camera_info_msg(stamp, frame_id, cam.width, cam.height, cam.distortion_model, cam.K, cam.D,
                                       cam.R, cam.P)
                w.write(topics.camera_info_topic(rid, 0, side), stamp, serialize_message(info))
                w.write(topics.image_topic(rid, 0, side), stamp + 1, encode_image(stamp, frame_id, img, "mono8"))
        small = np.zeros((10, 10), dtype=np.uint8)  # a third stamp with a wrong-size image: rejected, counted
        w.write(topics.image_topic(rid, 0, "left"), 10**8, encode_image(10**8, topics.optical_frame(rid, 0, "left"),
                                                                        small, "mono8"))
    out = tmp_path / "det.json"
    assert main(["perception", "--scenario", TRIANGLE, "--id", str(rid), "--bag", str(bag), "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    rows = [(d["id"], [d["x"], d["y"], d["z"]]) for d in data["detections"]]
    assert rows == expected(sc, rid, imgs) and [i for i, _ in rows] == [1, 1]
    assert data["rejected"]["wrong_size"] == 1 and set(data["rejected"]) <= {"wrong_size", "one_eye"}


@pytest.mark.parametrize(("args", "message"), [
    (["--scenario", str(CONFIG / "stereo_triangle.yaml"), "--id", "1", "--images", "."], "sensing.mode"),
    (["--scenario", TRIANGLE, "--id", "4", "--images", "."], "scripted"),
    (["--scenario", TRIANGLE, "--id", "9", "--images", "."], "--id 9"),
    (["--scenario", TRIANGLE, "--id", "1", "--images", "/nonexistent/pairs"], "not a directory"),
    (["--scenario", TRIANGLE, "--id", "1", "--images", "."], "no stereo pairs"),
    (["--scenario", TRIANGLE, "--id", "1", "--bag", "."], "not a rosbag2 bag"),
    (["--scenario", TRIANGLE, "--id", "1", "--images", ".", "--calibration", "/nonexistent"], "--calibration"),
    # --out is checked before the work (it was written at the end, its missing directories made, and a path in
    # the bag overwrote the bag's metadata.yaml)
    (["--scenario", TRIANGLE, "--id", "1", "--images", ".", "--out", "/nonexistent/dir/p.json"], "does not exist"),
    (["--scenario", TRIANGLE, "--id", "1", "--images", ".", "--out", "p.txt"], ".csv or .json"),
    (["--scenario", TRIANGLE, "--id", "1", "--bag", ".", "--out", "metadata.yaml"], ".csv or .json"),
    (["--scenario", TRIANGLE, "--id", "1", "--bag", ".", "--out", "p.csv"], "inside the bag"),
])
def test_bad_input_is_one_line_and_exit_2(args: list[str], message: str, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["perception", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and "Traceback" not in err


def test_a_calibration_that_does_not_fit_the_rig_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                            frames: tuple[Scenario, dict]) -> None:
    sc, _ = frames
    cal = scenario_calibrations(sc, 2)[0]
    write_stereo_calibration(tmp_path, 0, cal)
    text = (tmp_path / "stereo0_left.yaml").read_text().replace("image_width: 640", "image_width: 1280")
    (tmp_path / "stereo0_left.yaml").write_text(text)
    (tmp_path / "pairs" / "left").mkdir(parents=True)
    assert main(["perception", "--scenario", TRIANGLE, "--id", "2", "--images", str(tmp_path / "pairs"),
                 "--calibration", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "image_width" in err and len(err.strip().splitlines()) == 1


def test_undecodable_images_are_counted_not_a_crash(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Random bytes and a header announcing 99999 x 99999 pixels (OpenCV raises above 2^30 instead of returning
    None): each image is a corrupt_image reject, the run goes on (exit 0)."""
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        (tmp_path / side / "000.png").write_bytes(bytes(range(256)) * 8)
        (tmp_path / side / "001.pgm").write_bytes(b"P5\n99999 99999\n255\n")
    assert main(["perception", "--scenario", TRIANGLE, "--id", "1", "--images", str(tmp_path),
                 "--out", str(tmp_path / "out.json")]) == 0
    assert "corrupt_image 4" in capsys.readouterr().err
