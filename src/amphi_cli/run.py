"""``amphi run SCENARIO``: the orchestrated ROS 2 run (sim + one process per controlled robot); see
:mod:`amphi_cli.orchestrator` for what it does and what it writes."""

from __future__ import annotations

import argparse
import os
import sys

from amphi_cli.common import CliError, add_outcome_options, check_outcome_options, outcome_status
from amphi_cli.ros_network import DISCOVERY_RANGES
from amphi_formation.heartbeat import DEFAULT_HEARTBEAT_S
from amphi_live.address import DEFAULT as LIVE_DEFAULT  # socket only: a run without --live loads no foxglove
from amphi_ros.modes import MODES


def add_discovery_range(p: argparse.ArgumentParser) -> None:
    p.add_argument("--discovery-range", default="LOCALHOST", choices=DISCOVERY_RANGES,
                   metavar="RANGE", help="ROS_AUTOMATIC_DISCOVERY_RANGE of every node (default LOCALHOST: nothing "
                   "leaves this machine; SUBNET for robots on a network)")


def add_live(p: argparse.ArgumentParser, wait: bool = True) -> None:
    p.add_argument("--live", nargs="?", const=LIVE_DEFAULT, metavar="HOST:PORT",
                   help=f"serve a live view of the run to Foxglove (WebSocket on HOST:PORT, default {LIVE_DEFAULT}: "
                        "this machine only): every topic with its ROS 2 schema, the 3-D scene, /tf")
    if not wait:
        return
    p.add_argument("--live-wait", action="store_true",
                   help="hold the start until a viewer watches the live view (implies --live; no time-out: "
                        "Ctrl-C stops), so a lockstep run is seen from its first sample")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "run", help="run a scenario as a distributed ROS 2 system (sim + robot processes)",
        description="Validate SCENARIO, write a run directory, start the sim node and one robot node per controlled "
                    "robot, wait until all report ready, send /formation/start, show progress, print the summary. "
                    "Exit 0 when the run completed and formed without contact, 1 if a node died or never became "
                    "ready, 2 on bad input (nothing started), 3 if two robots came within 2r, 4 if the largest "
                    "final |de| is above --formation-tolerance, 130/143 on SIGINT/SIGTERM.")
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--mode", default="lockstep", choices=MODES,
                   help="lockstep (deterministic, as fast as possible; default) or realtime (wall-clock steps)")
    p.add_argument("--duration", type=float, metavar="S", help="override the scenario duration, seconds")
    p.add_argument("--seed", type=int, metavar="N", help="override the scenario seed")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key, e.g. trigger.sigma=0.3 (repeatable)")
    p.add_argument("--domain-id", type=int, metavar="N",
                   help="ROS_DOMAIN_ID of the run (default: a free one in 1..232, picked from PID and clock)")
    p.add_argument("--run-dir", metavar="DIR", help="run directory (default runs/<scenario>-<timestamp>)")
    p.add_argument("--json", metavar="FILE", help="also write the summary as JSON (as `amphi simulate --json`)")
    p.add_argument("--allow-gamma-above-bound", action="store_true",
                   help="run even if trigger.gamma is not below the correct bound")
    p.add_argument("--ready-timeout", type=float, default=60.0, metavar="S",
                   help="give up if not every node reports ready within S wall seconds (default 60)")
    p.add_argument("--record", metavar="DIR",
                   help="record every topic into a rosbag2 (MCAP) bag DIR (see amphi report); camera images "
                        "only with --record-images")
    p.add_argument("--record-images", action="store_true",
                   help="image sensing: the bag also holds every camera's image_rect and camera_info (for amphi "
                        "perception --bag; most of the run's bytes)")
    p.add_argument("--restart", action=argparse.BooleanOptionalAction, default=None,
                   help="restart a robot process that dies during the run (default: on in realtime mode, off in "
                        "lockstep, where it is refused)")
    p.add_argument("--max-restarts", type=int, default=3, metavar="N",
                   help="give up (exit 1) after N restarts of the same robot (default 3; backoff 0.5, 1, 2, 4 s)")
    p.add_argument("--realtime-factor", type=float, default=1.0, metavar="F",
                   help="realtime mode: sim seconds per wall second (default 1)")
    p.add_argument("--robots-per-process", type=int, default=1, metavar="K",
                   help="fleet mode: host K robot nodes per process, one executor each (default 1: a process per "
                        "robot); same topics and results, far less CPU for large fleets")
    p.add_argument("--single-process", action="store_true",
                   help="run the sim and every robot node in one process, one executor (ROS composition): same "
                        "topics and results; a lockstep run is then bounded by computation, not by inter-process "
                        "wake-ups")
    p.add_argument("--cmd-heartbeat", type=float, default=DEFAULT_HEARTBEAT_S, metavar="S",
                   help="realtime: robots send cmd_vel when their command changes and at least every S seconds "
                        f"(default {DEFAULT_HEARTBEAT_S:g}; 0: every sample, time-driven); lockstep sends every sample")
    add_live(p)
    add_discovery_range(p)
    add_outcome_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from amphi_cli.orchestrator import session  # imported here: `amphi run --help` loads no numpy or rclpy
    from amphi_cli.orchestrator.plan import RunOptions

    if getattr(args, "ros_args", None):
        raise CliError("run: --ros-args is for `amphi robot`/`amphi sim`; use --set to change the scenario")
    check_outcome_options(args)
    opts = RunOptions(
        scenario=args.scenario, mode=args.mode, duration=args.duration, domain_id=args.domain_id, seed=args.seed,
        sets=list(args.set or []), json_file=args.json, run_dir=args.run_dir,
        allow_gamma_above_bound=args.allow_gamma_above_bound, discovery_range=args.discovery_range,
        ready_timeout_s=args.ready_timeout, record=args.record, record_images=args.record_images,
        restart=args.restart,
        max_restarts=args.max_restarts, realtime_factor=args.realtime_factor,
        robots_per_process=args.robots_per_process, single_process=args.single_process, live=args.live,
        live_wait=getattr(args, "live_wait", False), cmd_heartbeat_s=args.cmd_heartbeat)
    outcome = session.run(opts)
    if outcome.exit_code == 0 and outcome.summary is not None:
        outcome.exit_code = outcome_status(outcome.summary, args)
    if outcome.hard_exit:  # our own DDS participant hung in its teardown: do not wait for it at interpreter exit
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(outcome.exit_code)
    return outcome.exit_code
