"""The run metrics (docs/design.md §9), one implementation for the batch engine, the ROS run and the bag report.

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
from amphi_formation.obstacles import Obstacle, ObstacleArrays, surface_distance
from amphi_formation.state_metrics import BLOCK, ClosestPair, StateStream, StateSummary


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
    updates_per_s: float  # U_i / T, 1/s: the driving frequency per second of mission (the baseline: 1/dt)
    # cmd_vel (docs/design.md §21): samples at which its command changed (thruster re-drives), and the messages a
    # ROS run counted (realtime: changes and heartbeats) or an event-driven robot would send (batch engine,
    # lockstep); None where unknown (a bag without its commands)
    command_changes: int | None = None
    command_messages: int | None = None


@dataclass
class ObstacleClearance:
    """The closest any robot's sphere came to an obstacle: surface distance minus r (≤ 0: touched)."""

    clearance_m: float
    time_s: float
    robot: int  # robot id
    obstacle: int  # index in the scenario's ``obstacles``
    kind: str  # circle | sphere | wall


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
    obstacle_clearance: ObstacleClearance | None = None  # None: the scenario has no obstacles

    @property
    def total_events(self) -> int:
        return sum(e.events for e in self.edges)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunSummary:
        """Inverse of :meth:`to_dict` (e.g. a ``summary.json`` a sim node wrote); KeyError/TypeError if malformed."""
        a, b = d["min_distance_pair"]
        clearance = d.get("obstacle_clearance")
        return cls(scenario=str(d["scenario"]), samples=int(d["samples"]), dt=float(d["dt"]),
                   edges=[EdgeMetrics(**e) for e in d["edges"]], robots=[RobotMetrics(**r) for r in d["robots"]],
                   min_distance_m=float(d["min_distance_m"]), min_distance_time_s=float(d["min_distance_time_s"]),
                   min_distance_pair=(int(a), int(b)), radius_m=float(d["radius_m"]),
                   extra=dict(d.get("extra") or {}),
                   obstacle_clearance=None if clearance is None else ObstacleClearance(**clearance))


CHUNK_ELEMENTS = 1 << 15  # (samples × edges) per vectorized block: keeps the temporaries in cache
# (samples × edges) of the event log the event metrics take at once: a 10,000-robot run's log is (6000, 9999), and its
# whole index arrays (np.nonzero) and (N, B) update matrix were 240 MB of the run's peak
EVENT_BLOCK_ELEMENTS = 1 << 22


def edge_error_norms(positions: NDArray[np.float64], heads: Sequence[int], tails: Sequence[int],
                     changes: Sequence[TargetChange], first: int = 0) -> NDArray[np.float64]:
    """‖Δe_l(t_k)‖ = ‖p_head - p_tail - e^e_l‖ for every sample state, shape (K, m), metres; ``positions`` (K, n, 3)
    are the states ``first``..``first`` + K - 1 (the targets in force at each)."""
    h, t = np.asarray(heads, dtype=np.int64), np.asarray(tails, dtype=np.int64)
    K = positions.shape[0]
    out = np.empty((K, len(h)))
    bounds = [c.start for c in changes[1:]] + [first + K]
    step = max(1, CHUNK_ELEMENTS // max(len(h), 1))
    for change, stop in zip(changes, bounds, strict=True):
        for a in range(max(change.start, first), min(stop, first + K), step):
            seg = positions[a - first:min(a + step, stop) - first]
            out[a - first:a - first + len(seg)] = norm3(seg[:, h] - seg[:, t] - change.targets[None])
    return out


def min_pair_distance(positions: NDArray[np.float64]) -> tuple[float, int, tuple[int, int]]:
    """Smallest centre distance over all pairs and samples: (metres, sample index, (index a, index b)).

    Ties go to the lowest a, then the earliest sample, then the lowest b. Above ``MIN_DISTANCE_TREE_ABOVE`` robots a
    k-d tree lists the candidate pairs (``amphi_formation.state_metrics``), with the same result.
    """
    closest = ClosestPair(positions.shape[1])
    for a in range(0, positions.shape[0], BLOCK):
        closest.add(positions[a:a + BLOCK], a)
    return closest.best, closest.key[1], (closest.key[0], closest.key[2])


def update_moments(events: NDArray[np.bool_], heads: Sequence[int], controlled: Sequence[int]) -> NDArray[np.bool_]:
    """(N, len(controlled)) bool: the samples at which robot ``controlled[b]`` updates its command, i.e. at which an
    edge it heads fired (``events`` (N, m); ``heads`` the edges' head indices). U_i is the count of a column."""
    out = np.zeros((events.shape[0], len(controlled)), dtype=bool)
    ks, ls = np.nonzero(events)
    slot = _slots(heads, controlled)[np.asarray(heads, dtype=np.int64)[ls]]
    mine = slot >= 0
    out[ks[mine], slot[mine]] = True
    return out


def _slots(heads: Sequence[int], controlled: Sequence[int]) -> NDArray[np.int64]:
    """Controlled slot of each robot index (-1: not controlled), long enough for every head."""
    ctrl = np.asarray(controlled, dtype=np.int64)
    size = max(int(np.max(heads, initial=-1)), int(np.max(ctrl, initial=-1))) + 1
    slot = np.full(size, -1, dtype=np.int64)
    slot[ctrl] = np.arange(len(ctrl))
    return slot


def min_obstacle_clearance(positions: NDArray[np.float64], obstacles: Sequence[Obstacle], radius: float
                           ) -> tuple[float, int, int, int]:
    """Smallest surface distance minus ``radius`` over every robot, obstacle and state: (metres, sample index,
    robot index, obstacle index). Ties go to the lowest robot, then the earliest sample, then the lowest obstacle.
    """
    arrays = ObstacleArrays.of(obstacles)
    best, key = np.inf, (0, 0, 0)
    step = max(1, CHUNK_ELEMENTS // max(positions.shape[1] * len(arrays), 1))
    for a in range(0, positions.shape[0], step):
        clear = surface_distance(positions[a:a + step], arrays)[0] - radius  # (L, n, K)
        low = float(clear.min())
        if low <= best:
            ks, js, os = np.nonzero(clear == low)
            found = min(zip(js.tolist(), (ks + a).tolist(), os.tolist(), strict=True))
            key = found if low < best else min(key, found)
            best = low
    j, k, o = key
    return best, k, j, o


def summarize(name: str, ids: Sequence[int], heads: Sequence[int], tails: Sequence[int],
              sensors: Sequence[int], controlled: Sequence[int], events: NDArray[np.bool_],
              positions: NDArray[np.float64] | None, changes: Sequence[TargetChange], dt: float,
              radius: float, obstacles: Sequence[Obstacle] = (), states: StateSummary | None = None) -> RunSummary:
    """Compute every metric from the event log ``events`` (N, m) and ground truth ``positions`` (N+1, n, 3), or the
    state metrics ``states`` a run streamed instead of keeping its trajectory (``StateStream``; not with obstacles:
    their clearance needs the positions).

    Robots and edges are given by 0-based indices; ``ids`` maps them to robot ids for display.
    """
    N, m = events.shape
    if states is None:
        if positions is None:
            raise ValueError("summarize: needs the positions or their streamed state metrics")
        stream = StateStream(positions.shape[0], heads, tails, changes)
        stream.add_block(positions)
        states = stream.result()
    count, min_gap, back_to_back = _event_gaps(events)
    edges = [EdgeMetrics(
        edge=f"{ids[heads[l]]}<-{ids[tails[l]]}", sensed_by=int(ids[sensors[l]]), events=int(count[l]),
        min_inter_event_s=float(min_gap[l] * dt) if count[l] > 1 else None,
        back_to_back=int(back_to_back[l]), final_error_m=float(states.final_error[l]),
        rms_error_m=float(states.rms_error[l]), rms_tail_error_m=float(states.rms_tail_error[l])) for l in range(m)]
    robots: list[RobotMetrics] = []
    updates = _update_counts(events, heads, controlled)
    sent = np.bincount(np.asarray(sensors, dtype=np.int64), weights=count, minlength=max(controlled, default=0) + 1)
    for b, i in enumerate(controlled):
        robots.append(RobotMetrics(robot=int(ids[i]), updates=int(updates[b]), periodic_updates=N,
                                   reduction=1.0 - int(updates[b]) / N if N else 0.0,
                                   event_messages=int(sent[i]),
                                   updates_per_s=int(updates[b]) / (N * dt) if N else 0.0))
    clearance = None
    if obstacles:
        if positions is None:
            raise ValueError("summarize: the obstacle clearance needs the positions")
        c, kc, jc, oc = min_obstacle_clearance(positions, obstacles, radius)
        clearance = ObstacleClearance(c, kc * dt, int(ids[jc]), oc, obstacles[oc].kind)
    a, b = states.min_pair
    return RunSummary(name, N, dt, edges, robots, states.min_distance, states.min_sample * dt,
                      (int(ids[a]), int(ids[b])), radius, obstacle_clearance=clearance)


def _update_counts(events: NDArray[np.bool_], heads: Sequence[int], controlled: Sequence[int]) -> NDArray[np.int64]:
    """U_i (len(controlled),): ``update_moments`` counted per robot, a block of samples at a time."""
    step = max(1, EVENT_BLOCK_ELEMENTS // max(events.shape[1], 1))
    total = np.zeros(len(controlled), dtype=np.int64)
    for a in range(0, events.shape[0], step):
        total += np.count_nonzero(update_moments(events[a:a + step], heads, controlled), axis=0)
    return total


def _event_gaps(events: NDArray[np.bool_]) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Per edge (m,): events, the smallest gap between consecutive ones in samples (meaningful with two or more),
    and the gaps of exactly one sample (back to back); a block of edges at a time (each edge's gaps are its own)."""
    m = events.shape[1]
    count, back_to_back = np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.int64)
    min_gap = np.full(m, np.iinfo(np.int64).max, dtype=np.int64)
    step = max(1, EVENT_BLOCK_ELEMENTS // max(events.shape[0], 1))
    for a in range(0, m, step):
        block = events[:, a:a + step]
        width = block.shape[1]
        ls, ks = np.nonzero(block.T)  # by edge, then sample
        count[a:a + width] = np.bincount(ls, minlength=width)
        same = ls[1:] == ls[:-1]
        gaps, gap_edge = (ks[1:] - ks[:-1])[same], ls[1:][same]
        np.minimum.at(min_gap[a:a + width], gap_edge, gaps)
        back_to_back[a:a + width] = np.bincount(gap_edge[gaps == 1], minlength=width)
    return count, min_gap, back_to_back


def format_table(s: RunSummary) -> str:
    """The summary as the plain-text tables ``simulate``, ``run`` and ``report`` print."""
    lines = [f"scenario {s.scenario}: N = {s.samples} samples of {s.dt:g} s (T = {s.samples * s.dt:g} s)", "",
             f"{'edge':>8} {'sensed_by':>9} {'events':>7} {'min gap [s]':>11} {'back2back':>9} "
             f"{'final |de| [m]':>14} {'rms |de| [m]':>12}"]
    for e in s.edges:
        gap = f"{e.min_inter_event_s:.3f}" if e.min_inter_event_s is not None else "-"
        lines.append(f"{e.edge:>8} {e.sensed_by:>9} {e.events:>7} {gap:>11} {e.back_to_back:>9} "
                     f"{e.final_error_m:>14.3e} {e.rms_error_m:>12.4f}")
    lines += ["", f"{'robot':>8} {'updates U':>9} {'periodic N':>10} {'reduction':>9} {'event msgs':>10} "
              f"{'U/T [1/s]':>9} {'N/T [1/s]':>9} {'cmd changes':>11} {'cmd msgs':>8}"]
    for r in s.robots:
        lines.append(f"{r.robot:>8} {r.updates:>9} {r.periodic_updates:>10} {100 * r.reduction:>8.1f}% "
                     f"{r.event_messages:>10} {r.updates_per_s:>9.3f} {1 / s.dt if s.dt else 0.0:>9.3g} "
                     f"{_count(r.command_changes):>11} {_count(r.command_messages):>8}")
    clear = "ok" if s.min_distance_m > 2 * s.radius_m else "COLLISION"
    lines += ["", f"min pairwise distance {s.min_distance_m:.3f} m between robots {s.min_distance_pair[0]} and "
              f"{s.min_distance_pair[1]} at t = {s.min_distance_time_s:.2f} s (2r = {2 * s.radius_m:g} m: {clear})"]
    if (oc := s.obstacle_clearance) is not None:
        touch = "ok" if oc.clearance_m > 0.0 else "CONTACT"
        lines.append(f"min obstacle clearance {oc.clearance_m:.3f} m between robot {oc.robot} and obstacles"
                     f"[{oc.obstacle}] ({oc.kind}) at t = {oc.time_s:.2f} s ({touch})")
    lines += [format_extra(key, value) for key, value in s.extra.items()]
    return "\n".join(lines)


def _count(value: int | None) -> str:
    return "-" if value is None else str(value)


def format_extra(key: str, value: Any) -> str:
    """One ``summary.extra`` entry as a table line: ``wall_time_s: 0.24`` -> ``wall time: 0.24 s``."""
    unit = " s" if key.endswith("_s") else ""
    label = (key[:-2] if unit else key).replace("_", " ")
    return f"{label}: {value}{unit}"
