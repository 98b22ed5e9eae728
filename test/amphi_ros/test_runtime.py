"""``amphi_ros.runtime.run_node``: how a node process ends."""

from __future__ import annotations

from typing import Any

import pytest
from rclpy.node import Node

from amphi_cli.orchestrator.dds import pick_domain_id
from amphi_ros import runtime


class _Node(Node):
    finished = False
    exit_code = 0

    def __init__(self) -> None:
        super().__init__("amphi_test_runtime")
        self.interrupted_calls = 0

    def interrupted(self) -> None:
        self.interrupted_calls += 1


def test_sigint_that_lands_while_a_raced_call_is_handled_is_a_clean_exit(monkeypatch: pytest.MonkeyPatch) -> None:
    # SIGINT: rclpy shuts the context down at once (a graph read then raises RCLError "context is invalid") and
    # Python raises KeyboardInterrupt at its next bytecode, which was inside the handler of that error: the robot
    # died by SIGINT with a traceback (seen once in a suite run). Both at once, here: exit 0, the node told.
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(pick_domain_id()))
    made: list[_Node] = []
    real_ok = runtime.rclpy.ok
    asked = []

    def ok(*args: Any, **kwargs: Any) -> bool:
        if not asked:  # the first question, in the handler of the raced call: the signal's KeyboardInterrupt
            asked.append(True)
            raise KeyboardInterrupt
        return bool(real_ok(*args, **kwargs))

    def raced(fn: Any, path: Any) -> int:
        raise RuntimeError("Failed to get information by topic for publishers: rcl node's context is invalid")

    monkeypatch.setattr(runtime, "profiled", raced)
    monkeypatch.setattr(runtime.rclpy, "ok", ok)
    assert runtime.run_node(lambda: made.append(_Node()) or made[-1], ["test"]) == 0
    assert asked and made[0].interrupted_calls == 1


def test_an_error_while_the_context_runs_is_not_swallowed(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(pick_domain_id()))

    def broken(fn: Any, path: Any) -> int:
        raise RuntimeError("a bug")

    monkeypatch.setattr(runtime, "profiled", broken)
    with pytest.raises(RuntimeError, match="a bug"):
        runtime.run_node(_Node, ["test"])
