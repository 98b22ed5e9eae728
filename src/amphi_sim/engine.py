"""The batch engine: a whole scenario in one process, vectorized over robots, no ROS.

It runs the same robot-side ``FleetController`` (over every controlled robot at once) and the same simulated sensing
(``amphi_sim.sensing``), IMU (``amphi_sim.imu``), ``integrate`` and ``integrate_yaw`` as the simulator node, so it is
the reference a lockstep ROS run must equal. The robots' side of the heading (docs/design.md §16) is theirs: each
takes its yaw from its IMU reading or from dead reckoning of its own turn commands, never from the true heading.

Large fleets (more than ``NEIGHBOUR_SEARCH_ABOVE`` robots, exact sensing) do not build the dense (B, n, 3)
measurement array each sample: a k-d tree keeps a list of the pairs that can be inside the APF protection
distance (a Verlet list: pairs within d0 + skin, rebuilt when some robot has moved skin/2), and only those pairs
and the sensed edges' endpoints are measured (``FleetController.step_pairs``). Every quantity is computed
elementwise alike and summed in the same order, so this path gives the same bits as the dense one.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from amphi_formation.actuation import DEFAULT_HEARTBEAT_S, SendCounter, heartbeat_samples
from amphi_formation.assembly import initial_changes, make_controller
from amphi_formation.controller import FleetController, PairLayout
from amphi_formation.frames import (
    FixedYaw,
    advance_yaw,
    body_to_world,
    command_to_body,
    measurements_to_world,
    quaternion_to_yaw,
)
from amphi_formation.metrics import TargetChange
from amphi_formation.result import RunResult
from amphi_formation.scenario import Scenario, keeps_trajectory
from amphi_formation.state_metrics import StateStream
from amphi_sim.imu import SimulatedImu
from amphi_sim.plant import make_plant
from amphi_sim.sensing import SimulatedSensing, make_sensing
from amphi_sim.world import integrate, integrate_yaw, neighbour_pairs

NEIGHBOUR_SEARCH_ABOVE = 64  # robots: larger fleets with exact sensing use the k-d tree pair path
NEIGHBOUR_SKIN = 0.25  # m: the pair list holds the pairs within d0 + skin


class NeighbourPerception:
    """Ideal sensing restricted to the pairs that matter, for the batch engine at scale.

    Each sample it measures (``SimulatedSensing.measure_pairs``, then to the world frame like
    ``measurements_to_world``) the pairs of a ``PairLayout``: every sensed edge's endpoints as seen by its sensor,
    and every (observer, robot) pair within d0 + ``skin`` when the k-d tree was last queried. The tree is queried
    again as soon as some robot has moved more than skin/2 since, so the layout always holds every pair within d0.
    """

    def __init__(self, sc: Scenario, sensing: SimulatedSensing, ctrl: FleetController,
                 skin: float = NEIGHBOUR_SKIN) -> None:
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
        self._yaw_rows = FixedYaw(self.yaw[layout.rows])  # static headings: the trigonometry once per layout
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
    """Whether ``run_batch`` takes the k-d tree pair path for this scenario (not with a changing or estimated yaw, nor
    with the safety filter, which needs every robot's measurements)."""
    return sc.n > NEIGHBOUR_SEARCH_ABOVE and sc.sensing.spec.exact and sc.heading.static and not sc.safety.enabled


PROGRESS_EVERY = 16  # samples between two calls of run_batch's ``progress`` (a sample can take 30 ms: images)


def run_batch(sc: Scenario, trajectory: bool | None = None, progress: Callable[[int], None] | None = None
              ) -> RunResult:
    """Simulate ``sc`` for N = T/dt samples with the step order of docs/design.md §7.

    ``trajectory``: keep the positions and commands (default: ``amphi_formation.scenario.keeps_trajectory``); without
    them the state metrics are streamed (``amphi_formation.state_metrics``) and the result holds the summary, the
    events and the final state only. ``progress(k)``: called every ``PROGRESS_EVERY`` samples with the sample about
    to run. A KeyboardInterrupt during the samples of a run that keeps its trajectory returns the K < N samples
    completed (``result.samples``); a streamed run re-raises it.
    """
    return run_batch_with(sc, neighbour_search=uses_neighbour_search(sc), trajectory=trajectory, progress=progress)


def run_batch_with(sc: Scenario, *, neighbour_search: bool, trajectory: bool | None = None,
                   progress: Callable[[int], None] | None = None) -> RunResult:
    """``run_batch`` with the perception path chosen by the caller (both give the same bits)."""
    # One function on purpose (90 lines): the per-sample loop is Table I's step order (docs/design.md §7) over
    # local variables; split into calls, its order is harder to check against the design and every call costs
    # at 10,000 robots × 6000 samples.
    N, n, m = sc.samples, sc.n, sc.m
    controlled, scripted = sc.controlled, sc.scripted
    keep = keeps_trajectory(sc) if trajectory is None else trajectory
    yaw = sc.yaws()[controlled]  # true headings (B,)
    psi = yaw  # the robots' own estimates of them
    imu = SimulatedImu(sc) if sc.heading.source == "imu" else None
    ctrl = make_controller(sc, controlled)
    sensing = make_sensing(sc)
    pairs = NeighbourPerception(sc, sensing, ctrl) if neighbour_search else None
    plant = make_plant(sc)  # None: the kinematic model (docs/design.md §15.3)
    idx = _index(controlled)
    B = len(controlled)
    positions = np.empty((N + 1, n, 3)) if keep else None
    p = sc.initial_positions()
    # the heading history is part of the trajectory: (N+1, B) float64 is another 480 MB at 10,000 robots x 6000 samples
    yaws = np.empty((N + 1, B)) if keep else None
    if yaws is not None:
        yaws[0] = yaw
    events = np.zeros((N, m), dtype=bool)
    commands = np.empty((N, B, 3)) if keep else None
    missing = np.zeros(m, dtype=np.int64)
    filtered = np.zeros((N, len(controlled)), dtype=bool) if sc.safety.enabled else None
    changes = initial_changes(sc)
    stream = None if keep else StateStream(N + 1, sc.edge_set.heads.tolist(), sc.edge_set.tails.tolist(), changes)
    sends = SendCounter(B, heartbeat_samples(DEFAULT_HEARTBEAT_S, sc.dt))  # what cmd_vel would carry (§21)
    last_u: NDArray[np.float64] | None = None
    cmd_body = np.zeros((B, 3))
    psi_fixed, yaw_fixed = _Fixed(psi), _Fixed(yaw)  # cos/sin while the heading arrays stay the same objects
    done, p_done = 0, p  # samples completed, and the state after them (Ctrl-C keeps those)
    try:
        for k in range(N):
            if progress is not None and k % PROGRESS_EVERY == 0:
                progress(k)
            if stream is not None:
                stream.add(p)
            elif positions is not None:
                positions[k] = p
            if (reshape := sc.reshape_at.get(k)) is not None:
                ctrl.set_targets(reshape.targets, k)
                changes.append(TargetChange(k, reshape.targets))
            if imu is not None:
                psi = quaternion_to_yaw(imu.read(yaw))
            if pairs is None:
                rel_body, valid = sensing.measure(p, yaw)
                out = ctrl.step(k, measurements_to_world(rel_body, psi), valid, psi)
            else:
                out = ctrl.step_pairs(k, *pairs.measure(p))
            if len(out.fired):
                events[k, out.fired] = True
            if len(out.missing):
                missing[out.missing] += 1
            if commands is not None:
                commands[k] = out.u
            if filtered is not None and out.filtered is not None:
                filtered[k] = out.filtered
            # the controller hands back the same array while the command holds; with an unchanged heading and no turn
            # the body-frame command is then the one of the last sample (and nothing changed for cmd_vel)
            if out.u is not last_u or out.rate is not None or imu is not None:
                if psi is not psi_fixed.yaw_of:
                    psi_fixed = _Fixed(psi)
                cmd_body = command_to_body(out.u, psi_fixed.yaw)
                sends.add(k, cmd_body, out.rate)
                last_u = out.u
            if yaw is not yaw_fixed.yaw_of:
                yaw_fixed = _Fixed(yaw)
            p = integrate(p, idx, cmd_body, yaw if plant is not None else yaw_fixed.yaw, scripted, sc, (k + 1) * sc.dt,
                          plant)
            if out.rate is not None:
                yaw = integrate_yaw(yaw, out.rate, sc.dt)
                psi = psi if imu is not None else advance_yaw(psi, out.rate, sc.dt)  # dead reckoning
            if yaws is not None:
                yaws[k + 1] = yaw
            done, p_done = k + 1, p
    except KeyboardInterrupt:
        if positions is None or done == 0:  # streamed metrics cover whole runs only; no sample: nothing to keep
            raise
        N, p = done, p_done
        positions[N] = p
        events, commands = events[:N], None if commands is None else commands[:N]
        yaws = None if yaws is None else yaws[:N + 1]
        filtered = None if filtered is None else filtered[:N]
        changes = [c for c in changes if c.start < N]
        positions = positions[:N + 1]
    if stream is not None:
        stream.add(p)
    elif positions is not None:
        positions[N] = p
    result = RunResult(sc, positions, events, changes, commands=commands, missing=missing, yaws=yaws,
                       lost=_lost_samples(ctrl, m), command_messages=sends.messages(N), command_changes=sends.changes,
                       states=None if stream is None else stream.result(), final_positions=p, filtered=filtered)
    return result


class _Fixed:
    """The cos and sin of a heading array of the run (``FixedYaw``), valid while the run holds that same array
    object: the engine replaces its heading arrays when they change and never writes into them."""

    def __init__(self, yaw: NDArray[np.float64]) -> None:
        self.yaw_of = yaw
        self.yaw = FixedYaw(yaw)


def _index(controlled: list[int]) -> NDArray[np.int64] | slice:
    """The controlled robots as an index: a slice when they are the first B robots (a view, not a gather)."""
    if controlled == list(range(len(controlled))):
        return slice(0, len(controlled))
    return np.asarray(controlled, dtype=np.int64)


def _lost_samples(ctrl: FleetController, m: int) -> NDArray[np.int64] | None:
    """Samples each edge spent lost (docs/design.md §17), (m,); None when the rule is off."""
    if ctrl.lost_edges is None:
        return None
    out = np.zeros(m, dtype=np.int64)
    out[ctrl.sensed] = ctrl.lost_edges.lost_samples
    return out
