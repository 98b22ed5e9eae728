"""The robot node with event timestamps, for bench_event_latency.py (same arguments as ``amphi_ros.robot_node``).

    AMPHI_TRACE_DIR=DIR python scripts/bench/_trace_robot.py --ros-args --params-file F -r __ns:=/robot1

It runs the unchanged ``RobotNode`` with four probes that read ``time.monotonic_ns()`` — CLOCK_MONOTONIC, one
clock for every process on the host, so a sender's and a receiver's readings compare directly; nothing is added to
the messages. An event is identified by (edge, stamp): the stamp is its sample time, unique per edge.

* ``pub``: right before the sensing robot's ``publish`` of an event (the message is serialized in that call);
* ``rx``: when the head's node gets the event from its executor (taken from DDS and decoded), before any check;
* ``ctrl``: when the head hands it to its controller (``FleetController.receive_event``), at once or, if it came
  before the head ran that sample, at the head's next sample (the batch engine's rule);
* ``step``: the start of every control step (which sample, when): the step that first applies an event;
* ``redrive``: a realtime head's re-drive right after it received an event (``FleetController.redrive``: the
  thrusters get the command with the event at once, not at the next sample), after the command is computed.

The head's t0 is written too, to turn stamps into sample indices.

At exit the probes are written to ``DIR/trace_robot<id>.json``.
"""

from __future__ import annotations

import atexit
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from _common import add_src_to_path

add_src_to_path()

from amphi_msgs_py.convert import stamp_to_ns  # noqa: E402
from amphi_ros import robot_node  # noqa: E402

mono = time.monotonic_ns
TRACE: dict[str, Any] = {"pub": [], "rx": [], "ctrl": [], "step": [], "redrive": [], "t0_ns": None}
_ids: list[int] = []
_nodes: list[Any] = []


class _TracedPublisher:
    """An event publisher that notes (edge, stamp, t) before each publish."""

    def __init__(self, pub: Any, msg: Any, edge: int) -> None:
        self._pub, self._msg, self._edge = pub, msg, edge

    def publish(self, data: Any) -> None:
        TRACE["pub"].append((self._edge, stamp_to_ns(self._msg.header.stamp), mono()))
        self._pub.publish(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pub, name)


class TracedRobot(robot_node.RobotNode):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        _ids.append(self.robot_id)
        _nodes.append(self)
        for edge, (pub, msg) in list(self._event_out.items()):
            self._event_out[edge] = (_TracedPublisher(pub, msg, edge), msg)  # type: ignore[assignment]
        self._rx_stamp: dict[int, int] = {}
        ctrl = self.controller
        receive, step, redrive = ctrl.receive_event, ctrl.step, ctrl.redrive
        last: list[tuple[int, int]] = []

        def traced_receive(edge: int, value: Any) -> None:
            key = (int(edge), self._event_k.get(int(edge), -1))
            TRACE["ctrl"].append((*key, mono()))
            last[:] = [key]
            receive(edge, value)

        def traced_redrive() -> Any:
            u = redrive()
            if u is not None and last:
                TRACE["redrive"].append((*last[0], mono()))
            return u

        def traced_step(k: int, *a: Any, **kw: Any) -> Any:
            TRACE["step"].append((int(k), mono()))
            return step(k, *a, **kw)

        ctrl.receive_event = traced_receive  # type: ignore[method-assign]
        ctrl.step = traced_step  # type: ignore[method-assign]
        ctrl.redrive = traced_redrive  # type: ignore[method-assign]

    def _on_event(self, edge: int, msg: Any) -> None:
        t = mono()
        TRACE["rx"].append((edge, stamp_to_ns(msg.header.stamp), t))
        super()._on_event(edge, msg)


def _dump() -> None:
    directory = os.environ.get("AMPHI_TRACE_DIR")
    if directory and _ids:
        TRACE["t0_ns"] = _nodes[0]._t0_ns
        Path(directory, f"trace_robot{_ids[0]}.json").write_text(json.dumps(TRACE))


atexit.register(_dump)
robot_node.RobotNode = TracedRobot  # type: ignore[misc]  # main() builds the class it finds in its module

if __name__ == "__main__":
    sys.exit(robot_node.main())
