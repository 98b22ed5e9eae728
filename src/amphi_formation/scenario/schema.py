"""The validated scenario (docs/design.md §1-§4) and everything derived from it, each built once.

A ``Scenario`` is immutable; derived structures (graph, edge index arrays, the solved linkage, the reshape schedule,
the rigs of each robot type) are computed on first use and cached, so the robot node, the simulator, the batch engine
and the report all read the same objects instead of rebuilding them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from amphi_formation.control import ApfParams
from amphi_formation.controller import EdgeSet, FeedForward
from amphi_formation.fields import ScenarioError
from amphi_formation.graph import DirectedGraph
from amphi_formation.heading import HeadingSpec
from amphi_formation.linkage import Link, LinkageSolution, solve_linkage, target_edge_vectors
from amphi_formation.obstacles import Obstacle
from amphi_formation.safety import SafetyParams
from amphi_formation.sensing import SensingConfig
from amphi_formation.sensing.rigs import RIG_FACTORIES, StereoRig
from amphi_formation.thrusters import ThrusterSpec, thrusters_of
from amphi_formation.triggers import TriggerPolicy

SCHEDULE_EPS = 1e-9  # s: a reshape at time t applies from the first sample t_k >= t (docs/design.md §7)


@dataclass(frozen=True)
class RobotSpec:
    """One robot of the scenario."""

    id: int
    type: str
    controlled: bool
    position: tuple[float, float, float]  # m, initial position (world)
    yaw: float  # rad, initial heading (constant unless the heading law turns it: docs/design.md §16)
    path: Mapping[str, Any]  # scripted robots: {kind: <amphi_formation.paths.PATH_KINDS>, ...}


@dataclass(frozen=True)
class EdgeSpec:
    """Edge head <- tail (robot ids), measured by ``sensed_by``."""

    head: int
    tail: int
    sensed_by: int


@dataclass(frozen=True)
class LinkSpec:
    """A virtual link between robot ids (see ``amphi_formation.linkage.Link``)."""

    parent: int
    child: int
    alpha: float  # rad
    beta: float  # m
    side: float  # -1 left, +1 right
    dz: float  # m


@dataclass(frozen=True)
class ReshapeStep:
    """At ``time`` (s) the link states become ``states`` ((L, 2): α, β per link, in link order)."""

    time: float
    states: tuple[tuple[float, float], ...]


@dataclass(frozen=True, eq=False)
class Reshape:
    """A scheduled formation change as the run applies it: from sample ``sample`` on, link states ``states``
    (L, 2) and target edge vectors ``targets`` (m, 3), metres."""

    sample: int
    states: NDArray[np.float64]
    targets: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario plus the quantities derived from it."""

    name: str
    description: str
    duration: float  # s
    dt: float  # s
    seed: int
    order: str
    omega: float
    u_max: float | None  # m/s
    allow_gamma_above_bound: bool
    trigger: TriggerPolicy
    apf: ApfParams
    sensing: SensingConfig
    robot_types: dict[str, dict[str, Any]]
    robots: list[RobotSpec]
    edges: list[EdgeSpec]
    links: list[LinkSpec]
    main_joint: int
    schedule: list[ReshapeStep]
    raw: dict[str, Any] = field(repr=False)
    source: str = ""
    feedforward_mode: str = "none"  # none | targets | all (see ``feedforward_spec``)
    feedforward_tau: float = 1.0  # s, time constant of the tail velocity estimate
    heading: HeadingSpec = field(default_factory=HeadingSpec)  # yaw source, turn law, IMU model (§16)
    lost_after: float | None = None  # s: an edge unmeasured this long is dropped until seen again (§17); None: never
    warnings: tuple[str, ...] = ()  # valid but suspicious (``amphi check`` prints them)
    plant: str = "kinematic"  # kinematic (p' = u) | drag (thrust -> velocity through drag, docs/design.md §15.3)
    obstacles: tuple[Obstacle, ...] = ()  # static obstacles (docs/design.md §19)
    safety: SafetyParams = field(default_factory=SafetyParams)  # the safety filter (docs/design.md §18): none
    restart_threshold: bool = True  # a reshape restarts the threshold's time origin (docs/design.md §4.4)
    command_deadband: float = 0.0  # m/s: send-on-delta of the commands (docs/design.md §21.1); 0: off

    # ---- sizes and indices ----------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.robots)

    @property
    def m(self) -> int:
        return len(self.edges)

    @property
    def samples(self) -> int:
        """N = T/dt control samples."""
        return round(self.duration / self.dt)

    @cached_property
    def ids(self) -> list[int]:
        return [r.id for r in self.robots]

    @cached_property
    def _index_of(self) -> dict[int, int]:
        return {r.id: k for k, r in enumerate(self.robots)}

    def index(self, robot_id: int) -> int:
        """Internal 0-based index of a robot id."""
        try:
            return self._index_of[robot_id]
        except KeyError:
            raise ValueError(f"{robot_id} is not a robot id") from None

    @cached_property
    def controlled(self) -> list[int]:
        """Indices of controlled robots."""
        return [k for k, r in enumerate(self.robots) if r.controlled]

    @cached_property
    def scripted(self) -> list[int]:
        """Indices of scripted robots (moved along their paths by the simulator)."""
        return [k for k, r in enumerate(self.robots) if not r.controlled]

    # ---- graph ----------------------------------------------------------------------------------
    @cached_property
    def edge_set(self) -> EdgeSet:
        return EdgeSet(np.array([self.index(e.head) for e in self.edges], dtype=np.int64),
                       np.array([self.index(e.tail) for e in self.edges], dtype=np.int64),
                       np.array([self.index(e.sensed_by) for e in self.edges], dtype=np.int64))

    @cached_property
    def graph(self) -> DirectedGraph:
        es = self.edge_set
        return DirectedGraph.from_edges(self.n, list(zip(es.heads.tolist(), es.tails.tolist(), strict=True)))

    # ---- formation ------------------------------------------------------------------------------
    def link_states(self) -> NDArray[np.float64]:
        """Initial link states, shape (L, 2): α, β."""
        return np.array([[lk.alpha, lk.beta] for lk in self.links], dtype=float).reshape(-1, 2)

    def solve_links(self, states: NDArray[np.float64] | None = None) -> LinkageSolution:
        """The linkage solved for the given link states (L, 2) (default: the initial ones, cached)."""
        if states is None:
            return self._initial_solution
        return self._solve(np.asarray(states, dtype=float))

    @cached_property
    def _initial_solution(self) -> LinkageSolution:
        return self._solve(self.link_states())

    def _solve(self, states: NDArray[np.float64]) -> LinkageSolution:
        links = [Link(self.index(lk.parent), self.index(lk.child), float(a), float(b), lk.side, lk.dz)
                 for lk, (a, b) in zip(self.links, states, strict=True)]
        return solve_linkage(self.n, links, self.index(self.main_joint))

    def target_edges(self, states: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """e^e_l for the given link states (default: the initial ones), shape (m, 3), metres."""
        es = self.edge_set
        return target_edge_vectors(self.solve_links(states).positions, es.heads.tolist(), es.tails.tolist())

    def linkage_residual(self, states: NDArray[np.float64] | None = None) -> tuple[float, tuple[int, ...]]:
        """Largest cycle mismatch of the links (m) and the robot ids on that cycle."""
        sol = self.solve_links(states)
        return sol.residual, tuple(self.ids[v] for v in sol.worst_cycle)

    def target_positions(self, states: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Target positions relative to the main joint, shape (n, 3), metres."""
        return self.solve_links(states).positions

    def schedule_sample(self, time_s: float) -> int:
        """The sample index at which a reshape scheduled at ``time_s`` takes effect (the first t_k ≥ time_s)."""
        return int(np.ceil(time_s / self.dt - SCHEDULE_EPS))

    @cached_property
    def reshapes(self) -> tuple[Reshape, ...]:
        """The formation schedule as the run applies it (sample > 0, in time order)."""
        out = []
        for step in self.schedule:
            states = np.array(step.states, dtype=float)
            targets = self.target_edges(states)
            states.flags.writeable = targets.flags.writeable = False  # shared by every reader of the schedule
            out.append(Reshape(self.schedule_sample(step.time), states, targets))
        return tuple(r for r in out if r.sample > 0)

    def threshold_origin(self, k: int) -> int:
        """The sample of the threshold's time origin in force at sample k: 0, or with ``restart_threshold`` the last
        reshape at or before k (docs/design.md §4.4)."""
        if not self.restart_threshold:
            return 0
        return max((r.sample for r in self.reshapes if r.sample <= k), default=0)

    @cached_property
    def reshape_at(self) -> Mapping[int, Reshape]:
        """``reshapes`` by sample."""
        return {r.sample: r for r in self.reshapes}

    def feedforward_spec(self) -> FeedForward | None:
        """The controller's velocity feed-forward: ``targets`` feeds forward the estimated velocity of scripted
        tails (the target), ``all`` that of every tail a robot both heads and senses; ``none`` is the paper."""
        if self.feedforward_mode == "none":
            return None
        scripted = {r.id for r in self.robots if not r.controlled}
        sources = np.array([self.feedforward_mode == "all" or e.tail in scripted for e in self.edges], dtype=bool)
        return FeedForward(sources, self.feedforward_tau)

    # ---- robots ---------------------------------------------------------------------------------
    def initial_positions(self) -> NDArray[np.float64]:
        return np.array([r.position for r in self.robots], dtype=float)

    def yaws(self) -> NDArray[np.float64]:
        return np.array([r.yaw for r in self.robots], dtype=float)

    def rigs(self, type_name: str) -> tuple[StereoRig, ...]:
        """The stereo rigs of a robot type (built-in ``eye2``/``eye8`` with the scenario's overrides), validated."""
        cache: dict[str, tuple[StereoRig, ...]] = self.__dict__.setdefault("_rigs", {})
        if type_name not in cache:
            cache[type_name] = build_rigs(self.robot_types, type_name)
        return cache[type_name]

    def thrusters(self, robot_id: int) -> ThrusterSpec | None:
        """The water-jet thrusters of robot ``robot_id``'s type (``robot_types.<type>.thrusters``), if it has any."""
        return thrusters_of(self.robot_types, self.robots[self.index(robot_id)].type)

    def robot_rigs(self, robot_id: int) -> tuple[StereoRig, ...]:
        """The rigs robot ``robot_id`` perceives with: its type's under rig-bounded sensing, none otherwise."""
        if not self.sensing.spec.rig_bounded:
            return ()
        return self.rigs(self.robots[self.index(robot_id)].type)


def build_rigs(robot_types: Mapping[str, Mapping[str, Any]], type_name: str) -> tuple[StereoRig, ...]:
    """The validated rigs of ``robot_types[type_name]`` (ScenarioError naming ``robot_types.<name>.rig``)."""
    spec = robot_types[type_name]
    try:
        return RIG_FACTORIES[spec["base"]](**spec.get("rig", {}))
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"robot_types.{type_name}.rig", str(exc)) from exc
