"""``amphi start`` and ``amphi stop``: start, stop and resume a fleet without the simulator (docs/ros_protocol.md
"Start and stop").

``amphi start SCENARIO [--in 2s]`` publishes the latched ``/formation/start`` (t0 = system time + delay, the
scenario's name) and a latched resume on ``/formation/stop``, waits until every controlled robot node (and a
simulator seen on ``/diagnostics``) reports ``running``, then holds both latched messages for nodes that (re)join
later until Ctrl-C (``--exit``: leave once they run). While it holds, it mirrors the newest ``/formation/stop`` on
its own latched publisher, so a robot restarted after an ``amphi stop`` still holds.

``amphi stop`` publishes the latched stop: every thruster layer zeroes its jets at once and every robot node holds
(zero commands) until ``amphi start`` resumes. It stays until every robot node and thruster layer subscribing to
the stop has confirmed it (at most ``--timeout``) and reports the nodes that confirmed.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from amphi_cli.common import CliError, load
from amphi_cli.ros_network import DOMAIN_MAX
from amphi_cli.run import add_discovery_range

_DELAY = re.compile(r"^\s*([0-9]*\.?[0-9]+)\s*(ms|s|min)?\s*$")


def parse_delay(text: str) -> float:
    """``2s``, ``500ms``, ``1.5``, ``1min`` -> seconds (CliError otherwise)."""
    m = _DELAY.match(text)
    if m is None:
        raise CliError(f"--in {text!r}: expected a delay like 2s, 500ms or 1.5")
    value = float(m.group(1)) * {"ms": 1e-3, "s": 1.0, "min": 60.0, None: 1.0}[m.group(2)]
    if value > 3600.0:
        raise CliError(f"--in {text!r}: at most an hour")
    return value


def check_seconds(args: argparse.Namespace, *options: str) -> None:
    """CliError for a negative or NaN duration option (``--timeout``, ``--wait``): before anything is published."""
    for option in options:
        value = getattr(args, option.removeprefix("--"))
        if not value >= 0:  # NaN too; inf is allowed: wait for ever
            raise CliError(f"{option}: must be >= 0 s, got {value:g}")


def _network(p: argparse.ArgumentParser) -> None:
    p.add_argument("--domain-id", type=int, metavar="N", help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else 0)")
    add_discovery_range(p)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    s = subparsers.add_parser(
        "start", help="start (or resume) the robots of SCENARIO without the simulator: the latched /formation/start",
        description="Publish /formation/start (t0 = system time + --in) for SCENARIO and a resume on /formation/stop; "
                    "wait until every controlled robot node reports running (exit 1 after --timeout, naming the "
                    "others), then keep the latched messages up until Ctrl-C (--exit: leave at once).")
    s.add_argument("scenario", help="scenario YAML file (the robots' own)")
    s.add_argument("--in", dest="delay", default="0s", metavar="DELAY",
                   help="t0 this far ahead, e.g. 2s (default 0: now; a robot that takes the start later misses the "
                        "samples already due, so give a fleet a lead)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario key")
    s.add_argument("--timeout", type=float, default=30.0, metavar="S",
                   help="give up if not every robot runs within S s after t0 (default 30)")
    s.add_argument("--exit", action="store_true",
                   help="leave once every robot runs instead of holding the start (a node that has not matched the "
                        "latched start by then, e.g. a sim discovered late, never gets it)")
    _network(s)
    s.set_defaults(func=run_start)
    t = subparsers.add_parser(
        "stop", help="e-stop: every thruster zero, every robot node holds (latched /formation/stop)",
        description="Publish the latched /formation/stop: thruster layers zero every jet at once, robot nodes hold "
                    "(zero cmd_vel) until `amphi start` resumes. Stays until every robot node and thruster layer "
                    "subscribing to it confirms (at most --timeout s), then lists the nodes that confirmed.")
    t.add_argument("--wait", type=float, default=1.0, metavar="S",
                   help="how long to collect confirmations once the stop is delivered (default 1)")
    t.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="exit 1 if no node has received the stop within S s; then wait at most S s more for the "
                        "robot nodes and thruster layers to confirm (default 10)")
    _network(t)
    t.set_defaults(func=run_stop)


class _Ros:
    """A node of its own in the given domain, with the latched start/stop publishers and the /diagnostics view."""

    def __init__(self, domain_id: int | None, discovery_range: str) -> None:
        # imported here, as rclpy: --help loads neither
        from amphi_cli.orchestrator.dds import fastdds_profile, udp_user_data_address

        if domain_id is not None and not 0 <= domain_id <= DOMAIN_MAX:
            raise CliError(f"--domain-id: expected 0..{DOMAIN_MAX}, got {domain_id}")
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range
        self._profile_dir: Path | None = None  # removed by close
        if not os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"):  # the fleet's fast discovery profile
            self._profile_dir = Path(tempfile.mkdtemp(prefix="amphi-"))
            profile = self._profile_dir / "fastdds_profile.xml"
            # user data over UDP only: every node's /diagnostics comes to this tool, and a tool stopped (Ctrl-Z)
            # inside its shared-memory port's mutex would block their publishes (docs/reliability.md)
            profile.write_text(fastdds_profile(udp_user_data=udp_user_data_address(discovery_range, os.environ)))
            os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Header

        from amphi_msgs_py import qos, topics

        self.rclpy = rclpy
        self.context = rclpy.context.Context()
        kwargs: dict[str, Any] = {} if domain_id is None else {"domain_id": domain_id}
        rclpy.init(args=[], context=self.context, **kwargs)
        self.domain_id = self.context.get_domain_id()
        self.node = rclpy.create_node(f"amphi_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.status: dict[str, dict[str, str]] = {}
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, qos.diagnostics_qos())
        self.start_pub = self.node.create_publisher(Header, topics.START, qos.latched_qos())
        self.stop_pub = self.node.create_publisher(Header, topics.STOP, qos.latched_qos())

    def _on_diag(self, msg: Any) -> None:
        for st in msg.status:
            self.status[st.name] = {kv.key: kv.value for kv in st.values}

    def stop_subscribers(self) -> list[tuple[str, str]]:
        """(namespace, name) of every node with a subscription to /formation/stop, from the graph."""
        from amphi_msgs_py import topics  # imported here: `amphi stop --help` loads no rclpy

        return [(i.node_namespace, i.node_name) for i in self.node.get_subscriptions_info_by_topic(topics.STOP)]

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(0.05, left))

    def close(self) -> None:
        from amphi_ros.node_fini import destroy_node

        self.executor.shutdown(timeout_sec=0.0)
        destroy_node(self.node)
        self.rclpy.try_shutdown(context=self.context)
        if self._profile_dir is not None:  # every `amphi start`/`stop` left one behind until 2026-12-18
            shutil.rmtree(self._profile_dir, ignore_errors=True)


def run_start(args: argparse.Namespace) -> int:
    from rclpy.duration import Duration

    from amphi_msgs_py import topics
    from amphi_msgs_py.convert import start_msg, stop_from_msg, stop_msg

    check_seconds(args, "--timeout")
    sc = load(args.scenario, args.set)
    delay = parse_delay(args.delay)
    ros = _Ros(args.domain_id, args.discovery_range)
    robots = {topics.robot_node(sc.ids[i]): sc.ids[i] for i in sc.controlled}
    newest_stop = [time.time_ns(), False]

    def mirror(msg: Any) -> None:  # the newest e-stop state stays latched here while this process holds
        try:
            stamp, stopped = stop_from_msg(msg)
        except ValueError:
            return
        if stamp > newest_stop[0]:
            newest_stop[:] = [stamp, stopped]
            ros.stop_pub.publish(stop_msg(stamp, stopped))

    from std_msgs.msg import Header

    from amphi_msgs_py import qos

    try:
        t0_ns = time.time_ns() + round(delay * 1e9)
        ros.stop_pub.publish(stop_msg(int(newest_stop[0]), False))
        ros.start_pub.publish(start_msg(t0_ns, sc.name))
        ros.node.create_subscription(Header, topics.STOP, mirror, qos.latched_qos())
        print(f"amphi start: {sc.name}, t0 = {t0_ns / 1e9:.3f} (system time, in {delay:g} s), ROS_DOMAIN_ID "
              f"{ros.domain_id}; waiting for robots {', '.join(map(str, robots.values()))}", file=sys.stderr)
        deadline = t0_ns / 1e9 + args.timeout
        running: set[str] = set()
        # a sim (plant only) seen on /diagnostics is waited for too: one that took our start only after we left
        # would hold it as a message of a publisher it cannot name any more (amphi_ros.guard)
        sim = topics.sim_node()
        while (missing := [n for n in (*robots, *([sim] if sim in ros.status else [])) if n not in running]) \
                and time.time() < deadline:
            ros.spin(0.1)
            running |= {n for n in missing if ros.status.get(n, {}).get("state") in ("running", "done")}
        if missing:
            print(f"amphi start: not running after {args.timeout:g} s: "
                  + ", ".join(f"robot {robots[n]}" if n in robots else f"the sim {n}" for n in missing)
                  + " (same --domain-id and scenario?)", file=sys.stderr)
            return 1
        print(f"amphi start: every robot runs ({len(robots)})" + (", and the sim" if sim in running else ""),
              file=sys.stderr)
        if args.exit:
            ros.start_pub.wait_for_all_acked(Duration(seconds=2))
            return 0
        print("amphi start: holding the latched start for robots that rejoin; Ctrl-C to leave", file=sys.stderr)
        signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
        while True:
            ros.spin(0.5)
    except KeyboardInterrupt:
        return 0
    finally:
        ros.close()


def pending_stop(subscribers: Iterable[tuple[str, str]], status: Mapping[str, Mapping[str, str]]) -> list[str]:
    """The nodes that hold on a stop and have not confirmed it (``stopped: True`` in their newest status): every
    robot node and thruster layer among ``subscribers`` ((namespace, name) of /formation/stop's subscriptions),
    whether or not its status has been seen yet, and any node whose status says ``stopped: False``."""
    from amphi_msgs_py import topics  # imported here: `amphi stop --help` loads no rclpy

    names = {f"{ns.rstrip('/')}/{name}" for ns, name in subscribers if name in topics.STOP_HOLDERS}
    names.update(n for n, v in status.items() if v.get("stopped") == "False")
    return sorted(n for n in names if status.get(n, {}).get("stopped") != "True")


def run_stop(args: argparse.Namespace) -> int:
    from rclpy.duration import Duration

    from amphi_msgs_py.convert import stop_msg

    check_seconds(args, "--timeout", "--wait")
    ros = _Ros(args.domain_id, args.discovery_range)
    try:
        stamp = time.time_ns()
        ros.stop_pub.publish(stop_msg(stamp, True))
        # what the stop does is said once a node has it (below), not before
        print(f"amphi stop: /formation/stop published (ROS_DOMAIN_ID {ros.domain_id}); waiting for the nodes to take "
              "it", file=sys.stderr)
        deadline = time.monotonic() + args.timeout  # discovery first: the latched stop reaches every match
        while not (ros.stop_pub.get_subscription_count() and ros.stop_pub.wait_for_all_acked(Duration())):
            if time.monotonic() > deadline:
                print(f"amphi stop: no node received the stop within {args.timeout:g} s (same --domain-id and "
                      "--discovery-range as the robots?)", file=sys.stderr)
                return 1
            ros.spin(0.05)
        ros.spin(args.wait)  # confirmations on /diagnostics
        # stay (with the latched stop) until every node that holds on a stop confirms it: a node admits the stop
        # only once the graph names this process's node (amphi_ros.guard), and a stop held for that is lost if
        # this participant leaves first (seen under load: a thruster layer that never disarmed, because its first
        # status, 1 Hz once running, came after --wait)
        deadline = time.monotonic() + args.timeout
        while (pending := pending_stop(ros.stop_subscribers(), ros.status)) and time.monotonic() < deadline:
            ros.spin(0.1)
        ros.stop_pub.wait_for_all_acked(Duration(seconds=1))
        confirmed = sorted(n for n, v in ros.status.items() if v.get("stopped") == "True")
        print(f"amphi stop: received by {ros.stop_pub.get_subscription_count()} subscriptions: every thruster zero, "
              f"every robot holds until `amphi start`; holding: "
              f"{', '.join(confirmed) if confirmed else 'no node confirmed yet'}", file=sys.stderr)
        if pending:
            print(f"amphi stop: warning: not confirmed within --timeout {args.timeout:g} s: {', '.join(pending)} "
                  "(the stop stays latched for them only while a publisher of it runs)", file=sys.stderr)
        return 0
    finally:
        ros.close()
