"""QoS profiles of the amphi wire contract (docs/design.md §13).

Every function returns a fresh :class:`rclpy.qos.QoSProfile` (profiles are mutable), so callers may adjust
one without affecting others. Publisher and subscriber of a topic must use the same function.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STEREO_LOCKSTEP_DEPTH = 100
"""Queue depth of stereo clouds in lockstep (reliable: the sim waits on the robots, nothing may drop)."""
STEREO_REALTIME_DEPTH = 5
"""Queue depth of stereo clouds in realtime (best effort, like rclpy's sensor-data profile)."""


def _keep_last(
    depth: int,
    reliability: ReliabilityPolicy = ReliabilityPolicy.RELIABLE,
    durability: DurabilityPolicy = DurabilityPolicy.VOLATILE,
) -> QoSProfile:
    return QoSProfile(  # type: ignore[no-untyped-call]  # rclpy's QoSProfile.__init__ takes **kwargs untyped
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=reliability,
        durability=durability,
    )


def latched_qos() -> QoSProfile:
    """Reliable, transient local, keep last 1: ``/formation/start`` and ``/formation/links``."""
    return _keep_last(1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def stereo_qos(lockstep: bool) -> QoSProfile:
    """Stereo clouds: reliable keep-last 100 in lockstep, best-effort keep-last 5 in realtime."""
    if lockstep:
        return _keep_last(STEREO_LOCKSTEP_DEPTH)
    return _keep_last(STEREO_REALTIME_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)


def imu_qos(lockstep: bool) -> QoSProfile:
    """``/robot{i}/imu``: as the stereo clouds (a sensor: reliable in lockstep, best effort in realtime)."""
    return stereo_qos(lockstep)


EVENT_DEPTH = 100
"""History of an edge's event topic (latched): what a late joiner receives, and how many events a reader that falls
behind can still ask for again. An edge fires at most once a sample, so 100 covers 100 samples, as the per-sample
topics' histories do: a lockstep recorder frozen for 80 samples lost 4-30 events per edge with 10
(test_recorder.py, falling behind)."""


def event_qos() -> QoSProfile:
    """Reliable, transient local, keep last ``EVENT_DEPTH`` (100): a (re)started head receives the edge's last events.

    Deeper than 1 so that a subscriber that falls behind (a recorder on a loaded machine: lockstep does not wait
    for it) still receives every event; a late joiner applies them in order, ending on the last.
    """
    return _keep_last(EVENT_DEPTH, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def cmd_qos() -> QoSProfile:
    """Reliable, keep last 100: ``/robot{i}/cmd_vel``."""
    return _keep_last(100)


def pose_qos() -> QoSProfile:
    """Reliable, keep last 100: ``/robot{i}/pose`` (ground truth)."""
    return _keep_last(100)


def diagnostics_qos() -> QoSProfile:
    """Reliable, keep last 50: ``/diagnostics``."""
    return _keep_last(50)


DIAGNOSTICS_INTAKE_DEPTH = 1000
"""Queue depth of a subscription that drains ``/diagnostics`` now and then instead of at every message (the sim,
the orchestrator): it keeps the statuses of a flood's rest period (amphi_ros.executor ``amphi_park_s``)."""


def diagnostics_intake_qos() -> QoSProfile:
    """``/diagnostics`` for a draining subscriber: as :func:`diagnostics_qos` (it matches every publisher), keep
    last ``DIAGNOSTICS_INTAKE_DEPTH``."""
    return _keep_last(DIAGNOSTICS_INTAKE_DEPTH)


MARKERS_DEPTH = 25
"""History of ``/sim/markers``: at the default 5 Hz (sim time) and dt = 0.05 s, 25 scene updates span 100 samples, the
per-sample topics' histories (a lockstep recorder frozen for 80 samples lost 16-18 of them with 5)."""


def markers_qos() -> QoSProfile:
    """Reliable, keep last ``MARKERS_DEPTH``: ``/sim/markers``."""
    return _keep_last(MARKERS_DEPTH)


def clock_qos(reliable: bool = False) -> QoSProfile:
    """Best effort, volatile, keep last 1: ``/clock``.

    rclpy 7.1.6 has no ``qos_profile_clock`` constant; this is the profile rclpy's ``TimeSource`` subscribes
    to ``/clock`` with (and rclcpp's ``ClockQoS``), so every ``use_sim_time`` node matches it.

    ``reliable``: the sim's publisher in a lockstep run with image sensing, whose perception nodes answer every
    sample's ``/clock`` with a held cloud and must not miss one (a reliable writer also serves best-effort readers).
    """
    return _keep_last(1, reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT)


IMAGE_DEPTH = 2
"""Queue depth of images and camera_info (one frame in flight; large messages, so no deep queues)."""


def image_qos(lockstep: bool) -> QoSProfile:
    """Images and camera_info: reliable keep-last 2 in lockstep (the sim waits on the robots, nothing may drop),
    best-effort keep-last 2 in realtime (a camera driver's sensor-data profile)."""
    if lockstep:
        return _keep_last(IMAGE_DEPTH)
    return _keep_last(IMAGE_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
