"""The plan of a run: what ``amphi run`` was asked, the validated scenario, the run directory and the children.

:func:`prepare` validates everything and writes the run directory (see :mod:`amphi_cli.orchestrator`); it starts
nothing. Each child is one process: the sim (``amphi_ros.sim_node``), one robot process per controlled robot
(``amphi_ros.robot_node``, or ``amphi_ros.fleet_host`` for several robots per process or the whole run in one
process), under image sensing one perception process per controlled robot (``amphi_ros.perception_node``) and, with
``--record``, the recorder.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from amphi_cli.common import CliError, check_realtime_factor, gamma_check, load
from amphi_cli.orchestrator.dds import (
    DISCOVERY_RANGES,
    DOMAIN_MAX,
    DOMAIN_MIN,
    fastdds_profile,
    pick_domain_id,
    ros_environment,
    udp_user_data,
    udp_user_data_address,
)
from amphi_cli.outputs import output_dir, output_file
from amphi_formation.actuation import DEFAULT_HEARTBEAT_S
from amphi_formation.limits import MAX_RUN_PROCESSES, MAX_RUN_ROBOTS
from amphi_formation.scenario import Scenario, check_recording
from amphi_live.address import DEFAULT as LIVE_DEFAULT_ADDRESS
from amphi_msgs_py import topics
from amphi_ros.params import MODES, node_params, perception_params, wall_clock, write_params
from amphi_ros.recorder_node import recorder_command, recorder_params

ROSTER_FILE = "roster.json"  # the participants of the run's nodes (amphi_cli.orchestrator.pins, amphi_ros.roster)
SIM_CHILD = "sim"
RECORDER_CHILD = "recorder"
LIVE_CHILD = "live"
PERCEPTION_CHILD = "perception"  # + robot id: the child of robot i's perception node (image sensing)


@dataclass
class RunOptions:
    """What ``amphi run`` was asked to do."""

    scenario: str
    mode: str = "lockstep"
    duration: float | None = None
    domain_id: int | None = None
    seed: int | None = None
    sets: list[str] = field(default_factory=list)
    json_file: str | None = None
    run_dir: str | None = None
    allow_gamma_above_bound: bool = False
    discovery_range: str = "LOCALHOST"
    ready_timeout_s: float = 60.0
    record: str | None = None  # bag directory (amphi run --record DIR)
    record_images: bool = False  # image sensing: the bag also holds the camera images (amphi run --record-images)
    restart: bool | None = None  # restart a robot process that dies mid-run (None: on in realtime, off in lockstep)
    max_restarts: int = 3  # per robot, with exponential backoff (RESTART_BACKOFF_S, doubled each time)
    realtime_factor: float = 1.0  # realtime mode: sim seconds per wall second
    robots_per_process: int = 1  # K > 1: fleet mode, K robot nodes per process (amphi_ros.fleet_host)
    single_process: bool = False  # the sim and every robot node in one process (amphi_ros.fleet_host --sim)
    live: str | None = None  # HOST:PORT of the live view (amphi run --live), None: no live view
    live_wait: bool = False  # hold the start until a viewer watches (amphi run --live-wait)
    cmd_heartbeat_s: float = DEFAULT_HEARTBEAT_S  # realtime: the robots' cmd_vel heartbeat (0: every sample)


@dataclass
class ChildSpec:
    """One process of the run."""

    name: str  # "sim", "robot1": log file and pids.json key
    node: str  # fully qualified node name, the name of its /diagnostics status
    argv: list[str]
    log: Path
    more_nodes: list[str] = field(default_factory=list)  # fleet mode: the other nodes this process hosts
    env: dict[str, str] = field(default_factory=dict)  # this process's own values over the run's environment


@dataclass
class RunPlan:
    scenario: Scenario
    mode: str
    run_dir: Path
    scenario_file: Path
    profile_file: Path | None  # None: the user's own FASTRTPS_DEFAULT_PROFILES_FILE is kept
    domain_id: int
    children: list[ChildSpec]
    env: dict[str, str]  # the children's full environment
    roster_file: Path | None = None  # where the orchestrator pins its children's participants (None: first come)


def robot_child(robot_id: int) -> str:
    return f"robot{robot_id}"


def robot_children(robots: Sequence[tuple[int, Path]], per_process: int, python: str, scenario_file: Path,
                   log_dir: Path) -> list[ChildSpec]:
    """The robot processes: one ``amphi_ros.robot_node`` per robot (``per_process`` 1), else fleet hosts of up to
    ``per_process`` robots each (``amphi_ros.fleet_host``, child ``robots1-3``), in scenario order.

    ``robots``: (robot id, its params file) of every controlled robot.
    """
    if per_process == 1:
        return [ChildSpec(robot_child(rid), topics.robot_node(rid),
                          [python, "-m", "amphi_ros.robot_node", "--ros-args", "--params-file", str(params),
                           "-r", f"__ns:={topics.robot_namespace(rid)}"], log_dir / f"{robot_child(rid)}.log")
                for rid, params in robots]
    from amphi_ros.fleet_host import format_ids

    out = []
    for start in range(0, len(robots), per_process):
        group = robots[start:start + per_process]
        ids = [rid for rid, _ in group]
        name = f"robots{format_ids(ids)}" if len(ids) > 1 else robot_child(ids[0])
        argv = [python, "-m", "amphi_ros.fleet_host", "--robots", ",".join(map(str, ids)),
                "--scenario", str(scenario_file), "--ros-args"]
        for _, params in group:
            argv += ["--params-file", str(params)]
        out.append(ChildSpec(name, topics.robot_node(ids[0]), argv, log_dir / f"{name}.log",
                             [topics.robot_node(rid) for rid in ids[1:]]))
    return out


def perception_children(sc: Scenario, opts: RunOptions, run_dir: Path, scenario_file: Path, python: str,
                        roster_file: Path | None = None, env: dict[str, str] | None = None) -> list[ChildSpec]:
    """Image sensing: one ``amphi_ros.perception_node`` process per controlled robot, reading its rigs' calibration
    from camera_info YAML files written here (``calibration/robot{i}/stereo{k}_{left,right}.yaml``: the sim's rigs,
    in the format ROS camera calibration writes); with a roster it admits what the orchestrator pins, the start
    from the orchestrator alone."""
    pins: dict[str, str] = ({"roster_file": str(roster_file), "start_publishers": topics.orchestrator_node()}
                            if roster_file is not None else {})
    from amphi_perception.calibration import write_stereo_calibration
    from amphi_perception.perceiver import scenario_calibrations

    out = []
    for i in sc.controlled:
        rid = sc.ids[i]
        cal_dir = run_dir / "calibration" / topics.robot_name(rid)
        for k, cal in enumerate(scenario_calibrations(sc, rid)):
            write_stereo_calibration(cal_dir, k, cal)
        name = f"{PERCEPTION_CHILD}{rid}"
        params = write_params(run_dir / "params" / f"{name}.yaml", topics.perception_node(rid),
                              {**perception_params(scenario_file, rid, opts.mode, run_dir, opts.realtime_factor,
                                                   cal_dir), **pins})
        out.append(ChildSpec(name, topics.perception_node(rid),
                             [python, "-m", "amphi_ros.perception_node", "--ros-args", "--params-file", str(params),
                              "-r", f"__ns:={topics.robot_namespace(rid)}"], run_dir / "logs" / f"{name}.log",
                             env=dict(env or {})))
    return out


def resolve_scenario(opts: RunOptions) -> Scenario:
    """The validated scenario with ``--set``/``--duration``/``--seed`` applied (CliError on anything wrong)."""
    if opts.mode not in MODES:
        raise CliError(f"--mode: expected one of {', '.join(MODES)}, got {opts.mode!r}")
    sets = list(opts.sets or [])
    if opts.duration is not None:
        sets.append(f"duration={opts.duration!r}")
    if opts.seed is not None:
        sets.append(f"seed={int(opts.seed)}")
    sc = load(opts.scenario, sets, gamma_check(opts.allow_gamma_above_bound))
    if not sc.controlled:
        raise CliError(f"{opts.scenario}: robots: no controlled robot, nothing to run")
    return sc


def default_run_dir(name: str, root: Path = Path("runs")) -> Path:
    """``runs/<name>-<YYYYmmdd-HHMMSS>`` (``-2``, ``-3``, ... if taken)."""
    base = root / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
    path, k = base, 1
    while path.exists():
        k += 1
        path = base.with_name(f"{base.name}-{k}")
    return path


def write_scenario(sc: Scenario, path: Path, allow_gamma_above_bound: bool) -> Path:
    """The resolved scenario as YAML (overrides applied) that every node of the run loads."""
    raw = dict(sc.raw)
    if allow_gamma_above_bound:
        raw["allow_gamma_above_bound"] = True
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"# resolved by amphi run from {sc.source or 'a scenario'}\n"
                    + yaml.safe_dump(raw, sort_keys=False))
    return path


def _check_network_options(opts: RunOptions) -> None:
    if opts.discovery_range not in DISCOVERY_RANGES:
        raise CliError(f"--discovery-range: expected one of {', '.join(DISCOVERY_RANGES)}, "
                       f"got {opts.discovery_range!r}")
    if opts.domain_id is not None and not DOMAIN_MIN - 1 <= opts.domain_id <= DOMAIN_MAX:
        raise CliError(f"--domain-id: expected 0..{DOMAIN_MAX}, got {opts.domain_id}")
    if not opts.ready_timeout_s > 0:
        raise CliError(f"--ready-timeout: must be > 0, got {opts.ready_timeout_s:g}")


def _check_process_options(opts: RunOptions) -> None:
    if opts.restart and opts.mode != "realtime":
        raise CliError("--restart: only in realtime mode (a lockstep sim waits for every robot's command of each "
                       "sample, and a restarted robot never received that sample's measurement)")
    if opts.max_restarts < 0:
        raise CliError(f"--max-restarts: must be >= 0, got {opts.max_restarts}")
    check_realtime_factor(opts.realtime_factor)
    if not 0.0 <= opts.cmd_heartbeat_s < float("inf"):
        raise CliError(f"--cmd-heartbeat: must be >= 0 s (0: every sample), got {opts.cmd_heartbeat_s:g}")
    if isinstance(opts.robots_per_process, bool) or not isinstance(opts.robots_per_process, int) \
            or opts.robots_per_process < 1:
        raise CliError(f"--robots-per-process: must be an integer >= 1, got {opts.robots_per_process!r}")
    if opts.single_process and opts.robots_per_process != 1:
        raise CliError("--single-process: the sim hosts every robot node; leave out --robots-per-process")
    output_dir(opts.record, "--record", new=True)
    if opts.record_images and opts.record is None:
        raise CliError("--record-images: records into the bag of --record DIR; give --record too")
    output_file(opts.json_file, "--json")
    output_dir(opts.run_dir, "--run-dir")
    if opts.live_wait and opts.live is None:
        opts.live = LIVE_DEFAULT_ADDRESS
    if opts.live is not None:
        check_live_address(opts.live)


def check_live_address(address: str) -> None:
    """CliError unless the live view can listen on ``address`` (HOST:PORT) now."""
    from amphi_live.address import check_bindable, parse_address

    try:
        check_bindable(*parse_address(address))
    except ValueError as exc:
        raise CliError(f"--live {address}: {exc}") from None


def _check_fleet_size(opts: RunOptions, sc: Scenario) -> None:
    """At most MAX_RUN_ROBOTS robot nodes in MAX_RUN_PROCESSES processes: a process per robot costs ~100 MB."""
    robots = len(sc.controlled)
    if robots > MAX_RUN_ROBOTS:
        raise CliError(f"{opts.scenario}: {robots} controlled robots, more than {MAX_RUN_ROBOTS} robot nodes in one "
                       "run (use amphi simulate, or split the fleet across machines)")
    per = robots if opts.single_process else opts.robots_per_process
    processes = -(-robots // per)
    if processes > MAX_RUN_PROCESSES:
        raise CliError(f"--robots-per-process: {robots} robots at {per} per process would start {processes} "
                       f"processes, more than {MAX_RUN_PROCESSES} (use --robots-per-process "
                       f"{-(-robots // MAX_RUN_PROCESSES)} or more)")


def _make_run_dir(opts: RunOptions, sc: Scenario) -> Path:
    """The new (or empty) run directory with its ``logs/``, as an absolute path."""
    run_dir = Path(opts.run_dir) if opts.run_dir else default_run_dir(sc.name)
    if run_dir.exists() and any(run_dir.iterdir()):
        raise CliError(f"--run-dir {run_dir}: exists and is not empty")
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "logs").mkdir(exist_ok=True)
    except OSError as exc:
        raise CliError(f"--run-dir {run_dir}: cannot create it ({exc.strerror})") from exc
    return run_dir.resolve()


def _wait_params(opts: RunOptions, roster_file: Path | None) -> dict[str, float | str]:
    """Parameters of the run for the sim and every robot: the robots' cmd_vel heartbeat (the sim judges silence by
    it); --live-wait holds the start for a viewer without a time-out: the nodes then wait for the start as long.
    With a roster the nodes admit the participants the orchestrator pins, and the start from it alone."""
    params: dict[str, float | str] = {"cmd_heartbeat_s": float(opts.cmd_heartbeat_s)}
    if opts.live_wait:
        params["wait_timeout_s"] = 0.0
    if roster_file is not None:
        params.update({"roster_file": str(roster_file), "start_publishers": topics.orchestrator_node()})
    return params


def use_roster() -> bool:
    """Whether this orchestrator can tell its children's participants (per-message GIDs, amphi_ros.identity)."""
    from amphi_ros import identity

    return identity.available()


def _plan_children(opts: RunOptions, sc: Scenario, run_dir: Path, scenario_file: Path, python: str,
                   roster_file: Path | None = None, readers_env: dict[str, str] | None = None) -> list[ChildSpec]:
    """Write every node's params file; the children in start order: sim, robots, perception (image sensing, with
    ``readers_env`` over the run's environment), recorder."""
    sim_params = write_params(run_dir / "params" / "sim.yaml", topics.sim_node(),
                              {**node_params(scenario_file, None, opts.mode, run_dir, opts.realtime_factor),
                               **_wait_params(opts, roster_file)})
    sim_log = run_dir / "logs" / f"{SIM_CHILD}.log"
    robot_params: dict[int, Path] = {}
    images = sc.sensing.spec.images
    for i in sc.controlled:
        rid = sc.ids[i]
        values = node_params(scenario_file, rid, opts.mode, run_dir, opts.realtime_factor)
        if images:  # its cloud comes from its own perception node, not from the sim
            values["stereo_publishers"] = topics.perception_node(rid)
        robot_params[rid] = write_params(run_dir / "params" / f"{robot_child(rid)}.yaml", topics.robot_node(rid),
                                         {**values, **_wait_params(opts, roster_file)})
    children: list[ChildSpec] = []
    if opts.single_process:  # one child, named "sim": it ends (exit 0) when the sim has finished
        argv = [python, "-m", "amphi_ros.fleet_host", "--sim", "--robots", ",".join(map(str, robot_params)),
                "--scenario", str(scenario_file), "--ros-args", "--params-file", str(sim_params)]
        for params in robot_params.values():
            argv += ["--params-file", str(params)]
        children.append(ChildSpec(SIM_CHILD, topics.sim_node(), argv, sim_log,
                                  [topics.robot_node(r) for r in robot_params]))
    else:
        children.append(ChildSpec(SIM_CHILD, topics.sim_node(), [python, "-m", "amphi_ros.sim_node", "--ros-args",
                                                                 "--params-file", str(sim_params)], sim_log))
        children += robot_children(list(robot_params.items()), opts.robots_per_process, python, scenario_file,
                                   run_dir / "logs")
    if opts.live is not None:
        from amphi_live.bridge import bridge_command, bridge_params
        from amphi_live.layout import LAYOUT_FILE, layout_json

        (run_dir / LAYOUT_FILE).write_text(layout_json(sc))  # the Foxglove layout of this scenario

        params = write_params(run_dir / "params" / f"{LIVE_CHILD}.yaml", topics.live_node(),
                              bridge_params(str(scenario_file), opts.mode, opts.live, opts.live_wait))
        children.append(ChildSpec(LIVE_CHILD, topics.live_node(), bridge_command(python, str(params)),
                                  run_dir / "logs" / f"{LIVE_CHILD}.log"))
    if images:
        children += perception_children(sc, opts, run_dir, scenario_file, python, roster_file, readers_env)
    if opts.record is not None:  # last, so the sequential stop ends it last and it sees every message
        # the bag's clock is the run's: sim time, or the system clock in realtime at 1x (the diagnostics before the
        # first /clock would be stamped 0 otherwise: "Start 1970-01-01, Duration 1.8e9 s")
        params = write_params(run_dir / "params" / f"{RECORDER_CHILD}.yaml", topics.recorder_node(),
                              recorder_params(str(Path(opts.record).resolve()), scenario_file, opts.mode,
                                              use_sim_time=not wall_clock(opts.mode, opts.realtime_factor),
                                              images=opts.record_images))
        # a recorder of the images reads them as the perception nodes do (over shared memory, docs/reliability.md)
        children.append(ChildSpec(RECORDER_CHILD, topics.recorder_node(), [python, *recorder_command(params)[1:]],
                                  run_dir / "logs" / f"{RECORDER_CHILD}.log",
                                  env=dict(readers_env or {}) if opts.record_images else {}))
    return children


def prepare(opts: RunOptions, base_env: Mapping[str, str] | None = None,
            python: str = sys.executable) -> RunPlan:
    """Validate and write the run directory; nothing is started. CliError on bad input."""
    _check_network_options(opts)
    _check_process_options(opts)
    sc = resolve_scenario(opts)
    _check_fleet_size(opts, sc)
    check_recording(sc)  # the sim node keeps the whole trajectory: refused here, before any process starts
    if opts.record_images and not sc.sensing.spec.images:
        raise CliError(f"--record-images: {sc.name} senses with {sc.sensing.mode!r}, not images: no cameras to record")
    env0 = dict(os.environ if base_env is None else base_env)
    run_dir = _make_run_dir(opts, sc)
    scenario_file = write_scenario(sc, run_dir / "scenario.yaml", opts.allow_gamma_above_bound)
    profile: Path | None = None
    images = sc.sensing.spec.images
    readers_env: dict[str, str] = {}  # the perception nodes' own profile
    if not env0.get("FASTRTPS_DEFAULT_PROFILES_FILE"):
        profile = run_dir / "fastdds_profile.xml"
        udp = udp_user_data_address(opts.discovery_range, env0) if udp_user_data(opts.mode) else None
        profile.write_text(fastdds_profile(large_data=images, udp_user_data=udp))
        if images and udp is not None:  # only the image readers listen on shared memory (docs/reliability.md)
            readers = run_dir / "fastdds_profile_images.xml"
            readers.write_text(fastdds_profile(large_data=True))
            readers_env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(readers)
    domain = opts.domain_id if opts.domain_id is not None else pick_domain_id()
    roster_file = run_dir / ROSTER_FILE if use_roster() else None
    children = _plan_children(opts, sc, run_dir, scenario_file, python, roster_file, readers_env)
    env = ros_environment(env0, domain, opts.discovery_range, profile, run_dir / "logs" / "ros")
    return RunPlan(sc, opts.mode, run_dir, scenario_file, profile, domain, children, env, roster_file)
