"""The scenario's ``safety`` section (docs/design.md §18.5): which filter, and its parameters beside it."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from amphi_formation.fields import ScenarioError, known_keys, mapping, number

SAFETY_FILTERS = ("none", "cbf")


@dataclass(frozen=True)
class SafetyParams:
    """``safety: {filter, margin, gamma, memory, spread, tau, range, reacquire}``; ``filter: none`` (the default)
    changes nothing."""

    filter: str = "none"  # none | cbf
    margin: float = 0.05  # m: kept beyond contact (2r between robots, r from an obstacle's surface)
    gamma: float = 4.0  # 1/s: the barrier may shrink at most at this rate, h_{k+1} >= (1 - γ dt) h_k
    memory: float = 2.0  # s: how long a robot that left the view is predicted forward and still avoided
    spread: float = 0.3  # m/s: the prediction's uncertainty grows by this per second out of view (kept in addition)
    tau: float = 0.25  # s: time constant of the velocity estimate of the robots seen
    range: float = 2.0  # m: robots and obstacles farther than this (centre or surface distance) are ignored
    reacquire: float = 0.5  # s: a robot seen again after longer out of view restarts its track's position (tracks)

    @property
    def enabled(self) -> bool:
        return self.filter != "none"


KEYS = frozenset({"filter", "margin", "gamma", "memory", "spread", "tau", "range", "reacquire"})


def parse_safety(raw: Mapping[str, Any], dt: float, radius: float) -> SafetyParams:
    """Validate ``safety`` (default: no filter); ``dt`` [s] and the robot radius r [m] bound its parameters."""
    d = mapping(raw.get("safety", {}), "safety")
    known_keys(d, KEYS, "safety")
    name = d.get("filter", "none")
    if name is False:  # YAML 1.1 reads a bare `off`/`no` as false
        name = "none"
    if name not in SAFETY_FILTERS:
        raise ScenarioError("safety.filter", f"must be one of {', '.join(SAFETY_FILTERS)}, got {name!r}")
    base = SafetyParams()
    margin = number(d.get("margin", base.margin), "safety.margin", minimum=0.0)
    gamma = number(d.get("gamma", base.gamma), "safety.gamma", minimum=0.0, exclusive_min=True)
    if gamma * dt > 1.0 + 1e-12:
        raise ScenarioError("safety.gamma", f"must be at most 1/dt = {1.0 / dt:g} 1/s (the barrier would be "
                            f"allowed to overshoot within one sample), got {gamma:g}")
    memory = number(d.get("memory", base.memory), "safety.memory", minimum=0.0)
    spread = number(d.get("spread", base.spread), "safety.spread", minimum=0.0)
    tau = number(d.get("tau", base.tau), "safety.tau", minimum=dt)
    reach = number(d.get("range", base.range), "safety.range", minimum=0.0, exclusive_min=True)
    # at least one sample: a track re-anchored at every sighting would never estimate a velocity
    reacquire = number(d.get("reacquire", base.reacquire), "safety.reacquire", minimum=dt)
    if reach <= 2 * radius + margin:
        raise ScenarioError("safety.range", f"must exceed 2r + margin = {2 * radius + margin:g} m, got {reach:g}")
    if not math.isfinite(reach):
        raise ScenarioError("safety.range", "must be finite")
    return SafetyParams(str(name), margin, gamma, memory, spread, tau, reach, reacquire)
