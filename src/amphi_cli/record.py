"""``amphi record BAG [--scenario S] [TOPIC ...]``: the recorder node in this process, until Ctrl-C.

With ``--scenario`` the topics, types and QoS are the scenario's (``amphi_msgs_py.all_topics``), recorded from
the start even before their publishers exist; without it they are discovered from the ROS graph (the listed
topics once each has a publisher, or every published topic once the graph has settled). ``amphi run --record``
starts the same node as a child process of the run.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from amphi_cli.common import CliError
from amphi_cli.outputs import output_dir
from amphi_ros.modes import MODES


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("record", help="record topics into a rosbag2 bag (MCAP) until Ctrl-C",
                              description="Record a run (or any topics) into a crash-bounded rosbag2 MCAP bag.")
    p.add_argument("bag", help="bag directory to create")
    p.add_argument("topics", nargs="*", metavar="TOPIC", help="only these topics (default: all)")
    p.add_argument("--scenario", metavar="FILE", help="the run's scenario: its topics, types and QoS (and the "
                                                      "scenario in the bag, for amphi report)")
    p.add_argument("--mode", choices=MODES, default="lockstep", help="the run's mode (stereo QoS); default lockstep")
    p.add_argument("--use-sim-time", action="store_true", help="timestamps from /clock (simulated runs)")
    p.add_argument("--split-seconds", type=float, default=1.0, metavar="S",
                   help="close a storage file every S seconds: what a crash can lose (default 1)")
    p.add_argument("--discovery-timeout", type=float, default=10.0, metavar="S",
                   help="without --scenario: how long to wait for the topics' publishers (default 10)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from amphi_ros import recorder_node  # rclpy only for this command
    from amphi_ros.bag import bag_info, format_bag_info  # imported here: `amphi record --help` loads no yaml

    bag = Path(args.bag)
    if bag.exists():
        raise CliError(f"{bag} already exists (choose a new bag directory)")
    output_dir(args.bag, "BAG", new=True)
    if args.scenario and not Path(args.scenario).is_file():
        raise CliError(f"--scenario {args.scenario}: no such file")
    if not args.split_seconds > 0:
        raise CliError("--split-seconds must be > 0")
    ros_args = ["--ros-args", "-p", f"use_sim_time:={'true' if args.use_sim_time else 'false'}",
                "-p", f"discovery_timeout_s:={float(args.discovery_timeout)}"]
    ros_args += [a for a in args.ros_args if a != "--ros-args"] if args.ros_args else []

    def make(should_stop: Callable[[], bool]) -> recorder_node.RecorderNode:
        if not args.scenario:
            print("amphi: discovering topics ...", file=sys.stderr)
        return recorder_node.RecorderNode(bag, args.scenario or "", args.topics, args.mode, args.split_seconds,
                                          should_stop=should_stop)

    def started(node: recorder_node.RecorderNode) -> None:
        print(f"amphi: recording {len(node.topics)} topics into {bag} (Ctrl-C to stop)", file=sys.stderr)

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
