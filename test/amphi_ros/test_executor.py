"""amphi_ros.executor.LeanExecutor: what a wake-up waits on."""

from __future__ import annotations

import rclpy
from std_msgs.msg import Header

from amphi_cli.orchestrator.dds import pick_domain_id
from amphi_ros.executor import LeanExecutor, release_signal_guards


def test_the_nodes_parameter_event_handlers_are_not_waited_on_other_event_handlers_are() -> None:
    ctx = rclpy.context.Context()
    rclpy.init(args=[], context=ctx, domain_id=pick_domain_id())
    node = rclpy.create_node("executor_test", context=ctx, start_parameter_services=False)
    executor = LeanExecutor(context=ctx)
    try:
        sub = node.create_subscription(Header, "/executor_test", lambda _m: None, 1)  # rclpy's default handlers
        executor.add_node(node)
        executor.spin_once(0.0)
        unused = {id(h) for h in node._parameter_event_publisher.event_handlers}
        assert unused  # rclpy gives that publisher its default QoS-event handlers (else nothing is tested here)
        waited = {id(w) for w in executor._waitables}
        assert not waited & unused
        assert {id(h) for h in sub.event_handlers} <= waited  # a handler the node made itself is served
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        release_signal_guards()
