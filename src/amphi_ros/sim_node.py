"""The sim node (docs/ros_protocol.md): integrates every robot, fakes their stereo, publishes the clock.

    python -m amphi_ros.sim_node --ros-args --params-file sim.yaml

The state and the stepping rules are ``amphi_ros.sim_loop.SimLoop`` (ROS-free, the batch engine's calls in its order);
this module moves messages. At the end it writes ``<run_dir>/summary.json``, ``positions.npy`` (N+1, n, 3) and
``events.npy`` (N, m) (``amphi_formation.result``) and exits 0; on SIGINT/SIGTERM after the start, the same files
over the K samples it integrated (``summary.extra.interrupted_at_sample`` = K).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, PointCloud2
from std_msgs.msg import Float64MultiArray, Header
from visualization_msgs.msg import MarkerArray

from amphi_formation.actuation import DEFAULT_HEARTBEAT_S
from amphi_formation.scenario import Scenario, ScenarioError, load_scenario
from amphi_msgs_py import qos, rawcdr, topics
from amphi_msgs_py.convert import (
    clock_msg,
    links_msg,
    pose_stamped,
    sample_time_ns,
    stamp_to_ns,
    start_from_msg,
    start_msg,
    twist_angular_z,
    twist_linear_to_np,
    vector3_to_np,
)
from amphi_msgs_py.validate import BAD_FRAME
from amphi_ros.guard import EVENT_HOLD, GuardRotation, PublisherGuard, intruder_report, parse_names
from amphi_ros.markers import Scene
from amphi_ros.node_status import ERROR, OK, STATUS_PERIOD_S, NodeStatus, declare_parameters
from amphi_ros.params import MODES, start_time_ns, wall_clock
from amphi_ros.roster import Roster
from amphi_ros.runtime import NODE_OPTIONS, await_acked, publisher, run_node, subscription, wall_timer
from amphi_ros.sim_cameras import camera_publishers, publish_images
from amphi_ros.sim_loop import (
    COMMAND_TIMEOUT_S,
    DONE,
    FAILED,
    FINISHING,
    MAX_LAG_S,
    READY,
    RUNNING,
    WAITING,
    Sample,
    SimLoop,
)
from amphi_ros.status_intake import StatusIntake
from amphi_ros.waiting import WaitWatch, describe_wait

NODE_NAME = topics.SIM_NODE_NAME
START_SYNC_S = 5.0  # realtime on sim time: wall s after the start the clock waits at most for every robot to run


@dataclass(frozen=True)
class SimParams:
    """The sim node's ROS parameters (docs/ros_protocol.md "Per-node parameters")."""

    scenario_file: str = ""
    mode: str = "lockstep"
    run_dir: str = ""
    realtime_factor: float = 1.0  # realtime: sim seconds per wall second
    autostart: bool = False  # publish /formation/start itself once every robot reports ready
    lockstep_timeout_s: float = 30.0  # wall seconds without progress before giving up
    finish_timeout_s: float = 5.0  # wall seconds to wait for the robots' final event counts
    marker_rate_hz: float = 5.0  # sim time; 0 = off
    check_publishers: bool = True  # admit commands, events, starts, robot statuses only from the roster's nodes
    roster_file: str = ""  # amphi run's roster of participants (amphi_ros.roster); empty: first come
    start_publishers: str = topics.START_PUBLISHERS  # node names allowed on /formation/start
    command_timeout_s: float = COMMAND_TIMEOUT_S  # realtime, sim s: a robot silent this long gets a zero command
    max_lag_s: float = MAX_LAG_S  # realtime, wall s: this far behind the wall clock the sim skips to the sample due
    wait_timeout_s: float = 120.0  # wall s without every robot (or the start) before giving up, exit 1; 0 = never
    wait_report_s: float = 10.0  # wall s between the lines that say what it still waits for
    # realtime: the robots' cmd_vel heartbeat (docs/design.md §21); a robot silent for longer is counted as held
    cmd_heartbeat_s: float = DEFAULT_HEARTBEAT_S


class SimNode(Node):
    """The simulator. ``scenario``/``mode``/``run_dir`` arguments override the parameters; ``node_options`` go to
    ``rclpy.node.Node``."""

    def __init__(self, scenario: Scenario | None = None, mode: str | None = None, run_dir: str | Path | None = None,
                 *, node_name: str = NODE_NAME, namespace: str | None = None, **node_options: Any) -> None:
        super().__init__(node_name, namespace=namespace or "", **{**NODE_OPTIONS, **node_options})
        self.finished, self.exit_code = False, 0
        self.params = p = declare_parameters(self, SimParams)
        sc = self.scenario = scenario or _load(p.scenario_file)
        self.mode = mode or p.mode
        if self.mode not in MODES:
            raise ScenarioError("mode", f"must be one of {', '.join(MODES)}, got {self.mode!r}")
        for name in ("realtime_factor", "command_timeout_s", "max_lag_s"):
            if not 0.0 < getattr(p, name) < 1e6:
                raise ScenarioError(name, f"must be > 0 (and below 1e6), got {getattr(p, name):g}")
        self.run_dir = Path(run_dir if run_dir is not None else p.run_dir or ".")
        if not 0.0 <= p.cmd_heartbeat_s < float("inf"):
            raise ScenarioError("cmd_heartbeat_s", f"must be >= 0 s, got {p.cmd_heartbeat_s:g}")
        self.loop = SimLoop(sc, self.mode, p.command_timeout_s, p.max_lag_s, cmd_heartbeat_s=p.cmd_heartbeat_s)
        self.roster = Roster(p.roster_file)
        self._hw_slot = {topics.robot_name(sc.ids[i]): b for b, i in enumerate(sc.controlled)}
        self._node_slot = {topics.robot_node(sc.ids[i]): b for b, i in enumerate(sc.controlled)}
        self._marker_every = max(1, round(1.0 / (p.marker_rate_hz * sc.dt))) if p.marker_rate_hz > 0 else 0
        self._scene = Scene(sc, self._marker_every * sc.dt)
        self._subscribe()
        self._cmd_guards, self._event_guards = self._make_guards(p.check_publishers)
        self._start_guard = self._make_start_guard(p)
        self._pub_guards = [*self._cmd_guards, *self._event_guards,
                            *(g for g in (self._start_guard,) if g is not None)]
        self._guard_rotation = GuardRotation(self._pub_guards)
        self.statuses = StatusIntake(self, self.loop, self.roster, self._node_slot, self._hw_slot, p.check_publishers,
                                     self._after_reports, lambda: self.loop.state == RUNNING)
        self._advertise(p.autostart)
        self.status = NodeStatus(self, NODE_NAME, lambda: self.loop.stamp_ns)
        self._unmatched: list[str] = []
        self._rt_timer: Timer | None = None
        self._t0_timer: Timer | None = None  # realtime at 1x: a start whose t0 is still ahead (`amphi start --in`)
        self._sync_since: float | None = None  # realtime on sim time: when it began waiting for the robots to run
        self._finish_deadline = 0.0
        try:
            self._wait = WaitWatch(p.wait_timeout_s, p.wait_report_s)
        except ValueError as exc:
            raise ScenarioError("wait_timeout_s", str(exc)) from None
        wall_timer(self, STATUS_PERIOD_S, self._on_status_timer)

    # ---- wiring ---------------------------------------------------------------------------------------------
    def _subscribe(self) -> None:
        """Event topics before cmd_vel (an event and the command that follows it, ready in the same wake-up, are
        taken in that order; both per-sample topics are read by amphi_msgs_py.rawcdr), then start (then the
        robots' statuses: amphi_ros.status_intake)."""
        sc = self.scenario
        self._event_subs = [subscription(self, Vector3Stamped, topics.event_topic(e.head, e.tail),
                                         partial(self._on_event, edge), qos.event_qos(),
                                         decode=rawcdr.decode_vector3_stamped) for edge, e in enumerate(sc.edges)]
        self._cmd_subs = [subscription(self, TwistStamped, topics.cmd_vel_topic(sc.ids[i]), partial(self._on_cmd, b),
                                       qos.cmd_qos(), decode=rawcdr.decode_twist_stamped)
                          for b, i in enumerate(sc.controlled)]
        self._start_sub = subscription(self, Header, topics.START, self._on_start, qos.latched_qos())

    def _make_guards(self, check: bool) -> tuple[list[PublisherGuard], list[PublisherGuard]]:
        """Inputs only from the roster: cmd_vel from its robot's node, an event from its sensing robot's node."""
        if not check:
            return [], []
        sc, rejects, roster = self.scenario, self.loop.rejects, self.roster
        cmds = [PublisherGuard(self, sub, [topics.robot_node(sc.ids[i])], rejects, partial(self._accept_cmd, b),
                               roster=roster, decode=rawcdr.decode_twist_stamped)
                for b, (i, sub) in enumerate(zip(sc.controlled, self._cmd_subs, strict=True))]
        events = [PublisherGuard(self, sub, [topics.robot_node(e.sensed_by)], rejects,
                                 partial(self._accept_event, edge), hold=EVENT_HOLD, roster=roster,
                                 decode=rawcdr.decode_vector3_stamped)
                  for edge, (e, sub) in enumerate(zip(sc.edges, self._event_subs, strict=True))]
        for g in (*cmds, *events):
            g.attach()
        return cmds, events

    def _make_start_guard(self, p: SimParams) -> PublisherGuard | None:
        """The start only from ``start_publishers``."""
        if not p.check_publishers:
            return None
        start = PublisherGuard(self, self._start_sub, parse_names(p.start_publishers), self.loop.rejects,
                               self._accept_start, roster=self.roster,
                               decode=partial(deserialize_message, message_type=Header))
        start.attach()
        return start

    def _advertise(self, autostart: bool) -> None:
        sc, lockstep = self.scenario, self.mode == "lockstep"
        images = self.loop.images is not None
        # image sensing in lockstep: each perception node answers every /clock with a cloud, so none may be lost
        self._clock_pub = publisher(self, Clock, topics.CLOCK, qos.clock_qos(reliable=images and lockstep))
        self._imu_pubs = [publisher(self, Imu, topics.imu_topic(sc.ids[i]), qos.imu_qos(lockstep))
                          for i in sc.controlled]
        self._cloud_pubs = [] if images else [
            publisher(self, PointCloud2, topics.stereo_topic(sc.ids[i]), qos.stereo_qos(lockstep))
            for i in sc.controlled]
        self._cameras = camera_publishers(self, sc, lockstep) if images else []
        self._sensor_pubs = [*self._cloud_pubs, *(pub for rigs in self._cameras for pair in rigs for c in pair
                                                  for pub in (c.image_pub, c.info_pub))]
        self._pose_pubs = [publisher(self, PoseStamped, topics.pose_topic(i), qos.pose_qos()) for i in sc.ids]
        self._pose_watched: list[int] = []  # the poses someone subscribes (_watch_poses: not asked every sample)
        self._links_pub = publisher(self, Float64MultiArray, topics.LINKS, qos.latched_qos())
        self._marker_pub = publisher(self, MarkerArray, topics.MARKERS, qos.markers_qos())
        self._start_pub = publisher(self, Header, topics.START, qos.latched_qos()) if autostart else None

    # ---- readiness and start -------------------------------------------------------------------------------
    def unmatched(self) -> list[str]:
        """What the sim still waits for: a subscriber on every stereo topic, a publisher on every cmd_vel and event
        topic, and a status on /diagnostics from every controlled robot (for the final event count check)."""
        missing = [pub.topic_name for pub in self._sensor_pubs if pub.get_subscription_count() < 1]
        missing += [s.topic_name for s in (*self._cmd_subs, *self._event_subs) if s.get_publisher_count() < 1]
        missing += [f"{g.topic}(foreign:{','.join(g.foreign)})" for g in self._pub_guards if not g.refresh()]
        states = self.loop.robot_state
        return missing + [f"{topics.DIAGNOSTICS}:{hw}" for hw, b in self._hw_slot.items() if not states[b]]

    def _on_start(self, msg: Header) -> None:
        if self._start_guard is None or self._start_guard.admit(msg):
            self._accept_start(msg)

    def _accept_start(self, msg: Header) -> None:
        t0_ns, name = start_from_msg(msg)
        if name != self.scenario.name:
            self.loop.rejects.add(BAD_FRAME)
            return
        if self.loop.t0_ns is None:
            self.loop.t0_ns = t0_ns
            self._maybe_begin()

    def _maybe_begin(self) -> None:
        loop = self.loop
        if loop.state == WAITING:
            self._unmatched = self.unmatched()
            if self._unmatched:
                return
            loop.state = READY
            self._publish_status()
        if loop.state != READY:
            return
        if loop.t0_ns is None:
            if self._start_pub is not None and all(s == "ready" for s in loop.robot_state):
                t0_ns = start_time_ns(self.mode, self.params.realtime_factor, self.get_clock().now().nanoseconds)
                self._start_pub.publish(start_msg(t0_ns, self.scenario.name))  # received back through _on_start
                self._start_pub = None  # once
            return
        if self._t0_ahead(loop.t0_ns) or self._robots_starting():
            return
        sample = loop.begin()
        self._watch_poses()
        if self.mode != "lockstep":  # the robots' statuses are not needed until the end: a flood must not reach us
            self.statuses.close()
        if wall_clock(self.mode, self.params.realtime_factor):  # sample k is due at t0 + k·dt on the system clock
            loop.pace(loop.t0_ns / 1e9, 1.0)
        else:
            loop.pace(time.perf_counter(), self.params.realtime_factor)
        self._publish_status()
        self._publish_sample(sample)
        if self.mode != "lockstep":
            self._rt_timer = wall_timer(self, self.scenario.dt / self.params.realtime_factor, self._on_realtime_tick)

    def _robots_starting(self) -> bool:
        """Realtime on sim time: True while a controlled robot has not yet reported that it runs (has taken the
        start), for at most START_SYNC_S. The sim's clock starts with its first sample, so this wait costs no sample;
        without it a robot whose start arrives later than the sim's (each node matches the start's writer in its own
        time) misses its first samples (seen: 15 at 2x) and its transient is not the batch engine's. On the system
        clock t0 is fixed by the sender and lockstep waits for every command anyway."""
        loop = self.loop
        if self.mode == "lockstep" or wall_clock(self.mode, self.params.realtime_factor):
            return False
        waiting = loop.not_running()
        if not waiting:
            return False
        now = time.monotonic()
        if self._sync_since is None:
            self._sync_since = now
        if now - self._sync_since < START_SYNC_S:
            return True
        names = ", ".join(topics.robot_node(self.scenario.ids[self.scenario.controlled[b]]) for b in waiting)
        self.get_logger().warning(f"{names} had not reported running {START_SYNC_S:g} s after the start: the clock "
                                  "starts without them (they miss the samples until their start arrives)")
        return False

    def _t0_ahead(self, t0_ns: int) -> bool:
        """On the system clock, a start for a t0 still ahead waits for it (a one-shot timer); True while it waits."""
        if not wall_clock(self.mode, self.params.realtime_factor):
            return False
        ahead_s = (t0_ns - time.time_ns()) / 1e9
        if ahead_s <= 0.0:
            return False
        if self._t0_timer is None:
            def due() -> None:
                assert self._t0_timer is not None
                self._t0_timer.cancel()
                self.destroy_timer(self._t0_timer)
                self._t0_timer = None
                self._maybe_begin()

            self._t0_timer = wall_timer(self, ahead_s, due)
        return True

    # ---- stepping --------------------------------------------------------------------------------------------
    def _publish_sample(self, s: Sample) -> None:
        """Reshape (if due), /clock = t_k, every robot's IMU reading (to robots that read one) and stereo cloud,
        ground truth, markers (reduced rate)."""
        loop, stamp_ns = self.loop, self.loop.stamp_ns
        if s.reshape is not None:
            self._links_pub.publish(links_msg(s.reshape.states))
            # lockstep: every robot applies it from its next sample, so it must have it before the clouds below
            if self.mode == "lockstep" and not await_acked(self._links_pub):
                self.get_logger().warning("a reader of /formation/links had not acknowledged the reshape in time")
        if self._clock_pub.get_subscription_count():  # observers only: skip the work when nobody listens
            self._clock_pub.publish(clock_msg(stamp_ns))
        for b, imu_pub in enumerate(self._imu_pubs):
            if imu_pub.get_subscription_count():
                imu_pub.publish(rawcdr.encode_imu(stamp_ns, loop.frames[b], s.imu[b], loop.imu_variance))
        ids = np.asarray(self.scenario.ids, dtype=np.int64)
        for b, pub in enumerate(self._cloud_pubs):
            seen = s.valid[b]
            pub.publish(rawcdr.encode_cloud(stamp_ns, loop.frames[b], ids[seen], s.rel[b, seen]))  # = points_to_cloud
        if s.images is not None:
            publish_images(self._cameras, s.images, stamp_ns)
        if self._pose_watched:
            yaws = self.scenario.yaws()
            yaws[self.scenario.controlled] = loop.yaw
            for j in self._pose_watched:
                self._pose_pubs[j].publish(pose_stamped(stamp_ns, loop.p[j], yaws[j]))
        if self._marker_every and s.k % self._marker_every == 0 and self._marker_pub.get_subscription_count():
            self._marker_pub.publish(self._scene.update(loop.p, loop.lit, loop.target, stamp_ns))
            loop.lit[:] = False

    def _step(self, nxt: Sample | None) -> None:
        if nxt is not None:
            self._publish_sample(nxt)
            return
        if self._rt_timer is not None:  # the last sample is integrated: wait for the robots' final counts
            self._rt_timer.cancel()
            self.destroy_timer(self._rt_timer)
            self._rt_timer = None
        assert self.loop.t0_ns is not None
        self.statuses.open()  # the robots' final statuses
        self._clock_pub.publish(clock_msg(sample_time_ns(self.loop.N, self.loop.t0_ns, self.scenario.dt)))
        self._finish_deadline = time.monotonic() + self.params.finish_timeout_s
        self._try_finish()

    def _on_cmd(self, b: int, msg: TwistStamped) -> None:
        if not self._cmd_guards or self._cmd_guards[b].admit(msg):
            self._accept_cmd(b, msg)

    def _accept_cmd(self, b: int, msg: TwistStamped) -> None:
        if self.loop.command(b, stamp_to_ns(msg.header.stamp), msg.header.frame_id, twist_linear_to_np(msg),
                             twist_angular_z(msg)):
            self._step(self.loop.integrate())

    def _on_realtime_tick(self) -> None:
        if self.loop.state == RUNNING:
            now = time.time() if wall_clock(self.mode, self.params.realtime_factor) else time.perf_counter()
            skipped = self.loop.skipped
            self._step(self.loop.realtime_tick(now))
            if self.loop.skipped > skipped:
                self.get_logger().warning(f"{self.loop.skipped - skipped} samples behind the wall clock (the sim was "
                                          f"stopped or starved): integrated them unpublished, on at sample "
                                          f"{self.loop.k}")

    # ---- events and robot reports ---------------------------------------------------------------------------
    def _on_event(self, edge: int, msg: Vector3Stamped) -> None:
        if not self._event_guards or self._event_guards[edge].admit(msg):
            self._accept_event(edge, msg)

    def _accept_event(self, edge: int, msg: Vector3Stamped) -> None:
        self.loop.event(edge, stamp_to_ns(msg.header.stamp), msg.header.frame_id, vector3_to_np(msg))

    def _after_reports(self) -> None:
        """Robot statuses were read: the end may be complete, or every robot ready."""
        if self.loop.state == FINISHING:
            self._try_finish()
        elif self.loop.state in (WAITING, READY):
            self._maybe_begin()

    def _try_finish(self) -> None:
        complete = self.loop.events_complete()
        if not complete and time.monotonic() < self._finish_deadline:
            return
        if not complete:
            self.get_logger().warning(f"robots reported {self.loop.robot_events.tolist()} events, the sim counted "
                                      f"{self.loop.received.tolist()}: the summary may miss events")
        self.write_outputs(complete)
        self.loop.state = DONE
        self._publish_status()
        self.finished = True

    def write_outputs(self, events_complete: bool = True, samples: int | None = None) -> Path:
        """summary.json, positions.npy, events.npy in ``run_dir`` over the first ``samples`` samples (default: the
        whole run); returns the summary path."""
        result = self.loop.result(samples)
        result.summary = self.loop.summary(events_complete, self.intruders(), samples)
        if samples is not None:
            result.summary.extra["interrupted_at_sample"] = samples
        return result.save(self.run_dir)

    def interrupted(self) -> None:
        """SIGINT/SIGTERM: a run that had started leaves the outputs of the samples it integrated (nothing lost on
        Ctrl-C; ``amphi run`` prints their table); ``summary.extra.interrupted_at_sample`` says where it stopped."""
        loop = self.loop
        if self.finished or loop.state not in (RUNNING, FINISHING) or loop.integrated == 0:
            return
        path = self.write_outputs(events_complete=False, samples=loop.integrated)
        print(f"sim: interrupted after {loop.integrated} of {loop.N} samples; wrote {path} and the trajectory so far",
              file=sys.stderr)

    # ---- diagnostics ----------------------------------------------------------------------------------------
    def _watch_poses(self) -> None:
        """Which ground-truth poses have a subscriber (observers only): asked at the start and every status tick
        instead of n times a sample (a subscriber that comes mid-run misses at most one tick of poses)."""
        self._pose_watched = [j for j, pub in enumerate(self._pose_pubs) if pub.get_subscription_count()]

    def _on_status_timer(self) -> None:
        loop = self.loop
        self._watch_poses()
        early = loop.state in (WAITING, READY)
        if early:
            if loop.state == READY:  # (WAITING refreshes every guard) releases a start held until its sender is named
                self._guard_rotation.tick()
            self._maybe_begin()
            if loop.state in (WAITING, READY) and self._watch_wait():
                return
        elif loop.state == RUNNING:
            self._guard_rotation.tick()  # catches a publisher that replaced an expected one (same matched count)
            stalled = time.monotonic() - loop.last_progress
            if loop.lockstep and stalled > self.params.lockstep_timeout_s:
                self.get_logger().error(f"lockstep stalled at sample {loop.k}: no cmd_vel from robots "
                                        f"{loop.waiting_for()} for {stalled:.1f} s")
                loop.state = FAILED
                self.exit_code, self.finished = 1, True
                self._publish_status()
                return
        elif loop.state == FINISHING:
            self._try_finish()
        if loop.state != FINISHING and self.status.due(early):
            self._publish_status()

    def _peers(self) -> dict[str, str]:
        """Topic -> who is behind it, for the lines that say what the sim waits for."""
        sc = self.scenario
        peers = {topics.START: "the start: amphi run (or --autostart once every robot is ready)"}
        for i in sc.controlled:
            rid = sc.ids[i]
            node = topics.robot_node(rid)
            peers[topics.stereo_topic(rid)] = f"a subscriber: robot {rid}'s node {node}"
            peers[topics.cmd_vel_topic(rid)] = f"a publisher: robot {rid}'s node {node}"
            peers[f"{topics.DIAGNOSTICS}:{topics.robot_name(rid)}"] = f"the status of robot {rid}'s node {node}"
        for e in sc.edges:
            peers[topics.event_topic(e.head, e.tail)] = f"a publisher: robot {e.sensed_by}'s node"
        return peers

    def _watch_wait(self) -> bool:
        """Say every wait_report_s what is missing; after wait_timeout_s without its peers give up (exit 1); once they
        are all there it waits for the start as long as it takes. Whether it gave up."""
        missing = self._unmatched if self.loop.state == WAITING else [topics.START]
        if self.loop.state == WAITING and self._wait.expired():
            self.get_logger().error(describe_wait("the sim", missing, self._peers(), self._wait.waited_s())
                                    + " Giving up (wait_timeout_s).")
            self.loop.state = FAILED
            self.exit_code, self.finished = 1, True
            self._publish_status()
            return True
        if self._wait.report_due():
            self.get_logger().warning(describe_wait("the sim", missing, self._peers(), self._wait.waited_s()))
        return False

    def status_values(self) -> dict[str, object]:
        values = self.loop.status_values()
        if self.loop.state == WAITING:
            values["unmatched"] = " ".join(self._unmatched)
        if intruders := self.intruders():
            values["intruders"] = " ".join(intruders)
        return values

    def intruders(self) -> list[str]:
        """``topic<-node`` of every intruder the sim's guards saw."""
        return [*intruder_report(self._pub_guards).split(), *self.statuses.intruders()]

    def _publish_status(self) -> None:
        self.status.publish(self.status_values(), ERROR if self.loop.state == FAILED else OK)

    def markers(self, stamp_ns: int) -> MarkerArray:
        """The scene now (robots, edges lit since the last call, target formation)."""
        out = self._scene.update(self.loop.p, self.loop.lit, self.loop.target, stamp_ns)
        self.loop.lit[:] = False
        return out


def _load(scenario_file: str) -> Scenario:
    if not scenario_file:
        raise ScenarioError("scenario_file", "parameter required (path of the scenario YAML)")
    return load_scenario(scenario_file)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m amphi_ros.sim_node --ros-args --params-file F``."""
    return run_node(SimNode, argv)


if __name__ == "__main__":
    sys.exit(main())
