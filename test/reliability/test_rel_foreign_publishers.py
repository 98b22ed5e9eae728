"""Attacks from the wire: nodes that are not of the run publish on its topics, under their own name or a forged one.

Admission is per message, by the writer's DDS participant (amphi_ros.identity, amphi_ros.guard): a message counts only
if its participant is pinned to a node the topic expects (amphi run pins its children's participants, checked against
their process ids, in the run's roster file; nodes started by hand pin the first one they see). So an intruder's
messages are rejected one by one while the fleet's own, on the same topic, keep flowing; a forged node name
(``/robot1/robot``) is an intruder like any other. Every intruder is in the diagnostics and the summary, and the run
exits with status 5. Without per-message GIDs the guard falls back to the topic: it is tested in
test/amphi_ros/test_guard.py, as the rule itself.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped, Vector3Stamped
from rclpy.context import Context
from rel_harness import AmphiRun, edge_errors, free_domain, observer, scenario_file, wait_for
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray, Header

from amphi_formation.scenario import load_scenario
from amphi_msgs_py import qos, rawcdr, topics
from amphi_msgs_py.convert import (
    diagnostic_array,
    diagnostic_status,
    links_msg,
    start_msg,
    twist_stamped,
    vector3_stamped,
)
from amphi_ros import identity
from amphi_ros.executor import LeanExecutor
from amphi_ros.robot_node import RobotNode

REMOTE = {"edges[1].sensed_by": 1}  # robot 3 steers by robot 1's events on /robot3/edges/robot2/event
EDGE = 1  # index of edge 3<-2
EXIT_INTRUDER = 5
FLOOD_S = 3.0  # wall s of the /diagnostics flood

pytestmark = pytest.mark.skipif(not identity.available(), reason="no per-message GIDs from rcl here (the per-topic "
                                "fallback is tested in test/amphi_ros/test_guard.py)")


@pytest.fixture
def contexts() -> Iterator[list[Context]]:
    """Four ROS contexts on one fresh domain: four DDS participants, as four processes would be."""
    import os

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    domain = free_domain()
    ctxs = []
    try:
        for _ in range(4):
            ctx = Context()
            rclpy.init(context=ctx, domain_id=domain)
            ctxs.append(ctx)
        yield ctxs
    finally:
        for ctx in ctxs:
            rclpy.try_shutdown(context=ctx)


def test_the_real_sensor_is_heard_while_a_foreign_node_and_a_forger_are_rejected(contexts: list[Context],
                                                                                 tmp_path: Path) -> None:
    sc = load_scenario(scenario_file(tmp_path, "paper_fig8.yaml", REMOTE))
    ctx_robot, ctx_real, ctx_mallory, ctx_forger = contexts
    node = RobotNode(sc, 3, "lockstep", context=ctx_robot)
    executor = LeanExecutor(context=ctx_robot)
    executor.add_node(node)
    real = rclpy.create_node(topics.ROBOT_NODE_NAME, namespace=topics.robot_namespace(1), context=ctx_real)
    mallory = rclpy.create_node("mallory", context=ctx_mallory)
    forger = rclpy.create_node(topics.ROBOT_NODE_NAME, namespace=topics.robot_namespace(1), context=ctx_forger)
    topic = topics.event_topic(3, 2)
    guard = node._event_guard[EDGE]
    assert guard.per_message

    def spin_until(cond, what: str) -> None:  # type: ignore[no-untyped-def]
        wait_for(cond, 30, what, poll=lambda: executor.spin_once(0.02))

    def event(k: int, value: float, pub) -> None:  # type: ignore[no-untyped-def]
        pub.publish(vector3_stamped(round(k * sc.dt * 1e9), "robot1", np.array([value, 0.0, 0.0])))

    try:
        node._on_start(start_msg(0, sc.name))
        pub_real = real.create_publisher(Vector3Stamped, topic, qos.event_qos())
        spin_until(lambda: pub_real.get_subscription_count() >= 1, "robot 3 to match the real sensor")
        event(0, 1.0, pub_real)
        spin_until(lambda: node.loop._event_k[EDGE] == 0, "the real event")
        pub_m = mallory.create_publisher(Vector3Stamped, topic, qos.event_qos())
        pub_f = forger.create_publisher(Vector3Stamped, topic, qos.event_qos())
        spin_until(lambda: pub_m.get_subscription_count() >= 1 and pub_f.get_subscription_count() >= 1,
                   "the intruders' matches")
        for k in (1, 2, 3):
            event(k, 9.0, pub_m)
            event(k, 9.0, pub_f)
        spin_until(lambda: node.loop.rejects["foreign_publisher"] >= 6, "six rejected intruder events")
        event(4, 2.0, pub_real)  # the real sensor, while both intruders are on the topic
        spin_until(lambda: node.loop._event_k[EDGE] == 4, "the real sensor's next event")
        assert [(k, float(v[0])) for k, e, v in node.loop.deferred if e == EDGE] == [(0, 1.0), (4, 2.0)]
        intruders = node.status_values()["intruders"]
        assert intruders == f"{topic}<-/mallory {topic}<-/robot1/robot(forged)", intruders
        assert guard.refresh() is True  # the topic stays usable: nothing of the intruders gets through
    finally:
        executor.shutdown()
        for n in (node, real, mallory, forger):
            n.destroy_node()


@pytest.mark.timeout(150)
def test_intruders_on_every_guarded_topic_change_nothing_and_fail_the_run(tmp_path: Path,
                                                                         record_property: pytest.RecordProperty
                                                                         ) -> None:
    """Realtime run (paper_fig8, robot 1 senses edge 3<-2 for robot 3, 2x). After the formation settled, for 3 s of wall
    time: ``/mallory`` drives robot 2 (0.8 m/s sideways), feeds robot 1 made-up clouds, publishes on the event topic
    of edge 3<-2, latches the formation x100 and a start of an hour ahead (latched before the run started too),
    sends a robot status whose event count is "²"; a node that calls itself ``/robot1/robot`` drives robot 1 and
    forges edge 3<-2's events. Nothing of it reaches a controller or the integration (the edge errors stay where
    they were, every event is counted), every intruder is named in the summary, and the run exits with status 5."""
    sc_file = scenario_file(tmp_path, "paper_fig8.yaml", {**REMOTE, "duration": 30.0})
    sc = load_scenario(sc_file)
    with AmphiRun(tmp_path, sc_file, "--mode", "realtime", "--realtime-factor", "2") as run, \
            observer(run.domain_id, {topics.CLOCK: Clock}) as obs:
        # before the run starts: a start an hour ahead, latched (on main the run then failed at readiness)
        mallory = rclpy.create_node("mallory", context=obs.node.context)
        start = mallory.create_publisher(Header, topics.START, qos.latched_qos())
        start.publish(start_msg(time.time_ns() + 3600 * 10**9, sc.name))
        run.wait_ready()
        clock = obs.msgs[topics.CLOCK]
        wait_for(lambda: bool(clock) and clock[-1].clock.sec >= 16, 60, "sim time 16 s", run.failure, obs.spin)
        forger_ctx = Context()
        rclpy.init(context=forger_ctx, domain_id=run.domain_id)
        forger = rclpy.create_node(topics.ROBOT_NODE_NAME, namespace=topics.robot_namespace(1), context=forger_ctx)
        try:
            cmd2 = mallory.create_publisher(TwistStamped, topics.cmd_vel_topic(2), qos.cmd_qos())
            cloud1 = mallory.create_publisher(PointCloud2, topics.stereo_topic(1), qos.stereo_qos(False))
            ev = mallory.create_publisher(Vector3Stamped, topics.event_topic(3, 2), qos.event_qos())
            links = mallory.create_publisher(Float64MultiArray, topics.LINKS, qos.latched_qos())
            diag = mallory.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.diagnostics_qos())
            f_cmd = forger.create_publisher(TwistStamped, topics.cmd_vel_topic(1), qos.cmd_qos())
            f_ev = forger.create_publisher(Vector3Stamped, topics.event_topic(3, 2), qos.event_qos())
            wait_for(lambda: min(p.get_subscription_count() for p in (cmd2, cloud1, ev, f_cmd, f_ev)) >= 1, 30,
                     "the intruders' matches", run.failure, obs.spin)
            c = clock[-1].clock
            t_in = c.sec + c.nanosec * 1e-9
            shape = sc.link_states().copy()
            shape[:, 1] *= 100.0
            links.publish(links_msg(shape))
            start.publish(start_msg(time.time_ns() + 3600 * 10**9, sc.name))
            status = diagnostic_status(topics.robot_node(1), topics.robot_name(1), 0,
                                       {"state": "done", "events_sent": "²", "first_sample": "²"})
            sent = 0
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                c = clock[-1].clock
                now_ns = c.sec * 1_000_000_000 + c.nanosec
                cmd2.publish(twist_stamped(now_ns, topics.base_frame(2), np.array([0.0, 0.8, 0.0])))
                f_cmd.publish(twist_stamped(now_ns, topics.base_frame(1), np.array([0.0, 0.8, 0.0])))
                cloud1.publish(rawcdr.encode_cloud(now_ns, topics.base_frame(1), np.array([2, 4], dtype=np.int64),
                                                   np.array([[3.0, 3.0, 0.0], [5.0, 5.0, 0.0]])))
                ev.publish(vector3_stamped(now_ns, "robot1", np.array([3.0, -3.0, 0.0])))
                f_ev.publish(vector3_stamped(now_ns, "robot1", np.array([3.0, -3.0, 0.0])))
                diag.publish(diagnostic_array(now_ns, [status]))
                sent += 1
                t_next = time.monotonic() + 0.025
                while time.monotonic() < t_next:
                    obs.spin(0.005)
            c = clock[-1].clock
            t_out = c.sec + c.nanosec * 1e-9
        finally:
            mallory.destroy_node()
            forger.destroy_node()
            rclpy.try_shutdown(context=forger_ctx)
        rc = run.wait_exit(90)
        assert rc == EXIT_INTRUDER, run.failure(f"exit {rc}")
    s = run.summary()
    intruders = set(s["extra"]["intruders"])
    want = {"/robot2/cmd_vel<-/mallory", "/robot1/cmd_vel<-/robot1/robot(forged)",
            "/robot1/stereo/points<-/mallory", "/robot3/edges/robot2/event<-/mallory",
            "/robot3/edges/robot2/event<-/robot1/robot(forged)", "/formation/links<-/mallory",
            "/formation/start<-/mallory"}
    assert want <= intruders, intruders
    assert f"exit status {EXIT_INTRUDER}" in run.err
    assert s["extra"]["events_complete"] is True  # the robots' real counts, not "²"
    assert s["extra"]["rejected_inputs"]["foreign_publisher"] >= 2 * sent  # cmd_vel of both, events of both
    r1 = json.loads((run.run_dir / "robot1.status.json").read_text())
    # the made-up clouds: best effort, keep last 5 in realtime, so a loaded robot process drops some unread (28 sent,
    # 15 taken under load 15); that none was used is what the edge errors below show
    assert r1["rejected.foreign_publisher"] >= min(3, sent), r1
    err = edge_errors(sc_file, np.load(run.run_dir / "positions.npy"))
    dt = s["dt"]
    k_in, k_out = int(t_in / dt), int(t_out / dt) + 1
    # accepted, the forged commands alone would move robots 1 and 2 by 0.8 m/s x 6 s of sim time
    assert err[k_in:k_out].max() < err[k_in] + 0.05, (err[k_in], err[k_in:k_out].max())
    assert err[-1] < 0.01
    record_property("forged_messages", 6 * sent)
    record_property("max_error_during_attack_m", round(float(err[k_in:k_out].max()), 4))


@pytest.mark.timeout(120)
def test_a_diagnostics_flood_does_not_delay_the_control_loop(tmp_path: Path,
                                                             record_property: pytest.RecordProperty) -> None:
    """Realtime run (2x: 20 s of sim time in 10 s); for 3 s of wall time this process floods /diagnostics as fast as
    it can (a few kHz here) with statuses that claim to be robot 1's, with an event count of "²". The sim takes no
    /diagnostics while it runs and decodes only its robots' own statuses; the orchestrator decodes only its
    children's: nothing of the flood is read (no ``bad_value``), the robots' real counts are (events complete), the
    claim is reported as a forger, and the run ends on its own. The flood's cost to the run on this 2-core machine
    is measured by scripts/bench/bench_attacks.py (diag_flood against its CPU-only control cpu_hog)."""
    from rclpy.serialization import serialize_message

    sc_file = scenario_file(tmp_path, "paper_fig8.yaml", {"duration": 20.0})
    with AmphiRun(tmp_path, sc_file, "--mode", "realtime", "--realtime-factor", "2") as run, \
            observer(run.domain_id) as obs:
        run.wait_ready()
        t_start = time.monotonic()
        wait_for(lambda: time.monotonic() - t_start > 2.0, 10, "2 s into the run", run.failure, obs.spin)
        flood = obs.node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.diagnostics_qos())
        status = diagnostic_status(topics.robot_node(1), topics.robot_name(1), 0,
                                   {"state": "done", "events_sent": "²", "first_sample": "²"})
        data = serialize_message(diagnostic_array(0, [status]))
        sent, end = 0, time.monotonic() + FLOOD_S
        while time.monotonic() < end:
            flood.publish(data)
            sent += 1
        obs.node.destroy_publisher(flood)
        rc = run.wait_exit(90)
    assert rc == EXIT_INTRUDER, run.failure(f"exit {rc}")
    s = run.summary()
    assert "/diagnostics<-/robot1/robot(forged)" in s["extra"]["intruders"]
    assert s["extra"]["events_complete"] is True
    assert "bad_value" not in s["extra"]["rejected_inputs"], s["extra"]["rejected_inputs"]
    err = edge_errors(sc_file, np.load(run.run_dir / "positions.npy"))
    assert err[-1] < 0.01
    record_property("flood_messages", sent)
    record_property("flood_rate_hz", round(sent / FLOOD_S))
    record_property("held_commands", sum(s["extra"]["held_commands"].values()))


def test_the_graph_read_of_the_guards_lists_what_rclpy_lists(contexts: list[Context]) -> None:
    """identity.graph_publishers reads rclpy's C call without building TopicEndpointInfo objects: the same
    publishers (participant, namespace, name) as ``Node.get_publishers_info_by_topic``, for a remapped-free resolved
    topic with publishers of three participants, two in one of them."""
    ctx_reader, ctx_a, ctx_b, _ = contexts
    reader = rclpy.create_node("reader", context=ctx_reader)
    a = rclpy.create_node(topics.ROBOT_NODE_NAME, namespace=topics.robot_namespace(1), context=ctx_a)
    b = rclpy.create_node("mallory", context=ctx_b)
    topic = topics.event_topic(3, 2)
    try:
        sub = reader.create_subscription(Vector3Stamped, topic, lambda _m: None, qos.event_qos())
        pubs = [a.create_publisher(Vector3Stamped, topic, qos.event_qos()) for _ in range(2)]
        pubs.append(b.create_publisher(Vector3Stamped, topic, qos.event_qos()))
        reader_pub = reader.create_publisher(Vector3Stamped, topic, qos.event_qos())

        def public() -> list[tuple[bytes, str, str]]:
            return sorted((identity.participant(i.endpoint_gid), i.node_namespace, i.node_name)
                          for i in reader.get_publishers_info_by_topic(topic))

        wait_for(lambda: len(public()) == 4 and all(n != "_NODE_NAME_UNKNOWN_" for _, _, n in public()), 30,
                 "the graph to name every publisher")
        got = sorted(identity.graph_publishers(reader, sub.topic_name))
        assert got == public()
        assert {(ns, name) for _, ns, name in got} == {("/robot1", topics.ROBOT_NODE_NAME), ("/", "mallory"),
                                                       ("/", "reader")}
        assert len({p for p, _, _ in got}) == 3 and reader_pub is not None
    finally:
        for n in (reader, a, b):
            n.destroy_node()
