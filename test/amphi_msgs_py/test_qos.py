"""QoS profiles of the wire contract."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSCompatibility,
    QoSProfile,
    ReliabilityPolicy,
    qos_check_compatible,
    qos_profile_sensor_data,
)

import amphi_msgs_py as m

R, BE = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
TL, VOL = DurabilityPolicy.TRANSIENT_LOCAL, DurabilityPolicy.VOLATILE

CASES: list[tuple[Callable[[], QoSProfile], ReliabilityPolicy, DurabilityPolicy, int]] = [
    (m.latched_qos, R, TL, 1),
    (lambda: m.stereo_qos(True), R, VOL, 100),
    (lambda: m.stereo_qos(False), BE, VOL, 5),
    (m.event_qos, R, TL, 100),
    (m.cmd_qos, R, VOL, 100),
    (m.pose_qos, R, VOL, 100),
    (m.diagnostics_qos, R, VOL, 50),
    (m.markers_qos, R, VOL, 25),
    (m.clock_qos, BE, VOL, 1),
]


@pytest.mark.parametrize(("factory", "reliability", "durability", "depth"), CASES)
def test_profile(
    factory: Callable[[], QoSProfile],
    reliability: ReliabilityPolicy,
    durability: DurabilityPolicy,
    depth: int,
) -> None:
    q = factory()
    assert q.history == HistoryPolicy.KEEP_LAST
    assert q.depth == depth
    assert q.reliability == reliability
    assert q.durability == durability
    compat, reason = qos_check_compatible(q, factory())
    assert compat != QoSCompatibility.ERROR, reason


@pytest.mark.parametrize("factory", [c[0] for c in CASES])
def test_fresh_objects(factory: Callable[[], QoSProfile]) -> None:
    a, b = factory(), factory()
    assert a is not b
    a.depth = 999
    assert factory().depth != 999


def test_realtime_stereo_matches_sensor_data_profile() -> None:
    q = m.stereo_qos(False)
    assert q.reliability == qos_profile_sensor_data.reliability
    assert q.depth == qos_profile_sensor_data.depth


def test_clock_matches_rclpy_time_source() -> None:
    # rclpy.time_source subscribes to /clock with QoSProfile(depth=1, reliability=BEST_EFFORT).
    sub = QoSProfile(depth=1, reliability=BE)
    assert m.clock_qos() == sub
    assert qos_check_compatible(m.clock_qos(), sub)[0] != QoSCompatibility.ERROR


def test_mixed_stereo_modes_do_not_match() -> None:
    # A best-effort (realtime) publisher never reaches a reliable (lockstep) subscriber: use one mode.
    assert qos_check_compatible(m.stereo_qos(False), m.stereo_qos(True))[0] == QoSCompatibility.ERROR
    assert qos_check_compatible(m.stereo_qos(True), m.stereo_qos(False))[0] != QoSCompatibility.ERROR
