"""The robot-side loop (Table I) for a set of robots: edge sensing -> trigger -> control.

One implementation serves both callers: the robot node runs a ``FleetController`` over its own robot,
the batch engine runs one over every controlled robot at once. Step order per sample t_k (DESIGN §2):
apply events received since the last sample -> measure e_l -> Δe_l -> trigger check -> on event update
Δê_l -> u^f -> u^a -> u -> saturate. With ``order="table1"`` the command is computed before the trigger
check (the paper's Table I: a one-sample delay).

An edge is sensed by ``sensor`` (its head unless ``sensed_by`` says otherwise). A sensor that is not the
head sends the event over the network; the head applies it at its next sample.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from amphi_formation.control import ApfParams, apf_velocity, combine, norm3
from amphi_formation.triggers import EdgeTrigger, TriggerParams

ORDERS = ("design", "table1")


@dataclass(frozen=True)
class EdgeSet:
    """The global edge list: head, tail and sensing robot index per edge, shape (m,) each."""

    heads: NDArray[np.int64]
    tails: NDArray[np.int64]
    sensors: NDArray[np.int64]


@dataclass
class StepOutput:
    """What one sample produced for the controller's robots."""

    u: NDArray[np.float64]  # (B, 3) world-frame velocity command, m/s
    fired: NDArray[np.int64]  # global indices of sensed edges that fired this sample
    fired_values: NDArray[np.float64]  # (len(fired), 3) Δe_l at the event, metres (the event message)
    missing: NDArray[np.int64]  # global indices of sensed edges with no measurement this sample


@dataclass
class FleetController:
    """Robot-side state and step for the robots ``robots`` (global indices, B of them)."""

    robots: Sequence[int]
    n: int  # robots in the scenario (measurement slots)
    edges: EdgeSet
    target_edges: NDArray[np.float64]  # (m, 3) e^e_l, metres
    trigger_params: TriggerParams  # for all m edges; subset to the sensed ones here
    apf: ApfParams
    omega: float
    u_max: float | None
    dt: float
    order: str = "design"
    sensed: NDArray[np.int64] = field(init=False)  # global indices of edges sensed here
    headed: NDArray[np.int64] = field(init=False)  # global indices of edges headed here
    delta_hat_sent: NDArray[np.float64] = field(init=False)  # (m_s, 3) sensor's copy of Δê
    sent_once: NDArray[np.bool_] = field(init=False)  # (m_s,) has this edge had its first event
    delta_hat: NDArray[np.float64] = field(init=False)  # (m, 3) heads' copy of Δê (rows of headed edges)
    trigger: EdgeTrigger = field(init=False)
    _pending: dict[int, NDArray[np.float64]] = field(init=False)
    _slot: dict[int, int] = field(init=False)

    def __post_init__(self) -> None:
        if self.order not in ORDERS:
            raise ValueError(f"order: must be one of {ORDERS}")
        self._slot = {int(r): b for b, r in enumerate(self.robots)}
        mine = np.array([int(s) in self._slot for s in self.edges.sensors], dtype=bool)
        self.sensed = np.flatnonzero(mine)
        self.headed = np.flatnonzero([int(h) in self._slot for h in self.edges.heads])
        self.delta_hat_sent = np.zeros((len(self.sensed), 3))
        self.sent_once = np.zeros(len(self.sensed), dtype=bool)
        self.delta_hat = np.zeros((len(self.edges.heads), 3))
        self.trigger = EdgeTrigger(self.trigger_params.subset(self.sensed.tolist()), self.dt)
        self._pending = {}
        self._head_slot = np.array([self._slot.get(int(h), -1) for h in self.edges.heads])
        self._sensor_slot = np.array([self._slot.get(int(s), -1) for s in self.edges.sensors[self.sensed]])

    def set_targets(self, target_edges: NDArray[np.float64]) -> None:
        """Change the formation (new e^e_l, metres); the triggers react through Δe_l."""
        self.target_edges = np.array(target_edges, dtype=float)

    def receive_event(self, edge: int, value: NDArray[np.float64]) -> None:
        """An event for an edge headed here, sensed elsewhere; applied at the next sample."""
        self._pending[int(edge)] = np.asarray(value, dtype=float)

    def step(self, k: int, rel: NDArray[np.float64], valid: NDArray[np.bool_]) -> StepOutput:
        """Run sample k. ``rel`` (B, n, 3): measured p_j - p_i in the world frame for each of the
        controller's robots i and every slot j (metres); ``valid`` (B, n): which slots were measured.
        """
        for edge, value in self._pending.items():
            self.delta_hat[edge] = value
        self._pending.clear()
        if self.order == "table1":
            u = self._command(rel, valid)
            fired, values, missing = self._sense(k, rel, valid)
        else:
            fired, values, missing = self._sense(k, rel, valid)
            u = self._command(rel, valid)
        return StepOutput(u, fired, values, missing)

    def _sense(self, k: int, rel: NDArray[np.float64], valid: NDArray[np.bool_]
               ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
        sensed = self.sensed
        slots = self._sensor_slot
        heads = self.edges.heads[sensed]
        tails = self.edges.tails[sensed]
        sensors = self.edges.sensors[sensed]
        own = np.zeros((len(sensed), 3))
        # e_l = m_s(head) - m_s(tail), with m_s(s) = 0: the sensor's own slot is the origin.
        m_head = np.where((heads == sensors)[:, None], own, rel[slots, heads])
        m_tail = np.where((tails == sensors)[:, None], own, rel[slots, tails])
        seen = ((heads == sensors) | valid[slots, heads]) & ((tails == sensors) | valid[slots, tails])
        edge_error = (m_head - m_tail) - self.target_edges[sensed]
        delta = self.delta_hat_sent - edge_error
        delta_norm = norm3(delta)
        # A missing measurement holds the last event value: no trigger check on that edge this sample.
        fire = self.trigger.fires(k, np.where(seen, delta_norm, 0.0), ~self.sent_once & seen) & seen
        idx = np.flatnonzero(fire)
        self.delta_hat_sent[idx] = edge_error[idx]
        self.sent_once[idx] = True
        fired = sensed[idx]
        local = self._head_slot[fired] >= 0
        for edge, value in zip(fired[local], edge_error[idx][local], strict=True):
            if self.edges.sensors[edge] == self.edges.heads[edge]:
                self.delta_hat[edge] = value
            else:  # sensed by another robot of this controller: travels over the network first
                self._pending[int(edge)] = value
        return fired, edge_error[idx], sensed[~seen]

    def _command(self, rel: NDArray[np.float64], valid: NDArray[np.bool_]) -> NDArray[np.float64]:
        u_formation = np.zeros((len(self._slot), 3))
        for edge in self.headed:  # u^f_i = -Σ_l d̄_il Δê_l, in edge order
            u_formation[self._head_slot[edge]] -= self.delta_hat[edge]
        return combine(u_formation, apf_velocity(rel, valid, self.apf), self.omega, self.u_max)
