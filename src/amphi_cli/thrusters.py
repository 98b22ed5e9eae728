"""``amphi thrusters``: robot I's thruster layer in this process (``amphi_thrusters.node``), on the robot next to
``amphi robot``::

    amphi thrusters --scenario S --id I --port /dev/ttyTHS1            # disarmed: every frame zero (dry run)
    amphi thrusters --scenario S --id I --port /dev/ttyTHS1 --arm      # drives the jets

The scenario gives the jets (``robot_types.<type>.thrusters``); ``--set`` overrides apply as for ``amphi robot``.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from amphi_cli.common import CliError
from amphi_cli.nodes import _prepare_dir, _resolve, _set_environment, announced
from amphi_cli.run import add_discovery_range
from amphi_formation.heartbeat import DEFAULT_HEARTBEAT_S, DEFAULT_WATCHDOG_S, WATCHDOG_PER_HEARTBEAT

MAX_BAUD = 4_000_000  # the highest standard rate pyserial knows (serial.Serial.BAUDRATES)
OPTION_OF_PARAM = {"period_s": "--period", "watchdog_s": "--watchdog", "port": "--port", "baudrate": "--baud",
                   "robot_id": "--id", "scenario_file": "--scenario"}
"""The node's parameter -> the option that sets it, so that its errors name what the user typed."""


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "thrusters", help="run robot I's thruster layer: cmd_vel -> water-jet thrusts -> motor controller (serial)",
        description="Allocate robot ID's cmd_vel to its water jets (robot_types.<type>.thrusters of SCENARIO) and "
                    "write framed thrust commands to the motor controller on --port. Disarmed unless --arm: every "
                    "frame is zero. A watchdog zeroes every jet when cmd_vel stops for --watchdog s; /formation/stop "
                    "(`amphi stop`) zeroes them at once until `amphi start`. Arguments after --ros-args go to the "
                    "node.")
    p.add_argument("--scenario", required=True, metavar="FILE", help="scenario YAML file")
    p.add_argument("--id", type=int, required=True, dest="robot_id", metavar="I", help="robot id in the scenario")
    p.add_argument("--port", required=True, metavar="DEV", help="serial device of the motor controller")
    p.add_argument("--baud", type=int, default=115200, metavar="B", help="baud rate (default 115200)")
    p.add_argument("--arm", action="store_true", help="drive the jets (default: disarmed, every frame zero)")
    p.add_argument("--period", type=float, default=0.02, metavar="S", help="control period, s (default 0.02)")
    p.add_argument("--watchdog", type=float, default=DEFAULT_WATCHDOG_S, metavar="S",
                   help=f"zero thrust after S s without cmd_vel (default {DEFAULT_WATCHDOG_S:g}: "
                        f"{WATCHDOG_PER_HEARTBEAT:g} x the robot's cmd_vel heartbeat of {DEFAULT_HEARTBEAT_S:g} s; "
                        "keep it at least twice the robot's cmd_heartbeat_s)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario key")
    p.add_argument("--domain-id", type=int, metavar="N", help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else 0)")
    add_discovery_range(p)
    p.set_defaults(func=run_thrusters, mode="realtime", allow_gamma_above_bound=True)


def check_options(args: argparse.Namespace) -> None:
    """CliError naming the option if --period, --watchdog, --baud or --port is unusable: before anything is
    written, opened or printed (the node would otherwise find it only after rclpy.init and the banner)."""
    from amphi_formation.fields import ScenarioError
    from amphi_thrusters.layer import ThrusterOptions

    try:
        ThrusterOptions(float(args.period), float(args.watchdog), bool(args.arm)).validate()
    except ScenarioError as exc:
        raise CliError(option_message(exc)) from None
    if not 0 < args.baud <= MAX_BAUD:
        raise CliError(f"--baud: expected a rate in 1..{MAX_BAUD} (e.g. 115200), got {args.baud}")
    if not args.port:
        raise CliError("--port: expected a serial device, e.g. /dev/ttyTHS1")
    if not Path(args.port).exists():
        raise CliError(f"--port {args.port}: no such device")


def option_message(exc: Exception) -> str:
    """A node's error on one of its parameters (a ``ScenarioError``), reworded with the option that sets it."""
    option = OPTION_OF_PARAM.get(str(getattr(exc, "field", "")))
    reason = str(getattr(exc, "reason", exc))
    if option is None:
        return str(exc)
    return reason if reason.startswith(option) else f"{option}: {reason}"


def run_thrusters(args: argparse.Namespace) -> int:
    from amphi_cli.orchestrator.plan import write_scenario  # imported here: `amphi thrusters --help` loads no rclpy
    from amphi_msgs_py import topics
    from amphi_ros.params import ANY_NODE, write_params

    check_options(args)
    sc = _resolve(args)
    rid = args.robot_id
    if rid not in sc.ids:
        raise CliError(f"--id {rid}: not a robot of {sc.name} (robots {', '.join(map(str, sc.ids))})")
    if sc.thrusters(rid) is None:
        rtype = sc.robots[sc.index(rid)].type
        raise CliError(f"--id {rid}: robot type {rtype!r} of {sc.name} declares no thrusters "
                       f"(robot_types.{rtype}.thrusters)")
    directory = _prepare_dir(Path(tempfile.mkdtemp(prefix=f"amphi-thrusters{rid}-")))
    try:
        scenario_file = write_scenario(sc, directory / "scenario.yaml", True)
        params = write_params(directory / "params" / f"thrusters{rid}.yaml", ANY_NODE, {
            "scenario_file": str(scenario_file), "robot_id": rid, "port": args.port, "baudrate": args.baud,
            "arm": bool(args.arm), "period_s": float(args.period), "watchdog_s": float(args.watchdog)})
        # realtime (its default mode): no shared-memory port, so a robot node frozen inside its mutex cannot hold up
        # the stops sent from this host (docs/reliability.md "A frozen robot and shared memory")
        _set_environment(args, directory)
        banner = f"amphi thrusters: robot {rid} of {sc.name} on {args.port}, " \
                 f"{'ARMED' if args.arm else 'disarmed (no --arm)'}"
        from amphi_ros.runtime import run_node
        from amphi_thrusters.node import ThrusterNode

        return run_node(announced(banner, ThrusterNode, option_message),
                        ["amphi-thrusters", "--ros-args", "--params-file", str(params),
                         "-r", f"__ns:={topics.robot_namespace(rid)}", *getattr(args, "ros_args", [])])
    finally:
        shutil.rmtree(directory, ignore_errors=True)
