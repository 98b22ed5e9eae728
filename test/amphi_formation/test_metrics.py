"""Metrics on hand-built event logs and trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from amphi_formation.metrics import TargetChange, format_table, min_pair_distance, summarize


def test_metrics_by_hand() -> None:
    # 3 robots (2 controlled), 2 edges: 0<-1 (sensed by 0), 1<-2 (sensed by 0); N = 10
    events = np.zeros((10, 2), dtype=bool)
    events[[0, 1, 5], 0] = True
    events[[0, 5, 9], 1] = True
    positions = np.zeros((11, 3, 3))
    positions[:, 1, 0] = 1.0
    positions[:, 2, 0] = 3.0
    positions[4, 2, 0] = 1.2  # closest approach: robots 2 and 3 (ids) 0.2 m apart at k = 4
    s = summarize("t", [1, 2, 3], [0, 1], [1, 2], [0, 0], [0, 1], events, positions,
                  [TargetChange(0, np.array([[-1.0, 0, 0], [-2.0, 0, 0]]))], dt=0.1, radius=0.15)
    e0, e1 = s.edges
    assert (e0.events, e1.events) == (3, 3)
    assert e0.min_inter_event_s == pytest.approx(0.1) and e0.back_to_back == 1
    assert e1.min_inter_event_s == pytest.approx(0.4) and e1.back_to_back == 0
    assert e0.final_error_m == 0.0 and e1.final_error_m == 0.0
    r0, r1 = s.robots
    assert (r0.updates, r0.reduction, r0.event_messages) == (3, 0.7, 6)
    assert (r1.updates, r1.reduction, r1.event_messages) == (3, 0.7, 0)
    assert r0.updates_per_s == pytest.approx(3 / 1.0)  # U_i / T with T = N·dt = 1 s
    assert s.min_distance_m == pytest.approx(0.2) and s.min_distance_pair == (2, 3)
    assert s.min_distance_time_s == pytest.approx(0.4)
    assert "COLLISION" in format_table(s)


def test_min_pair_distance_over_all_pairs() -> None:
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(7, 5, 3))
    d, k, (a, b) = min_pair_distance(pos)
    brute = min((np.linalg.norm(pos[t, i] - pos[t, j]), t, i, j) for t in range(7) for i in range(5)
                for j in range(i + 1, 5))
    assert d == pytest.approx(brute[0]) and (k, a, b) == brute[1:]


def test_update_rate_is_per_second_and_the_reduction_per_sample() -> None:
    # the same event times (every 0.5 s) sampled at dt and at dt/2: U/T is the same, 1 - U/N is not
    rates, reductions = [], []
    for dt, N in ((0.1, 20), (0.05, 40)):
        events = np.zeros((N, 1), dtype=bool)
        events[:: round(0.5 / dt), 0] = True
        positions = np.zeros((N + 1, 2, 3))
        positions[:, 1, 0] = 1.0
        s = summarize("t", [1, 2], [0], [1], [0], [0], events, positions,
                      [TargetChange(0, np.array([[-1.0, 0, 0]]))], dt=dt, radius=0.15)
        rates.append(s.robots[0].updates_per_s)
        reductions.append(s.robots[0].reduction)
    assert rates[0] == pytest.approx(2.0) and rates[1] == pytest.approx(2.0)
    assert reductions == [pytest.approx(0.8), pytest.approx(0.9)]


@pytest.mark.parametrize("block", [1, 7, 1 << 22])
def test_event_metrics_by_blocks_are_the_whole_logs(monkeypatch: pytest.MonkeyPatch, block: int) -> None:
    """The event metrics go through the log a block at a time (a 10,000-robot log's index arrays were 240 MB):
    every block size gives the counts, gaps and U_i taken from the whole log at once, here by plain loops."""
    import amphi_formation.metrics as metrics

    monkeypatch.setattr(metrics, "EVENT_BLOCK_ELEMENTS", block)
    rng = np.random.default_rng(5)
    N, n = 40, 6
    heads, tails = [0, 1, 2, 3, 4, 0, 2], [1, 2, 3, 4, 5, 5, 0]
    events = rng.random((N, len(heads))) < 0.3
    events[:, 4] = False  # an edge without events
    positions = np.zeros((N + 1, n, 3))
    positions[:, :, 0] = np.arange(n)
    s = summarize("t", list(range(1, n + 1)), heads, tails, heads, [0, 1, 2, 3], events, positions,
                  [TargetChange(0, np.zeros((len(heads), 3)))], dt=0.1, radius=0.15)
    for l, e in enumerate(s.edges):
        ks = np.flatnonzero(events[:, l])
        gaps = np.diff(ks)
        assert e.events == len(ks) and e.back_to_back == int(np.sum(gaps == 1))
        assert e.min_inter_event_s == (pytest.approx(0.1 * gaps.min()) if len(ks) > 1 else None)
    for r, i in zip(s.robots, [0, 1, 2, 3], strict=True):
        mine = [l for l, h in enumerate(heads) if h == i]
        assert r.updates == int(events[:, mine].any(axis=1).sum())
