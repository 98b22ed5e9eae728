"""``amphi record BAG [--scenario S --mode M] [TOPIC ...]``: the recorder node in this process, until Ctrl-C.

With ``--scenario`` the topics, types and QoS are the scenario's (``amphi_msgs_py.all_topics``), recorded from
the start even before their publishers exist; ``--mode`` is then required, since the sensor topics' QoS is the
mode's (reliable in lockstep, best effort in realtime: a reliable reader never matches a best-effort writer) and
``amphi report`` counts commands by it. Without a scenario the topics are discovered from the ROS graph (the listed
topics once each has a publisher, or every published topic once the graph has settled). It joins the network as
a hand-started node does (``--domain-id``, ``--discovery-range``, default LOCALHOST; ``amphi_cli.nodes``).
``amphi run --record`` starts the same node as a child process of the run.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from amphi_cli.common import CliError
from amphi_cli.outputs import output_dir
from amphi_cli.ros_network import DOMAIN_HELP, domain_id_error
from amphi_cli.run import add_discovery_range
from amphi_ros.modes import MODES


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("record", help="record topics into a rosbag2 bag (MCAP) until Ctrl-C",
                              description="Record a run (or any topics) into a crash-bounded rosbag2 MCAP bag.")
    p.add_argument("bag", help="bag directory to create")
    p.add_argument("topics", nargs="*", metavar="TOPIC", help="only these topics (default: all)")
    p.add_argument("--scenario", metavar="FILE",
                   help="the run's scenario: its topics, types and QoS, and the scenario in the bag for amphi report "
                        "(of an amphi run: RUN_DIR/scenario.yaml, which holds its --set/--duration overrides)")
    p.add_argument("--mode", choices=MODES, help="the run's mode, required with --scenario (the sensor topics' QoS)")
    p.add_argument("--images", action="store_true",
                   help="with --scenario under image sensing: also every camera's image_rect and camera_info")
    p.add_argument("--domain-id", type=int, metavar="N", help=DOMAIN_HELP)
    add_discovery_range(p)
    p.add_argument("--use-sim-time", action="store_true", help="timestamps from /clock (simulated runs)")
    p.add_argument("--split-seconds", type=float, default=1.0, metavar="S",
                   help="close a storage file every S seconds: what a crash can lose (default 1)")
    p.add_argument("--discovery-timeout", type=float, default=10.0, metavar="S",
                   help="without --scenario: how long to wait for the topics' publishers (default 10)")
    p.set_defaults(func=run, trailing_positionals="topics")  # amphi_cli.main.TRAILING_POSITIONALS


def run(args: argparse.Namespace) -> int:
    from amphi_ros import recorder_node  # rclpy only for this command
    from amphi_ros.bag import bag_info, format_bag_info  # imported here: `amphi record --help` loads no yaml

    bag = Path(args.bag)
    if bag.exists():
        raise CliError(f"{bag} already exists (choose a new bag directory)")
    output_dir(args.bag, "BAG", new=True)
    if args.scenario and not Path(args.scenario).is_file():
        raise CliError(f"--scenario {args.scenario}: no such file")
    if args.scenario and args.mode is None:
        raise CliError("--mode: required with --scenario: lockstep or realtime, the run's (its sensor topics are "
                       "reliable in lockstep, best effort in realtime)")
    if args.images and not args.scenario:
        raise CliError("--images: needs --scenario, which names the cameras")
    if (problem := domain_id_error(args.domain_id)) is not None:
        raise CliError(problem)
    if not args.split_seconds > 0:
        raise CliError("--split-seconds must be > 0")
    ros_args = ["--ros-args", "-p", f"use_sim_time:={'true' if args.use_sim_time else 'false'}",
                "-p", f"discovery_timeout_s:={float(args.discovery_timeout)}"]
    ros_args += [a for a in args.ros_args if a != "--ros-args"] if args.ros_args else []

    def make(should_stop: Callable[[], bool]) -> recorder_node.RecorderNode:
        if not args.scenario:
            print("amphi: discovering topics ...", file=sys.stderr)
        # a name of its own: beside `amphi run --record`, a second /recorder was that run's recorder forged
        # (an intruder on /diagnostics: the run exited 5)
        return recorder_node.RecorderNode(bag, args.scenario or "", args.topics, args.mode or "lockstep",
                                          args.split_seconds, images=args.images, should_stop=should_stop,
                                          node_name=f"{recorder_node.NODE_NAME}_{os.getpid()}")

    def started(node: recorder_node.RecorderNode) -> None:
        print(f"amphi: recording {len(node.topics)} topics into {bag} (Ctrl-C to stop)", file=sys.stderr)

    with tempfile.TemporaryDirectory(prefix="amphi_record_") as scratch:  # the Fast DDS profile, while it runs
        _join_network(args, Path(scratch))
        try:
            code = recorder_node.run_recorder(make, ["amphi", *ros_args], on_ready=started, raise_errors=True)
        except (recorder_node.RecorderError, FileExistsError) as exc:
            raise CliError(str(exc)) from None
    if bag.is_dir():
        try:
            print(format_bag_info(bag_info(bag)), end="")
        except Exception as exc:  # the bag is still there; say so instead of a traceback
            print(f"amphi: cannot summarize {bag}: {exc}", file=sys.stderr)
    return code


def _join_network(args: argparse.Namespace, scratch: Path) -> None:
    """This process's ROS environment, as a hand-started node's (``amphi_cli.nodes``): the domain, the discovery
    range, and a profile with realtime user data over UDP, so that a recorder frozen while it holds a shared-memory
    port cannot stall the run's writers (docs/reliability.md); one that records the images reads them as the
    perception nodes do."""
    from amphi_cli.nodes import _set_environment  # imported here: `amphi record --help` loads no rclpy

    node_args = argparse.Namespace(mode=args.mode or "lockstep", domain_id=args.domain_id,
                              discovery_range=args.discovery_range)
    _set_environment(node_args, scratch, large_data=args.images, image_reader=args.images)
