"""Offline perception (``amphi perception --images DIR`` / ``--bag BAG``): a robot's pipeline over recorded stereo
pairs, writing the measurements, so a user can check a calibration and the detector on their own footage.

A folder of pairs is ``DIR/stereo{k}/left/NAME.png`` and ``DIR/stereo{k}/right/NAME.png`` for each rig k of the
robot (``DIR/left``, ``DIR/right`` for a one-rig robot), the two images of a pair having the same file name; any
format OpenCV reads (png, jpg, pgm, ppm, bmp, tif). A frame is one NAME: its pairs of every rig that has it. Its
stamp is NAME as integer nanoseconds if it is a number, else the frame's index / camera rate. Images are used as
rectified (``image_rect``); with ``rectify`` they are raw and rectified first with the calibration's K, D, R, P.

The output is one row per detection: frame name, stamp [ns], robot id, x, y, z [m] in ``robot{i}/base_link``.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from amphi_formation.fields import ScenarioError
from amphi_msgs_py.camera import CORRUPT_IMAGE, WRONG_SIZE
from amphi_perception.calibration import CameraCalibration, StereoCalibration
from amphi_perception.detect import to_grey
from amphi_perception.perceiver import Pair, Perceiver

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".pgm", ".ppm", ".bmp", ".tif", ".tiff")
ENCODING_OF_CHANNELS = {1: "mono8", 3: "bgr8", 4: "bgra8"}  # what cv2.imread returns


@dataclass(frozen=True)
class Frame:
    """One frame: its name, stamp [ns] and, per rig, the paths (or arrays) of its pair (None: no pair)."""

    name: str
    stamp_ns: int
    pairs: Sequence[tuple[object, object] | None]


@dataclass(frozen=True)
class Row:
    frame: str
    stamp_ns: int
    id: int
    x: float
    y: float
    z: float


def _images(directory: Path) -> dict[str, Path]:
    return {p.stem: p for p in sorted(directory.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES}


def rig_dirs(root: Path, n_rigs: int) -> list[tuple[Path, Path] | None]:
    """The (left, right) directories of each rig under ``root`` (None: the rig has none). ScenarioError if there
    are none at all."""
    out: list[tuple[Path, Path] | None] = []
    for k in range(n_rigs):
        base = root / f"stereo{k}"
        if not base.is_dir() and k == 0 and (root / "left").is_dir():
            base = root
        left, right = base / "left", base / "right"
        out.append((left, right) if left.is_dir() and right.is_dir() else None)
    if all(d is None for d in out):
        raise ScenarioError(str(root), f"no stereo pairs: expected {root}/stereo<k>/left and .../right (or "
                            f"{root}/left and {root}/right) with images of the same names")
    return out


def folder_frames(root: str | Path, n_rigs: int, camera_rate: float) -> Iterator[Frame]:
    """The frames of a folder of pairs (module doc), in name order."""
    dirs = rig_dirs(Path(root), n_rigs)
    files = [None if d is None else (_images(d[0]), _images(d[1])) for d in dirs]
    names = sorted({n for f in files if f is not None for n in set(f[0]) & set(f[1])},
                   key=lambda n: (0, int(n), n) if n.isdigit() else (1, 0, n))
    for index, name in enumerate(names):
        stamp = int(name) if name.isdigit() else round(index / camera_rate * 1e9)
        pairs = [None if f is None or name not in f[0] or name not in f[1] else (f[0][name], f[1][name])
                 for f in files]
        yield Frame(name, stamp, pairs)


class Rectifier:
    """Undistort and rectify raw images of one camera with its calibration (``cv2.initUndistortRectifyMap``)."""

    def __init__(self, cal: CameraCalibration) -> None:
        self.maps = cv2.initUndistortRectifyMap(cal.K, cal.D, cal.R, cal.P[:, :3], (cal.width, cal.height),
                                                cv2.CV_32FC1)

    def __call__(self, img: NDArray[np.uint8]) -> NDArray[np.uint8]:
        return np.asarray(cv2.remap(img, self.maps[0], self.maps[1], cv2.INTER_LINEAR), dtype=np.uint8)


def read_grey(path: object, size: tuple[int, int], perceiver: Perceiver,
              rectify: Rectifier | None = None) -> NDArray[np.uint8] | None:
    """An image file as grey, checked (unreadable: corrupt_image, not ``size``: wrong_size; counted)."""
    try:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except cv2.error:  # a header OpenCV refuses to decode (more than CV_IO_MAX_IMAGE_PIXELS, 2^30): unreadable
        img = None
    if img is None or img.dtype != np.uint8 or (img.ndim == 3 and img.shape[2] not in ENCODING_OF_CHANNELS):
        perceiver.rejects.add(CORRUPT_IMAGE)
        return None
    if (img.shape[1], img.shape[0]) != size:
        perceiver.rejects.add(WRONG_SIZE)
        return None
    channels = 1 if img.ndim == 2 else img.shape[2]
    grey = to_grey(np.asarray(img, dtype=np.uint8), ENCODING_OF_CHANNELS[channels])
    return rectify(grey) if rectify is not None else grey


def perceive_frames(perceiver: Perceiver, frames: Iterable[Frame], sizes: Sequence[tuple[int, int]],
                    calibrations: Sequence[StereoCalibration], rectify: bool = False) -> Iterator[Row]:
    """The detections of every frame (images are paths to read, or grey arrays already checked)."""
    rect = [(Rectifier(c.left), Rectifier(c.right)) if rectify else None for c in calibrations]
    for frame in frames:
        pairs: list[Pair | None] = []
        for k, pair in enumerate(frame.pairs):
            if pair is None:
                pairs.append(None)
                continue
            r = rect[k]
            left, right = (img if isinstance(img, np.ndarray) else
                           read_grey(img, sizes[k], perceiver, None if r is None else r[side])
                           for side, img in enumerate(pair))
            pairs.append(None if left is None or right is None else (left, right))
        seen = perceiver.perceive(pairs)
        for rid, xyz in zip(seen.ids.tolist(), seen.xyz.tolist(), strict=True):
            yield Row(frame.name, frame.stamp_ns, int(rid), *xyz)


def write_rows(path: str | Path, rows: Sequence[Row], perceiver: Perceiver) -> Path:
    """CSV (``.csv``) or JSON (``.json``: the rows and the reject counts) of the detections."""
    p = Path(path)
    if p.suffix.lower() == ".json":
        p.write_text(json.dumps({"robot": perceiver.robot_id, "frames": perceiver.cost.frames,
                                 "rejected": perceiver.rejects.as_dict(),
                                 "detections": [r.__dict__ for r in rows]}, indent=1) + "\n")
        return p
    with p.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "stamp_ns", "id", "x", "y", "z"])
        for r in rows:
            w.writerow([r.frame, r.stamp_ns, r.id, repr(r.x), repr(r.y), repr(r.z)])
    return p
