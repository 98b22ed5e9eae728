"""A perception node's behaviour without ROS (docs/ros_protocol.md "Images"): images and camera_info in, one stereo
cloud per control sample out. The node only decodes and publishes.

Frames. The camera takes frame j at the first control sample t_k ≥ j/rate (``frame_samples``); its images, one
per camera of every rig, are stamped t_k. A frame is perceived once every camera's image of that stamp has arrived
(accepted or rejected: a rejected image leaves its rig without a pair for that frame), and its cloud, stamped t_k,
goes out at once.

Zero-order hold. The robot node computes a sample when its cloud arrives; between camera frames it must get a cloud
too, and it gets the last frame's detections again, stamped with the sample's time: the robot holds the last
measurement, as on hardware with a camera slower than the control loop. In lockstep the sample ticks are the sim's
``/clock`` (reliable in this mode): a tick of a sample without a frame releases the held cloud. In realtime a timer
does (``realtime_tick``); a held measurement older than ``max_hold_s`` is not repeated (the robot then holds its
command and counts held samples, as when a camera stops).
"""

from __future__ import annotations

import bisect
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from amphi_formation.scenario import Scenario
from amphi_formation.sensing.images import ImagingOptions, frame_samples
from amphi_msgs_py import topics
from amphi_msgs_py.camera import CAMERA_INFO_MISMATCH, CameraInfoArrays, image_array
from amphi_msgs_py.convert import sample_index, sample_time_ns
from amphi_msgs_py.validate import BAD_FRAME, FUTURE, STALE
from amphi_perception.calibration import CameraCalibration, StereoCalibration
from amphi_perception.detect import to_grey
from amphi_perception.perceiver import Perception, make_perceiver, scenario_rigs

WAITING, READY, RUNNING, DONE = "waiting", "ready", "running", "done"
# frames' worth of images kept from before the start, the oldest going first: what the image topics' queues hold
# (amphi_msgs_py.qos.IMAGE_DEPTH, not imported: that module needs rclpy and this one is ROS-free)
EARLY_FRAMES = 2
_MISSING = object()  # an image not (yet) received
_REJECTED = None  # an image received and rejected


@dataclass(frozen=True)
class Cloud:
    """A cloud to publish: sample k, its stamp, the detections (ids (k,), body-frame xyz (k, 3) m), held or new."""

    k: int
    stamp_ns: int
    ids: NDArray[np.int64]
    xyz: NDArray[np.float64]
    held: bool


@dataclass
class PerceptionCounters:
    frames: int = 0  # frames perceived
    clouds: int = 0  # clouds published
    held_clouds: int = 0  # of which the last frame's detections again (zero-order hold)
    incomplete_frames: int = 0  # realtime: frames dropped because an image never came
    late_frames: int = 0  # realtime: frames perceived after their sample's cloud had gone (held)


def info_matches(info: CameraInfoArrays, cal: CameraCalibration) -> bool:
    """A camera_info agrees with the calibration: size, distortion model and every matrix (to 1e-9 relative)."""
    return ((info.width, info.height) == (cal.width, cal.height) and info.distortion_model == cal.distortion_model
            and info.D.shape == cal.D.shape
            and all(np.allclose(a, b, rtol=1e-9, atol=1e-9)
                    for a, b in ((info.K, cal.K), (info.D, cal.D), (info.R, cal.R), (info.P, cal.P))))


class PerceptionLoop:
    """Robot ``robot_id``'s camera pipeline: frames assembled from its rigs' images, perceived, held between frames."""

    def __init__(self, sc: Scenario, robot_id: int, mode: str, calibrations: Sequence[StereoCalibration],
                 max_hold_s: float = 0.5) -> None:
        self.scenario, self.robot_id, self.mode = sc, robot_id, mode
        self.lockstep = mode == "lockstep"
        self.perceiver = make_perceiver(sc, robot_id, calibrations)
        self.rejects = self.perceiver.rejects
        self.calibrations = list(calibrations)
        opts = ImagingOptions.of(sc.sensing)
        self.encoding = opts.encoding
        self.frame_list = frame_samples(opts.camera_rate, sc.dt, sc.samples)
        self.frames = frozenset(self.frame_list)
        rigs = scenario_rigs(sc, robot_id)
        self.n_rigs = len(rigs)
        self.sizes = [(rig.width, rig.height) for rig in rigs]
        self.optical = [[topics.optical_frame(robot_id, k, side) for side in topics.CAMERA_SIDES]
                        for k in range(self.n_rigs)]
        self.info_ok = [[True, True] for _ in range(self.n_rigs)]
        self._dt, self._samples = sc.dt, sc.samples
        self._max_hold = max(1, round(max_hold_s / sc.dt))
        self.pending: dict[int, list[list[object]]] = {}  # frame sample -> [rig][side] grey image, None or _MISSING
        # images before the start: (rig, side, stamp ns, msg)
        self.early: deque[tuple[int, int, int, object]] = deque(maxlen=EARLY_FRAMES * 2 * self.n_rigs)
        self.t0_ns: int | None = None
        self.last_k = -1  # sample of the newest cloud published
        self.held: Perception | None = None
        self.held_k = -1  # the frame sample the held detections come from
        self.counters = PerceptionCounters()
        self.state = WAITING

    # ---- start -------------------------------------------------------------------------------------------------
    def start(self, t0_ns: int, scenario_name: str) -> bool:
        if scenario_name != self.scenario.name:
            self.rejects.add(BAD_FRAME)
            return False
        if self.t0_ns is not None:
            return False
        self.t0_ns = t0_ns
        if self.state != DONE:
            self.state = RUNNING
        return True

    def take_early(self) -> list[Cloud]:
        """After the start: the images that came before it, in arrival order, and the clouds they complete."""
        early = list(self.early)
        self.early.clear()
        return [cloud for rig, side, stamp_ns, msg in early for cloud in self.image(rig, side, stamp_ns, msg)]

    def _sample(self, stamp_ns: int) -> int:
        assert self.t0_ns is not None
        return sample_index(stamp_ns, self.t0_ns, self._dt)

    def _stamp(self, k: int) -> int:
        assert self.t0_ns is not None
        return sample_time_ns(k, self.t0_ns, self._dt)

    # ---- inputs ------------------------------------------------------------------------------------------------
    def camera_info(self, rig: int, side: int, info: CameraInfoArrays) -> None:
        """A camera_info of camera (rig, side): one that disagrees with the calibration is rejected, and so is every
        image of that camera until a matching one comes."""
        cal = (self.calibrations[rig].left, self.calibrations[rig].right)[side]
        ok = info.frame_id == self.optical[rig][side] and info_matches(info, cal)
        self.info_ok[rig][side] = ok
        if not ok:
            self.rejects.add(CAMERA_INFO_MISMATCH if info.frame_id == self.optical[rig][side] else BAD_FRAME)

    def image(self, rig: int, side: int, stamp_ns: int, msg: object) -> list[Cloud]:
        """An image (message or ``amphi_msgs_py.camera`` view) of camera (rig, side); the clouds it completes."""
        if self.t0_ns is None:
            # The sim sends sample 0's images once it has the start, and they can overtake ours (its guard may still
            # hold it): kept, and taken at the start (``take_early``), as the robot node keeps a cloud. Dropped,
            # sample 0 of a lockstep run never came and the sim stalled.
            self.early.append((rig, side, stamp_ns, msg))
            return []
        k = self._sample(stamp_ns)
        if k < 0 or k >= self._samples or k not in self.frames:
            self.rejects.add(FUTURE if k >= self._samples else STALE)
            return []
        if k <= self.held_k or (self.lockstep and k <= self.last_k):
            self.rejects.add(STALE)  # that frame is done
            return []
        slots = self.pending.setdefault(k, [[_MISSING, _MISSING] for _ in range(self.n_rigs)])
        if slots[rig][side] is not _MISSING:
            self.rejects.add(STALE)  # a second image of that camera for that frame
            return []
        reason, pixels = image_array(msg, self.optical[rig][side], self.sizes[rig])
        if reason is None and not self.info_ok[rig][side]:
            reason = CAMERA_INFO_MISMATCH
        if reason is not None:
            self.rejects.add(reason)
            pixels = None
        slots[rig][side] = _REJECTED if pixels is None else to_grey(pixels, self.encoding)
        if any(s is _MISSING for pair in slots for s in pair):
            return []
        return self._perceive_frame(k)

    def _perceive_frame(self, k: int) -> list[Cloud]:
        slots = self.pending.pop(k)
        for older in [f for f in self.pending if f < k]:  # realtime: an image of an older frame never came
            del self.pending[older]
            self.counters.incomplete_frames += 1
        pairs = [None if pair[0] is None or pair[1] is None else (pair[0], pair[1]) for pair in slots]
        self.held = self.perceiver.perceive(pairs)  # type: ignore[arg-type]
        self.held_k = k
        self.counters.frames += 1
        if k <= self.last_k:  # realtime: its sample's cloud went out held; the next tick sends it
            self.counters.late_frames += 1
            return []
        return [self._cloud(k, held=False)]

    def clock(self, stamp_ns: int) -> list[Cloud]:
        """Lockstep: the sim reached the sample of ``stamp_ns``; a sample without a frame gets the held cloud."""
        if self.t0_ns is None or self.held is None:
            return []
        k = self._sample(stamp_ns)
        if k in self.frames or k <= self.last_k or k >= self._samples:
            return []  # a frame sample's cloud goes out with its images; the end's /clock = T has no sample
        return [self._cloud(k, held=True)]

    def realtime_tick(self, now_ns: int) -> list[Cloud]:
        """Realtime: the current sample gets the held cloud if no frame's cloud has gone out for it yet, the next
        frame is not yet due (a late or lost frame is not papered over: those samples are the robot's held samples)
        and the held frame is at most ``max_hold_s`` old."""
        if self.t0_ns is None or self.held is None:
            return []
        k = self._sample(now_ns)
        if k <= self.last_k or k >= self._samples or k - self.held_k > self._max_hold:
            return []
        nxt = bisect.bisect_right(self.frame_list, self.held_k)
        if nxt < len(self.frame_list) and k >= self.frame_list[nxt]:
            return []  # the next frame is due: its cloud goes out with its images (none if they never come)
        return [self._cloud(k, held=self.held_k != k)]

    def _cloud(self, k: int, held: bool) -> Cloud:
        assert self.held is not None
        self.last_k = k
        self.counters.clouds += 1
        self.counters.held_clouds += held
        if k == self._samples - 1:
            self.state = DONE
        return Cloud(k, self._stamp(k), self.held.ids, self.held.xyz, held)

    # ---- diagnostics -------------------------------------------------------------------------------------------
    def status_values(self) -> dict[str, object]:
        c, cost = self.counters, self.perceiver.cost
        values: dict[str, object] = {
            "state": self.state, "robot_id": self.robot_id, "mode": self.mode, "sample": self.last_k,
            "samples": self._samples, "frames": c.frames, "clouds": c.clouds, "held_clouds": c.held_clouds,
            "incomplete_frames": c.incomplete_frames, "late_frames": c.late_frames,
            "detections": self.perceiver.detections, "rejected": self.rejects.total,
        }
        if cost.pairs:
            values["detect_ms"] = f"{1e3 * cost.detect_s / cost.pairs:.2f}"
            values["perceive_ms"] = f"{1e3 * (cost.detect_s + cost.stereo_s) / cost.pairs:.2f}"
        for reason, count in self.rejects.as_dict().items():
            values[f"rejected.{reason}"] = count
        return values


__all__ = ["DONE", "READY", "RUNNING", "WAITING", "Cloud", "PerceptionLoop", "info_matches"]
