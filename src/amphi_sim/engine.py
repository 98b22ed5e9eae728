"""The batch engine: a whole scenario in one process, vectorized over robots, no ROS.

It runs the same robot-side ``FleetController`` (over every controlled robot at once) and the same
``SensingModel``/``integrate`` as the simulator node, so it is the reference a lockstep ROS run must equal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from amphi_formation.controller import FleetController
from amphi_formation.metrics import RunSummary, TargetChange, summarize
from amphi_formation.scenario import Scenario
from amphi_sim.world import SensingModel, command_to_body, integrate, measurements_to_world

SCHEDULE_EPS = 1e-9  # s: a reshape at time t applies from the first sample t_k >= t


@dataclass
class BatchResult:
    """Everything one batch run produced."""

    scenario: Scenario
    positions: NDArray[np.float64]  # (N+1, n, 3) ground truth, metres
    events: NDArray[np.bool_]  # (N, m) edge l fired at sample k
    commands: NDArray[np.float64]  # (N, B, 3) world-frame velocity of each controlled robot, m/s
    changes: list[TargetChange]
    missing: NDArray[np.int64]  # (m,) samples at which a sensed edge had no measurement
    summary: RunSummary


def make_controller(sc: Scenario, robots: list[int]) -> FleetController:
    """The robot-side controller for the given robot indices, from the scenario."""
    return FleetController(robots=robots, n=sc.n, edges=sc.edge_set, target_edges=sc.target_edges(),
                           trigger_params=sc.trigger, apf=sc.apf, omega=sc.omega, u_max=sc.u_max, dt=sc.dt,
                           order=sc.order)


def schedule_sample(sc: Scenario, time_s: float) -> int:
    """The sample index at which a reshape scheduled at ``time_s`` takes effect."""
    return int(np.ceil(time_s / sc.dt - SCHEDULE_EPS))


def summarize_run(sc: Scenario, events: NDArray[np.bool_], positions: NDArray[np.float64],
                  changes: list[TargetChange]) -> RunSummary:
    """The metrics of a run of this scenario (shared by the batch engine, ROS runs and bag reports)."""
    es = sc.edge_set
    return summarize(sc.name, sc.ids, es.heads.tolist(), es.tails.tolist(), es.sensors.tolist(),
                     sc.controlled, events, positions, changes, sc.dt, sc.apf.r)


def run_batch(sc: Scenario) -> BatchResult:
    """Simulate ``sc`` for N = T/dt samples with the DESIGN §2 step order."""
    N, n, m = sc.samples, sc.n, sc.m
    controlled = sc.controlled
    scripted = [k for k in range(n) if k not in controlled]
    yaw = sc.yaws()[controlled]
    ctrl = make_controller(sc, controlled)
    sensing = SensingModel(sc)
    positions = np.empty((N + 1, n, 3))
    positions[0] = sc.initial_positions()
    events = np.zeros((N, m), dtype=bool)
    commands = np.empty((N, len(controlled), 3))
    missing = np.zeros(m, dtype=np.int64)
    changes = [TargetChange(0, ctrl.target_edges.copy())]
    reshapes = {schedule_sample(sc, step.time): np.array(step.states) for step in sc.schedule}
    p = positions[0]
    for k in range(N):
        if k in reshapes and k > 0:
            ctrl.set_targets(sc.target_edges(reshapes[k]))
            changes.append(TargetChange(k, ctrl.target_edges.copy()))
        rel_body, valid = sensing.measure(p)
        out = ctrl.step(k, measurements_to_world(rel_body, yaw), valid)
        events[k, out.fired] = True
        missing[out.missing] += 1
        commands[k] = out.u
        p = integrate(p, controlled, command_to_body(out.u, yaw), yaw, scripted, sc, (k + 1) * sc.dt)
        positions[k + 1] = p
    summary = summarize_run(sc, events, positions, changes)
    return BatchResult(sc, positions, events, commands, changes, missing, summary)
