"""Whole-scenario bounds (``amphi_formation.limits``): what a run of the scenario would record, how large its scene
is against the wire's bound on relative positions, and its first command against the simulator's bound on speed.
Called by the loader, so ``check``, ``simulate``, ``run`` and the nodes refuse the same scenarios, before anything
runs."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from amphi_formation.fields import ScenarioError
from amphi_formation.limits import KEEP_TRAJECTORY_BYTES, MAX_RELATIVE_M, MAX_RUN_BYTES, MAX_SPEED_M_S
from amphi_formation.paths import scripted_position
from amphi_formation.scenario.schema import Scenario

MAX_SCENE_M = MAX_RELATIVE_M / 2
"""Diagonal of the box holding every start, scripted path and target slot (m): a relative position in that box is
at most its diagonal, an edge error at most twice it, so neither can reach the wire's bound."""
PATH_SAMPLES = 65  # points per scripted path at which its extent is taken (the ends of a linear path exactly)
PATH_EVALUATIONS = 200_000  # at most this many path evaluations in all (fewer points per path in large fleets)


def trajectory_bytes(samples: int, n: int, controlled: int) -> int:
    """Bytes of a run's positions (N+1, n, 3), commands (N+1, B, 3) and headings (N+1, B) as float64."""
    return 8 * (samples + 1) * (3 * n + 4 * controlled)


def keeps_trajectory(sc: Scenario) -> bool:
    """Whether the batch engine keeps this scenario's positions, commands and headings by default (``run_batch``): when
    they fit in ``KEEP_TRAJECTORY_BYTES``, or always with obstacles (their clearance metric needs the positions)."""
    return bool(sc.obstacles) or trajectory_bytes(sc.samples, sc.n, len(sc.controlled)) <= KEEP_TRAJECTORY_BYTES


def run_bytes(samples: int, n: int, controlled: int, m: int, keep_trajectory: bool = True) -> int:
    """Estimated bytes a run records: events (N, m) as bool, and if it keeps its trajectory, positions and
    commands as float64 (:func:`trajectory_bytes`) and one float64 per edge and sample for the metrics."""
    events = samples * m
    if not keep_trajectory:
        return events
    return trajectory_bytes(samples, n, controlled) + events + 8 * (samples + 1) * m


def check_bounds(sc: Scenario, keep_trajectory: bool | None = None) -> None:
    """Raise ``ScenarioError`` when a run would not fit in memory or its scene exceeds ``MAX_SCENE_M``.

    ``keep_trajectory``: whether the run keeps positions, commands and per-sample metrics (None: as the batch
    engine decides, :func:`keeps_trajectory`; the loader's check, so ``check``, ``simulate`` and the nodes refuse
    the same scenarios). A consumer that always keeps them (the ROS sim) checks again with True:
    :func:`check_recording`."""
    check_recording(sc, keeps_trajectory(sc) if keep_trajectory is None else keep_trajectory)
    with np.errstate(over="ignore", invalid="ignore"):  # a coordinate of 1e300: inf and NaN are refused below
        _check_scene(sc)
    _check_first_command(sc)


def check_recording(sc: Scenario, keep_trajectory: bool = True) -> None:
    """Raise ``ScenarioError("duration", ...)`` when what a run of ``sc`` records (:func:`run_bytes`) exceeds
    ``MAX_RUN_BYTES``."""
    need = run_bytes(sc.samples, sc.n, len(sc.controlled), sc.m, keep_trajectory)
    if need > MAX_RUN_BYTES:
        raise ScenarioError("duration", f"a run of {sc.samples:,} samples of {sc.n} robots and {sc.m} edges would "
                            f"record about {need / 2**30:.1f} GiB, more than {MAX_RUN_BYTES / 2**30:g} GiB: "
                            "shorten it or raise dt")


def _check_first_command(sc: Scenario) -> None:
    """Without ``u_max``, the first command (every edge fires at t = 0: u_i = -ω Σ_l Δe_l(0) over the edges robot i
    heads) must stay within the simulator's plausibility bound, or every command of the run would be rejected."""
    if sc.u_max is not None or not sc.m:
        return
    es = sc.edge_set
    p = sc.initial_positions()
    error = p[es.heads] - p[es.tails] - sc.target_edges()
    u = np.zeros((sc.n, 3))
    np.add.at(u, es.heads, error)
    speed = sc.omega * np.linalg.norm(u, axis=1)
    worst = int(np.argmax(speed))
    if speed[worst] > MAX_SPEED_M_S:
        raise ScenarioError("u_max", f"robot {sc.ids[worst]} would start at {speed[worst]:.4g} m/s (ω·|Σ Δe_l(0)| "
                            f"over its edges), above the simulator's bound of {MAX_SPEED_M_S:g} m/s for a scenario "
                            "without u_max: set u_max or start closer to the formation")


def _diagonal(points: NDArray[np.float64]) -> float:
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def _too_large(field: str, what: str, span: float) -> ScenarioError:
    return ScenarioError(field, f"{what} span {span:.4g} m, more than {MAX_SCENE_M:g} m: relative positions and "
                         f"edge errors would exceed the wire's bound of {MAX_RELATIVE_M:g} m (the robots would reject "
                         "every measurement)")


def _scripted_points(sc: Scenario) -> list[tuple[int, NDArray[np.float64]]]:
    """(robot index, its positions (k, 3) along its path over [0, T]) for every scripted robot."""
    if not sc.scripted:
        return []
    k = max(2, min(PATH_SAMPLES, PATH_EVALUATIONS // len(sc.scripted)))
    times = np.linspace(0.0, sc.duration, k)
    starts = sc.initial_positions()
    out = []
    for i in sc.scripted:
        path = sc.robots[i].path
        out.append((i, np.array([scripted_position(path, starts[i], float(t)) for t in times])))
    return out


def _check_scene(sc: Scenario) -> None:
    """Starts, then scripted paths, then target slots (anchored at every position of the main joint): the first
    that makes the scene too large is named."""
    starts = sc.initial_positions()
    if not (span := _diagonal(starts)) <= MAX_SCENE_M:  # NaN-safe: inf - inf is NaN
        far = int(np.argmax(np.linalg.norm(starts - np.median(starts, axis=0), axis=1)))
        raise _too_large(f"robots[{far}].position", "the start positions", span)
    lo, hi = starts.min(axis=0), starts.max(axis=0)
    anchors = [starts[sc.index(sc.main_joint)][None, :]]
    for i, pts in _scripted_points(sc):
        lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
        if not (span := float(np.linalg.norm(hi - lo))) <= MAX_SCENE_M:
            raise _too_large(f"robots[{i}].path", "the starts and scripted paths", span)
        if sc.ids[i] == sc.main_joint:
            anchors.append(pts)
    anchor = np.concatenate(anchors)
    for k, states in enumerate([None, *(np.array(step.states) for step in sc.schedule)]):
        slots = sc.target_positions(states)
        t_lo, t_hi = anchor.min(axis=0) + slots.min(axis=0), anchor.max(axis=0) + slots.max(axis=0)
        lo, hi = np.minimum(lo, t_lo), np.maximum(hi, t_hi)
        if not (span := float(np.linalg.norm(hi - lo))) <= MAX_SCENE_M:
            field = "formation.links" if k == 0 else f"formation.schedule[{k - 1}]"
            raise _too_large(field, "the starts and the target formation", span)
