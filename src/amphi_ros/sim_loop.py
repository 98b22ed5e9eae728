"""The simulator node's state without ROS (docs/ros_protocol.md): the arrays the batch engine keeps, the stepping
rules of lockstep and realtime, the event log, and what the robots report at the end.

It calls the same functions in the same order as ``amphi_sim.engine.run_batch`` (IMU reading and measure -> robots
step -> integrate positions, then headings), so a lockstep run reproduces the batch engine bit for bit.

Realtime adds two rules a lockstep run never meets (docs/ros_protocol.md "Realtime"): *silence is not a command* — a
robot whose last accepted command arrived more than ``command_timeout_s`` of sim time ago is integrated with a zero
command (as its thrusters' watchdog would do), counted in ``timed_out_commands``; and *wall time wins* — a sim that
finds itself more than ``max_lag_s`` behind the wall clock (it was stopped, the machine stalled) integrates the
samples it missed without publishing them (``skipped_samples``) and publishes the sample due now, so the robots get
measurements they accept again.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from amphi_formation.actuation import DEFAULT_HEARTBEAT_S, WATCHDOG_PER_HEARTBEAT, SendCounter, heartbeat_samples
from amphi_formation.assembly import initial_changes
from amphi_formation.limits import MAX_RELATIVE_M, MAX_SPEED_M_S  # the wire's bounds, which every scenario meets
from amphi_formation.linkage import LinkageSolution
from amphi_formation.metrics import RunSummary, TargetChange
from amphi_formation.result import RunResult
from amphi_formation.scenario import Reshape, Scenario, check_recording
from amphi_msgs_py import topics
from amphi_msgs_py.convert import sample_index, sample_time_ns
from amphi_msgs_py.validate import (
    BAD_VALUE,
    FUTURE,
    NONFINITE,
    STALE,
    TOO_LARGE,
    RejectCounter,
    check_frame,
    check_vector,
)
from amphi_sim.imu import SimulatedImu
from amphi_sim.plant import make_plant
from amphi_sim.sensing import make_sensing
from amphi_sim.sensing.images import Images, ImageSensing
from amphi_sim.world import integrate, integrate_yaw

MAX_SPEED = MAX_SPEED_M_S  # m/s: plausible bound on a command when the scenario sets no u_max
MAX_TURN_RATE = 10.0  # rad/s: plausible bound on cmd_vel.angular.z when the scenario's heading law is off
COMMAND_TIMEOUT_S = 0.5  # sim s: realtime, a robot silent this long is integrated with a zero command
MAX_LAG_S = 0.2  # wall s: realtime, a sim this far behind the wall clock skips to the sample due
MAX_REPORT_INT = 10**12  # a robot's reported counter beyond this is not a count
WAITING, READY, RUNNING, FINISHING, DONE, FAILED = "waiting", "ready", "running", "finishing", "done", "failed"
ROBOT_STATES = frozenset({"waiting", "ready", "running", "done"})  # amphi_ros.robot_loop's states


def report_int(value: str) -> int | None:
    """A counter reported as text: ``-?[0-9]+`` in ASCII (``int`` would also take "²", "١٢", " 7_0"), at most
    ``MAX_REPORT_INT`` in size; None otherwise."""
    digits = value[1:] if value[:1] == "-" else value
    if not (0 < len(digits) <= 13 and digits.isascii() and digits.isdigit()):
        return None
    n = int(value)
    return n if abs(n) <= MAX_REPORT_INT else None


@dataclass
class Sample:
    """What the sim publishes for sample k: the reshape due (if any) and every controlled robot's measurements, or
    under image sensing the camera frame's images (None between frames) that the perception nodes measure from."""

    k: int
    reshape: Reshape | None
    rel: NDArray[np.float64]  # (B, n, 3) body-frame measurements, metres (empty under image sensing)
    valid: NDArray[np.bool_]  # (B, n)
    imu: NDArray[np.float64]  # (B, 4) each robot's IMU orientation reading, quaternion (x, y, z, w)
    images: Images | None = None  # image sensing: [observer][rig] -> (left, right) uint8, at camera frames


class SimLoop:
    """Positions, commands and events of a run; ``mode`` lockstep (wait for every command) or realtime (timer)."""

    def __init__(self, sc: Scenario, mode: str, command_timeout_s: float = COMMAND_TIMEOUT_S,
                 max_lag_s: float = MAX_LAG_S, *, cmd_heartbeat_s: float = DEFAULT_HEARTBEAT_S) -> None:
        # long (73 lines) because it only allocates the run's state, one commented attribute per line
        check_recording(sc)  # the sim keeps the whole trajectory, whatever the batch engine would stream
        self.scenario, self.mode, self.lockstep = sc, mode, mode == "lockstep"
        N, n, m = sc.samples, sc.n, sc.m
        self.N = N
        self.controlled = sc.controlled
        self._controlled_idx = np.asarray(self.controlled, dtype=np.int64)
        B = len(self.controlled)
        self.yaw = sc.yaws()[self.controlled]  # true heading of each controlled robot, rad
        self.yaws = np.empty((N + 1, B))
        self.yaws[0] = self.yaw
        self.sensing = make_sensing(sc)
        self.plant = make_plant(sc)  # None: the kinematic model; else thrust -> velocity (as run_batch)
        self.imu = SimulatedImu(sc)
        self.imu_variance = sc.heading.imu.noise ** 2  # rad², the readings' stated covariance
        # image sensing: the sim renders, each robot's perception node measures (docs/ros_protocol.md "Images")
        self.images = self.sensing if isinstance(self.sensing, ImageSensing) else None
        self._no_rel, self._no_valid = np.zeros((B, n, 3)), np.zeros((B, n), dtype=bool)
        self.positions = np.empty((N + 1, n, 3))
        self.positions[0] = sc.initial_positions()
        self.p = self.positions[0]
        self.events = np.zeros((N, m), dtype=bool)
        self.changes: list[TargetChange] = initial_changes(sc)
        self.target: LinkageSolution = sc.solve_links()  # target positions relative to the main joint (markers)
        self.cmd = np.zeros((B, 3))  # body-frame command of each controlled robot (the newest one)
        self.rate = np.zeros(B)  # its turn rate (cmd_vel.angular.z), rad/s
        self.max_rate = sc.heading.max_rate * (1.0 + 1e-9) + 1e-12 if sc.heading.control else MAX_TURN_RATE
        self._got = np.zeros(B, dtype=bool)  # lockstep: command for the current sample received
        self._n_got = 0
        self._newest_k = np.full(B, -1, dtype=np.int64)  # realtime: sample of the newest command
        # realtime: integrations with a held command although the robot owed a newer one — event-driven robots
        # (docs/design.md §21) send a command when it changes and at least every heartbeat, so only a robot silent
        # for longer than its heartbeat (or late, with heartbeat 0: every sample) is held
        self.held = np.zeros(B, dtype=np.int64)
        self._silent_after = heartbeat_samples(cmd_heartbeat_s, sc.dt)
        self.late = np.zeros(B, dtype=np.int64)  # realtime: commands that arrived after their sample
        self.commands = np.zeros(B, dtype=np.int64)  # accepted cmd_vel messages per robot
        self.command_changes = np.zeros(B, dtype=np.int64)  # of them, those that changed the robot's command
        self._any_cmd = np.zeros(B, dtype=bool)  # a first command has arrived (it counts as a change)
        # lockstep: the robots answer every sample (the handshake is the sim's clock); what event-driven actuation
        # would send is counted from the commands each sample integrates, as the batch engine counts it
        self._sends = SendCounter(B, self._silent_after) if self.lockstep else None
        self._integrated = 0  # samples integrated so far
        self._rx_k = np.full(B, -1, dtype=np.int64)  # realtime: the sample during which the newest command came in
        # an event-driven robot is silent up to a heartbeat by design: the timeout (the thrusters' watchdog) is at
        # least WATCHDOG_PER_HEARTBEAT heartbeats, as the thruster layer's default
        timeout_s = max(command_timeout_s, WATCHDOG_PER_HEARTBEAT * cmd_heartbeat_s)
        self._timeout_samples = max(1, round(timeout_s / sc.dt))
        self.timed_out = np.zeros(B, dtype=np.int64)  # realtime: integrations with a zero command (silent robot)
        self._lag_s = max_lag_s
        self.skipped = 0  # realtime: samples integrated without being published (the sim was behind wall time)
        self.wall_ref_s = 0.0  # realtime: the wall second at which sample 0 was due (see pace)
        self.factor = 1.0
        self.max_speed = MAX_SPEED if sc.u_max is None else sc.u_max * (1.0 + 1e-9) + 1e-12
        self.frames = [topics.base_frame(sc.ids[i]) for i in self.controlled]
        es = sc.edge_set
        slot = {i: b for b, i in enumerate(self.controlled)}
        self._edge_sensor_slot = np.array([slot[int(s)] for s in es.sensors], dtype=np.int64)
        self._edge_sensor_name = [topics.robot_name(sc.ids[int(s)]) for s in es.sensors]
        self.received = np.zeros(B, dtype=np.int64)  # events counted per sensing robot
        self.lit = np.zeros(m, dtype=bool)  # edges that fired since the last marker publish
        self.robot_state = [""] * B  # from the robots' diagnostics
        self.robot_events = np.full(B, -1, dtype=np.int64)
        self.robot_first = np.zeros(B, dtype=np.int64)  # first sample each robot process ran (> 0: restarted)
        self.rejects = RejectCounter()
        self.state = WAITING
        self.t0_ns: int | None = None
        self.k = 0  # the sample whose measurements were published last
        self.stamp_ns = 0  # its stamp t0 + k·dt, ns
        self.wall_start = 0.0
        self.wall_elapsed = 0.0
        self.last_progress = time.monotonic()

    # ---- stepping -------------------------------------------------------------------------------------------
    def begin(self) -> Sample:
        """The run starts: sample 0."""
        self.state = RUNNING
        self.wall_start = time.perf_counter()
        self.last_progress = time.monotonic()
        return self.sample(0)

    def sample(self, k: int) -> Sample:
        """Sample k: the reshape due (recorded in the target changes) and the measurements at p_k."""
        sc = self.scenario
        assert self.t0_ns is not None
        self.k, self.stamp_ns = k, sample_time_ns(k, self.t0_ns, sc.dt)
        reshape = sc.reshape_at.get(k)
        if reshape is not None:
            self.changes.append(TargetChange(k, reshape.targets))
            self.target = sc.solve_links(reshape.states)
        imu = self.imu.read(self.yaw)  # drawn before the measurements, as run_batch does
        if self.images is not None:
            return Sample(k, reshape, self._no_rel, self._no_valid, imu, self.images.render(self.p, k, self.yaw))
        rel, valid = self.sensing.measure(self.p, self.yaw)
        return Sample(k, reshape, rel, valid, imu)

    def _integrate_step(self) -> None:
        """p_{k+1} and yaw_{k+1} from the current commands (run_batch's integrate calls)."""
        k, sc = self.k, self.scenario
        if self._sends is not None:
            self._sends.add(k, self.cmd.copy(), self.rate.copy())
        self._integrated = k + 1
        self.p = integrate(self.p, self._controlled_idx, self.cmd, self.yaw, sc.scripted, sc, (k + 1) * sc.dt,
                           self.plant)
        self.positions[k + 1] = self.p
        self.yaw = integrate_yaw(self.yaw, self.rate if np.count_nonzero(self.rate) else None, sc.dt)  # None: no turn
        self.yaws[k + 1] = self.yaw
        self.last_progress = time.monotonic()

    def integrate(self) -> Sample | None:
        """p_{k+1} from the current commands; the next sample, or None at the end."""
        self._integrate_step()
        if self.k + 1 < self.N:
            return self.sample(self.k + 1)
        self.wall_elapsed = time.perf_counter() - self.wall_start
        self.state = FINISHING
        return None

    # ---- realtime -------------------------------------------------------------------------------------------
    def pace(self, wall_ref_s: float, factor: float) -> None:
        """Realtime: sample k is due at wall second ``wall_ref_s + k·dt/factor`` (the clock the node passes to
        ``realtime_tick``: the system clock when t0 is system time, else a monotonic one)."""
        self.wall_ref_s, self.factor = wall_ref_s, factor

    def due_sample(self, now_s: float) -> int:
        """The sample the wall clock says should be published now."""
        return int((now_s - self.wall_ref_s) * self.factor / self.scenario.dt)

    def realtime_tick(self, now_s: float | None = None) -> Sample | None:
        """Realtime: the sample just ended is integrated with the newest commands (a robot without one for it is
        held: its last command is reused and counted; one silent for longer than the command timeout gets zero).
        Given the wall clock ``now_s``, a sim more than ``max_lag_s`` behind it skips to the sample due."""
        self._hold_or_stop()
        if now_s is not None:
            due = self.due_sample(now_s)
            if (due - self.k - 1) * self.scenario.dt / self.factor > self._lag_s:
                return self._skip_to(due)
        return self.integrate()

    def _hold_or_stop(self) -> None:
        """Before integrating sample k: count the robots without a command of their own for it (held), and zero
        the command of those silent for longer than the command timeout (their thrusters' watchdog would)."""
        self.held += self.k - self._newest_k > self._silent_after  # owed a newer command (heartbeat 0: this one)
        silent = self.k - self._rx_k > self._timeout_samples
        if silent.any():
            self.cmd[silent] = 0.0
            self.rate[silent] = 0.0
            self.timed_out += silent

    def _skip_to(self, due: int) -> Sample | None:
        """Samples k .. due-1 integrated with the commands in force (the hold and silence rules apply to each),
        without measuring or publishing them; then the sample ``due`` as usual (with the newest reshape of the
        skipped ones, if any and it has none of its own)."""
        sc, reshape = self.scenario, None
        assert self.t0_ns is not None
        while self.k + 1 < min(due, self.N):
            self._integrate_step()
            self.k += 1
            self.stamp_ns = sample_time_ns(self.k, self.t0_ns, sc.dt)
            self.skipped += 1
            if (r := sc.reshape_at.get(self.k)) is not None:
                self.changes.append(TargetChange(self.k, r.targets))
                self.target = sc.solve_links(r.states)
                reshape = r
            self._hold_or_stop()
        nxt = self.integrate()
        if nxt is not None and nxt.reshape is None and reshape is not None:
            nxt.reshape = reshape
        return nxt

    # ---- inputs ---------------------------------------------------------------------------------------------
    def command(self, b: int, stamp_ns: int, frame_id: str, lin: NDArray[np.float64], rate: float = 0.0) -> bool:
        """A ``cmd_vel`` of controlled slot b (linear m/s, ``rate`` = angular.z rad/s); True when it completed a
        lockstep sample (integrate now)."""
        reason = check_frame(frame_id, self.frames[b]) or check_vector(lin, self.max_speed) or self._rate_reason(rate)
        if reason is None and self.state != RUNNING:
            reason = STALE  # before the start or after the end
        if self.lockstep:
            return self._lockstep_command(b, stamp_ns, lin, rate, reason)
        self._realtime_command(b, stamp_ns, lin, rate, reason)
        return False

    def _rate_reason(self, rate: float) -> str | None:
        if not math.isfinite(rate):
            return NONFINITE
        return TOO_LARGE if abs(rate) > self.max_rate else None

    def _lockstep_command(self, b: int, stamp_ns: int, lin: NDArray[np.float64], rate: float,
                          reason: str | None) -> bool:
        """Exactly one command per robot for the current sample; True once every robot's has arrived."""
        if reason is None and stamp_ns != self.stamp_ns:
            reason = STALE if stamp_ns < self.stamp_ns else FUTURE
        if reason is None and self._got[b]:
            reason = STALE  # a second command for the same sample
        if not self.rejects.ok(reason):
            return False
        self._take(b, lin, rate)
        self._got[b] = True
        self._n_got += 1
        if self._n_got < len(self._got):
            return False
        self._got[:] = False
        self._n_got = 0
        return True

    def _realtime_command(self, b: int, stamp_ns: int, lin: NDArray[np.float64], rate: float,
                          reason: str | None) -> None:
        """The newest command is in force; a second one for the newest sample replaces it (a re-drive)."""
        kc = sample_index(stamp_ns, self.t0_ns or 0, self.scenario.dt)
        if reason is None:
            reason = STALE if kc < self._newest_k[b] else FUTURE if kc > self.k else None
        if not self.rejects.ok(reason):
            return
        if kc < self.k and kc > self._newest_k[b]:
            self.late[b] += 1  # its sample was already integrated (with the previous command held)
        self._take(b, lin, rate)
        self._newest_k[b] = kc

    def _take(self, b: int, lin: NDArray[np.float64], rate: float) -> None:
        """Robot b's accepted command is in force from now on (held until the next one); counted."""
        changed = not self._any_cmd[b] or bool(np.count_nonzero(lin != self.cmd[b])) or rate != self.rate[b]
        self._any_cmd[b] = True
        self.commands[b] += 1
        self.command_changes[b] += changed
        self.cmd[b] = lin
        self.rate[b] = rate
        self._rx_k[b] = self.k  # it speaks: the silence clock starts again (a heartbeat repeating a stamp counts)

    def waiting_for(self) -> list[int]:
        """Lockstep: the robot ids whose command for the current sample has not arrived."""
        return [self.scenario.ids[i] for b, i in enumerate(self.controlled) if not self._got[b]]

    def event(self, edge: int, stamp_ns: int, frame_id: str, value: NDArray[np.float64]) -> None:
        """An edge event (counted for the summary; the sim never uses its value)."""
        reason = check_frame(frame_id, self._edge_sensor_name[edge]) or check_vector(value, MAX_RELATIVE_M)
        k = -1
        if reason is None:
            if self.t0_ns is None:
                reason = STALE  # no event is expected before the start
            else:
                k = sample_index(stamp_ns, self.t0_ns, self.scenario.dt)
                reason = STALE if k < 0 else FUTURE if k >= self.N or k > self.k else None
        if not self.rejects.ok(reason):
            return
        if not self.events[k, edge]:
            self.events[k, edge] = True
            self.received[self._edge_sensor_slot[edge]] += 1
            self.lit[edge] = True

    def robot_report(self, b: int, key: str, value: str) -> None:
        """One value of robot slot b's diagnostics (state, events_sent, first_sample); a value that is not what
        the key needs (a state the robots never report, a counter that is not a small integer) is rejected
        (``bad_value``) and changes nothing."""
        if key == "state":
            if value in ROBOT_STATES:
                self.robot_state[b] = value
            else:
                self.rejects.add(BAD_VALUE)
        elif key in ("events_sent", "first_sample"):
            n = report_int(value)
            if n is None:
                self.rejects.add(BAD_VALUE)
            elif key == "events_sent":
                self.robot_events[b] = n
            else:
                self.robot_first[b] = max(n, 0)

    def not_running(self) -> list[int]:
        """Slots of the robots that have not reported that they run (taken the start) or are done."""
        return [b for b, s in enumerate(self.robot_state) if s not in (RUNNING, DONE)]

    # ---- the end --------------------------------------------------------------------------------------------
    def events_complete(self) -> bool:
        """Every robot done and its event count equal to the events the sim counted from it."""
        if not all(s == "done" for s in self.robot_state):
            return False
        # a restarted robot counts its events from its first sample on
        expected = [int(self.received[b]) if first <= 0
                    else int(self.events[first:, self._edge_sensor_slot == b].sum())
                    for b, first in enumerate(self.robot_first.tolist())]
        return bool(np.all(self.robot_events == np.array(expected, dtype=np.int64)))

    @property
    def integrated(self) -> int:
        """Samples integrated so far (N once the run is through)."""
        return self._integrated

    def result(self, samples: int | None = None) -> RunResult:
        """The run over its first ``samples`` samples (default: all N; an interrupted run: ``integrated``). Command
        messages: realtime, the ``cmd_vel`` accepted; lockstep, what event-driven actuation sends for these commands
        (the handshake's one per sample is in the robots' diagnostics)."""
        K = self.N if samples is None else samples
        if self._sends is not None:
            messages, cmd_changes = self._sends.messages(self._integrated), self._sends.changes.copy()
        else:
            messages, cmd_changes = self.commands.copy(), self.command_changes.copy()
        changes = self.changes if samples is None else [c for c in self.changes if c.start < K]
        return RunResult(self.scenario, self.positions[:K + 1], self.events[:K], changes, yaws=self.yaws[:K + 1],
                         command_messages=messages, command_changes=cmd_changes)

    def summary(self, events_complete: bool, intruders: list[str], samples: int | None = None) -> RunSummary:
        """The run's summary with the sim's extras (docs/ros_protocol.md "Lockstep"), over its first ``samples``
        samples (default: all)."""
        sc = self.scenario
        summary = self.result(samples).summary
        ids = [str(sc.ids[i]) for i in self.controlled]
        sim_s = (self.N if samples is None else samples) * sc.dt
        wall = self.wall_elapsed if self.wall_elapsed > 0 else time.perf_counter() - self.wall_start
        summary.extra.update({
            "mode": self.mode,
            "wall_time_s": round(wall, 3),
            "sim_per_wall": round(sim_s / wall, 2) if wall > 0 else None,
            "events_complete": events_complete,
            "rejected_inputs": self.rejects.as_dict(),
        })
        if intruders:
            summary.extra["intruders"] = intruders
        restarted = {str(sc.ids[self.controlled[b]]): int(f) for b, f in enumerate(self.robot_first.tolist()) if f > 0}
        if restarted:
            summary.extra["restarted_at_sample"] = restarted
        if not self.lockstep:
            summary.extra["held_commands"] = dict(zip(ids, self.held.tolist(), strict=True))
            summary.extra["late_commands"] = dict(zip(ids, self.late.tolist(), strict=True))
            summary.extra["timed_out_commands"] = dict(zip(ids, self.timed_out.tolist(), strict=True))
            summary.extra["skipped_samples"] = self.skipped
        return summary

    def status_values(self) -> dict[str, object]:
        elapsed = (time.perf_counter() - self.wall_start) if self.state == RUNNING else self.wall_elapsed
        sim_s = self.k * self.scenario.dt
        values: dict[str, object] = {
            "state": self.state, "mode": self.mode, "sample": self.k, "samples": self.N,
            "sim_time_s": f"{sim_s:.3f}", "wall_time_s": f"{elapsed:.3f}",
            "sim_per_wall": f"{sim_s / elapsed:.2f}" if elapsed > 0 else "none",
            "events": int(self.received.sum()), "held_commands": int(self.held.sum()),
            "late_commands": int(self.late.sum()), "rejected": self.rejects.total,
        }
        if not self.lockstep:
            values.update({"timed_out_commands": int(self.timed_out.sum()), "skipped_samples": self.skipped})
        for reason, count in self.rejects.as_dict().items():
            values[f"rejected.{reason}"] = count
        return values
