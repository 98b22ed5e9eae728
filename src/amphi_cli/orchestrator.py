"""The orchestrator behind ``amphi run`` (docs/ros_protocol.md): one sim process + one robot process per controlled
robot, supervised from here.

Steps: validate the scenario; write the run directory; pick a ROS domain; spawn the children with the venv's python
and the full environment (DESIGN §6), each with its own log; wait until every node reports ``state=ready`` on
``/diagnostics``; publish the latched ``/formation/start``; show progress from the sim's diagnostics; when the sim
exits 0, stop the robots and read ``<run_dir>/summary.json``.

Run directory (default ``runs/<scenario>-<YYYYmmdd-HHMMSS>/``)::

    scenario.yaml          the resolved scenario (overrides applied) every node loads
    params/sim.yaml        ROS ``ros__parameters`` of each node (amphi_ros.params.write_params)
    params/robot<i>.yaml
    fastdds_profile.xml    Fast DDS participant profile (FASTRTPS_DEFAULT_PROFILES_FILE of every process)
    logs/<node>.log        stdout + stderr of each child; logs/ros/ holds the ROS log files (ROS_LOG_DIR)
    pids.json              {"orchestrator": pid, "children": {"sim": pid, "robot1": pid, ...}}
    summary.json, positions.npy, events.npy   written by the sim at the end

Domain id: ``--domain-id`` if given, else the first free one of 1..232 (the range whose Fast DDS ports fit in
16 bits) starting at a point derived from this process's PID and the clock; "free" means nobody on this host has
bound the domain's first participant port (7410 + 250 d). Two orchestrators starting in the same instant could
still pick the same domain: pass ``--domain-id`` when that matters (tests do).

Network: every child (and the orchestrator's own node) gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless
``--discovery-range`` says otherwise explicitly.

Stopping: Ctrl-C/SIGTERM stop every child (SIGINT, after 2 s SIGTERM, after 2 more s SIGKILL), then the exit
status is 130/143. Fast DDS shared-memory files in /dev/shm that a child had open and that nobody alive holds any
more (a SIGKILLed child cannot remove its own) are removed.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml

from amphi_cli.common import CliError, load, process_running
from amphi_formation.metrics import RunSummary, format_table
from amphi_formation.scenario import Scenario, ScenarioError, require_gamma_ok
from amphi_ros.params import MODES, node_params, start_time_ns, write_params
from amphi_ros.recorder_node import FULL_NAME as RECORDER_NODE
from amphi_ros.recorder_node import recorder_command, recorder_params

EXIT_OK, EXIT_FAILED = 0, 1
EXIT_SIGNAL_BASE = 128  # exit status 128 + signal number: 130 for SIGINT, 143 for SIGTERM

DOMAIN_MIN, DOMAIN_MAX = 1, 232  # 7400 + 250 * 232 + participant offsets still fits in a 16-bit port
FASTDDS_PORT_BASE, FASTDDS_DOMAIN_GAIN, FASTDDS_METATRAFFIC_UNICAST = 7400, 250, 10
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")

STOP_STEP_S = 2.0  # SIGINT -> SIGTERM -> SIGKILL spacing
RESTART_BACKOFF_S = 0.5  # first restart of a dead robot after this long, then 1, 2, ... s (at most 4 s)
RESTART_BACKOFF_MAX_S = 4.0
SEQUENTIAL_STOP_S = 1.0  # normal end: each robot gets this long to leave before the next one is asked
ROS_CLOSE_S = 1.0  # the orchestrator's own node leaves first (children stopped while it tears down can crash Fast DDS)
ROS_TEARDOWN_S = 0.5  # ... and is given up (os._exit at the end) after this much more
LOG_TAIL_LINES = 20
PROGRESS_EVERY_S = 5.0  # progress line period when stderr is not a terminal
SHM_SNAPSHOT_EVERY_S = 0.5  # /proc/locks + one /dev/shm listing: cheap
SPIN_PERIOD_S = 0.1

SIM_CHILD = "sim"
SIM_NODE = "/sim"  # amphi_ros.sim_node.NODE_NAME, no namespace
ROBOT_NODE_NAME = "robot"  # amphi_ros.robot_node.NODE_NAME, in namespace /robot<i>

SHM_DIR = Path("/dev/shm")
FASTDDS_SHM_PREFIX = "fastrtps_"

# Fast DDS 2.14 participant profile: more and denser initial announcements and a shorter announcement period, so a
# participant that missed its peers' first announcements (processes start up to seconds apart on a loaded 2-core
# machine) is found within ~1 s instead of waiting for the default 3 s lease announcement. leaseDuration stays
# generous: a participant starved of CPU for a few seconds must not be declared dead mid-run.
FASTDDS_PROFILE_XML = """\
<?xml version="1.0" encoding="UTF-8"?>
<!-- written by amphi run: default participant profile of every process of this run -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="amphi_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>1</sec><nanosec>0</nanosec></leaseAnnouncement>
          <leaseDuration><sec>10</sec><nanosec>0</nanosec></leaseDuration>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""


# ------------------------------------------------------------------------------------------------ the plan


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
    restart: bool | None = None  # restart a robot process that dies mid-run (None: on in realtime, off in lockstep)
    max_restarts: int = 3  # per robot, with exponential backoff (RESTART_BACKOFF_S, doubled each time)
    realtime_factor: float = 1.0  # realtime mode: sim seconds per wall second
    robots_per_process: int = 1  # K > 1: fleet mode, K robot nodes per process (amphi_ros.fleet_host)
    single_process: bool = False  # the sim and every robot node in one process (amphi_ros.fleet_host --sim)


@dataclass
class ChildSpec:
    """One process of the run."""

    name: str  # "sim", "robot1": log file and pids.json key
    node: str  # fully qualified node name, the name of its /diagnostics status
    argv: list[str]
    log: Path
    more_nodes: list[str] = field(default_factory=list)  # fleet mode: the other nodes this process hosts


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


def robot_child(robot_id: int) -> str:
    return f"robot{robot_id}"


def robot_node(robot_id: int) -> str:
    return f"/robot{robot_id}/{ROBOT_NODE_NAME}"


def robot_children(robots: Sequence[tuple[int, Path]], per_process: int, python: str, scenario_file: Path,
                   log_dir: Path) -> list[ChildSpec]:
    """The robot processes: one ``amphi_ros.robot_node`` per robot (``per_process`` 1), else fleet hosts of up to
    ``per_process`` robots each (``amphi_ros.fleet_host``, child ``robots1-3``), in scenario order.

    ``robots``: (robot id, its params file) of every controlled robot.
    """
    if per_process == 1:
        return [ChildSpec(robot_child(rid), robot_node(rid),
                          [python, "-m", "amphi_ros.robot_node", "--ros-args", "--params-file", str(params),
                           "-r", f"__ns:=/robot{rid}"], log_dir / f"{robot_child(rid)}.log")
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
        out.append(ChildSpec(name, robot_node(ids[0]), argv, log_dir / f"{name}.log",
                             [robot_node(rid) for rid in ids[1:]]))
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
    sc = load(opts.scenario, sets)
    try:
        require_gamma_ok(sc, opts.allow_gamma_above_bound)
    except ScenarioError as exc:
        raise CliError(f"{opts.scenario}: {exc}") from exc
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


def domain_in_use(domain_id: int) -> bool:
    """Whether a DDS participant on this host already bound the domain's first participant port."""
    port = FASTDDS_PORT_BASE + FASTDDS_DOMAIN_GAIN * domain_id + FASTDDS_METATRAFFIC_UNICAST
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return True
    return False


def pick_domain_id(in_use: Callable[[int], bool] = domain_in_use, start: int | None = None) -> int:
    """A free domain id in 1..232, searched from a PID/clock-derived start (see the module docstring)."""
    span = DOMAIN_MAX - DOMAIN_MIN + 1
    if start is None:
        start = (os.getpid() * 7919 + time.time_ns() // 1_000_000) % span
    for k in range(span):
        d = DOMAIN_MIN + (start + k) % span
        if not in_use(d):
            return d
    raise CliError("no free ROS domain id in 1..232 on this host: pass --domain-id")


def ros_environment(base: Mapping[str, str], domain_id: int, discovery_range: str,
                    profile_file: Path | None, log_dir: Path | None) -> dict[str, str]:
    """``base`` plus what every process of the run needs (domain, discovery range, DDS profile, log dir)."""
    env = dict(base)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range
    if profile_file is not None:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile_file)
    if log_dir is not None:
        env["ROS_LOG_DIR"] = str(log_dir)
    env["PYTHONUNBUFFERED"] = "1"  # logs/<node>.log up to date when a child dies
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


def write_scenario(sc: Scenario, path: Path, allow_gamma_above_bound: bool) -> Path:
    """The resolved scenario as YAML (overrides applied) that every node of the run loads."""
    raw = dict(sc.raw)
    if allow_gamma_above_bound:
        raw["allow_gamma_above_bound"] = True
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"# resolved by amphi run from {sc.source or 'a scenario'}\n"
                    + yaml.safe_dump(raw, sort_keys=False))
    return path


def prepare(opts: RunOptions, base_env: Mapping[str, str] | None = None,
            python: str = sys.executable) -> RunPlan:
    """Validate and write the run directory; nothing is started. CliError on bad input."""
    if opts.discovery_range not in DISCOVERY_RANGES:
        raise CliError(f"--discovery-range: expected one of {', '.join(DISCOVERY_RANGES)}, "
                       f"got {opts.discovery_range!r}")
    if opts.domain_id is not None and not DOMAIN_MIN - 1 <= opts.domain_id <= DOMAIN_MAX:
        raise CliError(f"--domain-id: expected 0..{DOMAIN_MAX}, got {opts.domain_id}")
    if not opts.ready_timeout_s > 0:
        raise CliError(f"--ready-timeout: must be > 0, got {opts.ready_timeout_s:g}")
    if opts.restart and opts.mode != "realtime":
        raise CliError("--restart: only in realtime mode (a lockstep sim waits for every robot's command of each "
                       "sample, and a restarted robot never received that sample's measurement)")
    if opts.max_restarts < 0:
        raise CliError(f"--max-restarts: must be >= 0, got {opts.max_restarts}")
    if not opts.realtime_factor > 0:
        raise CliError(f"--realtime-factor: must be > 0, got {opts.realtime_factor:g}")
    if isinstance(opts.robots_per_process, bool) or not isinstance(opts.robots_per_process, int) \
            or opts.robots_per_process < 1:
        raise CliError(f"--robots-per-process: must be an integer >= 1, got {opts.robots_per_process!r}")
    if opts.single_process and opts.robots_per_process != 1:
        raise CliError("--single-process: the sim hosts every robot node; leave out --robots-per-process")
    if opts.record is not None and Path(opts.record).exists():
        raise CliError(f"--record {opts.record}: exists (choose a new bag directory)")
    sc = resolve_scenario(opts)
    env0 = dict(os.environ if base_env is None else base_env)
    run_dir = Path(opts.run_dir) if opts.run_dir else default_run_dir(sc.name)
    if run_dir.exists() and any(run_dir.iterdir()):
        raise CliError(f"--run-dir {run_dir}: exists and is not empty")
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "logs").mkdir(exist_ok=True)
    except OSError as exc:
        raise CliError(f"--run-dir {run_dir}: cannot create it ({exc.strerror})") from exc
    run_dir = run_dir.resolve()
    scenario_file = write_scenario(sc, run_dir / "scenario.yaml", opts.allow_gamma_above_bound)
    profile: Path | None = None
    if not env0.get("FASTRTPS_DEFAULT_PROFILES_FILE"):
        profile = run_dir / "fastdds_profile.xml"
        profile.write_text(FASTDDS_PROFILE_XML)
    domain = opts.domain_id if opts.domain_id is not None else pick_domain_id()
    children: list[ChildSpec] = []
    sim_params = write_params(run_dir / "params" / "sim.yaml", SIM_NODE,
                              node_params(scenario_file, None, opts.mode, run_dir, opts.realtime_factor))
    children.append(ChildSpec(SIM_CHILD, SIM_NODE,
                              [python, "-m", "amphi_ros.sim_node", "--ros-args", "--params-file", str(sim_params)],
                              run_dir / "logs" / f"{SIM_CHILD}.log"))
    robot_params: dict[int, Path] = {}
    for i in sc.controlled:
        rid = sc.ids[i]
        robot_params[rid] = write_params(run_dir / "params" / f"{robot_child(rid)}.yaml", robot_node(rid),
                                         node_params(scenario_file, rid, opts.mode, run_dir, opts.realtime_factor))
    if opts.single_process:  # one child, named "sim": it ends (exit 0) when the sim has finished
        argv = [python, "-m", "amphi_ros.fleet_host", "--sim", "--robots", ",".join(map(str, robot_params)),
                "--scenario", str(scenario_file), "--ros-args", "--params-file", str(sim_params)]
        for params in robot_params.values():
            argv += ["--params-file", str(params)]
        children[0] = ChildSpec(SIM_CHILD, SIM_NODE, argv, children[0].log, [robot_node(r) for r in robot_params])
    else:
        children += robot_children(list(robot_params.items()), opts.robots_per_process, python, scenario_file,
                                   run_dir / "logs")
    if opts.record is not None:  # last, so the sequential stop ends it last and it sees every message
        params = write_params(run_dir / "params" / "recorder.yaml", RECORDER_NODE,
                              recorder_params(str(Path(opts.record).resolve()), scenario_file, opts.mode))
        children.append(ChildSpec("recorder", RECORDER_NODE, [python, *recorder_command(params)[1:]],
                                  run_dir / "logs" / "recorder.log"))
    env = ros_environment(env0, domain, opts.discovery_range, profile, run_dir / "logs" / "ros")
    return RunPlan(sc, opts.mode, run_dir, scenario_file, profile, domain, children, env)


# ------------------------------------------------------------------------------------- /dev/shm attribution


def _shm_name(path: str) -> str | None:
    """``/dev/shm/fastrtps_x`` or ``/dev/shm/sem.fastrtps_x_mutex`` -> the file name, else None."""
    path = path.removesuffix(" (deleted)")
    if not path.startswith(f"{SHM_DIR}/"):
        return None
    name = path[len(str(SHM_DIR)) + 1:]
    return name if name.startswith((FASTDDS_SHM_PREFIX, f"sem.{FASTDDS_SHM_PREFIX}")) else None


def shm_base(name: str) -> str:
    """The Fast DDS object a /dev/shm file belongs to: ``fastrtps_port7411`` for ``sem.fastrtps_port7411_mutex``,
    ``fastrtps_port7411_el`` and ``fastrtps_port7411`` alike."""
    if name.startswith("sem."):
        name = name[4:].removesuffix("_mutex")
    return name.removesuffix("_el")


def shm_lock_holders() -> dict[int, set[int]]:
    """inode -> PIDs holding a lock on it (/proc/locks); Fast DDS locks ``<object>_el`` while the owner lives."""
    out: dict[int, set[int]] = {}
    try:
        text = Path("/proc/locks").read_text()
    except OSError:
        return out
    for line in text.splitlines():
        parts = line.split()
        if "->" in parts:  # a blocked waiter: "1: -> FLOCK ..."
            parts.remove("->")
        if len(parts) < 6:
            continue
        try:
            pid, inode = int(parts[4]), int(parts[5].rsplit(":", 1)[1])
        except (ValueError, IndexError):
            continue
        out.setdefault(inode, set()).add(pid)
    return out


def shm_owned_by(pids: Iterable[int], holders: Mapping[int, set[int]] | None = None) -> dict[int, set[str]]:
    """PID -> the Fast DDS objects it owns: every ``X`` whose ``/dev/shm/X_el`` it holds locked.

    Fast DDS locks ``X_el`` for as long as the creator of segment or port ``X`` lives; other processes only map
    ``X``. So the lock, read while the process is alive, attributes ``X`` (and ``sem.X_mutex``) to it.
    """
    wanted = set(pids)
    holders = shm_lock_holders() if holders is None else holders
    by_inode: dict[int, set[int]] = {}
    for inode, holder_pids in holders.items():
        mine = holder_pids & wanted
        if mine:
            by_inode[inode] = mine
    out: dict[int, set[str]] = {pid: set() for pid in wanted}
    if not by_inode:
        return out
    try:
        for entry in os.scandir(SHM_DIR):
            if entry.name.startswith(FASTDDS_SHM_PREFIX) and entry.name.endswith("_el"):
                try:
                    owners = by_inode.get(entry.inode())
                except OSError:
                    continue
                for pid in owners or ():
                    out[pid].add(shm_base(entry.name))
    except OSError:
        pass
    return out


def shm_files_of(pid: int) -> set[str]:
    """The Fast DDS objects live process ``pid`` owns (:func:`shm_owned_by`), to hand to :func:`remove_stale_shm`
    after killing it yourself."""
    return shm_owned_by([pid]).get(pid, set())


def _shm_in_use(excluding: set[int]) -> set[str]:
    """Fast DDS /dev/shm files that some live process (other than ``excluding``) maps or has open."""
    used: set[str] = set()
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit() and int(proc.name) not in excluding:
            used |= _mapped_or_open(proc)
    return used


def _mapped_or_open(proc: Path) -> set[str]:
    names: set[str] = set()
    try:
        for line in (proc / "maps").read_text().splitlines():
            if "/dev/shm/" in line:
                parts = line.split(maxsplit=5)
                if len(parts) == 6 and (name := _shm_name(parts[5])):
                    names.add(name)
        for entry in os.scandir(proc / "fd"):
            try:
                if name := _shm_name(os.readlink(entry.path)):
                    names.add(name)
            except OSError:
                continue
    except OSError:
        pass
    return names


def stale_shm(candidates: Iterable[str], dead_pids: Iterable[int] = ()) -> list[str]:
    """The existing files of the Fast DDS objects ``candidates`` that nobody alive uses.

    An object (``X``, ``X_el``, ``sem.X_mutex``) is in use if its ``X_el`` is locked by a live process (other
    than ``dead_pids``) or any of its files is mapped/open in a live process. Port objects are named by port
    number only (``fastrtps_port7001`` is shared by all domains), so a name we saw may meanwhile belong to a
    participant of someone else's run: that one holds the lock, so it is left alone.
    """
    bases = {shm_base(n) for n in candidates}
    if not bases:
        return []
    dead = set(dead_pids)
    holders = shm_lock_holders()
    live_locked: set[int] = {inode for inode, pids in holders.items() if any(_alive(p) for p in pids - dead)}
    in_use = _shm_in_use(dead)
    stale: list[str] = []
    for base in sorted(bases):
        files = [base, f"{base}_el", f"sem.{base}_mutex"]
        if any(f in in_use for f in files):
            continue
        try:
            if (SHM_DIR / f"{base}_el").stat().st_ino in live_locked:
                continue
        except OSError:
            pass
        stale += [f for f in files if (SHM_DIR / f).exists()]
    return stale


def remove_stale_shm(candidates: Iterable[str], dead_pids: Iterable[int]) -> list[str]:
    """Remove :func:`stale_shm` files of the objects ``candidates`` (owned by our children, now ``dead_pids``);
    returns the removed file names."""
    removed: list[str] = []
    # our own process is left out: Fast DDS keeps the segments it read from cached (mapped) after our participant
    # is gone, and unlinking does not disturb a mapping anyway
    for f in stale_shm(candidates, [*dead_pids, os.getpid()]):
        try:
            (SHM_DIR / f).unlink()
            removed.append(f)
        except OSError:
            continue
    return removed


def read_child_pids(run_dir: str | Path) -> dict[str, int]:
    """The children of a run from its ``pids.json`` ({} while there is none): child name -> PID."""
    try:
        return json.loads((Path(run_dir) / "pids.json").read_text())["children"]
    except (OSError, ValueError, KeyError):
        return {}


def kill_children(run_dir: str | Path) -> list[int]:
    """Last-resort cleanup for tests and scripts: SIGKILL every child of the run still running, by PID (the
    orchestrator normally stops them itself). Returns the PIDs killed."""
    killed = []
    for pid in read_child_pids(run_dir).values():
        if process_running(pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
    return killed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ------------------------------------------------------------------------------------------- supervision

_PR_SET_PDEATHSIG = 1
_prctl: Any = None
with contextlib.suppress(OSError, AttributeError):  # not Linux: no PDEATHSIG
    _prctl = ctypes.CDLL(None, use_errno=True).prctl  # resolved here: the child only calls it


def _die_with_parent() -> None:
    """In the child between fork and exec: get SIGTERM if the orchestrator dies (even by SIGKILL)."""
    if _prctl is not None:
        _prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def describe_status(returncode: int | None) -> str:
    if returncode is None:
        return "running"
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit status {returncode}"


@dataclass
class Child:
    spec: ChildSpec
    proc: subprocess.Popen[bytes]
    started: float
    shm: set[str] = field(default_factory=set)  # Fast DDS objects it owns (seen while alive)
    stopping: bool = False  # we asked it to stop
    signals: list[str] = field(default_factory=list)  # signals we sent

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def name(self) -> str:
        return self.spec.name


def log_tail(path: Path, lines: int = LOG_TAIL_LINES) -> list[str]:
    try:
        with path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 64 * 1024))
            text = f.read().decode("utf-8", errors="replace")
    except OSError:
        return []
    return text.splitlines()[-lines:]


class Supervisor:
    """Starts, watches and stops the children (each by PID, nothing else)."""

    def __init__(self, specs: Sequence[ChildSpec], env: Mapping[str, str], cwd: Path | None = None) -> None:
        self.specs = list(specs)
        self.env = dict(env)
        self.cwd = cwd
        self.children: list[Child] = []
        self.restarts: dict[str, int] = {}  # child name -> how often it was restarted
        self._reported: set[int] = set()
        self._last_snapshot = 0.0

    def start(self) -> None:
        for spec in self.specs:
            spec.log.parent.mkdir(parents=True, exist_ok=True)
            with spec.log.open("wb") as log:
                log.write(f"# amphi run: {' '.join(spec.argv)}\n".encode())
                log.flush()
                proc = subprocess.Popen(spec.argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                        env=self.env, cwd=self.cwd, start_new_session=True,
                                        preexec_fn=_die_with_parent)
            self.children.append(Child(spec, proc, time.monotonic()))

    def restart(self, dead: Child) -> Child:
        """Start ``dead``'s process again (same command, same log, appended); its stale /dev/shm files go first."""
        remove_stale_shm(dead.shm, [dead.pid])
        spec = dead.spec
        with spec.log.open("ab") as log:
            log.write(f"# amphi run: restart after {describe_status(dead.proc.returncode)}\n".encode())
            log.flush()
            proc = subprocess.Popen(spec.argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                    env=self.env, cwd=self.cwd, start_new_session=True, preexec_fn=_die_with_parent)
        child = Child(spec, proc, time.monotonic())
        self.children.append(child)
        return child

    def write_pids(self, path: Path) -> None:
        data = {"orchestrator": os.getpid(), "children": {c.name: c.pid for c in self.children}}
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=2))
        tmp.replace(path)

    def get(self, name: str) -> Child:
        return next(c for c in self.children if c.name == name)

    def alive(self) -> list[Child]:
        return [c for c in self.children if c.proc.poll() is None]

    def newly_exited(self) -> list[Child]:
        """Children that exited since the last call."""
        out = []
        for c in self.children:
            if c.pid not in self._reported and c.proc.poll() is not None:
                self._reported.add(c.pid)
                out.append(c)
        return out

    def snapshot_shm(self, force: bool = False) -> None:
        """Remember which Fast DDS /dev/shm objects each live child owns (a SIGKILLed child cannot say later)."""
        now = time.monotonic()
        if not force and now - self._last_snapshot < SHM_SNAPSHOT_EVERY_S:
            return
        self._last_snapshot = now
        alive = self.alive()
        owned = shm_owned_by([c.pid for c in alive])
        for c in alive:
            c.shm |= owned.get(c.pid, set())

    def _signal(self, children: Iterable[Child], sig: signal.Signals) -> None:
        for c in children:
            if c.proc.poll() is None:
                try:
                    c.proc.send_signal(sig)
                    c.signals.append(sig.name)
                    c.stopping = True
                except ProcessLookupError:
                    pass

    @staticmethod
    def _wait(children: Sequence[Child], timeout: float) -> list[Child]:
        """Wait until all ``children`` exited or ``timeout``; returns those still alive."""
        deadline = time.monotonic() + timeout
        while True:
            left = [c for c in children if c.proc.poll() is None]
            if not left or time.monotonic() >= deadline:
                return left
            time.sleep(0.02)

    def stop(self, sequential: bool = False, interrupted: Callable[[], bool] = lambda: False) -> None:
        """SIGINT, after STOP_STEP_S SIGTERM, after STOP_STEP_S more SIGKILL; every child by its PID.

        ``sequential`` (a normal end): ask one child at a time first, because Fast DDS participants that leave
        together can deadlock in their teardown; ``interrupted()`` turning true switches to all at once.
        """
        targets = list(self.children)
        self.snapshot_shm(force=True)
        if sequential:
            for c in targets:
                if interrupted():
                    break
                self._signal([c], signal.SIGINT)
                self._wait([c], SEQUENTIAL_STOP_S)
        self._signal([c for c in targets if not c.signals], signal.SIGINT)
        left = self._wait(targets, STOP_STEP_S)
        if left:
            self._signal(left, signal.SIGTERM)
            left = self._wait(left, STOP_STEP_S)
        if left:
            self.snapshot_shm(force=True)
            self._signal(left, signal.SIGKILL)
            left = self._wait(left, 1.0)
        for c in left:
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=5.0)  # SIGKILL cannot be ignored: only an uninterruptible sleep delays it

    def forced(self) -> list[Child]:
        """Children that needed SIGTERM or SIGKILL."""
        return [c for c in self.children if {"SIGTERM", "SIGKILL"} & set(c.signals)]

    def cleanup_shm(self, record: Path | None = None) -> list[str]:
        """Remove Fast DDS /dev/shm files of our (exited) children that nobody uses any more.

        ``record``: also write what each child owned and what was removed there (JSON), for diagnosis.
        """
        if any(c.proc.poll() is None for c in self.children):
            return []  # only once everything is gone
        candidates = set().union(*(c.shm for c in self.children)) if self.children else set()
        removed = remove_stale_shm(candidates, [c.pid for c in self.children])
        if record is not None:
            with contextlib.suppress(OSError):
                record.write_text(json.dumps({"owned": {c.name: sorted(c.shm) for c in self.children},
                                              "removed": removed}, indent=2))
        return removed


# ------------------------------------------------------------------------------------------ the ROS side


class RosMonitor:
    """The orchestrator's own node: reads /diagnostics, publishes the latched /formation/start.

    rclpy is initialized without its signal handlers: the orchestrator handles SIGINT/SIGTERM itself.
    """

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.clock import Clock, ClockType
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Header

        from amphi_msgs_py import qos, topics

        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("amphi_run", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.status: dict[str, dict[str, str]] = {}  # node name -> newest status values
        self.heard: dict[str, float] = {}
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
                                      qos.diagnostics_qos())
        self._start_pub = self.node.create_publisher(Header, topics.START, qos.latched_qos())
        # a steady wake-up so spin_once returns (and signals/children are looked at) every SPIN_PERIOD_S
        self.node.create_timer(SPIN_PERIOD_S, lambda: None, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._teardown: threading.Thread | None = None
        self.hung = False

    def _on_diagnostics(self, msg: Any) -> None:
        now = time.monotonic()
        for st in msg.status:
            self.status[st.name] = {kv.key: kv.value for kv in st.values}
            self.heard[st.name] = now

    def spin_once(self) -> None:
        self.executor.spin_once()

    def state(self, node: str) -> str | None:
        return self.status.get(node, {}).get("state")

    def publish_start(self, scenario_name: str, t0_ns: int) -> None:
        from amphi_msgs_py.convert import start_msg

        self._start_pub.publish(start_msg(t0_ns, scenario_name))

    def close(self, timeout: float = ROS_TEARDOWN_S) -> bool:
        """Destroy the node and shut its context down, waiting at most ``timeout``; True once that finished.

        The teardown runs in a thread (rclpy releases the GIL inside it), so a Fast DDS teardown that hangs (2.14
        can deadlock in DomainParticipant::set_listener while remote endpoints are being removed) cannot hold up
        stopping the children; call again to wait longer. ``hung`` tells whether it never finished.
        """
        if self._teardown is None:
            def teardown() -> None:
                try:
                    self.executor.shutdown(timeout_sec=0.0)
                    self.node.destroy_node()
                finally:
                    self._rclpy.try_shutdown(context=self.context)

            self._teardown = threading.Thread(target=teardown, name="amphi-ros-teardown", daemon=True)
            self._teardown.start()
        self._teardown.join(timeout)
        self.hung = self._teardown.is_alive()
        return not self.hung


# -------------------------------------------------------------------------------------------- the run


class _Signals:
    """SIGINT/SIGTERM handlers that only record the signal (the main loop reacts within SPIN_PERIOD_S)."""

    def __init__(self) -> None:
        self.received: signal.Signals | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.received is None:
            self.received = signal.Signals(signum)

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


class RunError(Exception):
    """The run could not complete (a child died, readiness timed out); exit status 1."""


@dataclass
class RunOutcome:
    exit_code: int
    summary: RunSummary | None = None
    run_dir: Path | None = None
    hard_exit: bool = False  # the orchestrator's own DDS teardown hung: leave with os._exit


class Progress:
    """Live progress on stderr: rewritten in place on a terminal, a line every PROGRESS_EVERY_S otherwise."""

    def __init__(self, stream: IO[str], duration_s: float) -> None:
        self.stream = stream
        self.duration_s = duration_s
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self._last = 0.0
        self._pending_newline = False

    @staticmethod
    def line(values: Mapping[str, str], duration_s: float) -> str:
        """``sim t = 12.300 / 40 s ( 30.8%)  8.4x real time  events 57`` from the sim's diagnostics values."""
        try:
            k, n = int(values.get("sample", "0")), int(values.get("samples", "0"))
        except ValueError:
            k, n = 0, 0
        pct = f" ({100 * k / n:5.1f}%)" if n else ""
        rtf = values.get("sim_per_wall", "none")
        try:
            rtf_s = f"{float(rtf):.1f}x real time"
        except ValueError:
            rtf_s = "real-time factor -"
        text = (f"sim t = {values.get('sim_time_s', '?')} / {duration_s:g} s{pct}  {rtf_s}  "
                f"events {values.get('events', '?')}")
        held = values.get("held_commands", "0")
        if held not in ("0", ""):
            text += f"  held commands {held}"
        return text

    def update(self, values: Mapping[str, str], force: bool = False) -> None:
        now = time.monotonic()
        if not self.tty and not force and now - self._last < PROGRESS_EVERY_S:
            return
        self._last = now
        text = self.line(values, self.duration_s)
        if self.tty:
            self.stream.write(f"\r\x1b[K{text}")
            self._pending_newline = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        self.finish_line()
        self.stream.write(text + "\n")
        self.stream.flush()

    def finish_line(self) -> None:
        if self._pending_newline:
            self.stream.write("\n")
            self.stream.flush()
            self._pending_newline = False


def _say(stream: IO[str], text: str) -> None:
    stream.write(text + "\n")
    stream.flush()


def _apply_own_environment(plan: RunPlan) -> None:
    """The orchestrator's own rclpy participant follows the same rules as its children."""
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_LOG_DIR"):
        if key in plan.env:
            os.environ[key] = plan.env[key]


def read_summary(run_dir: Path) -> RunSummary:
    path = run_dir / "summary.json"
    try:
        return RunSummary.from_dict(json.loads(path.read_text()))
    except FileNotFoundError as exc:
        raise RunError(f"the sim exited 0 but wrote no {path}") from exc
    except (ValueError, KeyError, TypeError) as exc:
        raise RunError(f"{path}: unreadable summary ({exc})") from exc


def _failure_report(child: Child, what: str) -> str:
    tail = log_tail(child.spec.log)
    lines = [f"amphi: error: {child.name} (pid {child.pid}) {what}; last {len(tail)} lines of {child.spec.log}:"]
    lines += [f"  | {line}" for line in tail]
    return "\n".join(lines)


def run(opts: RunOptions, out: IO[str] | None = None, err: IO[str] | None = None) -> RunOutcome:
    """``amphi run``: everything from validation to the summary. CliError for bad input (before any process)."""
    out = out or sys.stdout
    err = err or sys.stderr
    plan = prepare(opts)
    sc = plan.scenario
    layout = (f"sim and {len(sc.controlled)} robots in one process" if opts.single_process
              else f"sim + {len(plan.children) - 1} robot processes")
    _say(err, f"amphi run: {sc.name}, {plan.mode}, {layout}, "
              f"ROS_DOMAIN_ID={plan.domain_id}, ROS_AUTOMATIC_DISCOVERY_RANGE={opts.discovery_range}, "
              f"run dir {plan.run_dir}")
    sup = Supervisor(plan.children, plan.env)
    mon: RosMonitor | None = None
    progress = Progress(err, sc.samples * sc.dt)
    outcome = RunOutcome(EXIT_FAILED, run_dir=plan.run_dir)
    with _Signals() as sigs:
        try:
            sup.start()
            sup.write_pids(plan.run_dir / "pids.json")
            _apply_own_environment(plan)
            mon = RosMonitor(plan.domain_id)
            code = _supervise(plan, opts, sup, mon, sigs, progress)
            if code == EXIT_OK:
                # a normal end: the sim has exited; our node leaves while the graph is quiet, then the robots
                progress.finish_line()
                mon.close(ROS_CLOSE_S)
                sup.stop(sequential=True, interrupted=lambda: sigs.received is not None)
                summary = read_summary(plan.run_dir)
                summary.extra["run_dir"] = str(plan.run_dir)
                summary.extra["domain_id"] = plan.domain_id
                restarts = {c.name: n for c in plan.children if (n := sup.restarts.get(c.name, 0))}
                if restarts:
                    summary.extra["restarts"] = restarts
                outcome.summary = summary
                out.write(format_table(summary) + "\n")
                out.flush()
                if opts.json_file:
                    Path(opts.json_file).write_text(summary.to_json())
                if summary.extra.get("events_complete") is False:
                    _say(err, "amphi run: warning: the sim did not count every event the robots sent "
                              "(events_complete: false)")
            outcome.exit_code = code
        except RunError as exc:
            progress.finish_line()
            _say(err, str(exc) if str(exc).startswith("amphi:") else f"amphi: error: {exc}")
            outcome.exit_code = EXIT_FAILED
        finally:
            progress.finish_line()
            if mon is not None:
                mon.close(ROS_CLOSE_S)
            sup.stop()
            if mon is not None and not mon.close(ROS_TEARDOWN_S):
                outcome.hard_exit = True
                _say(err, "amphi run: warning: the orchestrator's own DDS participant did not shut down")
            removed = sup.cleanup_shm(plan.run_dir / "logs" / "shm_cleanup.json")
            if opts.record is not None and outcome.exit_code == EXIT_FAILED:
                rec = [c for c in sup.children if c.name == "recorder"]
                if rec and rec[-1].proc.returncode == 0:
                    _say(err, f"amphi run: the run stopped early; the bag {opts.record} was closed and holds "
                              f"everything up to the failure (amphi bag info {opts.record})")
            forced = sup.forced()
            if forced:
                _say(err, "amphi run: had to force " + ", ".join(
                    f"{c.name} ({'+'.join(s for s in c.signals if s != 'SIGINT')})" for c in forced))
            if removed:
                _say(err, f"amphi run: removed {len(removed)} stale Fast DDS file(s) of its children from {SHM_DIR}")
            if sigs.received is not None and outcome.exit_code != EXIT_OK:
                outcome.exit_code = EXIT_SIGNAL_BASE + int(sigs.received)
                _say(err, f"amphi run: interrupted by {sigs.received.name}: stopped "
                          f"{', '.join(c.name for c in sup.children)}; exit status {outcome.exit_code}")
    return outcome


def _supervise(plan: RunPlan, opts: RunOptions, sup: Supervisor, mon: RosMonitor, sigs: _Signals,
               progress: Progress) -> int:
    """The main loop: readiness, start, progress, until the sim exits 0 (EXIT_OK) or a signal (128 + n).

    Raises RunError when a child exits before that or readiness times out."""
    sc = plan.scenario
    nodes = {node: c.name for c in plan.children for node in (c.node, *c.more_nodes)}
    t_spawn = time.monotonic()
    started = False
    last_sim_status: dict[str, str] = {}
    restart = opts.restart if opts.restart is not None else plan.mode == "realtime"
    pending: dict[str, tuple[float, Child]] = {}  # robot -> (when to restart it, its dead process)
    while True:
        mon.spin_once()
        sup.snapshot_shm()
        if sigs.received is not None:
            return EXIT_SIGNAL_BASE + int(sigs.received)
        for c in sup.newly_exited():
            rc = c.proc.returncode
            if c.name == SIM_CHILD and rc == 0 and started:
                progress.update(mon.status.get(SIM_NODE, last_sim_status), force=True)
                return EXIT_OK
            what = f"exited unexpectedly ({describe_status(rc)})"
            if restart and started and c.name.startswith("robot"):
                n = sup.restarts.get(c.name, 0)
                if n < opts.max_restarts:
                    delay = min(RESTART_BACKOFF_S * 2 ** n, RESTART_BACKOFF_MAX_S)
                    sup.restarts[c.name] = n + 1
                    pending[c.name] = (time.monotonic() + delay, c)
                    progress.message(f"amphi run: {c.name} (pid {c.pid}) {what}; restarting it in {delay:g} s "
                                     f"(restart {n + 1} of at most {opts.max_restarts})")
                    continue
                what += f", after {n} restart{'s' if n != 1 else ''} (--max-restarts {opts.max_restarts})"
            if c.name == SIM_CHILD and rc == 0:
                what = "exited before the start"
            raise RunError(_failure_report(c, what))
        for name, (due, dead) in list(pending.items()):
            if time.monotonic() >= due:
                del pending[name]
                child = sup.restart(dead)
                sup.write_pids(plan.run_dir / "pids.json")
                progress.message(f"amphi run: restarted {name} as pid {child.pid}; it takes t0 and the last "
                                 f"events of its remote edges from the latched topics")
        if not started:
            states = {node: mon.state(node) for node in nodes}
            if all(s == "ready" for s in states.values()):
                mon.publish_start(sc.name, start_time_ns(opts.mode, opts.realtime_factor, time.time_ns()))
                started = True
                sup.snapshot_shm(force=True)
                own_shm = shm_owned_by([os.getpid()]).get(os.getpid(), set())
                (plan.run_dir / "logs" / "orchestrator_shm.json").write_text(json.dumps(sorted(own_shm)))
                progress.message(f"amphi run: all {len(nodes)} nodes ready after {time.monotonic() - t_spawn:.2f} s;"
                                 f" /formation/start sent")
            elif time.monotonic() - t_spawn > opts.ready_timeout_s:
                missing = ", ".join(f"{nodes[n]} ({s or 'not heard from'})" for n, s in states.items() if s != "ready")
                raise RunError(f"not every node became ready within {opts.ready_timeout_s:g} s: {missing}; "
                                f"logs in {plan.run_dir / 'logs'}")
        else:
            status = mon.status.get(SIM_NODE)
            if status is not None and status is not last_sim_status:
                last_sim_status = status
                if status.get("state") == "running":
                    progress.update(status)
