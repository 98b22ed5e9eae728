"""What a scenario makes of the core: the robot-side controller of some robots and the metrics of a run.

The robot node (one robot), the simulator and the batch engine (every controlled robot) and the bag report all build
these here, so there is one way from a scenario to a ``FleetController`` and one to a ``RunSummary``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from amphi_formation.controller import FleetController
from amphi_formation.metrics import RunSummary, TargetChange, summarize
from amphi_formation.safety import SafetyFilter
from amphi_formation.scenario import Scenario
from amphi_formation.state_metrics import StateSummary


def make_controller(sc: Scenario, robots: Sequence[int]) -> FleetController:
    """The robot-side controller (edge sensing -> trigger -> control, the optional turn law, lost-edge rule and safety
    filter) of the robots with these indices."""
    heading = sc.heading if sc.heading.control else None
    rigs = [sc.robot_rigs(sc.ids[i]) for i in robots] if heading is not None else []
    safety = None
    if sc.safety.enabled:  # each robot starts its dead reckoning at its scenario start position
        safety = SafetyFilter(sc.safety, sc.n, sc.initial_positions()[list(robots)], sc.apf.r, sc.dt, sc.u_max,
                              sc.obstacles)
    return FleetController(robots=list(robots), n=sc.n, edges=sc.edge_set, target_edges=sc.target_edges(),
                           trigger_policy=sc.trigger, apf=sc.apf, omega=sc.omega, u_max=sc.u_max, dt=sc.dt,
                           order=sc.order, feedforward=sc.feedforward_spec(), heading=heading, rigs=rigs,
                           lost_after=sc.lost_after, safety=safety, restart_on_reshape=sc.restart_threshold,
                           deadband=sc.command_deadband)


def initial_changes(sc: Scenario) -> list[TargetChange]:
    """The target-change log of a run at its start: the scenario's initial targets from sample 0."""
    return [TargetChange(0, sc.target_edges())]


def summarize_run(sc: Scenario, events: NDArray[np.bool_], positions: NDArray[np.float64] | None,
                  changes: Sequence[TargetChange], states: StateSummary | None = None) -> RunSummary:
    """The metrics (docs/design.md §9) of a run of this scenario: events (N, m), ground truth (N+1, n, 3) m (or the
    state metrics the run streamed instead)."""
    es = sc.edge_set
    return summarize(sc.name, sc.ids, es.heads.tolist(), es.tails.tolist(), es.sensors.tolist(),
                     sc.controlled, events, positions, changes, sc.dt, sc.apf.r, sc.obstacles, states)
