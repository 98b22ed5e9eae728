"""The cmd_vel heartbeat of event-driven actuation (docs/design.md §21) and the thruster watchdog it must stay inside.

Stdlib only: ``amphi run --help`` and ``amphi thrusters --help`` show these defaults without loading numpy.
``amphi_formation.actuation`` and ``amphi_thrusters.layer`` re-export them.
"""

from __future__ import annotations

DEFAULT_HEARTBEAT_S = 0.5
"""s: the longest a realtime robot stays silent on ``cmd_vel`` (its heartbeat period). Keep it well inside the
thruster layer's watchdog (``watchdog_s``, default ``WATCHDOG_PER_HEARTBEAT`` times this) and the simulator's
bound on a silent robot: a lost heartbeat is repaired by the reliable QoS only with the next message."""
WATCHDOG_PER_HEARTBEAT = 2.5
"""The thruster watchdog's default timeout in heartbeat periods: one heartbeat may be lost (repaired at the next
one) and the next may be a sample late without the jets stopping."""
DEFAULT_WATCHDOG_S = WATCHDOG_PER_HEARTBEAT * DEFAULT_HEARTBEAT_S  # s: 1.25 with the default 0.5 s heartbeat
