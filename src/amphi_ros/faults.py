"""Injected message loss in a node's input path (docs/reliability.md): seeded and reproducible.

A decision depends only on (seed, robot, kind, key, sample, copy), never on arrival order or timing, so a lockstep
run with loss is deterministic and the same messages are lost in every run with the same seed. ``copy`` counts
how often the same message (same edge and stamp) arrived: a re-sent event gets its own, independent draw.
"""

from __future__ import annotations

_MASK = (1 << 64) - 1
MEASUREMENT, EVENT = 1, 2


def _splitmix(x: int) -> int:
    x = (x + 0x9E3779B97F4A7C15) & _MASK
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK
    return x ^ (x >> 31)


def uniform(*keys: int) -> float:
    """A uniform number in [0, 1) that is a fixed function of the integer ``keys``."""
    h = 0
    for key in keys:
        h = _splitmix(h ^ (key & _MASK))
    return (h >> 11) * (1.0 / (1 << 53))


class DropModel:
    """Drop a fraction of the measurement clouds and of the remote event messages a robot node receives."""

    def __init__(self, measurements: float = 0.0, events: float = 0.0, seed: int = 0, robot_id: int = 0) -> None:
        for name, p in (("drop_measurements", measurements), ("drop_events", events)):
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name}: expected a fraction in [0, 1], got {p:g}")
        self.measurements = float(measurements)
        self.events = float(events)
        self.seed = int(seed)
        self.robot_id = int(robot_id)
        self._copies: dict[tuple[int, int], int] = {}

    @property
    def active(self) -> bool:
        return self.measurements > 0.0 or self.events > 0.0

    def drop_measurement(self, k: int) -> bool:
        """Whether the cloud of sample ``k`` is lost."""
        return self.measurements > 0.0 and uniform(self.seed, self.robot_id, MEASUREMENT, 0, k) < self.measurements

    def drop_event(self, edge: int, k: int) -> bool:
        """Whether this arrival of the event of ``edge`` stamped at sample ``k`` is lost (each copy drawn anew)."""
        if self.events <= 0.0:
            return False
        copy = self._copies.get((edge, k), 0)
        self._copies[(edge, k)] = copy + 1
        return uniform(self.seed, self.robot_id, EVENT, edge, k, copy) < self.events
