"""``amphi thrusters`` against a fake motor controller on a pseudo-terminal pair: every frame decoded and checked
while cmd_vel drives it, the watchdog zeroes it, ``amphi stop`` zeroes and disarms it, a resume re-arms it."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Header

from amphi_cli.common import stop_processes
from amphi_cli.orchestrator.dds import pick_domain_id
from amphi_cli.orchestrator.shm import dds_receive_threads, shm_listening_ports
from amphi_msgs_py import qos, topics
from amphi_msgs_py.convert import ns_to_stamp, stop_msg
from amphi_thrusters import protocol
from amphi_thrusters.fake import FakeMotorController
from conftest import CONFIG, REPO

DRAG = str(CONFIG / "drag_triangle.yaml")


def live(frame: protocol.Frame) -> bool:
    return frame.kind == protocol.THRUST and any(frame.thrust)


def zero(frame: protocol.Frame) -> bool:
    return frame.kind == protocol.THRUST and not any(frame.thrust)


def test_thruster_node_on_a_pty(tmp_path: Path) -> None:
    domain = pick_domain_id()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain),
               PYTHONPATH=str(REPO / "src"))
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)  # amphi thrusters' own profile
    amphi = [sys.executable, "-m", "amphi_cli.main"]
    context = rclpy.context.Context()
    rclpy.init(args=[], context=context, domain_id=domain)
    # the thruster layer takes cmd_vel only from robot 1's node and the stop from `amphi stop`'s (amphi_*)
    node = rclpy.create_node("amphi_test_thrusters", context=context)
    robot = rclpy.create_node(topics.ROBOT_NODE_NAME, namespace=topics.robot_namespace(1), context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    cmd_pub = robot.create_publisher(TwistStamped, topics.cmd_vel_topic(1), qos.cmd_qos())
    stop_pub = node.create_publisher(Header, topics.STOP, qos.latched_qos())
    layer_status: dict[str, str] = {}  # the thruster layer's newest /diagnostics values (for failure messages)
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, lambda m: layer_status.update(
        {kv.key: kv.value for st in m.status if st.name == topics.thruster_node(1) for kv in st.values}),
        qos.diagnostics_qos())
    procs: list[subprocess.Popen[bytes]] = []

    def drive(seconds: float, until: Callable[[], Any] | None = None) -> Any:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = TwistStamped()
            msg.header.stamp = ns_to_stamp(time.time_ns())
            msg.header.frame_id = topics.base_frame(1)
            msg.twist.linear.x, msg.twist.linear.y = 0.4, 0.2
            cmd_pub.publish(msg)
            executor.spin_once(timeout_sec=0.02)
            if until is not None and (got := until()):
                return got
        return None

    try:
        with FakeMotorController(4, 3.0) as fake:
            log = (tmp_path / "thrusters.log").open("wb")
            procs.append(subprocess.Popen([*amphi, "thrusters", "--scenario", DRAG, "--id", "1", "--port", fake.port,
                                           "--arm", "--watchdog", "0.1"], env=env, stdout=log,
                                          stderr=subprocess.STDOUT))
            deadline = time.monotonic() + 60
            while cmd_pub.get_subscription_count() < 1 or stop_pub.get_subscription_count() < 1:
                assert time.monotonic() < deadline and procs[0].poll() is None, (tmp_path / "thrusters.log").read_text()
                executor.spin_once(timeout_sec=0.05)
            assert drive(10.0, lambda: any(live(r.frame) for r in fake.snapshot())), "no thrust"
            assert fake.armed and any(fake.output)
            # its own profile leaves it no shared-memory listening port: a robot node frozen inside such a port's
            # mutex held up every stop sent from this host (docs/reliability.md, `bench_thrusters.py frozen`)
            threads = dds_receive_threads(procs[0].pid)
            assert any(t.startswith("dds.udp.") for t in threads) and not shm_listening_ports(procs[0].pid), threads
            # the watchdog: commands stop, the jets go to zero (flag set) although nothing else happened
            w = fake.wait_for(zero, 2.0)
            assert w is not None and w.frame.flags & protocol.FLAG_WATCHDOG
            assert drive(5.0, lambda: fake.wait_for(live, 0.05)) is not None
            # a node that is not robot 1's: its commands neither drive the jets nor feed the watchdog
            assert fake.wait_for(zero, 2.0) is not None
            m_ctx = rclpy.context.Context()
            rclpy.init(args=[], context=m_ctx, domain_id=domain)
            mallory = rclpy.create_node("mallory", context=m_ctx)
            try:
                m_pub = mallory.create_publisher(TwistStamped, topics.cmd_vel_topic(1), qos.cmd_qos())
                while m_pub.get_subscription_count() < 1:
                    assert time.monotonic() < deadline + 60
                    executor.spin_once(timeout_sec=0.05)
                n_foreign = len(fake.snapshot())
                end = time.monotonic() + 1.0
                while time.monotonic() < end:
                    msg = TwistStamped()
                    msg.header.stamp = ns_to_stamp(time.time_ns())
                    msg.header.frame_id = topics.base_frame(1)
                    msg.twist.linear.x = 0.4
                    m_pub.publish(msg)
                    executor.spin_once(timeout_sec=0.02)
                assert not any(live(r.frame) for r in fake.snapshot()[n_foreign:])
            finally:
                mallory.destroy_node()
                rclpy.try_shutdown(context=m_ctx)
            assert drive(5.0, lambda: fake.wait_for(live, 0.05)) is not None
            # amphi stop: zero and DISARM at once, and no thrust while commands keep coming
            n_before = len(fake.snapshot())
            out = subprocess.run([*amphi, "stop", "--domain-id", str(domain), "--wait", "0.5"], env=env,
                                 capture_output=True, text=True, timeout=60)
            assert out.returncode == 0, out.stderr
            # `amphi stop`'s node is admitted once the graph names it (first come, amphi_ros.guard): a loaded machine
            # can take a second; its stop is kept until then, and from the DISARM on nothing drives the jets
            drive(5.0, lambda: any(r.frame.kind == protocol.DISARM for r in fake.snapshot()[n_before:]))
            drive(0.5)
            after = fake.snapshot()[n_before:]
            disarms = [k for k, r in enumerate(after) if r.frame.kind == protocol.DISARM]
            assert disarms, f"no DISARM after amphi stop; it said:\n{out.stderr}\nthe layer's status: " \
                f"{layer_status}\nits log:\n" + (tmp_path / "thrusters.log").read_text()
            first_disarm = disarms[0]
            assert not any(live(r.frame) for r in after[first_disarm:]) and not fake.armed
            assert any(zero(r.frame) and r.frame.flags & protocol.FLAG_ESTOP for r in after)
            # a resume (what `amphi start` publishes): ARM again, thrust follows the commands
            stop_pub.publish(stop_msg(time.time_ns(), False))
            assert drive(5.0, lambda: fake.wait_for(live, 0.05)) is not None and fake.armed
            stop_processes(procs)
            time.sleep(0.2)
            frames = fake.snapshot()
            assert frames[0].frame.kind == protocol.ARM and frames[-1].frame.kind == protocol.DISARM
            assert fake.decoder.crc_errors == 0 and fake.decoder.format_errors == 0
            assert fake.counters.seq_errors == 0 and fake.counters.violations == []
            assert procs[0].returncode == 0
    finally:
        stop_processes(procs)
        executor.shutdown(timeout_sec=0.0)
        node.destroy_node()
        robot.destroy_node()
        rclpy.try_shutdown(context=context)


def test_bad_port_and_a_type_without_thrusters_are_one_line_errors() -> None:
    amphi = [sys.executable, "-m", "amphi_cli.main", "thrusters"]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=str(REPO / "src"))
    out = subprocess.run([*amphi, "--scenario", str(CONFIG / "paper_fig8.yaml"), "--id", "1", "--port", "/dev/null"],
                         env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "declares no thrusters" in out.stderr and "Traceback" not in out.stderr
    out = subprocess.run([*amphi, "--scenario", DRAG, "--id", "1", "--port", "/nonexistent/tty"], env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "port" in out.stderr and "Traceback" not in out.stderr, out.stderr


@pytest.mark.parametrize(("option", "value", "line"), [
    ("--watchdog", "0.01",
     "amphi: error: --watchdog: must be at least two control periods (2 × period 0.02 s = 0.04 s), got 0.01"),
    ("--watchdog", "nan", "amphi: error: --watchdog: must be at least two control periods"),
    ("--period", "0", "amphi: error: --period: must be in [0.001, 1] s, got 0"),
    ("--baud", "-5", "amphi: error: --baud: expected a rate in 1..4000000"),
    ("--baud", "0", "amphi: error: --baud: expected a rate in 1..4000000"),
])
def test_a_bad_option_is_one_line_naming_it_and_opens_nothing(option: str, value: str, line: str) -> None:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=str(REPO / "src"))
    with FakeMotorController(4, 3.0) as fake:
        out = subprocess.run([sys.executable, "-m", "amphi_cli.main", "thrusters", "--scenario", DRAG, "--id", "1",
                              "--port", fake.port, option, value], env=env, capture_output=True, text=True,
                             timeout=60)
        time.sleep(0.1)  # a frame written before the exit would have arrived by now
        assert out.returncode == 2 and out.stderr.startswith(line) and out.stderr.count("\n") == 1, out.stderr
        assert fake.snapshot() == []


def test_a_port_that_is_no_serial_device_is_one_line_without_the_banner() -> None:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=str(REPO / "src"))
    out = subprocess.run([sys.executable, "-m", "amphi_cli.main", "thrusters", "--scenario", DRAG, "--id", "1",
                          "--port", "/dev/null"], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    assert out.stderr.startswith("amphi: error: --port /dev/null: cannot open the serial port"), out.stderr
