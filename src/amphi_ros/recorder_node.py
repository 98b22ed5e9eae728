"""The recorder node: every topic of a run, raw, into a crash-bounded rosbag2 bag (MCAP storage).

    python -m amphi_ros.recorder_node --ros-args --params-file recorder.yaml

Parameters: ``bag_dir`` (required, must not exist), ``scenario_file`` (the run's scenario: topics, types and QoS
come from ``amphi_msgs_py.all_topics``; empty: discover the topics from the ROS graph), ``mode``
(``lockstep`` | ``realtime``: selects the stereo QoS), ``use_sim_time`` (timestamps = the newest ``/clock``),
``topics`` (only these; names of the contract, or any topic in discovery mode), ``images`` (false: with a scenario
under image sensing, also its robots' camera images and camera_info, ``amphi_msgs_py.camera_topics``: what
``amphi perception --bag`` reads; off by default, they are most of a run's bytes), ``split_seconds`` (the crash
bound, 1 s), ``discovery_timeout_s``.

* Subscriptions are raw (``raw=True``): the CDR bytes rclpy receives are written unchanged with
  :class:`amphi_ros.bag.BagWriter`, which closes a storage file every ``split_seconds`` (a SIGKILL loses at most
  about that much; ``amphi bag repair`` makes the rest readable).
* Timestamps are receive times on the node's clock: sim time with ``use_sim_time`` (the ``/clock`` received so
  far; rclpy's time source processes ``/clock`` before the other subscriptions of the same wake-up), else
  system time. Message stamps are untouched, and the report works from them.
* Reliability and durability are the publishers' (the contract's); the subscription's history depth is larger
  (``record_topics.SUBSCRIPTION_DEPTH``) so that a burst does not overwrite messages the recorder has not taken yet.
* The latched ``/formation/start`` and ``/formation/links`` are written again at the start of every split, so
  each storage file opens alone in Foxglove; in the bag's counts such a topic therefore appears once per split.
* Custom data: ``scenario`` (the scenario YAML), ``amphi_version``, ``mode``.
* Readiness (docs/ros_protocol.md): ``/diagnostics`` status ``state=waiting`` (with ``unmatched``) every 0.2 s
  until every subscription whose publisher exists before the start is matched, then ``state=ready``;
  ``recording`` once ``/formation/start`` arrived. ``/formation/start`` itself is latched and need not match.
* SIGINT/SIGTERM: the node stops spinning, takes what is still queued (at most :data:`DRAIN_MAX_S`), closes the
  bag (the last split and metadata.yaml) and exits 0. A second signal skips the draining.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from amphi_formation.scenario import Scenario, ScenarioError, parse_scenario
from amphi_msgs_py import topics
from amphi_ros.bag import BagWriteError, BagWriter, TopicSpec
from amphi_ros.node_fini import destroy_node
from amphi_ros.node_status import ERROR, OK, STATUS_PERIOD_S, NodeStatus
from amphi_ros.params import MODES
from amphi_ros.record_topics import (
    RecorderError,
    RecordTopic,
    discover_topics,
    scenario_topics,
    select,
    subscription_qos,
)
from amphi_ros.runtime import NODE_OPTIONS, QUIET_SUB, shutdown_rclpy, wall_timer

NODE_NAME = topics.RECORDER_NODE_NAME
FULL_NAME = topics.recorder_node()
"""The recorder's fully qualified node name: its params-file key and its /diagnostics status name."""
SPIN_TIMEOUT_S = 0.1
"""The spin loop returns to Python at least this often, to see a signal (the events executor blocks in C++)."""
DRAIN_MAX_S = 1.0
"""After SIGINT/SIGTERM: the longest time spent taking messages still queued (the orchestrator escalates after 2 s)."""
DRAIN_QUIET_S = 0.1
"""... and draining ends when nothing arrived for this long."""
REPEATED = (topics.START, topics.LINKS)
"""Latched topics written again at the start of every split."""

WAITING, READY, RECORDING, FAILED = "waiting", "ready", "recording", "failed"


def recorder_params(bag_dir: str | Path, scenario_file: str | Path, mode: str, *, use_sim_time: bool = True,
                    split_seconds: float = 1.0, images: bool = False) -> dict[str, Any]:
    """The recorder's ``ros__parameters`` for a run (write them with ``amphi_ros.params.write_params``)."""
    if mode not in MODES:
        raise ValueError(f"mode: must be one of {', '.join(MODES)}, got {mode!r}")
    return {"bag_dir": str(Path(bag_dir).resolve()), "scenario_file": str(Path(scenario_file).resolve()),
            "mode": mode, "use_sim_time": use_sim_time, "split_seconds": float(split_seconds), "images": images}


def recorder_command(params_file: str | Path) -> list[str]:
    """The recorder's command line (the venv's python, as for every node)."""
    return [sys.executable, "-m", "amphi_ros.recorder_node", "--ros-args", "--params-file", str(params_file)]


def amphi_version() -> str:
    try:
        return importlib.metadata.version("amphi")
    except importlib.metadata.PackageNotFoundError:  # running from a source tree
        return "unknown"


@dataclass(frozen=True)
class RecorderParams:
    """The recorder's ROS parameters (see the module docstring)."""

    bag_dir: str
    scenario_file: str
    mode: str
    split_seconds: float
    topics: list[str]
    discovery_timeout_s: float
    images: bool = False


def _read_scenario(path: str) -> tuple[str, Scenario]:
    """The scenario file's text and the validated scenario (ScenarioError if unreadable or invalid)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(path, f"cannot read file ({exc.strerror})") from exc
    return text, parse_scenario(text, source=path)


class RecorderNode(Node):
    """Records the topics of a run. Arguments override the parameters (the ``amphi record`` command uses them)."""

    def __init__(self, bag_dir: str | Path | None = None, scenario_file: str | Path | None = None,
                 wanted: Sequence[str] | None = None, mode: str | None = None, split_seconds: float | None = None,
                 *, images: bool | None = None, node_name: str = NODE_NAME, namespace: str | None = None,
                 should_stop: Callable[[], bool] = lambda: False) -> None:
        super().__init__(node_name, namespace=namespace or "", **NODE_OPTIONS)
        self.finished = False
        self.exit_code = 0
        p = self._parameters_given(bag_dir, scenario_file, wanted, mode, split_seconds, images)
        self.bag, self.mode = Path(p.bag_dir), p.mode
        self.scenario: Scenario | None = None
        custom = {"amphi_version": amphi_version(), "mode": self.mode}
        if p.scenario_file:
            text, self.scenario = _read_scenario(p.scenario_file)
            record = select(scenario_topics(self.scenario, self.mode, p.images), p.topics)
            custom["scenario"] = text
        else:
            record = discover_topics(self, p.topics, p.discovery_timeout_s, should_stop)
        self.topics = record
        self.use_sim_time = bool(self.get_parameter("use_sim_time").value)
        specs = [TopicSpec(t.name, t.type_name, t.offered_qos_yaml) for t in record]
        self.writer = BagWriter(self.bag, specs, custom, p.split_seconds,
                                repeat_latched=[t.name for t in record if t.name in REPEATED])
        self.counts = dict.fromkeys((t.name for t in record), 0)
        self._now = self.get_clock().now
        self._subs = self._subscribe(record)
        self._waited_for = [s for s, t in zip(self._subs, record, strict=True) if t.expect_publisher]
        self.status = NodeStatus(self, node_name, lambda: self._now().nanoseconds)
        self._state = WAITING
        self._unmatched: list[str] = []
        self._error: str | None = None
        self._status_timer: Timer | None = wall_timer(self, STATUS_PERIOD_S, self._on_status_timer)
        self._on_status_timer()

    def _parameters_given(self, bag_dir: str | Path | None, scenario_file: str | Path | None,
                          wanted: Sequence[str] | None, mode: str | None, split_seconds: float | None,
                          images: bool | None) -> RecorderParams:
        """The parameters, each overridden by its argument when given; RecorderError if unusable."""
        p = RecorderParams(
            bag_dir=str(bag_dir if bag_dir is not None else self.declare_parameter("bag_dir", "").value),
            scenario_file=str(scenario_file if scenario_file is not None
                              else self.declare_parameter("scenario_file", "").value),
            mode=mode or str(self.declare_parameter("mode", "lockstep").value),
            split_seconds=float(split_seconds if split_seconds is not None
                                else self.declare_parameter("split_seconds", 1.0).value),
            topics=[t for t in (wanted if wanted is not None else
                                self.declare_parameter("topics", Parameter.Type.STRING_ARRAY).value or []) if t],
            discovery_timeout_s=float(self.declare_parameter("discovery_timeout_s", 10.0).value),
            images=bool(images if images is not None else self.declare_parameter("images", False).value))
        if not p.bag_dir or p.bag_dir == ".":
            raise RecorderError("bag_dir: parameter required (the bag directory to create)")
        if Path(p.bag_dir).exists():
            raise RecorderError(f"bag_dir: {p.bag_dir} already exists")
        if p.mode not in MODES:
            raise RecorderError(f"mode: must be one of {', '.join(MODES)}, got {p.mode!r}")
        if p.images and not p.scenario_file:
            raise RecorderError("images: needs the scenario (scenario_file), which names the cameras")
        return p

    def _subscribe(self, record: Sequence[RecordTopic]) -> list[Subscription]:
        """A raw subscription per topic (the bag is closed again if one cannot be made)."""
        subs: list[Subscription] = []
        try:
            for t in record:
                subs.append(self.create_subscription(t.msg_type, t.name, self._callback(t.name),
                                                     subscription_qos(t.qos), raw=True, event_callbacks=QUIET_SUB))
        except BaseException:
            self.close()
            raise
        return subs

    # ---- recording ------------------------------------------------------------------------------------------
    def _callback(self, name: str) -> Callable[[bytes], None]:
        write, now, counts = self.writer.write, self._now, self.counts
        is_start = name == topics.START

        def on_message(data: bytes) -> None:
            try:
                write(name, now().nanoseconds, data)
            except BagWriteError as exc:
                self._fail(str(exc))
                return
            counts[name] += 1
            if is_start and self._state in (WAITING, READY):
                self._state = RECORDING
                self._publish_status()

        return on_message

    def _fail(self, reason: str) -> None:
        if self._error is None:
            self._error = reason
            self.get_logger().error(f"recording failed: {reason}")
            self._state = FAILED
            self._publish_status()
            self.exit_code = 1
            self.finished = True

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def close(self) -> None:
        """Close the bag (idempotent): the open split and the final metadata.yaml."""
        try:
            self.writer.close()
        except BagWriteError as exc:
            self.get_logger().error(str(exc))
            self.exit_code = 1

    def stop_status(self) -> None:
        """No more status timer (before draining: only message callbacks are counted then)."""
        if self._status_timer is not None:
            self._status_timer.cancel()
            self.destroy_timer(self._status_timer)
            self._status_timer = None

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()

    # ---- readiness and diagnostics --------------------------------------------------------------------------
    def unmatched(self) -> list[str]:
        """Recorded topics whose publisher (one that exists before the start) has not been matched yet."""
        return [s.topic_name for s in self._waited_for if s.get_publisher_count() < 1]

    def _on_status_timer(self) -> None:
        early = self._state in (WAITING, READY)
        if early:
            self._unmatched = self.unmatched()
            self._state = WAITING if self._unmatched else READY
        if self.status.due(early):
            self._publish_status()

    def status_values(self) -> dict[str, object]:
        values: dict[str, object] = {
            "state": self._state, "bag_dir": str(self.bag), "mode": self.mode, "topics": len(self.topics),
            "messages": self.message_count, "files": len(self.writer.files),
            "clock": "sim" if self.use_sim_time else "system",
        }
        if self._state == WAITING:
            values["unmatched"] = " ".join(self._unmatched)
        if self._error:
            values["error"] = self._error
        return values

    def _publish_status(self) -> None:
        self.status.publish(self.status_values(), ERROR if self._state == FAILED else OK)


class _Stop:
    """SIGINT/SIGTERM flag (rclpy's own handlers would shut the context down before the queue is drained)."""

    def __init__(self) -> None:
        self.signals = 0

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.signals += 1

    def __bool__(self) -> bool:
        return self.signals > 0


def make_executor() -> Executor:
    """rclpy's C++ events executor (experimental in Jazzy; a fraction of the CPU per message: the recorder takes
    every message of the run), else the single-threaded executor. ``AMPHI_RECORDER_EXECUTOR=single`` forces the
    latter."""
    if os.environ.get("AMPHI_RECORDER_EXECUTOR", "events") == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            pass
        else:
            return EventsExecutor()
    return SingleThreadedExecutor()


def drain(executor: Executor, node: RecorderNode, stop: _Stop) -> int:
    """Take the messages still queued: until nothing arrived for DRAIN_QUIET_S, at most DRAIN_MAX_S, or a 2nd signal."""
    node.stop_status()
    deadline = time.monotonic() + DRAIN_MAX_S
    before = start = node.message_count
    while time.monotonic() < deadline and stop.signals < 2 and not node.finished:
        executor.spin_once(timeout_sec=DRAIN_QUIET_S)
        if node.message_count == before:
            break
        before = node.message_count
    return node.message_count - start


def run_recorder(make: Callable[[Callable[[], bool]], RecorderNode], argv: Sequence[str] | None,
                 on_ready: Callable[[RecorderNode], None] | None = None, *, raise_errors: bool = False) -> int:
    """Init rclpy without its signal handlers, build the recorder, spin until a signal, drain, close; exit status.

    ``make(should_stop)`` builds the node. RecorderError/ScenarioError/ValueError while building: one line and 2,
    or (``raise_errors``) the exception.
    """
    stop = _Stop()
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=list(argv) if argv is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node: RecorderNode | None = None
    executor = make_executor()
    try:
        try:
            node = make(lambda: bool(stop))
        except (RecorderError, ScenarioError, ValueError, FileExistsError) as exc:
            if raise_errors:
                raise
            print(f"error: {exc}", file=sys.stderr)
            return 2
        if on_ready is not None:
            on_ready(node)
        executor.add_node(node)
        try:
            while not stop and not node.finished:
                executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)  # returns to Python to see a signal
            if not node.finished:
                drain(executor, node, stop)
        except ExternalShutdownException:
            pass
        return node.exit_code
    finally:
        executor.shutdown(timeout_sec=0.0)
        if node is not None:
            destroy_node(node)  # closes the bag; the DDS participant deleted without the GIL
        shutdown_rclpy()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m amphi_ros.recorder_node --ros-args --params-file F``."""
    return run_recorder(lambda should_stop: RecorderNode(should_stop=should_stop), argv)


if __name__ == "__main__":
    sys.exit(main())
