"""Scenario YAML: schema, loader and validation (DESIGN §5).

Every problem is reported as a ``ScenarioError`` naming the field (a path such as ``robots[2].position``)
and the reason, so the CLI can print one line and exit 2. Numbers may be written as simple expressions
(``sqrt(2)``, ``3*pi/4``) because the paper states its link angles that way.
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from amphi_formation.control import APF_VARIANTS, ApfParams
from amphi_formation.controller import ORDERS, EdgeSet, FeedForward
from amphi_formation.graph import DirectedGraph
from amphi_formation.linkage import Link, link_vector, solve_linkage, target_edge_vectors
from amphi_formation.triggers import POLICIES, TriggerParams

CONSISTENCY_TOLERANCE = 1e-9  # m
PATH_KINDS = ("static", "linear", "circle")
SENSING_MODES = ("ideal", "stereo")
BUILTIN_TYPES = ("eye2", "eye8")


class ScenarioError(ValueError):
    """An invalid scenario: ``field`` names the offending key path, ``reason`` says what is wrong."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


@dataclass(frozen=True)
class RobotSpec:
    """One robot of the scenario."""

    id: int
    type: str
    controlled: bool
    position: tuple[float, float, float]  # m, initial position (world)
    yaw: float  # rad, heading (held constant: the model is holonomic first order)
    path: Mapping[str, Any]  # scripted robots: {kind: static|linear|circle, ...}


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
    alpha: float
    beta: float
    side: float
    dz: float


@dataclass(frozen=True)
class ReshapeStep:
    """At ``time`` (s) the link states become ``states`` ((L, 2): α, β per link, in link order)."""

    time: float
    states: tuple[tuple[float, float], ...]


@dataclass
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
    trigger: TriggerParams
    apf: ApfParams
    sensing: str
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

    # ---- derived -------------------------------------------------------------------------------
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

    @property
    def ids(self) -> list[int]:
        return [r.id for r in self.robots]

    def index(self, robot_id: int) -> int:
        """Internal 0-based index of a robot id."""
        cache = self.__dict__.get("_index_cache")  # id -> index, rebuilt if the robot list is replaced
        if cache is None or cache[0] is not self.robots or cache[1] != len(self.robots):
            cache = (self.robots, len(self.robots), {r.id: k for k, r in enumerate(self.robots)})
            self.__dict__["_index_cache"] = cache
        try:
            return cache[2][robot_id]
        except KeyError:
            raise ValueError(f"{robot_id} is not a robot id") from None

    @property
    def controlled(self) -> list[int]:
        """Indices of controlled robots."""
        return [k for k, r in enumerate(self.robots) if r.controlled]

    @property
    def graph(self) -> DirectedGraph:
        return DirectedGraph.from_edges(self.n, [(self.index(e.head), self.index(e.tail)) for e in self.edges])

    @property
    def edge_set(self) -> EdgeSet:
        return EdgeSet(np.array([self.index(e.head) for e in self.edges], dtype=np.int64),
                       np.array([self.index(e.tail) for e in self.edges], dtype=np.int64),
                       np.array([self.index(e.sensed_by) for e in self.edges], dtype=np.int64))

    def link_states(self) -> NDArray[np.float64]:
        """Current (initial) link states, shape (L, 2): α, β."""
        return np.array([[lk.alpha, lk.beta] for lk in self.links], dtype=float).reshape(-1, 2)

    def target_edges(self, states: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """e^e_l for the given link states (default: the scenario's), shape (m, 3), metres."""
        st = self.link_states() if states is None else np.asarray(states, dtype=float)
        links = [Link(self.index(lk.parent), self.index(lk.child), float(a), float(b), lk.side, lk.dz)
                 for lk, (a, b) in zip(self.links, st, strict=True)]
        sol = solve_linkage(self.n, links, self.index(self.main_joint))
        es = self.edge_set
        return target_edge_vectors(sol.positions, es.heads.tolist(), es.tails.tolist())

    def linkage_residual(self, states: NDArray[np.float64] | None = None) -> tuple[float, tuple[int, ...]]:
        """Largest cycle mismatch of the links (m) and the robot ids on that cycle."""
        st = self.link_states() if states is None else np.asarray(states, dtype=float)
        links = [Link(self.index(lk.parent), self.index(lk.child), float(a), float(b), lk.side, lk.dz)
                 for lk, (a, b) in zip(self.links, st, strict=True)]
        sol = solve_linkage(self.n, links, self.index(self.main_joint))
        return sol.residual, tuple(self.ids[v] for v in sol.worst_cycle)

    def target_positions(self) -> NDArray[np.float64]:
        """Target positions relative to the main joint, shape (n, 3), metres."""
        links = [Link(self.index(lk.parent), self.index(lk.child), lk.alpha, lk.beta, lk.side, lk.dz)
                 for lk in self.links]
        return solve_linkage(self.n, links, self.index(self.main_joint)).positions

    def feedforward_spec(self) -> FeedForward | None:
        """The controller's velocity feed-forward: ``targets`` feeds forward the estimated velocity of scripted
        tails (the target), ``all`` that of every tail a robot both heads and senses; ``none`` is the paper."""
        if self.feedforward_mode == "none":
            return None
        scripted = {r.id for r in self.robots if not r.controlled}
        sources = np.array([self.feedforward_mode == "all" or e.tail in scripted for e in self.edges], dtype=bool)
        return FeedForward(sources, self.feedforward_tau)

    def initial_positions(self) -> NDArray[np.float64]:
        return np.array([r.position for r in self.robots], dtype=float)

    def yaws(self) -> NDArray[np.float64]:
        return np.array([r.yaw for r in self.robots], dtype=float)


# ---- numbers ------------------------------------------------------------------------------------
_NAMES: dict[str, float] = {"pi": math.pi, "e": math.e}
_FUNCS: dict[str, Callable[[float], float]] = {"sqrt": math.sqrt, "sin": math.sin, "cos": math.cos,
                                               "radians": math.radians}
_BINOPS: dict[type, Callable[[float, float], float]] = {ast.Add: operator.add, ast.Sub: operator.sub,
                                                        ast.Mult: operator.mul, ast.Div: operator.truediv,
                                                        ast.Pow: operator.pow}


def _eval_expr(node: ast.AST) -> float:
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float) and not isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.Name) and node.id in _NAMES:
        return _NAMES[node.id]
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        v = _eval_expr(node.operand)
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        return _BINOPS[type(node.op)](_eval_expr(node.left), _eval_expr(node.right))
    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCS
            and len(node.args) == 1 and not node.keywords):
        return _FUNCS[node.func.id](_eval_expr(node.args[0]))
    raise ValueError("unsupported expression")


def number(value: Any, where: str, *, minimum: float | None = None, maximum: float | None = None,
           exclusive_min: bool = False, exclusive_max: bool = False) -> float:
    """A finite float from a YAML number or a simple expression string, range-checked."""
    if isinstance(value, bool) or value is None:
        raise ScenarioError(where, f"expected a number, got {value!r}")
    if isinstance(value, str):
        try:
            v = _eval_expr(ast.parse(value.strip(), mode="eval").body)
        except (SyntaxError, ValueError, ZeroDivisionError, OverflowError) as exc:
            raise ScenarioError(where, f"expected a number or expression like 3*pi/4, got {value!r}") from exc
    elif isinstance(value, int | float):
        v = float(value)
    else:
        raise ScenarioError(where, f"expected a number, got {type(value).__name__}")
    if not math.isfinite(v):
        raise ScenarioError(where, f"must be finite, got {v}")
    if minimum is not None and (v < minimum or (exclusive_min and v == minimum)):
        raise ScenarioError(where, f"must be {'>' if exclusive_min else '>='} {minimum:g}, got {v:g}")
    if maximum is not None and (v > maximum or (exclusive_max and v == maximum)):
        raise ScenarioError(where, f"must be {'<' if exclusive_max else '<='} {maximum:g}, got {v:g}")
    return v


def _vector(value: Any, where: str) -> tuple[float, float, float]:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ScenarioError(where, f"expected a list of 3 numbers [x, y, z], got {value!r}")
    x, y, z = (number(v, f"{where}[{k}]") for k, v in enumerate(value))
    return (x, y, z)


def _mapping(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ScenarioError(where, f"expected a mapping, got {type(value).__name__}")
    return value


def _list(value: Any, where: str, *, nonempty: bool = True) -> list[Any]:
    if not isinstance(value, list):
        raise ScenarioError(where, f"expected a list, got {type(value).__name__}")
    if nonempty and not value:
        raise ScenarioError(where, "must not be empty")
    return value


def _known_keys(d: Mapping[str, Any], allowed: set[str], where: str) -> None:
    for key in d:
        if key not in allowed:
            prefix = f"{where}." if where else ""
            raise ScenarioError(f"{prefix}{key}", f"unknown key (allowed: {', '.join(sorted(allowed))})")


def _per_edge(value: Any, m: int, where: str, *, minimum: float, exclusive: bool) -> NDArray[np.float64]:
    if isinstance(value, list):
        if len(value) != m:
            raise ScenarioError(where, f"expected one value per edge ({m}), got {len(value)}")
        return np.array([number(v, f"{where}[{k}]", minimum=minimum, exclusive_min=exclusive)
                         for k, v in enumerate(value)])
    return np.full(m, number(value, where, minimum=minimum, exclusive_min=exclusive))


def _robot_id(value: Any, where: str, ids: list[int]) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(where, f"expected a robot id (integer), got {value!r}")
    if value not in ids:
        raise ScenarioError(where, f"unknown robot id {value} (robots: {', '.join(map(str, ids))})")
    return value


# ---- loader -------------------------------------------------------------------------------------
TOP_KEYS = {"name", "description", "duration", "dt", "seed", "order", "omega", "u_max",
            "allow_gamma_above_bound", "trigger", "apf", "sensing", "robot_types", "robots", "edges",
            "formation", "feedforward"}
FEEDFORWARD_MODES = ("none", "targets", "all")


def load_scenario(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read, override (``{"trigger.sigma": 0.3}``) and validate a scenario file."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ScenarioError(str(p), f"cannot read file ({exc.strerror})") from exc
    return parse_scenario(text, overrides, source=str(p))


def parse_scenario(text: str, overrides: Mapping[str, Any] | None = None, source: str = "") -> Scenario:
    """Validate scenario YAML text (see ``load_scenario``)."""
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "yaml"
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ScenarioError(where, f"YAML syntax error: {problem}") from exc
    raw = _mapping(raw, "scenario") if raw is not None else {}
    for key, value in (overrides or {}).items():
        apply_override(raw, key, value)
    return from_dict(raw, source)


def apply_override(raw: dict[str, Any], key: str, value: Any) -> None:
    """Set a dotted key (``apf.eta``, ``robots[0].position``) in the raw scenario mapping."""
    parts = key.replace("]", "").replace("[", ".").split(".")
    node: Any = raw
    for k, part in enumerate(parts):
        last = k == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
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


def from_dict(raw: dict[str, Any], source: str = "") -> Scenario:
    """Validate a scenario mapping; raises ``ScenarioError`` on the first problem found."""
    _known_keys(raw, TOP_KEYS, "")
    name = raw.get("name", Path(source).stem if source else "scenario")
    if not isinstance(name, str) or not name or not name.replace("_", "").replace("-", "").isalnum():
        raise ScenarioError("name", f"expected a name of letters, digits, '_' or '-', got {name!r}")
    description = str(raw.get("description", ""))
    if "duration" not in raw:
        raise ScenarioError("duration", "required (run length T in seconds)")
    duration = number(raw["duration"], "duration", minimum=0.0, exclusive_min=True)
    if "dt" not in raw:
        raise ScenarioError("dt", "required (control period in seconds)")
    dt = number(raw["dt"], "dt", minimum=0.0, exclusive_min=True)
    if dt > duration:
        raise ScenarioError("dt", f"must not exceed duration ({duration:g} s), got {dt:g}")
    if abs(duration / dt - round(duration / dt)) > 1e-6:
        raise ScenarioError("dt", f"duration {duration:g} s is not a whole number of samples of {dt:g} s")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError("seed", f"expected a non-negative integer, got {seed!r}")
    order = raw.get("order", "design")
    if order not in ORDERS:
        raise ScenarioError("order", f"must be one of {', '.join(ORDERS)}, got {order!r}")
    if "omega" not in raw:
        raise ScenarioError("omega", "required (weight of formation vs APF, in [0, 1])")
    omega = number(raw["omega"], "omega", minimum=0.0, maximum=1.0)
    u_max_raw = raw.get("u_max")
    u_max = None if u_max_raw is None else number(u_max_raw, "u_max", minimum=0.0, exclusive_min=True)
    allow = raw.get("allow_gamma_above_bound", False)
    if not isinstance(allow, bool):
        raise ScenarioError("allow_gamma_above_bound", f"expected true or false, got {allow!r}")

    robots = _parse_robots(raw)
    ids = [r.id for r in robots]
    robot_types = _parse_types(raw, robots)
    edges = _parse_edges(raw, robots)
    m = len(edges)
    sensing_raw = _mapping(raw.get("sensing", {"mode": "ideal"}), "sensing")
    _known_keys(sensing_raw, {"mode"}, "sensing")
    sensing = sensing_raw.get("mode", "ideal")
    if sensing not in SENSING_MODES:
        raise ScenarioError("sensing.mode", f"must be one of {', '.join(SENSING_MODES)}, got {sensing!r}")
    by_id = {r.id: r for r in robots}
    sensor_types = [by_id[e.sensed_by].type for e in edges] if sensing == "stereo" else None
    trigger = _parse_trigger(raw, m, robot_types, sensor_types)
    apf = _parse_apf(raw)
    links, main_joint, schedule = _parse_formation(raw, ids, duration)

    ff_mode, ff_tau = _parse_feedforward(raw, dt)
    sc = Scenario(name, description, duration, dt, seed, order, omega, u_max, allow, trigger, apf, sensing,
                  robot_types, robots, edges, links, main_joint, schedule, raw, source, ff_mode, ff_tau)
    _check_semantics(sc)
    return sc


def _parse_robots(raw: Mapping[str, Any]) -> list[RobotSpec]:
    if "robots" not in raw:
        raise ScenarioError("robots", "required (the fleet)")
    items = _list(raw["robots"], "robots")
    robots: list[RobotSpec] = []
    seen: set[int] = set()
    for k, item in enumerate(items):
        where = f"robots[{k}]"
        d = _mapping(item, where)
        _known_keys(d, {"id", "type", "controlled", "position", "yaw", "path"}, where)
        rid = d.get("id")
        if isinstance(rid, bool) or not isinstance(rid, int) or rid < 1:
            raise ScenarioError(f"{where}.id", f"expected a positive integer, got {rid!r}")
        if rid in seen:
            raise ScenarioError(f"{where}.id", f"duplicate robot id {rid}")
        seen.add(rid)
        rtype = d.get("type", "eye2")
        if not isinstance(rtype, str):
            raise ScenarioError(f"{where}.type", f"expected a robot type name, got {rtype!r}")
        controlled = d.get("controlled", True)
        if not isinstance(controlled, bool):
            raise ScenarioError(f"{where}.controlled", f"expected true or false, got {controlled!r}")
        if "position" not in d:
            raise ScenarioError(f"{where}.position", "required ([x, y, z] in metres)")
        pos = _vector(d["position"], f"{where}.position")
        yaw = number(d.get("yaw", 0.0), f"{where}.yaw", minimum=-2 * math.pi, maximum=2 * math.pi)
        path = _parse_path(d.get("path", {"kind": "static"}), f"{where}.path", controlled)
        robots.append(RobotSpec(rid, rtype, controlled, pos, yaw, path))
    if not any(r.controlled for r in robots):
        raise ScenarioError("robots", "no controlled robot (at least one needs controlled: true)")
    return robots


def _parse_path(value: Any, where: str, controlled: bool) -> dict[str, Any]:
    d = _mapping(value, where)
    if controlled and d.get("kind", "static") != "static":
        raise ScenarioError(where, "a controlled robot cannot follow a scripted path")
    kind = d.get("kind", "static")
    if kind not in PATH_KINDS:
        raise ScenarioError(f"{where}.kind", f"must be one of {', '.join(PATH_KINDS)}, got {kind!r}")
    if kind == "static":
        _known_keys(d, {"kind"}, where)
        return {"kind": "static"}
    if kind == "linear":
        _known_keys(d, {"kind", "velocity", "start_time"}, where)
        return {"kind": "linear", "velocity": _vector(d.get("velocity"), f"{where}.velocity"),
                "start_time": number(d.get("start_time", 0.0), f"{where}.start_time", minimum=0.0)}
    _known_keys(d, {"kind", "center", "angular_speed", "start_time"}, where)
    return {"kind": "circle", "center": _vector(d.get("center"), f"{where}.center"),
            "angular_speed": number(d.get("angular_speed"), f"{where}.angular_speed"),
            "start_time": number(d.get("start_time", 0.0), f"{where}.start_time", minimum=0.0)}


def _parse_types(raw: Mapping[str, Any], robots: list[RobotSpec]) -> dict[str, dict[str, Any]]:
    types: dict[str, dict[str, Any]] = {t: {"base": t} for t in BUILTIN_TYPES}
    for name, spec in _mapping(raw.get("robot_types", {}), "robot_types").items():
        where = f"robot_types.{name}"
        d = _mapping(spec, where)
        _known_keys(d, {"base", "rig"}, where)
        base = d.get("base", "eye2")
        if base not in BUILTIN_TYPES:
            raise ScenarioError(f"{where}.base", f"must be one of {', '.join(BUILTIN_TYPES)}, got {base!r}")
        rig = _mapping(d.get("rig", {}), f"{where}.rig")
        types[str(name)] = {"base": base, "rig": dict(rig)}
    for k, r in enumerate(robots):
        if r.type not in types:
            raise ScenarioError(f"robots[{k}].type", f"unknown robot type {r.type!r} "
                                f"(known: {', '.join(sorted(types))})")
    return types


def _parse_edges(raw: Mapping[str, Any], robots: list[RobotSpec]) -> list[EdgeSpec]:
    if "edges" not in raw:
        raise ScenarioError("edges", "required (the communication graph)")
    ids = [r.id for r in robots]
    controlled = {r.id for r in robots if r.controlled}
    edges: list[EdgeSpec] = []
    seen: set[tuple[int, int]] = set()
    for k, item in enumerate(_list(raw["edges"], "edges")):
        where = f"edges[{k}]"
        d = _mapping(item, where)
        _known_keys(d, {"head", "tail", "sensed_by"}, where)
        head = _robot_id(d.get("head"), f"{where}.head", ids)
        tail = _robot_id(d.get("tail"), f"{where}.tail", ids)
        if head == tail:
            raise ScenarioError(where, f"self-loop {head} <- {tail}")
        if (head, tail) in seen:
            raise ScenarioError(where, f"duplicate edge {head} <- {tail}")
        seen.add((head, tail))
        if head not in controlled:
            raise ScenarioError(f"{where}.head", f"robot {head} is scripted: only a controlled robot can head an edge")
        sensed_by = _robot_id(d.get("sensed_by", head), f"{where}.sensed_by", ids)
        if sensed_by not in controlled:
            raise ScenarioError(f"{where}.sensed_by", f"robot {sensed_by} is scripted and runs no robot node")
        edges.append(EdgeSpec(head, tail, sensed_by))
    return edges


def _parse_trigger(raw: Mapping[str, Any], m: int, robot_types: Mapping[str, Mapping[str, Any]] | None = None,
                   sensor_types: list[str] | None = None) -> TriggerParams:
    """The ``trigger`` block; ``sensor_types`` (robot type of each edge's sensing robot, stereo sensing only)
    gives the ``stereo`` policy its depth noise coefficients κ_l."""
    d = _mapping(raw.get("trigger"), "trigger") if "trigger" in raw else {}
    _known_keys(d, {"policy", "sigma", "gamma", "c0", "theta", "eta_decay", "eta0", "noise_k", "depth_coeff"},
                "trigger")
    policy = d.get("policy", "exponential")
    if policy not in POLICIES:
        raise ScenarioError("trigger.policy", f"must be one of {', '.join(POLICIES)}, got {policy!r}")
    needs = policy != "periodic"
    if needs and "sigma" not in d:
        raise ScenarioError("trigger.sigma", f"required for policy {policy}")
    if needs and "gamma" not in d:
        raise ScenarioError("trigger.gamma", f"required for policy {policy}")
    sigma = _per_edge(d.get("sigma", 1.0), m, "trigger.sigma", minimum=0.0, exclusive=True)
    gamma = number(d.get("gamma", 0.0), "trigger.gamma", minimum=0.0, exclusive_min=needs)
    if policy in ("mixed", "dynamic", "stereo", "stereo_dynamic") and "c0" not in d:
        raise ScenarioError("trigger.c0", f"required for policy {policy} (the noise floor in metres)")
    c0 = _per_edge(d.get("c0", 0.0), m, "trigger.c0", minimum=0.0, exclusive=False)
    theta = number(d.get("theta", 1.0), "trigger.theta", minimum=0.0, exclusive_min=True)
    eta_decay = number(d.get("eta_decay", 1.0), "trigger.eta_decay", minimum=0.0, exclusive_min=True)
    eta0 = number(d.get("eta0", 0.0), "trigger.eta0", minimum=0.0)
    noise_k = number(d.get("noise_k", 3.0), "trigger.noise_k", minimum=0.0)
    depth_coeff = None
    if "depth_coeff" in d:
        depth_coeff = _per_edge(d["depth_coeff"], m, "trigger.depth_coeff", minimum=0.0, exclusive=False)
    elif policy in ("stereo", "stereo_dynamic"):
        depth_coeff = _depth_coefficients(robot_types or {}, sensor_types, m)
    return TriggerParams(policy, sigma, gamma, c0, theta, eta_decay, eta0, noise_k, depth_coeff)


def _depth_coefficients(robot_types: Mapping[str, Mapping[str, Any]], sensor_types: list[str] | None,
                        m: int) -> NDArray[np.float64]:
    """κ_l (1/m): depth noise std at 1 m of the rigs of each edge's sensing robot (0 under ideal sensing)."""
    if sensor_types is None:
        return np.zeros(m)
    from amphi_sim.stereo import depth_std, eight_eye_rigs, two_eye_rigs  # the rig model (numpy + OpenCV)

    coeff: dict[str, float] = {}
    for name in set(sensor_types):
        spec = robot_types[name]
        make = eight_eye_rigs if spec.get("base") == "eye8" else two_eye_rigs
        try:
            rigs = make(**spec.get("rig", {}))
        except (TypeError, ValueError) as exc:
            raise ScenarioError(f"robot_types.{name}.rig", str(exc)) from exc
        coeff[name] = max(depth_std(1.0, rig, include_quantization=True) for rig in rigs)
    return np.array([coeff[t] for t in sensor_types])


def _parse_feedforward(raw: Mapping[str, Any], dt: float) -> tuple[str, float]:
    """``feedforward: {mode: none | targets | all, tau: seconds}`` (default: none)."""
    d = _mapping(raw.get("feedforward", {}), "feedforward")
    _known_keys(d, {"mode", "tau"}, "feedforward")
    mode = d.get("mode", "none")
    if mode not in FEEDFORWARD_MODES:
        raise ScenarioError("feedforward.mode", f"must be one of {', '.join(FEEDFORWARD_MODES)}, got {mode!r}")
    tau = number(d.get("tau", 1.0), "feedforward.tau", minimum=dt)
    return mode, tau


def _parse_apf(raw: Mapping[str, Any]) -> ApfParams:
    d = _mapping(raw.get("apf", {}), "apf")
    _known_keys(d, {"variant", "eta", "r", "d0"}, "apf")
    variant = d.get("variant", "continuous")
    if variant is False:  # YAML 1.1 reads a bare `off` as false
        variant = "off"
    if variant not in APF_VARIANTS:
        raise ScenarioError("apf.variant", f"must be one of {', '.join(APF_VARIANTS)}, got {variant!r}")
    if "r" not in d:
        raise ScenarioError("apf.r", "required (robot radius in metres)")
    r = number(d["r"], "apf.r", minimum=0.0, exclusive_min=True)
    eta = number(d.get("eta", 0.05), "apf.eta", minimum=0.0)
    d0 = number(d.get("d0", 4 * r), "apf.d0", minimum=0.0, exclusive_min=True)
    if d0 <= r:
        raise ScenarioError("apf.d0", f"protection distance must exceed the radius r = {r:g} m, got {d0:g}")
    return ApfParams(variant, eta, r, d0)


def _parse_formation(raw: Mapping[str, Any], ids: list[int], duration: float
                     ) -> tuple[list[LinkSpec], int, list[ReshapeStep]]:
    if "formation" not in raw:
        raise ScenarioError("formation", "required (virtual links that define the target shape)")
    d = _mapping(raw["formation"], "formation")
    _known_keys(d, {"main_joint", "links", "schedule"}, "formation")
    links: list[LinkSpec] = []
    for k, item in enumerate(_list(d.get("links"), "formation.links")):
        where = f"formation.links[{k}]"
        lk = _mapping(item, where)
        _known_keys(lk, {"parent", "child", "alpha", "beta", "side", "dz"}, where)
        parent = _robot_id(lk.get("parent"), f"{where}.parent", ids)
        child = _robot_id(lk.get("child"), f"{where}.child", ids)
        if parent == child:
            raise ScenarioError(where, f"link from robot {parent} to itself")
        for key in ("alpha", "beta"):
            if key not in lk:
                raise ScenarioError(f"{where}.{key}", "required")
        side = number(lk.get("side", 1), f"{where}.side")
        if side not in (-1.0, 1.0):
            raise ScenarioError(f"{where}.side", f"must be -1 (left) or +1 (right), got {side:g}")
        links.append(LinkSpec(parent, child, number(lk["alpha"], f"{where}.alpha"),
                              number(lk["beta"], f"{where}.beta", minimum=0.0, exclusive_min=True), side,
                              number(lk.get("dz", 0.0), f"{where}.dz")))
    main = _robot_id(d.get("main_joint", links[0].parent), "formation.main_joint", ids)
    schedule: list[ReshapeStep] = []
    last = 0.0
    for k, item in enumerate(_list(d.get("schedule", []), "formation.schedule", nonempty=False)):
        where = f"formation.schedule[{k}]"
        st = _mapping(item, where)
        _known_keys(st, {"time", "states"}, where)
        t = number(st.get("time"), f"{where}.time", minimum=last, exclusive_min=True, maximum=duration)
        states = _list(st.get("states"), f"{where}.states")
        if len(states) != len(links):
            raise ScenarioError(f"{where}.states", f"expected one [alpha, beta] per link ({len(links)}), "
                                f"got {len(states)}")
        pairs = []
        for q, s in enumerate(states):
            if not isinstance(s, list) or len(s) != 2:
                raise ScenarioError(f"{where}.states[{q}]", f"expected [alpha, beta], got {s!r}")
            pairs.append((number(s[0], f"{where}.states[{q}][0]"),
                          number(s[1], f"{where}.states[{q}][1]", minimum=0.0, exclusive_min=True)))
        schedule.append(ReshapeStep(t, tuple(pairs)))
        last = t
    return links, main, schedule


def _check_semantics(sc: Scenario) -> None:
    g = sc.graph
    if not g.has_spanning_tree():
        missing = [sc.ids[v] for v in g.unreachable_from_best_root()]
        raise ScenarioError("edges", "graph has no directed spanning tree: robots "
                            f"{', '.join(map(str, missing))} are unreachable from the best root")
    idx = {rid: k for k, rid in enumerate(sc.ids)}
    links = [Link(idx[lk.parent], idx[lk.child], lk.alpha, lk.beta, lk.side, lk.dz) for lk in sc.links]
    sol = solve_linkage(sc.n, links, idx[sc.main_joint])
    edge_robots = {e.head for e in sc.edges} | {e.tail for e in sc.edges}
    unplaced = [rid for rid in sorted(edge_robots) if not sol.reached[idx[rid]]]
    if unplaced:
        raise ScenarioError("formation.links", f"robots {', '.join(map(str, unplaced))} are not connected "
                            f"to the main joint {sc.main_joint} by any link")
    for k, step in enumerate([None, *sc.schedule]):
        states = None if step is None else np.array(step.states)
        residual, cycle = sc.linkage_residual(states)
        if residual > CONSISTENCY_TOLERANCE:
            where = "formation.links" if step is None else f"formation.schedule[{k - 1}]"
            raise ScenarioError(where, f"inconsistent targets: cycle {' -> '.join(map(str, cycle))} misses "
                                f"closing by {residual:.3g} m")
    positions = sc.initial_positions()
    # The first overlapping pair in (a, b) order; a k-d tree lists the candidates (with a margin over 2r), the
    # exact test is the same as checking all pairs.
    close = cKDTree(positions).query_pairs(2 * sc.apf.r * (1 + 1e-9) + 1e-12, output_type="ndarray")
    for a, b in sorted(map(tuple, close.tolist())):
        d = float(np.linalg.norm(positions[a] - positions[b]))
        if d <= 2 * sc.apf.r:
            raise ScenarioError(f"robots[{b}].position", f"robots {sc.ids[a]} and {sc.ids[b]} start "
                                f"{d:.3f} m apart, closer than 2r = {2 * sc.apf.r:g} m (they overlap)")


def gamma_warning(sc: Scenario) -> str | None:
    """Why γ is unsafe for this scenario's graph, or None (periodic ignores γ)."""
    if sc.trigger.policy == "periodic":
        return None
    bound = sc.graph.gamma_bound(sc.omega)
    if sc.trigger.gamma < bound:
        return None
    return (f"{sc.trigger.gamma:g} is not below the bound omega*min Re(lambda_i>=2)/2 = {bound:.3f} 1/s: "
            "the threshold decays faster than the formation converges and events pile up")


def require_gamma_ok(sc: Scenario, allow: bool = False) -> None:
    """Refuse a γ above the bound unless the scenario or the caller opted in (``simulate``, ``run``)."""
    why = gamma_warning(sc)
    if why and not (allow or sc.allow_gamma_above_bound):
        raise ScenarioError("trigger.gamma", f"{why}; set allow_gamma_above_bound: true in the scenario "
                            "or pass --allow-gamma-above-bound to run it anyway")


def link_offsets(sc: Scenario) -> NDArray[np.float64]:
    """Child - parent offset of every link, shape (L, 3), metres (for plots and markers)."""
    st = sc.link_states()
    return link_vector(st[:, 0], st[:, 1], np.array([lk.side for lk in sc.links]),
                       np.array([lk.dz for lk in sc.links]))
