"""What the amphi nodes share: the ``main`` skeleton (init, spin, shutdown), lean publishers/subscriptions and a
wall-clock timer."""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from amphi_formation.scenario import ScenarioError
from amphi_ros.executor import make_executor, profile_path, profiled, release_signal_guards
from amphi_ros.node_fini import destroy_node

STEADY = ClockType.STEADY_TIME
# rclpy's executor rebuilds its wait set in Python from every entity of the node at every wake-up, so the nodes
# keep their entity count small: no default QoS-event handlers (each publisher and subscription would add two
# waitables; an incompatible QoS shows up instead as a topic that never matches, in the readiness status) and no
# parameter services (parameters are read once, at start). Measured here: ~25 % less executor time per message.
QUIET_PUB = PublisherEventCallbacks(use_default_callbacks=False)
QUIET_SUB = SubscriptionEventCallbacks(use_default_callbacks=False)
NODE_OPTIONS: dict[str, Any] = {"start_parameter_services": False}


class RunnableNode(Protocol):
    """A node that says when it is finished (``finished``) and with which exit status."""

    finished: bool
    exit_code: int


def publisher(node: Node, msg_type: type, topic: str, profile: QoSProfile) -> Publisher:
    """``node.create_publisher`` without the default QoS-event handlers."""
    return node.create_publisher(msg_type, topic, profile, event_callbacks=QUIET_PUB)


def subscription(node: Node, msg_type: type, topic: str, callback: Callable[[Any], None],
                 profile: QoSProfile, decode: Callable[[bytes], Any] | None = None) -> Subscription:
    """``node.create_subscription`` without the default QoS-event handlers.

    ``decode``: take the messages raw and hand ``callback`` ``decode(bytes)`` instead of rclpy's conversion (the
    per-sample topics, with the decoders of ``amphi_msgs_py.rawcdr``).
    """
    if decode is None:
        return node.create_subscription(msg_type, topic, callback, profile, event_callbacks=QUIET_SUB)
    return node.create_subscription(msg_type, topic, lambda raw: callback(decode(raw)),  # type: ignore[arg-type]
                                    profile, event_callbacks=QUIET_SUB, raw=True)  # raw: the callback gets bytes


ACK_TIMEOUT = Duration(seconds=0.5)  # lockstep: how long a message waits for every reader's acknowledgement


def await_acked(pub: Publisher) -> bool:
    """Lockstep ordering across writers: block until every matched reader has acknowledged ``pub``'s messages
    (they are in its history, so its executor sees them ready no later than anything published after), at most
    ACK_TIMEOUT; False if a reader (a stalled observer) had not."""
    return bool(pub.wait_for_all_acked(ACK_TIMEOUT))


def wall_timer(node: Node, period_s: float, callback: Callable[[], None]) -> Timer:
    """A timer on the steady clock: runs at wall-clock rate whatever ``use_sim_time`` says."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=STEADY))


def run_node(make: Callable[[], Node], argv: Sequence[str] | None) -> int:
    """``rclpy.init(args=argv)``, build the node, spin until it has finished or shut down; returns the exit status.

    A ``ScenarioError`` (or ``ValueError`` from a bad parameter) while building gives one line on stderr and 2.
    SIGINT/SIGTERM end the spin with ExternalShutdownException/KeyboardInterrupt: exit 0.
    """
    rclpy.init(args=list(argv) if argv is not None else sys.argv)
    node: Node | None = None
    executor: Any = None
    status = 1  # an unexpected exception propagates with status 1 after the teardown
    try:
        try:
            try:
                node = make()
            except (ScenarioError, ValueError) as exc:
                print(f"error: {exc}", file=sys.stderr)
                status = 2
                return status
            executor = make_executor([node])  # AMPHI_EXECUTOR, default the lean wait-set loop
            runnable: RunnableNode = node  # type: ignore[assignment]
            status = profiled(lambda: spin_until_finished(executor, [runnable]),
                              profile_path(node.get_fully_qualified_name()))
            return status
        except Exception:
            if rclpy.ok():
                raise
            raise ExternalShutdownException from None  # a call that raced the context's shutdown by SIGINT/SIGTERM
    # the outer handler: SIGINT's KeyboardInterrupt can come while the inner one runs (rclpy shuts the context
    # down at once, Python raises at its next bytecode: seen once, a robot that died by SIGINT inside rclpy.ok())
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 0
        notify_interrupted(node)
        return status
    finally:
        _bounded_teardown(executor, node, status)


def notify_interrupted(node: Node | None) -> None:
    """A node's own ``interrupted()`` on SIGINT/SIGTERM, if it has one (the sim writes what it has run)."""
    hook = getattr(node, "interrupted", None)
    if callable(hook):
        try:
            hook()
        except Exception as exc:  # the exit must go on: say why the outputs are missing
            print(f"warning: could not write the outputs of the interrupted run: {exc}", file=sys.stderr)


TEARDOWN_TIMEOUT_S = 1.5  # wall s the DDS teardown may take (inside the 2 s before a supervisor escalates to SIGTERM)


def _bounded_teardown(executor: Any, node: Node | None, status: int) -> None:
    """Destroy the executor, node and context; if Fast DDS hangs in it, leave the process anyway.

    Fast DDS 2.14 can deadlock in ``destroy_participant`` while peers are leaving at the same moment (seen in
    ~2 of 30 five-process exits: the main thread spins in ``DomainParticipant::set_listener``). SIGTERM cannot
    help then (rclpy owns it), so the teardown runs in a thread and the process exits on its own after
    ``TEARDOWN_TIMEOUT_S`` with its intended status instead of waiting for a SIGKILL.
    """
    def teardown() -> None:
        if executor is not None:
            executor.shutdown(timeout_sec=0.0)
        if node is not None:
            destroy_node(node)  # the DDS participant deleted without the GIL: the join below can time out
        shutdown_rclpy()

    worker = threading.Thread(target=teardown, name="dds-teardown", daemon=True)
    worker.start()
    worker.join(TEARDOWN_TIMEOUT_S)
    if worker.is_alive():
        print(f"warning: DDS teardown still running after {TEARDOWN_TIMEOUT_S:g} s; exiting without it",
              file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)


def shutdown_rclpy() -> None:
    """``rclpy.try_shutdown()`` (which uninstalls rclpy's signal handlers and joins their thread), then the SIGINT
    guard conditions the executors kept until then (amphi_ros.executor.LeanExecutor.shutdown)."""
    rclpy.try_shutdown()
    release_signal_guards()


def spin_until_finished(executor: Any, nodes: Sequence[RunnableNode]) -> int:
    """Spin until every node has finished; the first non-zero exit status of them (else 0)."""
    # SingleThreadedExecutor: no timeout (one would allocate an rcl timer per call); EventsExecutor (rclpy 7.1.6)
    # never returns from spin_once() without one.
    timeout = None if isinstance(executor, SingleThreadedExecutor) else 1.0
    context = executor.context if hasattr(executor, "context") else None
    while not all(n.finished for n in nodes):
        executor.spin_once(timeout)
        if not rclpy.ok(context=context):  # EventsExecutor returns instead of raising after SIGINT/SIGTERM
            raise ExternalShutdownException()
    return next((n.exit_code for n in nodes if n.exit_code), 0)
