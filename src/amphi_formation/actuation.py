"""Event-driven actuation (docs/design.md §21): when a robot re-drives its thrusters.

Between events the formation term of a robot's command is held (zero-order hold), and with nobody inside the APF
protection distance, no turn and no other active term, the whole command is unchanged. A realtime robot therefore
sends ``cmd_vel`` only when its command differs from the last one it sent, plus a heartbeat: the last command again
once ``heartbeat_samples`` samples have passed without a send, which is what keeps the thruster layer's watchdog
(and the simulator's bound on a silent robot) from stopping it. The receiver holds the last command.

One rule for every caller: the robot loop gates its own command with it (one robot), the batch engine counts with
it what each robot would send (every robot at once).

Optional, off by default: a *deadband* (``actuation.deadband``, m/s; ``CommandHold``). The controller then keeps
its last command until the new one moved more than the deadband away from it (send-on-delta), so the APF's small
sample-to-sample changes near d0 no longer re-drive the thrusters; a change at an event, by the safety filter or
along the APF's repulsion goes out at once. Unlike the gate this changes what the robot drives, so it runs inside
the controller, where the batch engine, the simulator's lockstep robots and a realtime robot all take it from.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

# re-exported: the defaults live in a stdlib-only module (`amphi run --help` shows them without numpy)
from amphi_formation.heartbeat import DEFAULT_HEARTBEAT_S as DEFAULT_HEARTBEAT_S
from amphi_formation.heartbeat import WATCHDOG_PER_HEARTBEAT as WATCHDOG_PER_HEARTBEAT


def _rows_differ(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.bool_]:
    """(B,) whether rows of two (B, 3) arrays differ (elementwise, not ``any(axis=1)``: this runs every sample and
    a numpy reduction costs several microseconds)."""
    ne = a != b
    out: NDArray[np.bool_] = ne[:, 0] | ne[:, 1] | ne[:, 2]
    return out


def heartbeat_samples(heartbeat_s: float, dt: float) -> int:
    """The heartbeat as a whole number of samples (at least 1); 0 for ``heartbeat_s`` <= 0: send every sample (the
    time-driven robot of the paper's comparison)."""
    if not heartbeat_s > 0.0:
        return 0
    return max(1, round(heartbeat_s / dt))


class CommandHold:
    """Send-on-delta for B robots' world-frame commands: a robot keeps its held command until the new one is more
    than ``deadband`` m/s (Euclidean) away from it, ``force`` says so (an event, the safety filter) or the change
    points along ``away`` (the APF's repulsion). The first command is always taken. ``deadband`` 0: every command
    passes as it is (the same array, no copy)."""

    def __init__(self, robots: int, deadband: float) -> None:
        if not 0.0 <= deadband < float("inf"):
            raise ValueError(f"deadband: must be >= 0 m/s, got {deadband!r}")
        self.deadband = deadband
        self._band2 = deadband * deadband
        self._held = np.full((robots, 3), np.nan)  # (B, 3) the commands in force; NaN: none yet (always moved)
        self._held.flags.writeable = False

    def apply(self, u: NDArray[np.float64], force: NDArray[np.bool_] | None = None,
              away: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """The commands (B, 3) m/s in force after the computed ``u`` (B, 3): the same array object as the last call's
        while no robot's command moved (callers rely on that to skip unchanged work), else a new read-only one.
        ``away`` (B, 3): a direction per robot along which a change is never held (the APF's repulsion: a robot
        must not push towards a neighbour harder than its computed command does)."""
        if not self._band2:
            return u
        held = self._held
        d = u - held
        # elementwise, the same operations for one robot or many: a robot node and the batch engine decide alike
        moved = ~(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2] <= self._band2)  # NaN: the first
        if force is not None:
            moved |= force
        if away is not None:
            moved |= d[:, 0] * away[:, 0] + d[:, 1] * away[:, 1] + d[:, 2] * away[:, 2] > 0.0
        if not np.count_nonzero(moved):
            return held
        out = held.copy()
        out[moved] = u[moved]
        out.flags.writeable = False
        self._held = out
        return out


class CommandGate:
    """Which of B robots send their command at a sample: a changed command (linear part or turn rate, compared bit
    for bit, -0.0 equal to 0.0), their first one, or a heartbeat due. Counts what it lets through."""

    def __init__(self, robots: int, heartbeat: int) -> None:
        self.heartbeat = heartbeat  # samples; 0: every sample is sent
        self._last = np.full((robots, 4), np.nan)  # (B, 4): the last sent (vx, vy, vz, rate); NaN: none yet
        self._last_k = np.full(robots, -1, dtype=np.int64)  # sample of the last send
        self.messages = np.zeros(robots, dtype=np.int64)  # sends so far
        self.changes = np.zeros(robots, dtype=np.int64)  # sends whose command differed from the previous one

    def due(self, k: int, cmd: NDArray[np.float64], rate: NDArray[np.float64] | float = 0.0) -> NDArray[np.bool_]:
        """The robots (B,) that send at sample k the commands ``cmd`` (B, 3) with turn rates ``rate`` (B,) (rad/s);
        what they send is recorded as sent."""
        rates = np.broadcast_to(np.asarray(rate, dtype=np.float64), (cmd.shape[0],))
        last = self._last
        changed = _rows_differ(cmd, last[:, :3]) | (rates != last[:, 3])
        send: NDArray[np.bool_] = changed | (k - self._last_k >= self.heartbeat) | (self._last_k < 0)
        if np.count_nonzero(send):
            last[send, :3] = cmd[send]
            last[send, 3] = rates[send]
            self._last_k[send] = k
            self.messages += send
            self.changes += changed
        return send

    def due_one(self, b: int, k: int, cmd: NDArray[np.float64], rate: float) -> bool:
        """:meth:`due` for robot b alone, ``cmd`` (3,): the same rule in plain floats (a robot node asks this every
        sample, and the array form costs it ~10 numpy calls)."""
        x, y, z = cmd.tolist()
        rate = float(rate)
        last = self._last[b]
        lx, ly, lz, lr = last.tolist()
        changed = x != lx or y != ly or z != lz or rate != lr  # NaN (none sent yet) differs from everything
        last_k = int(self._last_k[b])
        send = changed or last_k < 0 or k - last_k >= self.heartbeat
        if send:
            last[0], last[1], last[2], last[3] = x, y, z, rate
            self._last_k[b] = k
            self.messages[b] += 1
            self.changes[b] += changed
        return send

    def unchanged(self, b: int, cmd: NDArray[np.float64], rate: float) -> bool:
        """Whether robot b's last sent command is ``cmd`` (3,) with turn rate ``rate``."""
        return not np.count_nonzero(cmd != self._last[b, :3]) and rate == self._last[b, 3]

    def last(self, b: int) -> tuple[NDArray[np.float64], float]:
        """Robot b's last sent command (3,) and turn rate (zero before its first)."""
        if self._last_k[b] < 0:
            return np.zeros(3), 0.0
        return self._last[b, :3].copy(), float(self._last[b, 3])

    def sent(self, b: int, k: int, cmd: NDArray[np.float64], rate: float) -> None:
        """Robot b sent ``cmd`` (3,) outside a sample (a re-drive, the e-stop's zero), answering sample k."""
        changed = bool(np.count_nonzero(cmd != self._last[b, :3])) or rate != self._last[b, 3]
        self._last[b, :3] = cmd
        self._last[b, 3] = rate
        self._last_k[b] = k
        self.messages[b] += 1
        self.changes[b] += changed


class SendCounter:
    """What ``CommandGate`` lets through, counted from the samples at which each of B commands changed, without
    keeping the commands (the batch engine: every robot, any fleet size). Between two changes at samples a < b the
    gate sends (b - a - 1) // heartbeat heartbeats; the first sample always sends."""

    def __init__(self, robots: int, heartbeat: int) -> None:
        self.heartbeat = heartbeat
        self._prev: NDArray[np.float64] | None = None  # (B, 3) the previous sample's commands
        self._prev_rate: NDArray[np.float64] | None = None  # (B,) and turn rates (None: zero)
        self._last_change = np.zeros(robots, dtype=np.int64)
        self.changes = np.zeros(robots, dtype=np.int64)
        self._heartbeats = np.zeros(robots, dtype=np.int64)

    def add(self, k: int, cmd: NDArray[np.float64], rate: NDArray[np.float64] | None = None) -> None:
        """Sample k's commands (B, 3) and turn rates (B,) (None: nobody turns); ``cmd`` is kept, not copied."""
        prev, prev_rate = self._prev, self._prev_rate
        self._prev, self._prev_rate = cmd, rate
        if prev is None:
            self.changes += 1  # the first command
            return
        changed = _rows_differ(cmd, prev)
        if rate is not None or prev_rate is not None:
            changed |= (0.0 if rate is None else rate) != (0.0 if prev_rate is None else prev_rate)
        if not np.count_nonzero(changed):
            return
        idx = changed.nonzero()[0]
        self.changes[idx] += 1
        if self.heartbeat:
            self._heartbeats[idx] += (k - self._last_change[idx] - 1) // self.heartbeat
        self._last_change[idx] = k

    def messages(self, samples: int) -> NDArray[np.int64]:
        """The sends (B,) over ``samples`` samples: every sample without a heartbeat, else changes + heartbeats."""
        if not self.heartbeat:
            return np.full(len(self.changes), samples, dtype=np.int64)
        tail = (samples - 1 - self._last_change) // self.heartbeat if samples else 0
        return self.changes + self._heartbeats + tail
