"""The floor of a robot node's cost: a node that only takes its stereo cloud and answers with a command.

    python scripts/bench/_echo.py source RATE_HZ N_ROBOTS DURATION_S     # /clock + N clouds at RATE_HZ
    python scripts/bench/_echo.py echo ID [--raw] [--sim-time] [--lockstep] [--every N]  # take its cloud, answer
    python scripts/bench/_echo.py ping N_ROBOTS ROUNDS OUT_JSON          # lockstep floor: N clouds, wait N answers

Same topics, types and QoS as a realtime run (amphi_msgs_py), the lean executor, no computation: what is left is
rclpy, Fast DDS and the wake-ups. ``--raw`` takes and publishes serialized bytes (as the robot node's per-sample
topics do), ``--sim-time`` subscribes /clock as a robot on sim time (realtime at another speed than 1x) does,
``--every N`` answers only every N-th cloud (an event-driven robot takes every cloud but sends a command only when it
changes: N = samples per command it sends). bench_robot_loop.py and bench_targets.py measure its CPU. ``ping`` is
the lockstep floor (bench_targets.py): like the sim of a lockstep run it publishes a cloud to each of N echo nodes
and waits for all N answers before the next round; it writes the round-trip times (ms) of ROUNDS rounds after a
warm-up.
"""

from __future__ import annotations

import sys
import time

from _common import add_src_to_path

add_src_to_path()

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from geometry_msgs.msg import TwistStamped  # noqa: E402
from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.executors import ExternalShutdownException  # noqa: E402
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock as ClockMsg  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from amphi_msgs_py import qos, rawcdr, topics  # noqa: E402
from amphi_msgs_py.convert import clock_msg, points_to_cloud  # noqa: E402
from amphi_ros.executor import LeanExecutor  # noqa: E402
from amphi_ros.runtime import NODE_OPTIONS, publisher, subscription  # noqa: E402


def source(rate: float, n: int, duration: float) -> None:
    node = Node("echo_source", **NODE_OPTIONS)
    clock = publisher(node, ClockMsg, topics.CLOCK, qos.clock_qos())
    clouds = [publisher(node, PointCloud2, topics.stereo_topic(i), qos.stereo_qos(False)) for i in range(1, n + 1)]
    for i in range(1, n + 1):
        subscription(node, TwistStamped, topics.cmd_vel_topic(i), lambda _m: None, qos.cmd_qos(),
                     decode=lambda raw: raw)
    ids, xyz = np.array([2, 3, 4]), np.array([[0.5, 0.0, 0.0], [0.2, -0.4, 0.0], [6.0, 6.0, 0.0]])
    k = [0]
    dt_ns = round(1e9 / rate)

    def tick() -> None:
        if not node.context.ok():  # SIGINT shut the context down within this spin: nothing may be published
            return
        k[0] += 1
        ns = k[0] * dt_ns
        if clock.get_subscription_count():
            clock.publish(clock_msg(ns))
        for i, pub in enumerate(clouds, start=1):
            pub.publish(points_to_cloud(ns, topics.base_frame(i), ids, xyz))

    ex = LeanExecutor()
    ex.add_node(node)
    while not all(p.get_subscription_count() for p in clouds):
        ex.spin_once(0.1)
    node.create_timer(1.0 / rate, tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
    end = time.monotonic() + duration
    while time.monotonic() < end:
        ex.spin_once(0.1)
    ex.shutdown()
    node.destroy_node()


def ping(n: int, rounds: int, out_path: str) -> None:
    import json

    node = Node("echo_ping", **NODE_OPTIONS)
    clouds = [publisher(node, PointCloud2, topics.stereo_topic(i), qos.stereo_qos(True)) for i in range(1, n + 1)]
    got = [0]

    def on_cmd(_raw: object) -> None:
        got[0] += 1

    for i in range(1, n + 1):
        subscription(node, TwistStamped, topics.cmd_vel_topic(i), on_cmd, qos.cmd_qos(), decode=lambda raw: raw)
    ids, xyz = np.array([2, 3, 4]), np.array([[0.5, 0.0, 0.0], [0.2, -0.4, 0.0], [6.0, 6.0, 0.0]])
    ex = LeanExecutor()
    ex.add_node(node)
    deadline = time.monotonic() + 60.0
    while not all(p.get_subscription_count() for p in clouds):
        assert time.monotonic() < deadline, "echo nodes not matched in 60 s"
        ex.spin_once(0.1)
    rtts: list[float] = []
    warmup = max(50, rounds // 10)
    for k in range(warmup + rounds):
        got[0] = 0
        t = time.perf_counter()
        for i, pub in enumerate(clouds, start=1):
            pub.publish(points_to_cloud(k * 10_000_000, topics.base_frame(i), ids, xyz))
        while got[0] < n:
            ex.spin_once(1.0)
        if k >= warmup:
            rtts.append((time.perf_counter() - t) * 1e3)
    ex.shutdown()
    node.destroy_node()
    with open(out_path, "w") as f:
        json.dump(rtts, f)


def echo(rid: int, raw: bool, sim_time: bool, lockstep: bool = False, every: int = 1) -> None:
    node = Node(topics.ROBOT_NODE_NAME, namespace=topics.robot_namespace(rid), parameter_overrides=[
        Parameter("use_sim_time", value=sim_time)], **NODE_OPTIONS)
    pub = publisher(node, TwistStamped, topics.cmd_vel_topic(rid), qos.cmd_qos())
    frame = topics.base_frame(rid)
    out = TwistStamped()
    out.header.frame_id = frame
    taken = [0]

    def on_cloud(msg: object) -> None:
        taken[0] += 1
        if taken[0] % every:
            return
        stamp = msg.header.stamp  # type: ignore[attr-defined]
        if raw:
            pub.publish(rawcdr.encode_twist_stamped(stamp, frame, (0.0, 0.0, 0.0)))
        else:
            out.header.stamp = stamp
            pub.publish(out)

    subscription(node, PointCloud2, topics.stereo_topic(rid), on_cloud, qos.stereo_qos(lockstep),
                 decode=rawcdr.decode_cloud if raw else None)
    ex = LeanExecutor()
    ex.add_node(node)
    try:
        while True:
            ex.spin_once(1.0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        ex.shutdown()
        node.destroy_node()


def main(argv: list[str]) -> int:
    rclpy.init(args=argv)
    try:
        if argv[1] == "source":
            source(float(argv[2]), int(argv[3]), float(argv[4]))
        elif argv[1] == "ping":
            ping(int(argv[2]), int(argv[3]), argv[4])
        else:
            every = int(argv[argv.index("--every") + 1]) if "--every" in argv else 1
            echo(int(argv[2]), "--raw" in argv, "--sim-time" in argv, "--lockstep" in argv, max(1, every))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok():  # a publish racing the SIGINT that stops the process is not an error
            raise
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
