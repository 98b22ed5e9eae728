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
  (:data:`SUBSCRIPTION_DEPTH`) so that a burst does not overwrite messages the recorder has not taken yet.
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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any, Literal

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from amphi_formation.scenario import Scenario, ScenarioError, parse_scenario
from amphi_msgs_py import topics
from amphi_ros.bag import BagWriteError, BagWriter, TopicSpec, qos_yaml
from amphi_ros.bag.typestore import message_definition
from amphi_ros.node_fini import destroy_node
from amphi_ros.node_status import ERROR, OK, STATUS_PERIOD_S, NodeStatus
from amphi_ros.params import MODES
from amphi_ros.runtime import NODE_OPTIONS, QUIET_SUB, shutdown_rclpy, wall_timer

NODE_NAME = topics.RECORDER_NODE_NAME
FULL_NAME = topics.recorder_node()
"""The recorder's fully qualified node name: its params-file key and its /diagnostics status name."""
SUBSCRIPTION_DEPTH = 2000
"""History depth of every recorder subscription: messages buffered while the recorder is busy (e.g. closing)."""
SPIN_TIMEOUT_S = 0.1
"""The spin loop returns to Python at least this often, to see a signal (the events executor blocks in C++)."""
DRAIN_MAX_S = 1.0
"""After SIGINT/SIGTERM: the longest time spent taking messages still queued (the orchestrator escalates after 2 s)."""
DRAIN_QUIET_S = 0.1
"""... and draining ends when nothing arrived for this long."""
DISCOVERY_SETTLE_S = 1.0
"""Discovery without a topic list: the set of published topics must stay the same this long."""
HIDDEN_BY_DEFAULT = ("/rosout", "/parameter_events")
REPEATED = (topics.START, topics.LINKS)
"""Latched topics written again at the start of every split."""

WAITING, READY, RECORDING, FAILED = "waiting", "ready", "recording", "failed"


class RecorderError(ValueError):
    """A recording cannot start (bad parameter, unknown topic, no publisher): one line, exit status 2."""


@dataclass(frozen=True)
class RecordTopic:
    """A topic to record: name, type, message class, the publishers' QoS, whether a publisher precedes the start."""

    name: str
    type_name: str
    msg_type: type
    qos: QoSProfile
    offered_qos_yaml: str
    expect_publisher: bool = True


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


def profile_yaml(profile: QoSProfile) -> str:
    """One rclpy QoS profile as rosbag2 ``offered_qos_profiles`` YAML."""
    reliability: Literal["reliable", "best_effort"] = (
        "best_effort" if profile.reliability == ReliabilityPolicy.BEST_EFFORT else "reliable")
    durability: Literal["volatile", "transient_local"] = (
        "transient_local" if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile")
    return qos_yaml(reliability, durability, max(1, int(profile.depth)))


def subscription_qos(profile: QoSProfile) -> QoSProfile:
    """The publishers' reliability and durability, keep last :data:`SUBSCRIPTION_DEPTH`."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(SUBSCRIPTION_DEPTH, int(profile.depth)),
                      reliability=profile.reliability, durability=profile.durability)


def message_class(type_name: str) -> type:
    """The rclpy message class of ``pkg/msg/Type`` (RecorderError if it is not installed)."""
    package, kind, name = [*type_name.split("/"), "", ""][:3]
    try:
        module = importlib.import_module(f"{package}.{kind}")
        cls = getattr(module, name)
    except (ImportError, AttributeError, ValueError):
        raise RecorderError(f"message type {type_name} is not installed") from None
    if not isinstance(cls, type):
        raise RecorderError(f"message type {type_name} is not installed")
    return cls


def scenario_topics(sc: Scenario, mode: str, images: bool = False) -> list[RecordTopic]:
    """Every topic a run of ``sc`` publishes (``amphi_msgs_py.all_topics``), with the publishers' QoS.

    Scripted robots run no robot node: their stereo and cmd_vel topics are left out. The IMU topics are in when the
    robots take their heading from them (``heading.source: imu``). ``images``: also the controlled robots' camera
    topics (``amphi_msgs_py.camera_topics``); RecorderError unless the scenario senses with images.
    """
    scripted = [sc.ids[k] for k in range(sc.n) if k not in sc.controlled]
    absent = {topics.stereo_topic(i) for i in scripted} | {topics.cmd_vel_topic(i) for i in scripted}
    imu_ids = [sc.ids[i] for i in sc.controlled] if sc.heading.source == "imu" else []
    specs = topics.all_topics(sc.ids, [(e.head, e.tail) for e in sc.edges], lockstep=mode == "lockstep",
                              imu_ids=imu_ids)
    if images:
        if not sc.sensing.spec.images:
            raise RecorderError(f"images: the scenario senses with {sc.sensing.mode!r}, not images: it has no camera "
                                "topics to record")
        for i in sc.controlled:
            rid = sc.ids[i]
            specs += topics.camera_topics(rid, len(sc.robot_rigs(rid)), lockstep=mode == "lockstep")
    return [RecordTopic(s.name, s.type_name, s.msg_type, s.qos, profile_yaml(s.qos), s.name != topics.START)
            for s in specs if s.name not in absent]


def select(available: Sequence[RecordTopic], wanted: Sequence[str]) -> list[RecordTopic]:
    """The topics named in ``wanted`` (all if empty), in ``available`` order."""
    if not wanted:
        return list(available)
    by_name = {t.name: t for t in available}
    if unknown := [w for w in wanted if w not in by_name]:
        raise RecorderError(f"not a topic of this scenario: {', '.join(unknown)}")
    keep = set(wanted)
    return [t for t in available if t.name in keep]


def combined_qos(profiles: Sequence[QoSProfile]) -> QoSProfile:
    """A subscription profile matching every publisher (rosbag2's rule: reliable / transient local only if all are)."""
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(int(p.depth) for p in profiles),
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _published(node: Node) -> dict[str, list[Any]]:
    """Every topic with a publisher other than ``node`` itself: name -> the publishers' endpoint infos."""
    own = node.get_fully_qualified_name()
    out = {}
    for name, _types in node.get_topic_names_and_types():
        infos = [x for x in node.get_publishers_info_by_topic(name)
                 if f"{x.node_namespace.rstrip('/')}/{x.node_name}" != own]
        if infos:
            out[name] = infos
    return out


def _wait_for_publishers(node: Node, wanted: Sequence[str], timeout_s: float, should_stop: Callable[[], bool]
                         ) -> dict[str, list[Any]]:
    """The published topics once ``wanted`` all have a publisher, or (``wanted`` empty) once the set of published
    topics has not changed for :data:`DISCOVERY_SETTLE_S`; RecorderError on timeout or a stop."""
    deadline = time.monotonic() + timeout_s
    settled = _Settled()
    while True:
        found = _published(node)
        if all(w in found for w in wanted) if wanted else settled(found):
            return found
        if should_stop():
            raise RecorderError("interrupted while discovering topics")
        if time.monotonic() > deadline:
            missing = [w for w in wanted if w not in found] if wanted else []
            what = f"no publisher of {', '.join(missing)}" if missing else "no published topic"
            raise RecorderError(f"{what} after {timeout_s:g} s (start the system first, or pass the scenario)")
        time.sleep(0.05)  # polling the graph cache, which DDS discovery updates in the background


class _Settled:
    """True once the set of published topics (besides ``HIDDEN_BY_DEFAULT``) is non-empty and has not changed for
    :data:`DISCOVERY_SETTLE_S`."""

    def __init__(self) -> None:
        self._since, self._last = time.monotonic(), frozenset[str]()

    def __call__(self, found: Mapping[str, Any]) -> bool:
        names = frozenset(n for n in found if n not in HIDDEN_BY_DEFAULT)
        if names != self._last:
            self._last, self._since = names, time.monotonic()
            return False
        return bool(names) and time.monotonic() - self._since >= DISCOVERY_SETTLE_S


def _discovered(node: Node, name: str, infos: list[Any], strict: bool) -> RecordTopic | None:
    """The topic to record from its publishers' infos; None (with a warning) if it cannot be, or RecorderError
    when ``strict`` (the topic was asked for by name)."""
    type_names = sorted({x.topic_type for x in infos})
    if len(type_names) != 1:
        node.get_logger().warning(f"{name}: publishers disagree on the type {type_names}; not recorded")
        return None
    type_name = type_names[0]
    try:
        message_definition(type_name)
        cls = message_class(type_name)
    except (ValueError, RecorderError) as exc:
        if strict:
            raise RecorderError(f"{name}: {exc}") from None
        node.get_logger().warning(f"{name}: {exc}; not recorded")
        return None
    profiles = [x.qos_profile for x in infos]
    offered = "".join(profile_yaml(p) for p in profiles)
    return RecordTopic(name, type_name, cls, combined_qos(profiles), offered, True)


def discover_topics(node: Node, wanted: Sequence[str], timeout_s: float, should_stop: Callable[[], bool]
                    ) -> list[RecordTopic]:
    """Topics from the ROS graph: those in ``wanted`` once each has a publisher, or (``wanted`` empty) every
    published topic once the set has not changed for :data:`DISCOVERY_SETTLE_S`. Polls the graph (no spinning
    needed); raises RecorderError on timeout. Types outside the Jazzy standard messages are skipped with a warning.
    """
    found = _wait_for_publishers(node, wanted, timeout_s, should_stop)
    names = list(wanted) if wanted else sorted(n for n in found if n not in HIDDEN_BY_DEFAULT)
    out = [t for name in names if (t := _discovered(node, name, found[name], bool(wanted))) is not None]
    if not out:
        raise RecorderError("no recordable topic found")
    return out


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
        self.status = NodeStatus(self, NODE_NAME, lambda: self._now().nanoseconds)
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
