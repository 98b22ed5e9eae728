"""``amphi robot`` and ``amphi sim``: one node in this process, for a real robot or for a run by hand.

Both resolve the scenario (``--set`` applied, validated) into a directory, write the node's ROS parameters there
(amphi_ros.params) and run the node's ``main`` in-process with
``--ros-args --params-file <dir>/params/<node>.yaml [-r __ns:=/robot<I>]`` followed by the user's own
``--ros-args ...``. By hand, in separate terminals (same ``--domain-id`` everywhere)::

    amphi sim   --scenario config/paper_fig8.yaml --domain-id 42 --run-dir runs/by-hand
    amphi robot --scenario config/paper_fig8.yaml --id 1 --domain-id 42 --mode lockstep
    amphi robot --scenario config/paper_fig8.yaml --id 2 --domain-id 42 --mode lockstep
    amphi robot --scenario config/paper_fig8.yaml --id 3 --domain-id 42 --mode lockstep

The sim sends ``/formation/start`` itself once every robot reports ready (``--no-autostart``: wait for someone
else's, e.g. ``amphi start``), writes ``summary.json`` into its run directory when done, prints the summary table
and exits; stop the robots with Ctrl-C. Discovery stays on this machine (LOCALHOST) unless ``--discovery-range
SUBNET`` is given. ``amphi robot`` defaults to realtime (a real robot); ``amphi sim`` to lockstep.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from amphi_cli.common import CliError, check_realtime_factor
from amphi_cli.outputs import output_dir
from amphi_cli.ros_network import DOMAIN_HELP, domain_id_error
from amphi_cli.run import add_discovery_range, add_live
from amphi_ros.modes import MODES

if TYPE_CHECKING:
    from amphi_formation.scenario import Scenario


def _common(p: argparse.ArgumentParser, mode: str = "lockstep") -> None:
    p.add_argument("--scenario", required=True, metavar="FILE", help="scenario YAML file")
    other = next(m for m in MODES if m != mode)
    p.add_argument("--mode", default=mode, choices=MODES, help=f"{mode} (default) or {other}")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key (repeatable); use the same overrides for every node of a run")
    p.add_argument("--domain-id", type=int, metavar="N", help=DOMAIN_HELP)
    p.add_argument("--allow-gamma-above-bound", action="store_true",
                   help="run even if trigger.gamma is not below the correct bound")
    p.add_argument("--realtime-factor", type=float, default=1.0, metavar="F",
                   help="realtime mode: sim seconds per wall second (default 1: every node on the system clock; "
                        "another factor puts the robots on the sim's /clock; give robots and sim the same)")
    add_discovery_range(p)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    r = subparsers.add_parser(
        "robot", help="run one robot node (on a robot, or by hand)",
        description="Run the robot node of robot ID from SCENARIO in this process; arguments after --ros-args go "
                    "to the node. Safe for a real robot by default: realtime on the system clock, best-effort camera "
                    "input, and it only publishes cmd_vel (the jets move only under `amphi thrusters --arm`). Until "
                    "the start it says what it waits for. `--mode lockstep` for a run with `amphi sim` by hand.")
    _common(r, mode="realtime")
    r.add_argument("--id", type=int, required=True, dest="robot_id", metavar="I", help="robot id in the scenario")
    r.add_argument("--run-dir", metavar="DIR",
                   help="where the resolved scenario and parameters go (default: a new temporary directory)")
    r.set_defaults(func=run_robot)
    s = subparsers.add_parser(
        "sim", help="run the simulator node (by hand; `amphi run` starts everything at once)",
        description="Run the sim node for SCENARIO in this process; it writes summary.json into --run-dir and "
                    "prints the summary table at the end. Arguments after --ros-args go to the node.")
    _common(s)
    s.add_argument("--run-dir", metavar="DIR", help="run directory (default runs/<scenario>-<timestamp>)")
    s.add_argument("--no-autostart", action="store_true",
                   help="wait for an external /formation/start instead of sending it when every robot is ready")
    add_live(s, wait=False)
    s.set_defaults(func=run_sim)


def _resolve(args: argparse.Namespace) -> Scenario:
    from amphi_cli.orchestrator.plan import RunOptions, resolve_scenario  # imported here: --help loads no numpy

    opts = RunOptions(scenario=args.scenario, mode=args.mode, sets=list(args.set or []),
                                   allow_gamma_above_bound=args.allow_gamma_above_bound)
    if (problem := domain_id_error(args.domain_id)) is not None:
        raise CliError(problem)
    return resolve_scenario(opts)


def _prepare_dir(path: Path) -> Path:
    output_dir(str(path), "--run-dir")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"--run-dir {path}: cannot create it ({exc.strerror})") from exc
    return path.resolve()


def _set_environment(args: argparse.Namespace, directory: Path, large_data: bool = False,
                     image_reader: bool = False) -> None:
    """This process is the node: the same ROS environment rules as the orchestrator's children (``large_data``: the
    32 MB shared-memory transport of image sensing; in realtime user data over UDP only, on 127.0.0.1 or, when other
    machines can reach this one, on every interface, unless the node reads images, ``image_reader``). A profile file
    the caller set in FASTRTPS_DEFAULT_PROFILES_FILE is kept as it is."""
    from amphi_cli.orchestrator.dds import (  # imported here: --help loads no rclpy
        fastdds_profile,
        udp_user_data,
        udp_user_data_address,
    )

    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = args.discovery_range
    if not os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"):
        profile = directory / "fastdds_profile.xml"
        udp = udp_user_data(args.mode) and not image_reader
        address = udp_user_data_address(args.discovery_range, os.environ) if udp else None
        profile.write_text(fastdds_profile(large_data, udp_user_data=address))
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)


def run_robot(args: argparse.Namespace) -> int:
    from amphi_cli.orchestrator.plan import write_scenario  # imported here: `amphi robot --help` loads no rclpy
    from amphi_msgs_py import topics
    from amphi_ros.params import ANY_NODE, node_params, write_params

    sc = _resolve(args)
    rid = args.robot_id
    if rid not in sc.ids:
        raise CliError(f"--id {rid}: not a robot of {sc.name} (robots {', '.join(map(str, sc.ids))})")
    if not sc.robots[sc.index(rid)].controlled:
        raise CliError(f"--id {rid}: robot {rid} of {sc.name} is scripted (moved by the sim), it runs no node")
    check_realtime_factor(args.realtime_factor)
    temporary = not args.run_dir
    directory = _prepare_dir(Path(args.run_dir) if args.run_dir
                             else Path(tempfile.mkdtemp(prefix=f"amphi-robot{rid}-")))
    try:
        scenario_file = write_scenario(sc, directory / "scenario.yaml", args.allow_gamma_above_bound)
        values = node_params(scenario_file, rid, args.mode, directory, args.realtime_factor)
        images = sc.sensing.spec.images
        if images:  # its cloud comes from its perception node (amphi perception --id I)
            values["stereo_publishers"] = topics.perception_node(rid)
        params = write_params(directory / "params" / f"robot{rid}.yaml", ANY_NODE, values)
        _set_environment(args, directory, large_data=images)
        banner = (f"amphi robot: robot {rid} of {sc.name} ({args.mode}), ROS_DOMAIN_ID "
                  f"{os.environ.get('ROS_DOMAIN_ID', '0')}, discovery {args.discovery_range}, parameters {params}; "
                  "publishes cmd_vel only (the jets: `amphi thrusters ... --arm`)")
        from amphi_ros.robot_node import RobotNode
        from amphi_ros.runtime import run_node

        return run_node(announced(banner, RobotNode), ["amphi-robot", "--ros-args", "--params-file", str(params),
                                                       "-r", f"__ns:={topics.robot_namespace(rid)}",
                                                       *getattr(args, "ros_args", [])])
    finally:
        if temporary:
            shutil.rmtree(directory, ignore_errors=True)


def announced(banner: str, make_node: Callable[[], Any], message: Callable[[Exception], str] = str
              ) -> Callable[[], Any]:
    """A node factory for ``amphi_ros.runtime.run_node``: the command's banner once the node stands, and a node that
    cannot be built (a bad ``--ros-args`` parameter, a serial port that does not open) as the command's one line
    (a CliError, which run_node lets through after its teardown; ``message`` words it) instead of the banner
    followed by the node's own ``error: ...`` line."""
    from amphi_formation.scenario import ScenarioError  # imported here: --help loads no numpy

    def make() -> Any:
        try:
            node = make_node()
        except (ScenarioError, ValueError) as exc:
            raise CliError(message(exc)) from None
        print(banner, file=sys.stderr)
        return node

    return make


def _start_live(args: argparse.Namespace, scenario_file: Path, directory: Path) -> subprocess.Popen[bytes] | None:
    """``--live``: the live view's bridge (amphi_live.bridge) as a child process of this one, same environment."""
    if args.live is None:
        return None
    from amphi_cli.orchestrator.plan import check_live_address
    from amphi_live.bridge import bridge_command, bridge_params
    from amphi_msgs_py import topics
    from amphi_ros.params import write_params

    check_live_address(args.live)
    params = write_params(directory / "params" / "live.yaml", topics.live_node(),
                          bridge_params(str(scenario_file), args.mode, args.live))
    return subprocess.Popen(bridge_command(sys.executable, str(params)), env=dict(os.environ))


def stop_process(proc: subprocess.Popen[bytes], grace_s: float = 3.0) -> None:
    """Stop a child of this process by its PID: SIGINT, then after ``grace_s`` SIGKILL."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_sim(args: argparse.Namespace) -> int:
    from amphi_cli.orchestrator.plan import default_run_dir, write_scenario  # imported here: --help loads no rclpy
    from amphi_formation.metrics import RunSummary, format_table
    from amphi_ros.params import ANY_NODE, node_params, write_params

    sc = _resolve(args)
    check_realtime_factor(args.realtime_factor)
    run_dir = Path(args.run_dir) if args.run_dir else default_run_dir(sc.name)
    directory = _prepare_dir(run_dir)
    scenario_file = write_scenario(sc, directory / "scenario.yaml", args.allow_gamma_above_bound)
    values = node_params(scenario_file, None, args.mode, directory, args.realtime_factor)
    values["autostart"] = not args.no_autostart
    params = write_params(directory / "params" / "sim.yaml", ANY_NODE, values)
    _set_environment(args, directory, large_data=sc.sensing.spec.images)
    banner = (f"amphi sim: {sc.name} ({args.mode}), {len(sc.controlled)} robot nodes expected "
              f"(ids {', '.join(str(sc.ids[i]) for i in sc.controlled)}), run dir {directory}")
    from amphi_ros.runtime import run_node
    from amphi_ros.sim_node import SimNode

    live = _start_live(args, scenario_file, directory)
    try:
        code = run_node(announced(banner, SimNode),
                        ["amphi-sim", "--ros-args", "--params-file", str(params), *getattr(args, "ros_args", [])])
    finally:
        if live is not None:
            stop_process(live)
    summary_file = directory / "summary.json"
    if code == 0 and summary_file.exists():
        try:
            print(format_table(RunSummary.from_dict(json.loads(summary_file.read_text()))))
        except (ValueError, KeyError, TypeError) as exc:
            print(f"amphi sim: cannot read {summary_file}: {exc}", file=sys.stderr)
    return code
