"""The run metrics of DESIGN §2, one implementation for the batch engine, the ROS run and the bag report.

Inputs are the event log (which edge fired at which sample) and the ground-truth trajectory; the
time-driven baseline updates every controller at every one of the N samples.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from amphi_formation.control import norm3


@dataclass(frozen=True)
class TargetChange:
    """From sample ``start`` on, the target edge vectors are ``targets`` (m, 3), metres."""

    start: int
    targets: NDArray[np.float64]


@dataclass
class EdgeMetrics:
    edge: str  # "1<-2"
    sensed_by: int
    events: int
    min_inter_event_s: float | None  # None with fewer than two events
    back_to_back: int  # events one sample after the previous one (Zeno check)
    final_error_m: float  # ‖Δe_l‖ at t = T (state after the last sample)
    rms_error_m: float  # RMS of ‖Δe_l‖ over samples 0..N
    rms_tail_error_m: float  # RMS of ‖Δe_l‖ over the last quarter of the run


@dataclass
class RobotMetrics:
    robot: int
    updates: int  # U_i: distinct samples at which any edge headed by i fired
    periodic_updates: int  # N
    reduction: float  # 1 - U_i / N
    event_messages: int  # events sent by this robot (edges it senses)


@dataclass
class RunSummary:
    scenario: str
    samples: int
    dt: float
    edges: list[EdgeMetrics]
    robots: list[RobotMetrics]
    min_distance_m: float
    min_distance_time_s: float
    min_distance_pair: tuple[int, int]
    radius_m: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def total_events(self) -> int:
        return sum(e.events for e in self.edges)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)


def edge_error_norms(positions: NDArray[np.float64], heads: Sequence[int], tails: Sequence[int],
                     changes: Sequence[TargetChange]) -> NDArray[np.float64]:
    """‖Δe_l(t_k)‖ = ‖p_head - p_tail - e^e_l‖ for every sample state, shape (K, m), metres."""
    h, t = list(heads), list(tails)
    out = np.empty((positions.shape[0], len(h)))
    bounds = [c.start for c in changes[1:]] + [positions.shape[0]]
    for change, stop in zip(changes, bounds, strict=True):
        seg = positions[change.start:stop]
        out[change.start:stop] = norm3(seg[:, h] - seg[:, t] - change.targets[None])
    return out


def min_pair_distance(positions: NDArray[np.float64]) -> tuple[float, int, tuple[int, int]]:
    """Smallest centre distance over all pairs and samples: (metres, sample index, (index a, index b))."""
    n = positions.shape[1]
    best, best_k, best_pair = np.inf, 0, (0, 1)
    for a in range(n - 1):
        d = norm3(positions[:, a + 1:] - positions[:, a:a + 1])  # (K, n-a-1)
        flat = int(np.argmin(d))
        k, b = divmod(flat, d.shape[1])
        if d[k, b] < best:
            best, best_k, best_pair = float(d[k, b]), k, (a, a + 1 + b)
    return best, best_k, best_pair


def summarize(name: str, ids: Sequence[int], heads: Sequence[int], tails: Sequence[int],
              sensors: Sequence[int], controlled: Sequence[int], events: NDArray[np.bool_],
              positions: NDArray[np.float64], changes: Sequence[TargetChange], dt: float,
              radius: float) -> RunSummary:
    """Compute every metric from the event log ``events`` (N, m) and ground truth ``positions`` (N+1, n, 3).

    Robots and edges are given by 0-based indices; ``ids`` maps them to robot ids for display.
    """
    N, m = events.shape
    err = edge_error_norms(positions, heads, tails, changes)
    tail_from = (3 * err.shape[0]) // 4
    edges: list[EdgeMetrics] = []
    for l in range(m):
        ks = np.flatnonzero(events[:, l])
        gaps = np.diff(ks)
        edges.append(EdgeMetrics(
            edge=f"{ids[heads[l]]}<-{ids[tails[l]]}", sensed_by=int(ids[sensors[l]]), events=len(ks),
            min_inter_event_s=float(gaps.min() * dt) if len(gaps) else None,
            back_to_back=int(np.sum(gaps == 1)), final_error_m=float(err[-1, l]),
            rms_error_m=float(np.sqrt(np.mean(err[:, l] ** 2))),
            rms_tail_error_m=float(np.sqrt(np.mean(err[tail_from:, l] ** 2)))))
    robots: list[RobotMetrics] = []
    heads_arr, sensors_arr = np.asarray(heads), np.asarray(sensors)
    for i in controlled:
        mine = heads_arr == i
        updates = int(np.count_nonzero(events[:, mine].any(axis=1))) if mine.any() else 0
        robots.append(RobotMetrics(robot=int(ids[i]), updates=updates, periodic_updates=N,
                                   reduction=1.0 - updates / N if N else 0.0,
                                   event_messages=int(events[:, sensors_arr == i].sum())))
    dmin, kmin, (a, b) = min_pair_distance(positions)
    return RunSummary(name, N, dt, edges, robots, dmin, kmin * dt, (int(ids[a]), int(ids[b])), radius)


def format_table(s: RunSummary) -> str:
    """The summary as the plain-text tables ``simulate``, ``run`` and ``report`` print."""
    lines = [f"scenario {s.scenario}: N = {s.samples} samples of {s.dt:g} s (T = {s.samples * s.dt:g} s)", "",
             f"{'edge':>8} {'sensed_by':>9} {'events':>7} {'min gap [s]':>11} {'back2back':>9} "
             f"{'final |de| [m]':>14} {'rms |de| [m]':>12}"]
    for e in s.edges:
        gap = f"{e.min_inter_event_s:.3f}" if e.min_inter_event_s is not None else "-"
        lines.append(f"{e.edge:>8} {e.sensed_by:>9} {e.events:>7} {gap:>11} {e.back_to_back:>9} "
                     f"{e.final_error_m:>14.3e} {e.rms_error_m:>12.4f}")
    lines += ["", f"{'robot':>8} {'updates U':>9} {'periodic N':>10} {'reduction':>9} {'event msgs':>10}"]
    for r in s.robots:
        lines.append(f"{r.robot:>8} {r.updates:>9} {r.periodic_updates:>10} {100 * r.reduction:>8.1f}% "
                     f"{r.event_messages:>10}")
    clear = "ok" if s.min_distance_m > 2 * s.radius_m else "COLLISION"
    lines += ["", f"min pairwise distance {s.min_distance_m:.3f} m between robots {s.min_distance_pair[0]} and "
              f"{s.min_distance_pair[1]} at t = {s.min_distance_time_s:.2f} s (2r = {2 * s.radius_m:g} m: {clear})"]
    for key, value in s.extra.items():
        lines.append(f"{key}: {value}")
    return "\n".join(lines)
