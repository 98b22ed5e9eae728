"""The batch engine: a whole scenario in one process, vectorized over robots, no ROS.

It runs the same robot-side ``FleetController`` (over every controlled robot at once) and the same
``SensingModel``/``integrate`` as the simulator node, so it is the reference a lockstep ROS run must equal.

Large fleets (more than ``NEIGHBOUR_SEARCH_ABOVE`` robots, ideal sensing) do not build the dense (B, n, 3)
measurement array each sample: a k-d tree keeps a list of the pairs that can be inside the APF protection
distance (a Verlet list: pairs within d0 + skin, rebuilt when some robot has moved skin/2), and only those pairs
and the sensed edges' endpoints are measured (``FleetController.step_pairs``). Every quantity is computed
elementwise alike and summed in the same order, so this path gives the same bits as the dense one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from amphi_formation.control import body_to_world
from amphi_formation.controller import FleetController, PairLayout
from amphi_formation.metrics import RunSummary, TargetChange, summarize
from amphi_formation.scenario import Scenario
from amphi_sim.world import SensingModel, command_to_body, integrate, measurements_to_world, neighbour_pairs

SCHEDULE_EPS = 1e-9  # s: a reshape at time t applies from the first sample t_k >= t
NEIGHBOUR_SEARCH_ABOVE = 64  # robots: larger fleets with ideal sensing use the k-d tree pair path
NEIGHBOUR_SKIN = 0.25  # m: the pair list holds the pairs within d0 + skin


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
                           order=sc.order, feedforward=sc.feedforward_spec())


def schedule_sample(sc: Scenario, time_s: float) -> int:
    """The sample index at which a reshape scheduled at ``time_s`` takes effect."""
    return int(np.ceil(time_s / sc.dt - SCHEDULE_EPS))


def summarize_run(sc: Scenario, events: NDArray[np.bool_], positions: NDArray[np.float64],
                  changes: list[TargetChange]) -> RunSummary:
    """The metrics of a run of this scenario (shared by the batch engine, ROS runs and bag reports)."""
    es = sc.edge_set
    return summarize(sc.name, sc.ids, es.heads.tolist(), es.tails.tolist(), es.sensors.tolist(),
                     sc.controlled, events, positions, changes, sc.dt, sc.apf.r)


class NeighbourPerception:
    """Ideal sensing restricted to the pairs that matter, for the batch engine at scale.

    Each sample it measures (``SensingModel.measure_pairs``, then to the world frame like
    ``measurements_to_world``) the pairs of a ``PairLayout``: every sensed edge's endpoints as seen by its sensor,
    and every (observer, robot) pair within d0 + ``skin`` when the k-d tree was last queried. The tree is queried
    again as soon as some robot has moved more than skin/2 since, so the layout always holds every pair within d0.
    """

    def __init__(self, sc: Scenario, sensing: SensingModel, ctrl: FleetController, skin: float = NEIGHBOUR_SKIN):
        self.n = sc.n
        self.observers = list(sc.controlled)
        self.sensing = sensing
        self.yaw = sc.yaws()[self.observers]
        rows, cols = ctrl.endpoint_pairs()
        self._edge_keys = np.unique(rows * self.n + cols)
        self.apf_on = sc.apf.variant != "off"
        self.skin = skin
        # Conservative margins: tree distances and the measured (rotated) distances differ by a few ulps.
        self.radius = (sc.apf.d0 + skin) * (1.0 + 1e-9) + 1e-12
        self._move2 = (0.5 * skin) ** 2 * (1.0 - 1e-9)
        self._ref: NDArray[np.float64] | None = None
        self.layout = self._layout(self._edge_keys)
        self.rebuilds = 0

    def _layout(self, keys: NDArray[np.int64]) -> PairLayout:
        layout = PairLayout(keys // self.n, keys % self.n)
        self._yaw_rows = self.yaw[layout.rows]
        return layout

    def measure(self, positions: NDArray[np.float64]) -> tuple[PairLayout, NDArray[np.float64], NDArray[np.bool_]]:
        """The layout and, for its pairs, world-frame p_j - p_i (P, 3) metres and visibility (P,)."""
        if self.apf_on and (self._ref is None or float(((positions - self._ref) ** 2).sum(axis=1).max()) > self._move2):
            rows, cols = neighbour_pairs(positions, self.observers, self.radius)
            self.layout = self._layout(np.union1d(self._edge_keys, rows * self.n + cols))
            self._ref = positions.copy()
            self.rebuilds += 1
        rel_body, valid = self.sensing.measure_pairs(positions, self.layout.rows, self.layout.cols)
        return self.layout, body_to_world(rel_body, self._yaw_rows), valid


def uses_neighbour_search(sc: Scenario) -> bool:
    """Whether ``run_batch`` takes the k-d tree pair path for this scenario."""
    return sc.n > NEIGHBOUR_SEARCH_ABOVE and sc.sensing == "ideal"


def run_batch(sc: Scenario) -> BatchResult:
    """Simulate ``sc`` for N = T/dt samples with the DESIGN §2 step order."""
    return run_batch_with(sc, neighbour_search=uses_neighbour_search(sc))


def run_batch_with(sc: Scenario, *, neighbour_search: bool) -> BatchResult:
    """``run_batch`` with the perception path chosen by the caller (both give the same bits)."""
    N, n, m = sc.samples, sc.n, sc.m
    controlled = sc.controlled
    is_controlled = set(controlled)
    scripted = [k for k in range(n) if k not in is_controlled]
    yaw = sc.yaws()[controlled]
    ctrl = make_controller(sc, controlled)
    sensing = SensingModel(sc)
    pairs = NeighbourPerception(sc, sensing, ctrl) if neighbour_search else None
    idx = np.asarray(controlled, dtype=np.int64)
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
        if pairs is None:
            rel_body, valid = sensing.measure(p)
            out = ctrl.step(k, measurements_to_world(rel_body, yaw), valid)
        else:
            out = ctrl.step_pairs(k, *pairs.measure(p))
        if len(out.fired):
            events[k, out.fired] = True
        if len(out.missing):
            missing[out.missing] += 1
        commands[k] = out.u
        p = integrate(p, idx, command_to_body(out.u, yaw), yaw, scripted, sc, (k + 1) * sc.dt)
        positions[k + 1] = p
    summary = summarize_run(sc, events, positions, changes)
    return BatchResult(sc, positions, events, commands, changes, missing, summary)
