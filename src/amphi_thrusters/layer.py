"""The thruster layer without ROS (docs/thrusters.md): ``cmd_vel`` in, jet thrusts out, with the safety rules.

Every control period (``tick``) it decides the thrusts the motor controller gets:

* **zero** unless armed (``--arm``), while the fleet is stopped (``/formation/stop``), before the first command, and
  once no command has arrived for ``watchdog_s`` (the watchdog). Robots send ``cmd_vel`` only when their command
  changes, plus a heartbeat every ``cmd_heartbeat_s`` (docs/design.md §21): the watchdog must stay well above that
  period (default ``WATCHDOG_PER_HEARTBEAT`` heartbeats), and between messages the layer holds the newest command
  (zero-order hold). Zero is applied at once, without the rate limit;
* else the allocation of the newest command (``amphi_formation.thrusters.Allocator``: least squares inside the
  limits, a command beyond them scaled down along its own direction), each jet moved towards it by at most its rate
  limit per period.

A stop also sends its zero frame at once (``stop``), not at the next tick, so the e-stop reaction is the message's
delivery plus one write.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from amphi_formation.fields import ScenarioError
from amphi_formation.heartbeat import DEFAULT_WATCHDOG_S  # s: 1.25 with the default 0.5 s heartbeat
from amphi_formation.thrusters import Allocation, Allocator, ThrusterSpec, rate_limit
from amphi_thrusters import protocol

MAX_SPEED = 100.0  # m/s: a plausible bound on a commanded speed (larger: rejected, not allocated)
MAX_YAW_RATE = 100.0  # rad/s
DISARMED, ARMED, STOPPED, WATCHDOG, IDLE = "disarmed", "armed", "stopped", "watchdog", "idle"


@dataclass(frozen=True)
class ThrusterOptions:
    """The thruster layer's parameters (the node's ROS parameters too)."""

    period_s: float = 0.02  # control period: one THRUST frame per period
    watchdog_s: float = DEFAULT_WATCHDOG_S  # no cmd_vel for this long -> zero thrust (>= 2 x the robot's heartbeat)
    arm: bool = False  # drive the jets; without it every frame is zero and the controller stays disarmed

    def validate(self) -> None:
        if not (math.isfinite(self.period_s) and 0.001 <= self.period_s <= 1.0):
            raise ScenarioError("period_s", f"must be in [0.001, 1] s, got {self.period_s:g}")
        if not (math.isfinite(self.watchdog_s) and self.watchdog_s >= 2 * self.period_s):
            # named with the period: a --period alone can make the default watchdog too short
            raise ScenarioError("watchdog_s", f"must be at least two control periods (2 × period {self.period_s:g} s "
                                f"= {2 * self.period_s:g} s), got {self.watchdog_s:g}")


@dataclass
class ThrusterCounters:
    commands: int = 0
    rejected: int = 0
    saturated: int = 0  # commands the jets could not produce in full (scaled down)
    watchdog_trips: int = 0
    stops: int = 0


class ThrusterLoop:
    """One robot's thruster layer; times are seconds of a monotonic clock."""

    def __init__(self, spec: ThrusterSpec, options: ThrusterOptions) -> None:
        options.validate()
        self.spec, self.options = spec, options
        self.allocator = Allocator(spec)
        self.counters = ThrusterCounters()
        self.armed = options.arm
        self.stopped = False
        self._stop_stamp_ns = -1  # the newest /formation/stop applied
        self.thrust = np.zeros(spec.k)  # N per jet, as last sent
        self.allocation: Allocation | None = None  # of the newest command
        self.last_command_s: float | None = None
        self._last_tick_s: float | None = None
        self._tripped = False

    # ---- inputs -----------------------------------------------------------------------------------------------
    def command(self, v_body: NDArray[np.float64], yaw_rate: float, now_s: float) -> bool:
        """A ``cmd_vel`` (body-frame m/s, rad/s) arrived; False if rejected (not finite, implausible)."""
        v = np.asarray(v_body, dtype=float)
        if (v.shape != (3,) or not np.all(np.isfinite(v)) or not math.isfinite(yaw_rate)
                or float(np.linalg.norm(v)) > MAX_SPEED or abs(yaw_rate) > MAX_YAW_RATE):
            self.counters.rejected += 1
            return False
        self.allocation = self.allocator.allocate(self.spec.wrench(v, yaw_rate))
        self.counters.commands += 1
        self.counters.saturated += self.allocation.saturated
        self.last_command_s = now_s
        self._tripped = False
        return True

    def stop(self, stamp_ns: int, stopped: bool) -> bool:
        """A ``/formation/stop`` (``stopped``) or resume issued at ``stamp_ns``; True if it changed the state (older
        messages than the one applied are ignored: the latched topic may deliver several publishers' last ones)."""
        if stamp_ns < self._stop_stamp_ns:
            return False
        self._stop_stamp_ns = stamp_ns
        if stopped == self.stopped:
            return False
        self.stopped = stopped
        if stopped:
            self.counters.stops += 1
            self.thrust = np.zeros(self.spec.k)
            self.allocation = None  # a resume waits for a fresh command
        return True

    # ---- the control period -----------------------------------------------------------------------------------
    def tick(self, now_s: float) -> NDArray[np.float64]:
        """The thrusts (K,) N to send now."""
        dt = self.options.period_s if self._last_tick_s is None else max(0.0, now_s - self._last_tick_s)
        self._last_tick_s = now_s
        if self.state(now_s) != ARMED or self.allocation is None:
            if self.state(now_s) == WATCHDOG and not self._tripped:
                self._tripped = True
                self.counters.watchdog_trips += 1
            self.thrust = np.zeros(self.spec.k)
            return self.thrust
        self.thrust = rate_limit(self.thrust, self.allocation.thrust, self.spec.rate, dt)
        return self.thrust

    def state(self, now_s: float) -> str:
        """disarmed | stopped | idle (no command yet) | watchdog (commands stopped) | armed (driving)."""
        if not self.armed:
            return DISARMED
        if self.stopped:
            return STOPPED
        if self.last_command_s is None:
            return IDLE
        if now_s - self.last_command_s > self.options.watchdog_s:
            return WATCHDOG
        return ARMED

    def flags(self, now_s: float) -> int:
        """The THRUST frame's flags for the current state."""
        state = self.state(now_s)
        return ((protocol.FLAG_ARMED if self.armed and not self.stopped else 0)
                | (protocol.FLAG_ESTOP if state == STOPPED else 0)
                | (protocol.FLAG_WATCHDOG if state == WATCHDOG else 0))

    def status_values(self, now_s: float) -> dict[str, object]:
        c = self.counters
        values: dict[str, object] = {
            "state": self.state(now_s), "armed": self.armed, "stopped": self.stopped, "commands": c.commands,
            "rejected": c.rejected, "saturated": c.saturated, "watchdog_trips": c.watchdog_trips, "stops": c.stops,
            "thrust_n": " ".join(f"{f:.3f}" for f in self.thrust),
            "scale": "none" if self.allocation is None else f"{self.allocation.scale:.3f}",
            "command_age_s": "none" if self.last_command_s is None else f"{now_s - self.last_command_s:.3f}",
        }
        return values
