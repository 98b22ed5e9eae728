"""Reading a scenario: file -> YAML -> ``--set`` overrides -> validated ``Scenario`` (docs/design.md; README
"Scenario keys"). Every problem is one ``ScenarioError`` naming the field and the reason.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from amphi_formation.controller import ORDERS
from amphi_formation.fields import ScenarioError, choice, known_keys, mapping, name, number
from amphi_formation.limits import MAX_SAMPLES, MAX_SEED, MAX_TEXT_CHARS, MIN_DT_S
from amphi_formation.obstacles import parse_obstacles
from amphi_formation.safety import parse_safety
from amphi_formation.scenario import sections
from amphi_formation.scenario.bounds import check_bounds
from amphi_formation.scenario.checks import check_semantics
from amphi_formation.scenario.reader import load_yaml, read_text
from amphi_formation.scenario.schema import Scenario
from amphi_formation.triggers import TriggerContext

TOP_KEYS = {"name", "description", "duration", "dt", "seed", "order", "omega", "u_max",
            "allow_gamma_above_bound", "trigger", "apf", "sensing", "robot_types", "robots", "edges",
            "formation", "feedforward", "plant", "heading", "lost_edges", "obstacles", "safety", "actuation"}


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read, override (``{"trigger.sigma": 0.3}``) and validate a scenario file."""
    p = Path(path)
    return parse_scenario(read_text(p), overrides, source=str(p))


def parse_scenario(text: str, overrides: Mapping[str, Any] | None = None, source: str = "") -> Scenario:
    """Validate scenario YAML text (see ``load_scenario``); the YAML is read within ``amphi_formation.limits``."""
    return with_overrides(load_yaml(text), (overrides or {}).items(), source)


def with_overrides(document: Any, overrides: Iterable[tuple[str, Any]], source: str = "") -> Scenario:
    """Validate a scenario document (``load_yaml``'s value) with ``(dotted key, value)`` overrides applied in order.
    The overrides are set in ``document`` itself: a caller that validates it again passes a copy."""
    if document is None:  # no document (empty, only comments): say so, not "omega: required"
        raise ScenarioError(source or "scenario", "the file is empty (a scenario is a YAML mapping: "
                                                  "docs/design.md §12)")
    raw = mapping(document, "scenario")
    for key, value in overrides:
        apply_override(raw, key, value)
    return from_dict(raw, source)


def key_path(key: str) -> list[str]:
    """The parts of a dotted key or field: ``robots[0].position`` and ``robots.0.position`` -> robots, 0, position."""
    return key.replace("]", "").replace("[", ".").split(".")


def apply_override(raw: dict[str, Any], key: str, value: Any) -> None:
    """Set a dotted key (``apf.eta``, ``robots[0].position``) in the raw scenario mapping."""
    parts = key_path(key)
    node: Any = raw
    for k, part in enumerate(parts):
        last = k == len(parts) - 1
        if isinstance(node, list):
            # ASCII digits only: "²".isdigit() is true, and int("²") raises
            if not (part.isascii() and part.isdigit()) or len(part) > 9 or int(part) >= len(node):
                raise ScenarioError(key, f"no list element {part!r}")
            if last:
                node[int(part)] = value
            else:
                node = node[int(part)]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                node = node.setdefault(part, {})
        else:
            raise ScenarioError(key, f"cannot set {part!r} inside a {type(node).__name__}")


def _timing(raw: Mapping[str, Any]) -> tuple[float, float]:
    """``duration`` T and ``dt``: both > 0, dt ≤ T, T a whole number of samples."""
    if "duration" not in raw:
        raise ScenarioError("duration", "required (run length T in seconds)")
    duration = number(raw["duration"], "duration", minimum=0.0, exclusive_min=True)
    if "dt" not in raw:
        raise ScenarioError("dt", "required (control period in seconds)")
    dt = number(raw["dt"], "dt", minimum=0.0, exclusive_min=True)
    if dt < MIN_DT_S:  # the nodes count time in integer nanoseconds
        raise ScenarioError("dt", f"must be at least {MIN_DT_S:g} s (the nodes stamp samples in nanoseconds), "
                            f"got {dt:g}")
    if dt > duration:
        raise ScenarioError("dt", f"must not exceed duration ({duration:g} s), got {dt:g}")
    if not duration / dt <= MAX_SAMPLES + 0.5:  # inf for duration 1e300
        raise ScenarioError("duration", f"{duration:g} s is more than {MAX_SAMPLES:,} samples of {dt:g} s")
    if abs(duration / dt - round(duration / dt)) > 1e-6:
        raise ScenarioError("dt", f"duration {duration:g} s is not a whole number of samples of {dt:g} s")
    return duration, dt


def _header(raw: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The scalar top-level keys: name, description, seed, order, omega, u_max, allow_gamma_above_bound."""
    default = Path(source).stem if source else "scenario"
    title = name(raw.get("name", default), "name" if "name" in raw else "name (from the file name; set name:)")
    description = raw.get("description", "")
    if isinstance(description, list | dict | tuple | set) or len(str(description)) > MAX_TEXT_CHARS:
        raise ScenarioError("description", f"expected a text of at most {MAX_TEXT_CHARS:,} characters")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ScenarioError("seed", f"expected an integer in 0..2^63-1, got {seed!r}")
    order = raw.get("order", "design")
    choice(order, ORDERS, "order")
    if "omega" not in raw:
        raise ScenarioError("omega", "required (weight of formation vs APF, in [0, 1])")
    omega = number(raw["omega"], "omega", minimum=0.0, maximum=1.0)
    u_max_raw = raw.get("u_max")
    u_max = None if u_max_raw is None else number(u_max_raw, "u_max", minimum=0.0, exclusive_min=True)
    allow = raw.get("allow_gamma_above_bound", False)
    if not isinstance(allow, bool):
        raise ScenarioError("allow_gamma_above_bound", f"expected true or false, got {allow!r}")
    return {"name": title, "description": str(description), "seed": seed, "order": order,
            "omega": omega, "u_max": u_max, "allow_gamma_above_bound": allow}


def from_dict(raw: dict[str, Any], source: str = "") -> Scenario:
    """Validate a scenario mapping; raises ``ScenarioError`` on the first problem found."""
    known_keys(raw, TOP_KEYS, "")
    header = _header(raw, source)
    duration, dt = _timing(raw)
    robots = sections.parse_robots(raw)
    robot_types = sections.parse_types(raw, robots)
    edges = sections.parse_edges(raw, robots)
    sensing = sections.parse_sensing(raw, robots, robot_types)
    kappa = sections.depth_coefficients(sensing, robots, edges, robot_types)
    trigger, warnings = sections.parse_trigger(raw, TriggerContext(len(edges), kappa, sections.edge_groups(edges)))
    apf = sections.parse_apf(raw)
    links, main_joint, schedule = sections.parse_formation(raw, {r.id for r in robots}, duration)
    ff_mode, ff_tau = sections.parse_feedforward(raw, dt)
    plant = sections.parse_plant(raw, robots, robot_types)
    heading = sections.parse_heading(raw, dt, sum(r.controlled for r in robots))
    lost_after = sections.parse_lost_edges(raw, dt)
    obstacles = parse_obstacles(raw)
    safety = parse_safety(raw, dt, apf.r)
    sc = Scenario(plant=plant,
                  duration=duration, dt=dt, trigger=trigger, apf=apf, sensing=sensing, robot_types=robot_types,
                  robots=robots, edges=edges, links=links, main_joint=main_joint, schedule=schedule, raw=raw,
                  source=source, feedforward_mode=ff_mode, feedforward_tau=ff_tau, warnings=tuple(warnings),
                  heading=heading, lost_after=lost_after, obstacles=obstacles, safety=safety,
                  restart_threshold=sections.parse_restart_threshold(raw),
                  command_deadband=sections.parse_actuation(raw),
                  **header)
    check_bounds(sc)  # first: the semantic checks compute distances, which overflow for coordinates of 1e300
    check_semantics(sc)
    return sc
