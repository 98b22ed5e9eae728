"""The robot-side loop (Table I) for a set of robots: edge sensing -> trigger -> control.

One implementation serves both callers: the robot node runs a ``FleetController`` over its own robot,
the batch engine runs one over every controlled robot at once. Step order per sample t_k (docs/design.md §7):
apply events received since the last sample -> measure e_l -> Δe_l -> trigger check -> on event update
Δê_l -> u^f -> u^a -> u -> saturate. With ``order="table1"`` the command is computed before the trigger
check (the paper's Table I: a one-sample delay).

An edge is sensed by ``sensor`` (its head unless ``sensed_by`` says otherwise). A sensor that is not the
head sends the event over the network; the head applies it at its next sample.

Optional, off by default (docs/design.md §16, §17): the turn-rate law of robots whose cameras do not see all around
(``heading``, ``amphi_formation.heading.TurnLaw``: a rate per robot on top of the velocity command) and the lost-edge
rule (``lost_after``, ``amphi_formation.lost_edges``: a sensor that has not measured an edge for that long sends a
loss event, Δe_l = 0, which drops the edge's term at its head until the edge is measured again).
With a deadband (``deadband`` m/s, ``amphi_formation.actuation.CommandHold``, docs/design.md §21.1) a robot keeps its
last command until the computed one moves farther from it: ``step``'s and ``redrive``'s ``u`` are the commands in
force, what the robot drives.

Perception comes dense (``step``: every robot's measurement of every slot, what a robot node receives) or as a
sorted pair list (``step_pairs``: what the batch engine builds with a spatial neighbour search for large fleets).
Both are elementwise the same arithmetic, summed in the same order, so they give bit-identical commands.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from amphi_formation.actuation import CommandHold
from amphi_formation.control import ApfParams, apf_velocity_or_none, apf_velocity_pairs_or_none, combine, norm3
from amphi_formation.heading import HeadingSpec, TurnLaw
from amphi_formation.lost_edges import LostEdges
from amphi_formation.safety import SafetyFilter
from amphi_formation.safety.cbf import saturate
from amphi_formation.sensing.rigs import StereoRig
from amphi_formation.triggers import EdgeTrigger, TriggerPolicy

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
    rate: NDArray[np.float64] | None = None  # (B,) turn rate about +z, rad/s (None: no robot of it turns)
    lost: NDArray[np.int64] | None = None  # global indices of sensed edges lost after this sample (None: rule off)
    filtered: NDArray[np.bool_] | None = None  # (B,) the safety filter changed the command (None: no filter)


@dataclass(frozen=True)
class FeedForward:
    """Optional velocity feed-forward (scenario key ``feedforward``), off unless given.

    Each robot estimates the velocity of the tail of every edge it both heads and senses and whose ``sources``
    flag is set, from successive measurements of that edge: with its dead-reckoned displacement D_k (the sum
    of its own commands times dt), q_k = D_k - e_l(t_k) = p_tail(t_k) - p_head(0) is the tail's position in
    the robot's own frame, and a critically damped α-β filter (fading memory θ = e^{-dt/τ}: α = 1 - θ²,
    β = (1 - θ)²) tracks q and its rate v̂. The feed-forward u_ff,i is the mean v̂ over those edges, latched
    at the robot's update samples (a sample where an event of an edge it heads reaches it), so the thruster
    command still changes only on events: u_i = sat(ω u^f_i + (1 - ω) u^a_i + u_ff,i).
    """

    sources: NDArray[np.bool_]  # (m,) edges whose tail velocity is fed forward (by their head, if it senses them)
    tau: float  # s, time constant of the velocity estimate


@dataclass(frozen=True)
class PairLayout:
    """Which (observer, robot) pairs a sparse measurement holds.

    ``rows`` (P,): controller slot b of the observer; ``cols`` (P,): observed robot index j. Sorted by
    (row, col), without duplicates. It must hold, for every observer, each robot it perceives within the APF
    protection distance and the head and tail of each edge it senses (unless that is the observer itself).
    """

    rows: NDArray[np.int64]
    cols: NDArray[np.int64]


@dataclass(frozen=True)
class _PairLookup:
    layout: PairLayout
    head_at: NDArray[np.int64]  # (m_s,) pair index of (sensor, head) per sensed edge (0 where absent)
    tail_at: NDArray[np.int64]
    head_found: NDArray[np.bool_]  # (m_s,) the pair is in the layout
    tail_found: NDArray[np.bool_]


_NO_EDGES = np.zeros(0, dtype=np.int64)  # no edge fired / none missing (shared, read-only)
_NO_EDGES.flags.writeable = False
_NO_VALUES = np.zeros((0, 3))
_NO_VALUES.flags.writeable = False


def _ranks(slots: NDArray[np.int64], edges: NDArray[np.int64]) -> list[tuple[NDArray[np.int64], NDArray[np.int64]]]:
    """(slots, edges) of each rank r: the slots that head an r-th edge and that edge (in edge order per slot), so that
    subtracting rank by rank sums each slot's edges in edge order. Within a rank every slot appears once."""
    order = np.argsort(slots, kind="stable")  # by slot, edges in their order within a slot
    s, e = slots[order], edges[order]
    start = np.searchsorted(s, s, side="left")
    rank = np.arange(len(s)) - start
    return [(s[rank == r], e[rank == r]) for r in range(int(rank.max()) + 1 if len(rank) else 0)]


@dataclass
class FleetController:
    """Robot-side state and step for the robots ``robots`` (global indices, B of them)."""

    robots: Sequence[int]
    n: int  # robots in the scenario (measurement slots)
    edges: EdgeSet
    target_edges: NDArray[np.float64]  # (m, 3) e^e_l, metres
    trigger_policy: TriggerPolicy  # for all m edges; subset to the sensed ones here
    apf: ApfParams
    omega: float
    u_max: float | None
    dt: float
    order: str = "design"
    feedforward: FeedForward | None = None
    heading: HeadingSpec | None = None  # with ``control``: the turn law for the robots whose ``rigs`` need it
    rigs: Sequence[tuple[StereoRig, ...]] = ()  # per robot (B of them) when ``heading`` is given
    lost_after: float | None = None  # s without a measurement before an edge is dropped (None: never)
    safety: SafetyFilter | None = None  # the safety filter between the command and the saturation (docs/design.md §18)
    restart_on_reshape: bool = False  # a formation change restarts the threshold's time origin (design §4.4)
    deadband: float = 0.0  # m/s: keep the last command until the new one is farther away (0: every change)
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
        heads, tails, sensors = (np.asarray(a, dtype=np.int64) for a in
                                 (self.edges.heads, self.edges.tails, self.edges.sensors))
        slot_of = np.full(self.n, -1, dtype=np.int64)
        slot_of[np.fromiter(self._slot, dtype=np.int64, count=len(self._slot))] = list(self._slot.values())
        self.sensed = np.flatnonzero(slot_of[sensors] >= 0)
        self.headed = np.flatnonzero(slot_of[heads] >= 0)
        self.delta_hat_sent = np.zeros((len(self.sensed), 3))
        self.sent_once = np.zeros(len(self.sensed), dtype=bool)
        self.delta_hat = np.zeros((len(heads), 3))
        self.trigger = EdgeTrigger(self.trigger_policy.subset(self.sensed.tolist()), self.dt)
        self._pending = {}
        self._head_slot = slot_of[heads]
        self._sensor_slot = slot_of[sensors[self.sensed]]
        # Per sensed edge, fixed for the run: endpoints, which endpoint is the sensor itself (its own slot is
        # the origin), and where an event goes (straight into Δê if this robot heads and senses the edge,
        # through the network otherwise).
        self._s_heads = heads[self.sensed]
        self._s_tails = tails[self.sensed]
        s_sensors = sensors[self.sensed]
        self._own_head = self._s_heads == s_sensors
        self._own_tail = self._s_tails == s_sensors
        self._to_local = (self._head_slot[self.sensed] >= 0) & self._own_head
        self._to_pending = (self._head_slot[self.sensed] >= 0) & ~self._own_head
        self._headed_slots = self._head_slot[self.headed]
        self._formation_ranks = _ranks(self._headed_slots, self.headed)
        self._all_own_head = bool(self._own_head.all())
        self._any_own_tail = bool(self._own_tail.any())
        self._all_true = np.ones(len(self.sensed), dtype=bool)
        self._all_true.flags.writeable = False
        self._zero_heads = np.zeros((len(self.sensed), 3))  # m_head when every edge is sensed by its head
        self._zero_heads.flags.writeable = False
        self._unsent = ~self.sent_once  # edges without a first event (kept with sent_once)
        self._targets_of: NDArray[np.float64] | None = None  # target_edges the cached rows below are of
        self._sensed_targets = np.zeros((0, 3))
        self._lookup: _PairLookup | None = None
        self._stepped = False  # a sample has run (redrive needs its u^a)
        self._last_apf: NDArray[np.float64] | None = None  # u^a of the last sample (B, 3); None: zero (nobody near)
        self._no_field: NDArray[np.float64] | None = None  # the command with u^a = 0 for the current Δê (cached)
        self._filtered = np.zeros(len(self._slot), dtype=bool)  # the safety filter changed the last command
        self._init_feedforward()
        self.lost_edges = None if self.lost_after is None else \
            LostEdges(len(self.sensed), max(1, round(self.lost_after / self.dt)))
        self.turn = self._init_turn()
        self.hold = CommandHold(len(self._slot), self.deadband)
        self._event_slots: list[int] = []  # with a deadband: robots whose Δê changed since the last command

    def _init_turn(self) -> TurnLaw | None:
        """The turn law over the robots that need one; None when no robot turns."""
        if self.heading is None or not self.heading.control:
            return None
        required = []
        for b in range(len(self._slot)):  # the endpoints of the edges robot b senses, other than itself
            mine = self._sensor_slot == b
            ends = np.concatenate((self._s_heads[mine & ~self._own_head], self._s_tails[mine & ~self._own_tail]))
            required.append(np.unique(ends))
        law = TurnLaw(self.heading, self.dt, required, list(self.rigs))
        return law if law.active else None

    def _init_feedforward(self) -> None:
        B = len(self._slot)
        self.u_ff = np.zeros((B, 3))  # latched feed-forward velocity per robot, m/s
        self._dead_reckoning = np.zeros((B, 3))  # D: own displacement from the commands, metres
        self._updated = np.zeros(B, dtype=bool)  # robots whose Δê changed this sample
        ff = self.feedforward
        if ff is None:
            self._ff_edges = np.zeros(0, dtype=np.int64)
            return
        # rows of the sensed edges that feed forward: headed and sensed by the same robot of this controller
        self._ff_edges = np.flatnonzero(np.asarray(ff.sources, dtype=bool)[self.sensed] & self._to_local)
        self._ff_slot = self._sensor_slot[self._ff_edges]
        theta = float(np.exp(-self.dt / ff.tau))
        self._ff_alpha, self._ff_beta = 1.0 - theta * theta, (1.0 - theta) ** 2
        self._ff_q = np.zeros((len(self._ff_edges), 3))  # filtered tail position, metres
        self._ff_v = np.zeros((len(self._ff_edges), 3))  # filtered tail velocity, m/s
        self._ff_started = np.zeros(len(self._ff_edges), dtype=bool)
        self._ff_count = np.zeros(B)
        np.add.at(self._ff_count, self._ff_slot, 1.0)

    def _estimate_tails(self, edge_error: NDArray[np.float64], seen: NDArray[np.bool_]) -> None:
        """One α-β step per feed-forward edge with the measurement e_l = Δe_l + e^e_l (metres)."""
        rows = self._ff_edges
        e = edge_error[rows] + self.target_edges[self.sensed[rows]]
        q = self._dead_reckoning[self._ff_slot] - e
        ok = seen[rows]
        pred = self._ff_q + self.dt * self._ff_v
        resid = q - pred
        fresh = ok & ~self._ff_started
        upd = ok & self._ff_started
        self._ff_q = np.where(upd[:, None], pred + self._ff_alpha * resid, np.where(fresh[:, None], q, pred))
        self._ff_v = np.where(upd[:, None], self._ff_v + (self._ff_beta / self.dt) * resid, self._ff_v)
        self._ff_started |= ok

    def _latch_feedforward(self) -> None:
        """u_ff of the robots updated this sample: mean estimated tail velocity over their feed-forward edges."""
        total = np.zeros_like(self.u_ff)
        np.add.at(total, self._ff_slot, self._ff_v)  # in edge order
        mean = total / np.where(self._ff_count > 0.0, self._ff_count, 1.0)[:, None]
        self.u_ff = np.where(self._updated[:, None], mean, self.u_ff)

    def set_targets(self, target_edges: NDArray[np.float64], k: int | None = None) -> None:
        """Change the formation (new e^e_l, metres) from sample ``k`` on; the triggers react through Δe_l, and with
        ``restart_on_reshape`` the threshold's time origin moves to k (docs/design.md §4.4)."""
        self.target_edges = np.array(target_edges, dtype=float)
        if self.restart_on_reshape and k is not None:
            self.trigger.restart(k)

    def receive_event(self, edge: int, value: NDArray[np.float64]) -> None:
        """An event for an edge headed here, sensed elsewhere; applied at the next sample (or by ``redrive``)."""
        self._pending[int(edge)] = np.asarray(value, dtype=float)

    def redrive(self) -> NDArray[np.float64] | None:
        """Apply the received events now and return the new command (B, 3), world frame, m/s — the command of the
        last sample with the new Δê and that sample's APF term; None before the first sample or with nothing
        received. For a realtime robot that re-drives its thrusters when a remote event arrives instead of at its
        next sample (the paper's u changes at the event); the next ``step`` then starts with nothing pending.
        """
        if not self._stepped or not self._pending:
            return None
        if self.feedforward is not None:
            self._updated[:] = False
        self._apply_pending()
        return self._hold(self._command(self._last_apf))

    def step(self, k: int, rel: NDArray[np.float64], valid: NDArray[np.bool_],
             yaw: NDArray[np.float64] | None = None) -> StepOutput:
        """Run sample k. ``rel`` (B, n, 3): measured p_j - p_i in the world frame for each of the
        controller's robots i and every slot j (metres); ``valid`` (B, n): which slots were measured; ``yaw`` (B,)
        the robots' heading estimates (rad), needed by the turn law.
        """
        out = self._step_dense(k, rel, valid)
        if self.turn is not None:
            if yaw is None:
                raise ValueError("step: the turn law needs the robots' yaw")
            out.rate = self.turn.step(k, rel, valid, yaw, out.u)
        return out

    def _step_dense(self, k: int, rel: NDArray[np.float64], valid: NDArray[np.bool_]) -> StepOutput:
        slots = self._sensor_slot
        if self._all_own_head:  # the usual case: every edge is sensed by its head
            m_head, v_head = self._zero_heads, self._all_true
        else:
            m_head, v_head = rel[slots, self._s_heads], valid[slots, self._s_heads]
        m_tail, v_tail = rel[slots, self._s_tails], valid[slots, self._s_tails]
        if self.safety is not None:
            self.safety.observe(k, rel, valid)
        return self._step(k, m_head, m_tail, v_head, v_tail, lambda: apf_velocity_or_none(rel, valid, self.apf))

    def step_pairs(self, k: int, layout: PairLayout, rel: NDArray[np.float64],
                   valid: NDArray[np.bool_]) -> StepOutput:
        """``step`` with sparse perception: ``rel`` (P, 3) world-frame p_j - p_i and ``valid`` (P,) for the pairs
        of ``layout``. Bit-identical to ``step`` on the dense arrays holding the same values.
        """
        if self.turn is not None:
            raise ValueError("step_pairs: the turn law needs dense perception (use step)")
        if self.safety is not None:
            raise ValueError("step_pairs: the safety filter needs every robot's measurements (use step)")
        look = self._lookup
        if look is None or look.layout is not layout:
            look = self._lookup = self._pair_lookup(layout)
        if self._all_own_head:
            m_head, v_head = self._zero_heads, self._all_true
        else:
            m_head, v_head = rel[look.head_at], look.head_found & valid[look.head_at]
        m_tail = rel[look.tail_at]
        v_tail = look.tail_found & valid[look.tail_at]
        rows = layout.rows
        return self._step(k, m_head, m_tail, v_head, v_tail,
                          lambda: apf_velocity_pairs_or_none(rows, rel, valid, len(self._slot), self.apf))

    def endpoint_pairs(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """The (observer slot, robot) pairs the sensed edges need, (rows, cols), without the sensors' own slots:
        a ``PairLayout`` for ``step_pairs`` must contain them.
        """
        rows = np.concatenate((self._sensor_slot[~self._own_head], self._sensor_slot[~self._own_tail]))
        cols = np.concatenate((self._s_heads[~self._own_head], self._s_tails[~self._own_tail]))
        return rows, cols

    def _pair_lookup(self, layout: PairLayout) -> _PairLookup:
        keys = np.asarray(layout.rows, dtype=np.int64) * self.n + np.asarray(layout.cols, dtype=np.int64)
        if len(keys) > 1 and not (keys[1:] > keys[:-1]).all():
            raise ValueError("PairLayout: pairs must be sorted by (row, col) without duplicates")
        at, found = [], []
        for ends, own in ((self._s_heads, self._own_head), (self._s_tails, self._own_tail)):
            want = self._sensor_slot * self.n + ends
            pos = np.searchsorted(keys, want)
            hit = pos < len(keys)
            hit[hit] = keys[pos[hit]] == want[hit]
            if not (hit | own).all():
                raise ValueError("PairLayout: misses the endpoint of a sensed edge")
            at.append(np.where(hit, pos, 0))
            found.append(hit)
        return _PairLookup(layout, at[0], at[1], found[0], found[1])

    def _step(self, k: int, m_head: NDArray[np.float64], m_tail: NDArray[np.float64], v_head: NDArray[np.bool_],
              v_tail: NDArray[np.bool_], apf: Callable[[], NDArray[np.float64] | None]) -> StepOutput:
        ff = self.feedforward is not None
        if ff:
            self._updated[:] = False
        self._apply_pending()
        # the hold right after the command: with table1 the events sensed after it change the next sample's command,
        # so the next sample's hold is the one that must let them through
        if self.order == "table1":
            u = self._hold(self._command(self._apf_now(apf)))
            fired, values, missing = self._sense(k, m_head, m_tail, v_head, v_tail)
        else:
            fired, values, missing = self._sense(k, m_head, m_tail, v_head, v_tail)
            u = self._hold(self._command(self._apf_now(apf)))
        if ff:
            self._dead_reckoning = self._dead_reckoning + self.dt * u
        lost = None if self.lost_edges is None else self.sensed[self.lost_edges.lost]
        filtered = None if self.safety is None else self._filtered.copy()
        return StepOutput(u, fired, values, missing, lost=lost, filtered=filtered)

    def _hold(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """The commands in force after the computed ``u``: the deadband's hold, except for a robot whose formation term
        changed (an event: holding it would leave the robot drifting on a stale term, which fires more events), whose
        command the safety filter changed, or whose command moved along its APF repulsion (it must not close on a
        neighbour faster than its computed command would)."""
        if not self.deadband:
            return u
        force = self._filtered.copy() if self.safety is not None else None
        if self._event_slots:  # most samples have none: no mask to build
            if force is None:
                force = np.zeros(len(self._slot), dtype=bool)
            force[self._event_slots] = True
            self._event_slots.clear()
        held = self.hold.apply(u, force, self._last_apf)  # None: nobody within d0
        if self.safety is not None:
            self.safety.commanded(held)  # its own dead reckoning integrates what the robot drives
        return held

    def _apply_pending(self) -> None:
        """Δê_l of the headed edges takes the events received from other sensors (in arrival order)."""
        if self._pending:
            self._no_field = None  # Δê changes
        for edge, value in self._pending.items():
            self.delta_hat[edge] = value
            if self.deadband:
                self._event_slots.append(int(self._head_slot[edge]))
            if self.feedforward is not None:
                self._updated[self._head_slot[edge]] = True
        self._pending.clear()

    def _apf_now(self, apf: Callable[[], NDArray[np.float64] | None]) -> NDArray[np.float64] | None:
        self._last_apf = apf()  # kept for redrive
        self._stepped = True
        return self._last_apf

    def _sense(self, k: int, m_head: NDArray[np.float64], m_tail: NDArray[np.float64], v_head: NDArray[np.bool_],
               v_tail: NDArray[np.bool_]) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
        """``m_head``/``m_tail`` (m_s, 3): the sensor's measurement of each sensed edge's head and tail (fresh
        arrays, overwritten here); ``v_head``/``v_tail`` (m_s,): whether they were measured.
        """
        # 62 lines on purpose: steps 1-4 of docs/design.md §7 (measure, lost edges, trigger, send) in their order,
        # over arrays shared between the steps
        sensed = self.sensed
        # e_l = m_s(head) - m_s(tail), with m_s(s) = 0: the sensor's own slot is the origin.
        if self._any_own_tail:
            m_tail[self._own_tail] = 0.0
        if self._all_own_head:  # m_head is zeros (step, step_pairs) and every head is "seen"
            seen = self._own_tail | v_tail
            diff = np.subtract(0.0, m_tail)  # = m_head - m_tail, bit for bit
        else:
            m_head[self._own_head] = 0.0
            seen = (self._own_head | v_head) & (self._own_tail | v_tail)
            diff = m_head - m_tail
        if self._targets_of is not self.target_edges:  # the targets of the sensed edges, again after set_targets
            self._targets_of, self._sensed_targets = self.target_edges, self.target_edges[sensed]
        edge_error = diff - self._sensed_targets
        delta = self.delta_hat_sent - edge_error
        delta_norm = norm3(delta)
        range2 = None
        all_seen = np.count_nonzero(seen) == len(seen)  # the usual case: skip the masking below
        if self.trigger.policy.uses_range:  # ρ_l = √(r_head⁴ + r_tail⁴); the sensor's own slot has r = 0
            r2_head = m_head[:, 0] * m_head[:, 0] + m_head[:, 1] * m_head[:, 1] + m_head[:, 2] * m_head[:, 2]
            r2_tail = m_tail[:, 0] * m_tail[:, 0] + m_tail[:, 1] * m_tail[:, 1] + m_tail[:, 2] * m_tail[:, 2]
            range2 = np.where(seen, np.sqrt(r2_head * r2_head + r2_tail * r2_tail), 0.0)
        # A missing measurement holds the last event value: no trigger check on that edge this sample.
        if all_seen:
            fire = self.trigger.fires(k, delta_norm, self._unsent, range2, seen=seen, delta=delta,
                                      sent=self.delta_hat_sent)
        else:
            fire = self.trigger.fires(k, np.where(seen, delta_norm, 0.0), self._unsent & seen, range2, seen=seen,
                                      delta=delta, sent=self.delta_hat_sent) & seen
        if self.feedforward is not None:  # the tail velocity estimate runs on every measurement
            self._estimate_tails(edge_error, seen)
        drop = None
        if self.lost_edges is not None:  # docs/design.md §17: a loss event, Δe_l = 0, for a fired edge just lost
            drop = self.lost_edges.update(k, seen) & self.sent_once
            fire |= drop
            edge_error[drop] = 0.0
        idx = fire.nonzero()[0]
        missing = _NO_EDGES if all_seen else sensed[~seen]
        if len(idx) == 0 and self.feedforward is None:  # most samples: no event, nothing to update
            return _NO_EDGES, _NO_VALUES, missing
        values = edge_error[idx]
        self.delta_hat_sent[idx] = values
        self.sent_once[idx] = True
        if drop is not None:
            self.sent_once[drop] = False  # the next measurement fires at once, like a first event
        self._unsent = ~self.sent_once
        fired = sensed[idx]
        local = self._to_local[idx]
        self.delta_hat[fired[local]] = values[local]
        self._no_field = None
        if self.deadband:
            self._event_slots.extend(self._head_slot[fired[local]].tolist())
        if self.feedforward is not None:
            self._updated[self._head_slot[fired[local]]] = True
        remote = self._to_pending[idx]
        if np.count_nonzero(remote):  # sensed by another robot of this controller: travels over the network first
            for edge, value in zip(fired[remote].tolist(), values[remote], strict=True):
                self._pending[edge] = value
        return fired, values, missing

    def _formation(self) -> NDArray[np.float64]:
        u_formation = np.zeros((len(self._slot), 3))
        # u^f_i = -Σ_l d̄_il Δê_l, in edge order: each robot's first headed edge, then its second, ... (what
        # np.subtract.at does row by row, in a few whole-array steps)
        dh = self.delta_hat
        for slots, edges in self._formation_ranks:
            u_formation[slots] -= dh[edges]
        return u_formation

    def _command(self, u_apf: NDArray[np.float64] | None) -> NDArray[np.float64]:
        """u (B, 3) m/s from Δê and u^a (None: zero). Without feed-forward, safety filter and field the command
        only changes with Δê, so it is computed once per change of Δê (with the zero field, the same bits) and
        reused."""
        if u_apf is None and self.feedforward is None and self.safety is None:
            if self._no_field is None:
                self._no_field = combine(self._formation(), np.zeros((len(self._slot), 3)), self.omega, self.u_max)
                self._no_field.flags.writeable = False  # shared by the samples until Δê changes
            return self._no_field
        u_formation = self._formation()
        if u_apf is None:
            u_apf = np.zeros((len(self._slot), 3))
        if self.safety is not None:
            return self._safe_command(u_formation, u_apf)
        if self.feedforward is None:
            return combine(u_formation, u_apf, self.omega, self.u_max)
        self._latch_feedforward()
        u = combine(u_formation, u_apf, self.omega, None) + self.u_ff
        if self.u_max is None:
            return u
        speed = norm3(u)  # the saturation of ``combine``
        scale = np.where(speed > self.u_max, self.u_max / np.where(speed > 0.0, speed, 1.0), 1.0)
        return u * scale[:, None]

    def _safe_command(self, u_formation: NDArray[np.float64], u_apf: NDArray[np.float64]) -> NDArray[np.float64]:
        """u = sat(filter(ω u^f + (1 - ω) u^a [+ u_ff])): the safety filter before the saturation (§18)."""
        assert self.safety is not None
        u = combine(u_formation, u_apf, self.omega, None)
        if self.feedforward is not None:
            self._latch_feedforward()
            u = u + self.u_ff
        u, self._filtered = self.safety.apply(u)
        u = saturate(u, self.u_max)
        self.safety.commanded(u)
        return u
