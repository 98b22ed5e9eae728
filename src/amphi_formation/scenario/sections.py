"""Parsers of the scenario's sections (docs/design.md; the scenario keys in README "Where things live").

Each returns validated values or raises ``ScenarioError`` naming the field. The registries' own keys are read by the
registry entries: trigger policies (``amphi_formation.triggers``), sensing models (``amphi_formation.sensing``) and
path kinds (``amphi_formation.paths``).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from amphi_formation.control import APF_VARIANTS, ApfParams
from amphi_formation.fields import (
    ScenarioError,
    choice,
    known_keys,
    listing,
    mapping,
    name,
    number,
    robot_id,
    vector,
)
from amphi_formation.heading import HEADING_SOURCES, HeadingSpec, ImuSpec
from amphi_formation.limits import MAX_EDGES, MAX_ROBOT_ID, MAX_ROBOTS, MAX_SCHEDULE_STEPS
from amphi_formation.paths import parse_path
from amphi_formation.scenario.schema import EdgeSpec, LinkSpec, ReshapeStep, RobotSpec, build_rigs
from amphi_formation.sensing import SENSING_MODELS, SensingConfig
from amphi_formation.sensing.rigs import RIG_FACTORIES, depth_std
from amphi_formation.thrusters import parse_thrusters, thrusters_of
from amphi_formation.triggers import ALL_KEYS, POLICIES, TriggerContext, TriggerPolicy

FEEDFORWARD_MODES = ("none", "targets", "all")
PLANT_MODELS = ("kinematic", "drag")  # docs/design.md §15.3: p' = u (the paper), or thrust -> velocity with drag
BARRIER_MARGIN = 0.05  # m: the barrier APF's default margin beyond contact (2r)


def parse_robots(raw: Mapping[str, Any]) -> list[RobotSpec]:
    if "robots" not in raw:
        raise ScenarioError("robots", "required (the fleet)")
    robots: list[RobotSpec] = []
    seen: set[int] = set()
    for k, item in enumerate(listing(raw["robots"], "robots", maximum=MAX_ROBOTS)):
        where = f"robots[{k}]"
        d = mapping(item, where)
        known_keys(d, {"id", "type", "controlled", "position", "yaw", "path"}, where)
        rid = d.get("id")
        if isinstance(rid, bool) or not isinstance(rid, int) or not 1 <= rid <= MAX_ROBOT_ID:
            raise ScenarioError(f"{where}.id", f"expected a positive integer up to {MAX_ROBOT_ID}, got {rid!r}")
        if rid in seen:
            raise ScenarioError(f"{where}.id", f"duplicate robot id {rid}")
        seen.add(rid)
        rtype = name(d.get("type", "eye2"), f"{where}.type")
        controlled = d.get("controlled", True)
        if not isinstance(controlled, bool):
            raise ScenarioError(f"{where}.controlled", f"expected true or false, got {controlled!r}")
        if "position" not in d:
            raise ScenarioError(f"{where}.position", "required ([x, y, z] in metres)")
        pos = vector(d["position"], f"{where}.position")
        yaw = number(d.get("yaw", 0.0), f"{where}.yaw", minimum=-2 * math.pi, maximum=2 * math.pi)
        path = parse_path(d.get("path", {"kind": "static"}), f"{where}.path", controlled)
        robots.append(RobotSpec(rid, rtype, controlled, pos, yaw, path))
    if not any(r.controlled for r in robots):
        raise ScenarioError("robots", "no controlled robot (at least one needs controlled: true)")
    return robots


def parse_types(raw: Mapping[str, Any], robots: list[RobotSpec]) -> dict[str, dict[str, Any]]:
    """``robot_types``: named variants of the built-in types (``base``) with rig overrides (``rig``) and optional
    water-jet thrusters (``thrusters``, ``amphi_formation.thrusters.parse_thrusters``)."""
    types: dict[str, dict[str, Any]] = {t: {"base": t} for t in RIG_FACTORIES}
    for type_name, spec in mapping(raw.get("robot_types", {}), "robot_types").items():
        where = f"robot_types.{name(type_name, 'robot_types')}"
        d = mapping(spec, where)
        known_keys(d, {"base", "rig", "thrusters"}, where)
        base = choice(d.get("base", "eye2"), RIG_FACTORIES, f"{where}.base")
        rig = mapping(d.get("rig", {}), f"{where}.rig")
        types[type_name] = {"base": base, "rig": dict(rig)}
        if "thrusters" in d:
            types[type_name]["thrusters"] = parse_thrusters(d["thrusters"], f"{where}.thrusters")
    for k, r in enumerate(robots):
        if r.type not in types:
            raise ScenarioError(f"robots[{k}].type", f"unknown robot type {r.type!r} "
                                f"(known: {', '.join(sorted(types))})")
    return types


def parse_edges(raw: Mapping[str, Any], robots: list[RobotSpec]) -> list[EdgeSpec]:
    if "edges" not in raw:
        raise ScenarioError("edges", "required (the communication graph)")
    ids = {r.id for r in robots}
    controlled = {r.id for r in robots if r.controlled}
    edges: list[EdgeSpec] = []
    seen: set[tuple[int, int]] = set()
    for k, item in enumerate(listing(raw["edges"], "edges", maximum=MAX_EDGES)):
        where = f"edges[{k}]"
        d = mapping(item, where)
        known_keys(d, {"head", "tail", "sensed_by"}, where)
        head = robot_id(d.get("head"), f"{where}.head", ids)
        tail = robot_id(d.get("tail"), f"{where}.tail", ids)
        if head == tail:
            raise ScenarioError(where, f"self-loop {head} <- {tail}")
        if (head, tail) in seen:
            raise ScenarioError(where, f"duplicate edge {head} <- {tail}")
        seen.add((head, tail))
        if head not in controlled:
            raise ScenarioError(f"{where}.head", f"robot {head} is scripted: only a controlled robot can head an edge")
        sensed_by = robot_id(d.get("sensed_by", head), f"{where}.sensed_by", ids)
        if sensed_by not in controlled:
            raise ScenarioError(f"{where}.sensed_by", f"robot {sensed_by} is scripted and runs no robot node")
        edges.append(EdgeSpec(head, tail, sensed_by))
    return edges


def parse_sensing(raw: Mapping[str, Any], robots: list[RobotSpec],
                  robot_types: Mapping[str, Mapping[str, Any]]) -> SensingConfig:
    """``sensing: {mode: <SENSING_MODELS>, ...}``; rig-bounded models validate the rigs of every robot type used."""
    d = mapping(raw.get("sensing", {"mode": "ideal"}), "sensing")
    mode = choice(d.get("mode", "ideal"), SENSING_MODELS, "sensing.mode")
    spec = SENSING_MODELS[mode]
    known_keys(d, {"mode", *spec.keys}, "sensing")
    if not spec.exact:
        for rtype in dict.fromkeys(r.type for r in robots):
            build_rigs(robot_types, rtype)
    return SensingConfig(spec, spec.parse(d))


def depth_coefficients(sensing: SensingConfig, robots: list[RobotSpec], edges: list[EdgeSpec],
                       robot_types: Mapping[str, Mapping[str, Any]]) -> NDArray[np.float64] | None:
    """κ_l (1/m): depth noise std at 1 m of the rigs of each edge's sensing robot; None under exact sensing."""
    if sensing.spec.exact:
        return None
    type_of = {r.id: r.type for r in robots}
    coeff = {t: max(depth_std(1.0, rig, include_quantization=True) for rig in build_rigs(robot_types, t))
             for t in {type_of[e.sensed_by] for e in edges}}
    return np.array([coeff[type_of[e.sensed_by]] for e in edges])


def edge_groups(edges: list[EdgeSpec]) -> NDArray[np.int64]:
    """(m,) a number per (sensing robot, head) pair, in order of first appearance: the edges whose sent values one
    sensing robot holds for one head (the state-dependent triggers' threshold sums over them)."""
    numbers: dict[tuple[int, int], int] = {}
    return np.array([numbers.setdefault((e.sensed_by, e.head), len(numbers)) for e in edges], dtype=np.int64)


def parse_trigger(raw: Mapping[str, Any], ctx: TriggerContext) -> tuple[TriggerPolicy, list[str]]:
    """The ``trigger`` block: the policy, validated by the policy; keys that belong to other policies are returned
    as warnings (switching ``trigger.policy`` with ``--set`` leaves the previous policy's keys behind)."""
    d = mapping(raw.get("trigger"), "trigger") if "trigger" in raw else {}
    known_keys(d, {"policy", *ALL_KEYS}, "trigger")
    policy_name = choice(d.get("policy", "exponential"), POLICIES, "trigger.policy")
    policy = POLICIES[policy_name]
    unused = [f"trigger.{k}: not a parameter of policy {policy_name}, ignored" for k in d if k != "policy"
              and k not in policy.keys]
    return policy.parse(d, ctx), unused


def parse_apf(raw: Mapping[str, Any]) -> ApfParams:
    d = mapping(raw.get("apf", {}), "apf")
    known_keys(d, {"variant", "eta", "r", "d0", "margin"}, "apf")
    variant = d.get("variant", "continuous")
    if variant is False:  # YAML 1.1 reads a bare `off` as false
        variant = "off"
    choice(variant, APF_VARIANTS, "apf.variant")
    if "r" not in d:
        raise ScenarioError("apf.r", "required (robot radius in metres)")
    r = number(d["r"], "apf.r", minimum=0.0, exclusive_min=True)
    eta = number(d.get("eta", 0.05), "apf.eta", minimum=0.0)
    d0 = number(d.get("d0", 4 * r), "apf.d0", minimum=0.0, exclusive_min=True)
    if d0 <= r:
        raise ScenarioError("apf.d0", f"protection distance must exceed the radius r = {r:g} m, got {d0:g}")
    if variant != "barrier":
        return ApfParams(variant, eta, r, d0)
    margin = number(d.get("margin", BARRIER_MARGIN), "apf.margin", minimum=0.0)
    if d0 <= 2 * r + margin:
        raise ScenarioError("apf.d0", f"the barrier variant needs d0 > 2r + margin = {2 * r + margin:g} m, got {d0:g}")
    return ApfParams(variant, eta, r, d0, margin)


def parse_formation(raw: Mapping[str, Any], ids: Collection[int], duration: float
                    ) -> tuple[list[LinkSpec], int, list[ReshapeStep]]:
    if "formation" not in raw:
        raise ScenarioError("formation", "required (virtual links that define the target shape)")
    d = mapping(raw["formation"], "formation")
    known_keys(d, {"main_joint", "links", "schedule", "restart_threshold"}, "formation")
    links: list[LinkSpec] = []
    for k, item in enumerate(listing(d.get("links"), "formation.links", maximum=MAX_EDGES)):
        where = f"formation.links[{k}]"
        lk = mapping(item, where)
        known_keys(lk, {"parent", "child", "alpha", "beta", "side", "dz"}, where)
        parent = robot_id(lk.get("parent"), f"{where}.parent", ids)
        child = robot_id(lk.get("child"), f"{where}.child", ids)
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
    main = robot_id(d.get("main_joint", links[0].parent), "formation.main_joint", ids)
    return links, main, _parse_schedule(d, len(links), duration)


def parse_restart_threshold(raw: Mapping[str, Any]) -> bool:
    """``formation.restart_threshold`` (default true): a reshape restarts the threshold's time origin."""
    value = mapping(raw["formation"], "formation").get("restart_threshold", True)
    if not isinstance(value, bool):
        raise ScenarioError("formation.restart_threshold", f"expected true or false, got {value!r}")
    return value


def _parse_schedule(d: Mapping[str, Any], n_links: int, duration: float) -> list[ReshapeStep]:
    schedule: list[ReshapeStep] = []
    last = 0.0
    for k, item in enumerate(listing(d.get("schedule", []), "formation.schedule", nonempty=False,
                                     maximum=MAX_SCHEDULE_STEPS)):
        where = f"formation.schedule[{k}]"
        st = mapping(item, where)
        known_keys(st, {"time", "states"}, where)
        t = number(st.get("time"), f"{where}.time", minimum=last, exclusive_min=True, maximum=duration)
        states = listing(st.get("states"), f"{where}.states")
        if len(states) != n_links:
            raise ScenarioError(f"{where}.states", f"expected one [alpha, beta] per link ({n_links}), "
                                f"got {len(states)}")
        pairs = []
        for q, s in enumerate(states):
            if not isinstance(s, list) or len(s) != 2:
                raise ScenarioError(f"{where}.states[{q}]", f"expected [alpha, beta], got {s!r}")
            pairs.append((number(s[0], f"{where}.states[{q}][0]"),
                          number(s[1], f"{where}.states[{q}][1]", minimum=0.0, exclusive_min=True)))
        schedule.append(ReshapeStep(t, tuple(pairs)))
        last = t
    return schedule


def parse_feedforward(raw: Mapping[str, Any], dt: float) -> tuple[str, float]:
    """``feedforward: {mode: none | targets | all, tau: seconds}`` (default: none)."""
    d = mapping(raw.get("feedforward", {}), "feedforward")
    known_keys(d, {"mode", "tau"}, "feedforward")
    mode = choice(d.get("mode", "none"), FEEDFORWARD_MODES, "feedforward.mode")
    tau = number(d.get("tau", 1.0), "feedforward.tau", minimum=dt)
    return mode, tau


def parse_plant(raw: Mapping[str, Any], robots: list[RobotSpec], robot_types: Mapping[str, Mapping[str, Any]]) -> str:
    """``plant: {model: kinematic | drag}`` (default kinematic): how the simulator turns commands into motion. ``drag``
    needs thrusters on the type of every controlled robot."""
    d = mapping(raw.get("plant", {}), "plant")
    known_keys(d, {"model"}, "plant")
    model = choice(d.get("model", "kinematic"), PLANT_MODELS, "plant.model")
    if model == "drag":
        for k, r in enumerate(robots):
            if r.controlled and thrusters_of(robot_types, r.type) is None:
                raise ScenarioError(f"robots[{k}].type", f"plant.model drag needs thrusters: robot type {r.type!r} "
                                    f"declares none (robot_types.{r.type}.thrusters)")
    return model


def parse_heading(raw: Mapping[str, Any], dt: float, n_controlled: int) -> HeadingSpec:
    """``heading: {source: scenario | imu, control, max_rate, margin, search_after, imu: {...}}`` (docs/design.md
    §16); every key optional, the default is the paper's fixed yaw."""
    d = mapping(raw.get("heading", {}), "heading")
    known_keys(d, {"source", "control", "max_rate", "margin", "search_after", "look_ahead", "imu"}, "heading")
    source = choice(d.get("source", "scenario"), HEADING_SOURCES, "heading.source")
    control = d.get("control", False)
    if not isinstance(control, bool):
        raise ScenarioError("heading.control", f"expected true or false, got {control!r}")
    max_rate = number(d.get("max_rate", 0.5), "heading.max_rate", minimum=0.0, exclusive_min=True, maximum=10.0)
    margin = number(d.get("margin", math.radians(10.0)), "heading.margin", minimum=0.0, maximum=math.pi / 2,
                    exclusive_max=True)
    search_after = number(d.get("search_after", 1.0), "heading.search_after", minimum=dt)
    look_ahead = d.get("look_ahead", False)
    if not isinstance(look_ahead, bool):
        raise ScenarioError("heading.look_ahead", f"expected true or false, got {look_ahead!r}")
    return HeadingSpec(source, control, max_rate, margin, search_after, _parse_imu(d, n_controlled), look_ahead)


def _parse_imu(heading: Mapping[str, Any], n_controlled: int) -> ImuSpec:
    """``heading.imu: {noise: rad, bias: rad or one per controlled robot, bias_walk: rad/√s, seed}``."""
    d = mapping(heading.get("imu", {}), "heading.imu")
    known_keys(d, {"noise", "bias", "bias_walk", "seed"}, "heading.imu")
    noise = number(d.get("noise", 0.0), "heading.imu.noise", minimum=0.0, maximum=math.pi)
    walk = number(d.get("bias_walk", 0.0), "heading.imu.bias_walk", minimum=0.0, maximum=math.pi)
    raw_bias = d.get("bias", 0.0)
    if isinstance(raw_bias, list):
        if len(raw_bias) != n_controlled:
            raise ScenarioError("heading.imu.bias", f"expected one value per controlled robot ({n_controlled}), "
                                f"got {len(raw_bias)}")
        bias = tuple(number(v, f"heading.imu.bias[{k}]", minimum=-math.pi, maximum=math.pi)
                     for k, v in enumerate(raw_bias))
    else:
        bias = (number(raw_bias, "heading.imu.bias", minimum=-math.pi, maximum=math.pi),) * n_controlled
    seed = d.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ScenarioError("heading.imu.seed", f"expected a non-negative integer, got {seed!r}")
    return ImuSpec(noise, bias, walk, seed)


def parse_lost_edges(raw: Mapping[str, Any], dt: float) -> float | None:
    """``lost_edges: {after: seconds}`` (docs/design.md §17): None (the default, or ``after: null``) keeps every edge
    driving on its last event value however long it goes unmeasured."""
    d = mapping(raw.get("lost_edges", {}), "lost_edges")
    known_keys(d, {"after"}, "lost_edges")
    after = d.get("after")
    return None if after is None else number(after, "lost_edges.after", minimum=dt)


MAX_DEADBAND = 10.0  # m/s: far above a small robot's top speed; a larger band would hold every command


def parse_actuation(raw: Mapping[str, Any]) -> float:
    """``actuation: {deadband: m/s}`` (default 0: every change of the command goes out): a robot keeps its command
    until the computed one is more than the deadband away from it (docs/design.md §21.1)."""
    d = mapping(raw.get("actuation", {}), "actuation")
    known_keys(d, {"deadband"}, "actuation")
    return number(d.get("deadband", 0.0), "actuation.deadband", minimum=0.0, maximum=MAX_DEADBAND)
