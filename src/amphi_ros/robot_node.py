"""The robot node (docs/ros_protocol.md): one robot's edge sensing -> trigger -> control loop on ROS.

The same code runs on a real robot: it sees only its own stereo topic, the event topics of the edges it heads
that another robot senses, ``/formation/start``, ``/formation/links`` and its parameters. The math is
``amphi_formation.controller.FleetController`` over this one robot; this module only moves messages.

    python -m amphi_ros.robot_node --ros-args --params-file robot1.yaml -r __ns:=/robot1

Each stereo cloud (stamp t_k) runs sample k = round((t_k - t0)/dt): fired events are published, then ``cmd_vel``
stamped t_k. A sample whose cloud never arrives is not computed: the last command and the last event values
stay in force (zero-order hold by the thrusters or the sim) and the sample is counted as held. A cloud for a
sample already run (late, duplicate) is rejected as stale. A robot missing from a cloud leaves its edges at
their last event value (counted as held edge samples). Rejected inputs never reach the controller.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from functools import partial

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped, Vector3Stamped
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray, Header

from amphi_formation.scenario import CONSISTENCY_TOLERANCE, Scenario, ScenarioError, load_scenario
from amphi_msgs_py import qos, topics
from amphi_msgs_py.convert import (
    cloud_to_points,
    diagnostic_array,
    diagnostic_status,
    dt_to_ns,
    links_from_msg,
    sample_index,
    stamp_to_ns,
    start_from_msg,
    vector3_to_np,
)
from amphi_msgs_py.validate import (
    BAD_FRAME,
    BAD_LAYOUT,
    BAD_LINKS,
    BAD_SHAPE,
    STALE,
    RejectCounter,
    check_frame,
    check_links,
    check_points,
    check_stamp,
    check_vector,
)
from amphi_ros.params import MODES
from amphi_ros.runtime import NODE_OPTIONS, publisher, run_node, subscription, wall_timer
from amphi_sim.engine import make_controller
from amphi_sim.world import command_to_body, measurements_to_world

NODE_NAME = "robot"
MAX_RELATIVE_M = 1.0e4  # plausible bound on a measured relative position or an edge error, metres
STATUS_PERIOD_S = 0.2  # wall clock: readiness status until started
STATUS_EVERY = 5  # ... then every 5th tick (1 Hz)
EVENT_FUTURE_SAMPLES = 2  # a remote event may be this many samples ahead of the head's clock
WARN_AGE_S = 1.0  # diagnostics warn when the newest measurement is older than this (while running)

WAITING, READY, RUNNING, DONE = "waiting", "ready", "running", "done"


class RobotNode(Node):
    """One controlled robot. Parameters: ``scenario_file``, ``robot_id`` (or from the namespace ``/robot{i}``),
    ``mode`` (lockstep|realtime), ``run_dir``, ``max_measurement_age_s`` (realtime freshness bound).

    ``scenario``/``robot_id``/``mode`` arguments override the parameters (several robots in one process).
    """

    def __init__(self, scenario: Scenario | None = None, robot_id: int | None = None, mode: str | None = None,
                 *, node_name: str = NODE_NAME, namespace: str | None = None) -> None:
        if namespace is None and robot_id is not None:
            namespace = "/" + topics.robot_name(robot_id)
        super().__init__(node_name, namespace=namespace or "", **NODE_OPTIONS)
        self.finished = False  # a robot runs until it is stopped
        self.exit_code = 0
        scenario_file = str(self.declare_parameter("scenario_file", "").value)
        param_id = int(self.declare_parameter("robot_id", 0).value)
        param_mode = str(self.declare_parameter("mode", "lockstep").value)
        self.declare_parameter("run_dir", "")
        max_age_s = float(self.declare_parameter("max_measurement_age_s", 0.5).value)
        if scenario is None:
            if not scenario_file:
                raise ScenarioError("scenario_file", "parameter required (path of the scenario YAML)")
            scenario = load_scenario(scenario_file)
        sc = scenario
        rid = robot_id or param_id or topics.parse_robot_name(self.get_namespace().strip("/"))
        if not rid or rid not in sc.ids:
            raise ScenarioError("robot_id", f"expected one of the scenario's robots {sc.ids} (parameter or "
                                f"namespace /robot<id>), got {rid or 'none'}")
        ns_id = topics.parse_robot_name(self.get_namespace().strip("/"))
        if ns_id is not None and ns_id != rid:
            raise ScenarioError("robot_id", f"robot {rid} runs in the namespace of robot {ns_id} "
                                f"({self.get_namespace()}): use -r __ns:=/{topics.robot_name(rid)}")
        if not sc.robots[sc.index(rid)].controlled:
            raise ScenarioError("robot_id", f"robot {rid} is scripted: it runs no robot node")
        self.mode = mode or param_mode
        if self.mode not in MODES:
            raise ScenarioError("mode", f"must be one of {', '.join(MODES)}, got {self.mode!r}")
        self.scenario = sc
        self.robot_id = rid
        self.index = sc.index(rid)
        self.controller = make_controller(sc, [self.index])
        lockstep = self.mode == "lockstep"
        self._lockstep = lockstep
        self._dt = sc.dt
        self._dt_ns = dt_to_ns(sc.dt)
        self._max_age_ns = round(max_age_s * 1e9)
        self._samples = sc.samples
        self._yaw = sc.yaws()[[self.index]]  # (1,)
        self._frame = topics.base_frame(rid)
        self._name = topics.robot_name(rid)
        self._known_ids = tuple(sc.ids)
        lookup = np.full(max(sc.ids) + 1, -1, dtype=np.int64)
        lookup[sc.ids] = np.arange(sc.n)
        self._slot_of_id = lookup
        self._rel = np.full((1, sc.n, 3), np.nan)  # reused measurement buffers (body frame)
        self._valid = np.zeros((1, sc.n), dtype=bool)
        es = sc.edge_set
        self._headed_local = (es.heads == self.index) & (es.sensors == self.index)

        # Subscriptions first, in this order: a wake-up that finds several ready runs them in creation order,
        # so the start, a reshape and remote events are applied before a cloud that arrived with them.
        subscription(self, Header, topics.START, self._on_start, qos.latched_qos())
        subscription(self, Float64MultiArray, topics.LINKS, self._on_links, qos.latched_qos())
        self._remote_subs: list[Subscription] = []
        self._sensor_frame: dict[int, str] = {}
        self._event_k: dict[int, int] = {}
        for edge in np.flatnonzero((es.heads == self.index) & (es.sensors != self.index)).tolist():
            topic = topics.event_topic(sc.ids[es.heads[edge]], sc.ids[es.tails[edge]])
            self._sensor_frame[edge] = topics.robot_name(sc.ids[es.sensors[edge]])
            self._event_k[edge] = -1
            self._remote_subs.append(subscription(self, Vector3Stamped, topic, partial(self._on_event, edge),
                                                  qos.event_qos()))
        self._cloud_sub = subscription(self, PointCloud2, topics.stereo_topic(rid), self._on_cloud,
                                       qos.stereo_qos(lockstep))
        self._event_out: dict[int, tuple[Publisher, Vector3Stamped]] = {}
        for edge in self.controller.sensed.tolist():
            topic = topics.event_topic(sc.ids[es.heads[edge]], sc.ids[es.tails[edge]])
            msg = Vector3Stamped()
            msg.header.frame_id = self._name
            self._event_out[edge] = (publisher(self, Vector3Stamped, topic, qos.event_qos()), msg)
        self._cmd_pub = publisher(self, TwistStamped, topics.cmd_vel_topic(rid), qos.cmd_qos())
        self._cmd_msg = TwistStamped()
        self._cmd_msg.header.frame_id = self._frame
        self._diag_pub = publisher(self, DiagnosticArray, topics.DIAGNOSTICS, qos.diagnostics_qos())

        self._state = WAITING
        self._t0_ns: int | None = None
        self._early_cloud: PointCloud2 | None = None
        self._last_k = -1
        self._last_rx: float | None = None  # monotonic time of the newest accepted measurement
        self._remote_pending = False
        self._deferred: list[tuple[int, int, np.ndarray]] = []  # (sample, edge, Δe) of remote events held back
        self._rejects = RejectCounter()
        self._events_sent = 0
        self._updates = 0
        self._held_samples = 0
        self._held_edge_samples = 0
        self._late_remote = 0
        self._reshapes = 0
        self._ticks = 0
        self._unmatched: list[str] = []
        wall_timer(self, STATUS_PERIOD_S, self._on_status_timer)

    # ---- inputs ---------------------------------------------------------------------------------------------
    def _on_start(self, msg: Header) -> None:
        t0_ns, name = start_from_msg(msg)
        if name != self.scenario.name:
            self._rejects.add(BAD_FRAME)  # a start for another scenario
            return
        if self._t0_ns is not None:
            return  # the first start wins (the latched message is re-delivered on re-match)
        self._t0_ns = t0_ns
        if self._state != DONE:
            self._state = RUNNING
        self._publish_status()
        early, self._early_cloud = self._early_cloud, None
        if early is not None:
            self._on_cloud(early)

    def _on_links(self, msg: Float64MultiArray) -> None:
        try:
            states = links_from_msg(msg)
        except ValueError:
            self._rejects.add(BAD_SHAPE)
            return
        reason = check_links(states, len(self.scenario.links))
        if reason is None and self.scenario.linkage_residual(states)[0] > CONSISTENCY_TOLERANCE:
            reason = BAD_LINKS  # the new shape does not close around a cycle of the graph
        if self._rejects.ok(reason):
            self.controller.set_targets(self.scenario.target_edges(states))
            self._reshapes += 1

    def _on_event(self, edge: int, msg: Vector3Stamped) -> None:
        value = vector3_to_np(msg)
        reason = check_frame(msg.header.frame_id, self._sensor_frame[edge]) or check_vector(value, MAX_RELATIVE_M)
        k = -1
        if reason is None and self._t0_ns is not None:  # before the start: a restarted head takes the last value
            stamp_ns = stamp_to_ns(msg.header.stamp)
            k = sample_index(stamp_ns, self._t0_ns, self._dt)
            if k <= self._event_k[edge]:
                reason = STALE  # older than (or the same as) the event already applied
            else:
                reason = check_stamp(stamp_ns, self._reference_ns(), None, EVENT_FUTURE_SAMPLES * self._dt_ns)
        if not self._rejects.ok(reason):
            return
        if k >= 0:
            self._event_k[edge] = k
            if k > self._last_k:  # the sensor is ahead: hold it until this robot runs sample k + 1
                self._deferred.append((k, edge, value))
                return
            if k < self._last_k:
                self._late_remote += 1  # should have applied at sample k + 1, which already ran
        self.controller.receive_event(edge, value)
        self._remote_pending = True

    def _release_deferred(self, k: int) -> None:
        """Hand the controller the remote events of samples before k, in arrival order (they apply at k)."""
        keep = []
        for item in self._deferred:
            if item[0] < k:
                self.controller.receive_event(item[1], item[2])
                self._remote_pending = True
            else:
                keep.append(item)
        self._deferred = keep

    def _on_cloud(self, msg: PointCloud2) -> None:
        t0_ns = self._t0_ns
        if t0_ns is None:
            self._early_cloud = msg  # keep the newest; it runs when the start arrives
            return
        stamp_ns = stamp_to_ns(msg.header.stamp)
        k = sample_index(stamp_ns, t0_ns, self._dt)
        if k <= self._last_k or k < 0:
            reason: str | None = STALE  # late, duplicate, or before t0
        elif self._lockstep:
            reason = None  # the sample stamps are the clock
        else:
            reason = check_stamp(stamp_ns, self._now_ns(), self._max_age_ns, self._dt_ns)
        # check_cloud's checks, decoding the cloud once: frame, layout, then the detections.
        reason = reason or check_frame(msg.header.frame_id, self._frame)
        if reason is None:
            try:
                ids, xyz = cloud_to_points(msg)
            except ValueError:
                reason = BAD_LAYOUT
            else:
                reason = check_points(ids, xyz, self._known_ids, MAX_RELATIVE_M, self.robot_id)
        if not self._rejects.ok(reason):
            return
        self._held_samples += k - self._last_k - 1
        self._last_k = k
        self._last_rx = time.monotonic()
        if self._deferred:
            self._release_deferred(k)
        rel, valid = self._rel, self._valid
        rel.fill(np.nan)
        valid.fill(False)
        slots = self._slot_of_id[ids]
        rel[0, slots] = xyz
        valid[0, slots] = True
        out = self.controller.step(k, measurements_to_world(rel, self._yaw), valid)
        self._publish_outputs(msg, out.fired, out.fired_values, command_to_body(out.u, self._yaw)[0])
        self._held_edge_samples += len(out.missing)
        if self._remote_pending or self._headed_local[out.fired].any():
            self._updates += 1
        self._remote_pending = False
        if k == self._samples - 1:
            self._state = DONE
            self._publish_status()  # the sim waits for this to know every event has been counted

    # ---- outputs --------------------------------------------------------------------------------------------
    def _publish_outputs(self, cloud: PointCloud2, fired: np.ndarray, values: np.ndarray, cmd: np.ndarray) -> None:
        stamp = cloud.header.stamp
        for edge, value in zip(fired.tolist(), values.tolist(), strict=True):
            pub, ev = self._event_out[edge]
            ev.header.stamp = stamp
            v = ev.vector
            v.x, v.y, v.z = value
            pub.publish(ev)
        self._events_sent += len(fired)
        c = self._cmd_msg
        c.header.stamp = stamp
        lin = c.twist.linear
        lin.x, lin.y, lin.z = cmd.tolist()
        self._cmd_pub.publish(c)

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _reference_ns(self) -> int:
        """The node's notion of now: the newest sample run (lockstep), or the clock if it is ahead (realtime)."""
        newest = (self._t0_ns or 0) + max(self._last_k, 0) * self._dt_ns
        return newest if self._lockstep else max(self._now_ns(), newest)

    # ---- readiness and diagnostics --------------------------------------------------------------------------
    def unmatched(self) -> list[str]:
        """Topics still unmatched: cmd_vel needs a subscriber, stereo and every remote event topic a publisher.

        A topic that never matches although its peer runs has an incompatible QoS or type.
        """
        missing = [self._cmd_pub.topic_name] if self._cmd_pub.get_subscription_count() < 1 else []
        return missing + [s.topic_name for s in (self._cloud_sub, *self._remote_subs) if s.get_publisher_count() < 1]

    @property
    def state(self) -> str:
        return self._state

    def _on_status_timer(self) -> None:
        self._ticks += 1
        if self._state in (WAITING, READY):
            self._unmatched = self.unmatched()
            self._state = WAITING if self._unmatched else READY
            self._publish_status()
        elif self._ticks % STATUS_EVERY == 0:
            self._publish_status()

    def status_values(self) -> dict[str, object]:
        """The diagnostics key/values (also handy in tests)."""
        age = "none" if self._last_rx is None else f"{time.monotonic() - self._last_rx:.3f}"
        values: dict[str, object] = {
            "state": self._state, "robot_id": self.robot_id, "mode": self.mode, "sample": self._last_k,
            "samples": self._samples, "events_sent": self._events_sent, "updates": self._updates,
            "held_samples": self._held_samples, "held_edge_samples": self._held_edge_samples,
            "late_remote_events": self._late_remote, "reshapes": self._reshapes, "measurement_age_s": age,
            "rejected": self._rejects.total,
        }
        if self._state == WAITING:
            values["unmatched"] = " ".join(self._unmatched)
        for reason, count in self._rejects.as_dict().items():
            values[f"rejected.{reason}"] = count
        return values

    def _publish_status(self) -> None:
        values = self.status_values()
        level, message = 0, ""
        age = values["measurement_age_s"]
        if self._state == RUNNING and age != "none" and float(str(age)) > WARN_AGE_S:
            level, message = 1, f"no measurement for {age} s"
        status = diagnostic_status(self.get_fully_qualified_name(), self._name, level, values, message)
        self._diag_pub.publish(diagnostic_array(self._now_ns(), [status]))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m amphi_ros.robot_node --ros-args --params-file F -r __ns:=/robot<id>``."""
    return run_node(RobotNode, argv)


if __name__ == "__main__":
    sys.exit(main())

