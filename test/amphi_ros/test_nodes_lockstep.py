"""A lockstep ROS run (1 sim + n robot processes on localhost) equals the batch engine bit for bit.

The test plays the orchestrator: it waits for every node's ``ready`` diagnostics, then publishes the latched
``/formation/start``, and waits for the sim to write its summary and exit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from amphi_cli.common import stop_processes
from amphi_cli.orchestrator.dds import pick_domain_id
from amphi_formation.actuation import DEFAULT_HEARTBEAT_S
from amphi_formation.scenario import Scenario, load_scenario
from amphi_msgs_py import qos, topics
from amphi_msgs_py.convert import start_msg
from amphi_ros.params import START_LEAD_NS, node_params, start_time_ns, write_params
from amphi_sim.engine import run_batch
from conftest import CONFIG

SIM = topics.sim_node()
READY_TIMEOUT_S = 60.0
RUN_TIMEOUT_S = 240.0


@dataclass
class Observed:
    """Messages seen on one topic."""

    count: int = 0
    last: object | None = None

    def add(self, msg: object) -> None:
        self.count += 1
        self.last = msg


def ros_env(domain_id: int) -> dict[str, str]:
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain_id))


def stop(procs: list[subprocess.Popen[bytes]]) -> dict[int, str]:
    """SIGINT (one process at a time), then SIGTERM, then SIGKILL, by PID; returns pid -> what ended it, and when."""
    return stop_processes(procs, grace_s=10.0)


@contextmanager
def orchestrator_node(domain_id: int) -> Iterator[tuple[Node, SingleThreadedExecutor, dict[str, str],
                                                        dict[str, dict[str, str]]]]:
    """A node in this process on the run's domain; yields (node, executor, latest state per status name,
    latest values per status name)."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # this process's participant too (docs/design.md §14)
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node("amphi_test_orchestrator", context=context)  # amphi_*: may send the start (start_publishers)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    states: dict[str, str] = {}
    values: dict[str, dict[str, str]] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for status in msg.status:
            values[status.name] = {kv.key: kv.value for kv in status.values}
            if "state" in values[status.name]:
                states[status.name] = values[status.name]["state"]

    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, qos.diagnostics_qos())
    try:
        yield node, executor, states, values
    finally:
        executor.shutdown(timeout_sec=0.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def run_lockstep(sc: Scenario, scenario_file: Path, run_dir: Path, profile_dir: Path | None = None,
                 mode: str = "lockstep", sim_params: dict[str, object] | None = None,
                 observed: dict[str, Observed] | None = None, realtime_factor: float = 1.0,
                 robot_params: dict[str, object] | None = None
                 ) -> tuple[dict[str, float], dict[str, dict[str, str]]]:
    """Run the scenario as processes; returns timings and every node's last diagnostics values.

    Raises AssertionError with the node logs on failure. With ``profile_dir`` every node runs under cProfile and
    writes ``<profile_dir>/<node>.prof``; ``mode``, ``realtime_factor`` and ``sim_params`` (extra sim parameters)
    serve realtime runs.
    ``observed``: topics to subscribe before the nodes start (type and QoS from ``amphi_msgs_py.topics.all_topics``),
    filled with their message count and last message.
    """
    domain_id = pick_domain_id()
    env = ros_env(domain_id)
    cmds = {SIM: ["-m", "amphi_ros.sim_node", "--ros-args", "--params-file",
                     str(write_params(run_dir / "params" / "sim.yaml", SIM,
                                      {**node_params(scenario_file, None, mode, run_dir, realtime_factor),
                                       **(sim_params or {})}))]}
    for i in sc.controlled:
        rid = sc.ids[i]
        name = topics.robot_node(rid)
        params = write_params(run_dir / "params" / f"robot{rid}.yaml", name,
                              {**node_params(scenario_file, rid, mode, run_dir, realtime_factor),
                               **(robot_params or {})})
        cmds[name] = ["-m", "amphi_ros.robot_node", "--ros-args", "--params-file", str(params),
                      "-r", f"__ns:=/{topics.robot_name(rid)}"]
    procs: dict[str, subprocess.Popen[bytes]] = {}
    stems = {name: name.strip("/").replace("/", "_") for name in cmds}
    logs = {name: run_dir / f"{stem}.log" for name, stem in stems.items()}
    for name, args in cmds.items():
        prefix = ["-m", "cProfile", "-o", str(profile_dir / f"{stems[name]}.prof")] if profile_dir else []
        cmds[name] = [sys.executable, *prefix, *args]

    def failure(what: str) -> str:
        text = [what]
        for name, proc in procs.items():
            text.append(f"--- {name} (rc {proc.poll()}):\n{logs[name].read_text()[-3000:]}")
        return "\n".join(text)

    try:
        with orchestrator_node(domain_id) as (node, executor, states, values):
            es = sc.edge_set
            edges = [(sc.ids[h], sc.ids[t]) for h, t in zip(es.heads.tolist(), es.tails.tolist(), strict=True)]
            for spec in topics.all_topics(sc.ids, edges, lockstep=mode == "lockstep"):
                if observed is not None and spec.name in observed:
                    node.create_subscription(spec.msg_type, spec.name, observed[spec.name].add, spec.qos)
            t_spawn = time.monotonic()
            for name, cmd in cmds.items():
                with logs[name].open("wb") as log:
                    procs[name] = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
            deadline = time.monotonic() + READY_TIMEOUT_S
            while not all(states.get(name) == "ready" for name in cmds):
                assert time.monotonic() < deadline, failure(f"not ready after {READY_TIMEOUT_S} s: {states}")
                assert all(p.poll() is None for p in procs.values()), failure("a node exited before the start")
                executor.spin_once(timeout_sec=0.05)
            t_ready = time.monotonic()
            start_pub = node.create_publisher(Header, topics.START, qos.latched_qos())
            start = start_msg(start_time_ns(mode, realtime_factor, time.time_ns()), sc.name)
            start_pub.publish(start)
            sim = procs[SIM]
            deadline = time.monotonic() + RUN_TIMEOUT_S
            resend = time.monotonic() + 2.0
            while sim.poll() is None:
                assert time.monotonic() < deadline, failure(f"the sim did not finish in {RUN_TIMEOUT_S} s")
                executor.spin_once(timeout_sec=0.05)
                # the same start again while the sim still waits for it: once in a loaded suite run the sim never
                # took the first (held while this node's participant was unnamed on the graph, and no refresh came
                # while the sim was ready: fixed in the guard; kept as a margin that costs nothing)
                if states.get(SIM) == "ready" and time.monotonic() > resend:
                    start_pub.publish(start)
                    resend = time.monotonic() + 2.0
            t_done = time.monotonic()
            while not all(states.get(name) == "done" for name in cmds if name != SIM):  # robots' final counts
                assert time.monotonic() < t_done + 5.0, failure(f"robots not done: {states}")
                executor.spin_once(timeout_sec=0.05)
            assert sim.returncode == 0, failure(f"the sim exited with {sim.returncode}")
            assert all(p.poll() is None for name, p in procs.items() if name != SIM), failure("a robot died")
    finally:
        ended = stop(list(procs.values()))
    for name, proc in procs.items():
        if name != SIM:
            assert proc.returncode == 0, failure(f"{name} exited with {proc.returncode}: {ended.get(proc.pid)}")
    return {"ready_s": t_ready - t_spawn, "run_s": t_done - t_ready}, dict(values)


def assert_equals_batch(sc: Scenario, run_dir: Path) -> dict[str, object]:
    batch = run_batch(sc)
    ros = json.loads((run_dir / "summary.json").read_text())
    extra = ros.pop("extra")
    expected = json.loads(batch.summary.to_json())
    expected.pop("extra")
    events = np.load(run_dir / "events.npy")
    differ = np.flatnonzero((events != batch.events).any(axis=1))
    # where the run left the batch engine's (the sample, and the reshapes' samples) says which input came late
    assert differ.size == 0, (f"events differ from sample {differ[0]} on ({differ.size} samples); reshapes at "
                              f"{sorted(sc.reshape_at)}", extra)
    assert [e["events"] for e in ros["edges"]] == [e.events for e in batch.summary.edges]
    assert [r["updates"] for r in ros["robots"]] == [r.updates for r in batch.summary.robots]
    assert [r["reduction"] for r in ros["robots"]] == [r.reduction for r in batch.summary.robots]
    np.testing.assert_array_equal(events, batch.events)
    positions = np.load(run_dir / "positions.npy")
    np.testing.assert_allclose(positions[-1], batch.positions[-1], rtol=0.0, atol=1e-9)
    np.testing.assert_array_equal(positions, batch.positions)  # in fact bit-identical
    assert ros == expected
    assert extra["events_complete"] is True
    assert extra["rejected_inputs"] == {}
    return extra


def assert_clean(diagnostics: dict[str, dict[str, str]]) -> None:
    """No node rejected an input, no robot missed a sample or applied a remote event late, or at once as a latched
    last value (no robot restarted here: such an event came before the head's start and belongs to its next sample)."""
    for name, values in diagnostics.items():
        assert values["rejected"] == "0", (name, values)
        if name != SIM:
            assert values["late_remote_events"] == "0" and values["held_samples"] == "0", (name, values)
            assert values["recovered_events"] == "0", (name, values)


def scenario_variant(tmp_path: Path, base: str, overrides: dict[str, object]) -> tuple[Scenario, Path]:
    """The base scenario with overrides, written to a file the nodes can load."""
    sc = load_scenario(CONFIG / base, overrides)
    path = tmp_path / f"{sc.name}_variant.yaml"
    path.write_text(yaml.safe_dump(sc.raw, sort_keys=False))
    return load_scenario(path), path


@pytest.mark.timeout(300)
def test_lockstep_paper_fig8_equals_batch(tmp_path: Path, record_property: pytest.RecordProperty) -> None:
    """With event-driven actuation on (``cmd_heartbeat_s``, docs/design.md §21) the lockstep run is the batch
    engine's bit for bit: lockstep answers every sample (the sim's clock), and each robot's gate sees exactly the
    command changes the batch engine counts."""
    scenario_file = CONFIG / "paper_fig8.yaml"
    sc = load_scenario(scenario_file)
    timing, diagnostics = run_lockstep(sc, scenario_file, tmp_path,
                                       robot_params={"cmd_heartbeat_s": DEFAULT_HEARTBEAT_S})
    assert_clean(diagnostics)
    extra = assert_equals_batch(sc, tmp_path)
    batch = run_batch(sc).summary
    for i, robot in zip(sc.controlled, batch.robots, strict=True):
        values = diagnostics[topics.robot_node(sc.ids[i])]
        assert int(values["command_changes"]) == robot.command_changes, (sc.ids[i], values)
        assert int(values["commands_sent"]) == sc.samples  # the per-sample handshake
    record_property("ready_s", round(timing["ready_s"], 2))
    record_property("sim_per_wall", extra["sim_per_wall"])


# A reshape at run time (sim -> /formation/links -> robots) and an edge sensed by a robot other than its head
# (its events travel robot 1 -> robot 3 over the network and apply at the head's next sample).
RESHAPE_AND_REMOTE = {
    "edges[1].sensed_by": 1,
    "formation.schedule": [{"time": 12.0, "states": [["3*pi/4", "sqrt(2)"], ["pi/2", 1.5], ["pi/4", "sqrt(2)"],
                                                    [0.0, 1.0]]}],
}


# Robots that turn (docs/design.md §16, §17): robot 3 starts facing away from robot 2, searches by turning, loses and
# re-acquires its edge; every robot reads a noisy, biased IMU (/robot{i}/imu) and sends its turn rate on cmd_vel.
TURNING_IMU = {"robots[2].yaw": 0.0, "duration": 10.0}


@pytest.mark.timeout(300)
@pytest.mark.parametrize(("base", "overrides"), [
    pytest.param("stereo_triangle.yaml", {}, id="stereo-noise-fov-yaw"),
    pytest.param("paper_fig8.yaml", RESHAPE_AND_REMOTE, id="reshape-and-remote-event"),
    pytest.param("stereo_heading.yaml", TURNING_IMU, id="imu-heading-turn-lost-edge"),
])
def test_lockstep_variants_equal_batch(tmp_path: Path, base: str, overrides: dict[str, object]) -> None:
    sc, path = scenario_variant(tmp_path, base, overrides)
    _, diagnostics = run_lockstep(sc, path, tmp_path)
    assert_clean(diagnostics)
    assert_equals_batch(sc, tmp_path)
    if sc.heading.control:  # the headings too, and robot 3 really turned, lost its edge and took it up again
        batch = run_batch(sc)
        yaws = np.load(tmp_path / "yaws.npy")
        assert batch.yaws is not None and yaws.tobytes() == batch.yaws.tobytes()
        assert yaws[-1, 2] != yaws[0, 2]
        robot3 = diagnostics[topics.robot_node(3)]
        assert robot3["heading_source"] == "imu" and int(robot3["edges_reacquired"]) >= 1, robot3


@pytest.mark.timeout(300)
@pytest.mark.parametrize("redrive", [True, False])
def test_realtime_remote_event_redrives_the_head(tmp_path: Path, redrive: bool) -> None:
    """Realtime at 1x (every node on the system clock, t0 = the system time at the start) with edge 3 <- 2 sensed
    by robot 1: the head re-drives its thrusters on each remote event (the sim takes the second command of a sample
    as a replacement: nothing rejected); with ``redrive_on_event`` off it waits for its next sample. Both converge
    like the batch engine."""
    src = load_scenario(CONFIG / "paper_fig8.yaml", {"edges[1].sensed_by": 1, "duration": 12.0})
    scenario_file = tmp_path / "remote.yaml"
    scenario_file.write_text(yaml.safe_dump(src.raw, sort_keys=False))
    sc = load_scenario(scenario_file)
    _, diagnostics = run_lockstep(sc, scenario_file, tmp_path / "run", mode="realtime",
                                  robot_params={"redrive_on_event": redrive})
    ros = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert ros["extra"]["events_complete"] is True and ros["extra"]["rejected_inputs"] == {}
    head = diagnostics[topics.robot_node(3)]
    # nothing rejected but what a loaded machine makes late (a cloud older than max_measurement_age_s: stale), and
    # that rarely (12 s at 50 Hz: 600 samples)
    for name, v in diagnostics.items():
        reasons = {k: int(c) for k, c in v.items() if k.startswith("rejected.")}
        assert set(reasons) <= {"rejected.stale"} and sum(reasons.values()) <= 30, (name, reasons)
    remote = next(e["events"] for e in ros["edges"] if e["edge"] == "3<-2")
    if redrive:
        assert 1 <= int(head["redrives"]) <= remote  # at most one per remote event (all but the latched first)
    else:
        assert int(head["redrives"]) == 0
    batch = {e.edge: e.final_error_m for e in run_batch(sc).summary.edges}
    for e in ros["edges"]:
        assert abs(e["final_error_m"] - batch[e["edge"]]) < 0.02, (e, batch)


@pytest.mark.timeout(300)
def test_realtime_event_driven_actuation_keeps_the_formation_error(tmp_path: Path) -> None:
    """Realtime paper_tuned (16 s at 2x wall speed), with event-driven actuation (cmd_vel on a change plus the
    heartbeat), time-driven (heartbeat 0: every sample) and event-driven with the studied 5 cm/s deadband
    (docs/design.md §21.1): each near the batch engine's formation error (of the same scenario) within the
    realtime noise (held commands under load); the event-driven robots send about what the batch engine predicts,
    a fraction of the samples, and the deadband's robots about half of that again."""
    src = load_scenario(CONFIG / "paper_tuned.yaml", {"duration": 16.0})
    runs, batches = {}, {}
    for label, heartbeat_s, deadband in (("event-driven", DEFAULT_HEARTBEAT_S, 0.0), ("time-driven", 0.0, 0.0),
                                         ("deadband", DEFAULT_HEARTBEAT_S, 0.05)):
        scenario_file = tmp_path / f"{label}.yaml"
        scenario_file.write_text(yaml.safe_dump({**src.raw, "actuation": {"deadband": deadband}}, sort_keys=False))
        sc = load_scenario(scenario_file)
        batches[label] = run_batch(sc).summary
        run_dir = tmp_path / label
        # 2x, max_lag_s: a loaded machine lags a faster wall clock (time-driven robots are then held more often);
        # skipping samples (and perhaps the last one) is not what this test is about
        run_lockstep(sc, scenario_file, run_dir, mode="realtime", realtime_factor=2.0,
                     robot_params={"cmd_heartbeat_s": heartbeat_s},
                     sim_params={"cmd_heartbeat_s": heartbeat_s, "max_lag_s": 1000.0})
        runs[label] = json.loads((run_dir / "summary.json").read_text())
    # realtime noise: a robot late for its sample is held (more so on a loaded machine); the RMS over the run is
    # dominated by the transient (~1.7 m on the long edges), so its tolerance is relative. The time-driven run is
    # the message-count reference: each of its late commands is a held sample, so under load its RMS moves more
    # (seen: 11 % off the batch engine's at load 2); the claim is the event-driven runs', held to 5 %.
    for label, rel in (("event-driven", 0.05), ("time-driven", 0.15), ("deadband", 0.05)):
        ros, batch = runs[label], batches[label]
        assert ros["extra"]["events_complete"] is True and ros["samples"] == sc.samples
        # every robot ran from sample 0: the sim's clock waits until every robot has the start (a robot that got it
        # 0.15 s after the sim missed its first 15 samples and moved the RMS by 11 %)
        assert "restarted_at_sample" not in ros["extra"], (label, ros["extra"])
        for e, b in zip(ros["edges"], batch.edges, strict=True):
            assert abs(e["rms_error_m"] - b.rms_error_m) < rel * b.rms_error_m + 0.02, (label, e, b, ros["extra"])
            assert abs(e["final_error_m"] - b.final_error_m) < 0.03, (label, e, b, ros["extra"])
        if label != "time-driven":
            for r, b in zip(ros["robots"], batch.robots, strict=True):
                assert b.command_messages is not None and r["command_messages"] <= 1.2 * b.command_messages + 5, \
                    (label, r, b)
    for r, t in zip(runs["event-driven"]["robots"], runs["time-driven"]["robots"], strict=True):
        assert 5 * r["command_messages"] < t["command_messages"], (r, t)  # time-driven: one per sample it ran
    # the deadband holds the APF's small changes back: robots 2 and 3 send about half (batch engine: 64 / 56
    # against 123 / 123 in these 16 s); robot 1, driven by its events, about the same
    plain, banded = runs["event-driven"]["robots"], runs["deadband"]["robots"]
    assert sum(r["command_messages"] for r in banded) < 0.8 * sum(r["command_messages"] for r in plain), (plain, banded)


@pytest.mark.timeout(300)
def test_realtime_imu_heading_turns_finds_and_forms(tmp_path: Path) -> None:
    """Realtime at 1x with IMU heading (best-effort /robot{i}/imu, noise and bias): robot 3 starts facing away from
    robot 2, turns until it sees it and the triangle forms, like the batch engine's run of the same scenario."""
    sc, path = scenario_variant(tmp_path, "stereo_heading.yaml", {"robots[2].yaw": 0.0, "duration": 15.0})
    _, diagnostics = run_lockstep(sc, path, tmp_path, mode="realtime")
    ros = json.loads((tmp_path / "summary.json").read_text())
    assert ros["extra"]["events_complete"] is True
    assert set(ros["extra"]["rejected_inputs"]) <= {"stale", "future"}, ros["extra"]  # late clouds under load only
    robot3 = diagnostics[topics.robot_node(3)]
    assert robot3["heading_source"] == "imu" and int(robot3["edges_reacquired"]) >= 1, robot3
    assert int(robot3["imu_missing_samples"]) < 0.1 * sc.samples, robot3
    yaws = np.load(tmp_path / "yaws.npy")
    assert abs(yaws[-1, 2] - yaws[0, 2]) > 1.5  # it turned towards robot 2 (about 2.7 rad in the batch run)
    batch = run_batch(sc).summary
    assert max(e["final_error_m"] for e in ros["edges"]) < max(0.15, 3 * max(e.final_error_m for e in batch.edges))


@pytest.mark.timeout(300)
def test_realtime_paper_fig8_converges_and_counts(tmp_path: Path) -> None:
    """Realtime (4x wall speed here): not bit-exact, but the formation converges and held/late are reported."""
    scenario_file = CONFIG / "paper_fig8.yaml"
    sc = load_scenario(scenario_file)
    observed = {topics.MARKERS: Observed(), topics.CLOCK: Observed(), topics.pose_topic(4): Observed()}
    _, diagnostics = run_lockstep(sc, scenario_file, tmp_path, mode="realtime", realtime_factor=4.0,
                                  observed=observed)
    ros = json.loads((tmp_path / "summary.json").read_text())
    assert ros["samples"] == sc.samples
    assert ros["extra"]["mode"] == "realtime" and ros["extra"]["events_complete"] is True
    assert set(ros["extra"]["held_commands"]) == {str(sc.ids[i]) for i in sc.controlled}
    assert set(ros["extra"]["late_commands"]) == set(ros["extra"]["held_commands"])
    assert max(e["final_error_m"] for e in ros["edges"]) < 1e-2
    assert ros["min_distance_m"] > sc.apf.r  # realtime on a loaded machine holds commands: only no deep overlap
    for name, values in diagnostics.items():
        assert values["state"] == "done", (name, values)
    # the observer topics are published once someone subscribes: markers ~5 Hz sim time, clock and poses per sample
    assert observed[topics.MARKERS].count > 0.5 * sc.duration * 5
    assert observed[topics.CLOCK].count > 0.5 * sc.samples
    assert observed[topics.pose_topic(4)].count > 0.5 * sc.samples
    markers = observed[topics.MARKERS].last
    assert isinstance(markers, MarkerArray)
    kinds = {(m.ns, m.type) for m in markers.markers}
    assert kinds == {("robots", Marker.SPHERE), ("labels", Marker.TEXT_VIEW_FACING), ("edges", Marker.LINE_LIST),
                     ("targets", Marker.SPHERE), ("trails", Marker.LINE_STRIP)}
    assert len(next(m for m in markers.markers if m.ns == "edges").points) == 2 * sc.m


def test_params_file_is_read_by_rclpy(tmp_path: Path) -> None:
    scenario_file = CONFIG / "paper_fig8.yaml"
    # realtime at 2x: the robots follow the sim's /clock
    path = write_params(tmp_path / "robot2.yaml", topics.robot_node(2),
                        node_params(scenario_file, 2, "realtime", tmp_path, realtime_factor=2.0))
    context = Context()
    rclpy.init(context=context, args=["--ros-args", "--params-file", str(path)], domain_id=pick_domain_id())
    try:
        node = Node(topics.ROBOT_NODE_NAME, namespace=topics.robot_namespace(2), context=context)
        got = {name: node.declare_parameter(name, default).value for name, default in
               (("scenario_file", ""), ("robot_id", 0), ("mode", ""), ("run_dir", ""))}
        assert got == {"scenario_file": str(scenario_file.resolve()), "robot_id": 2, "mode": "realtime",
                       "run_dir": str(tmp_path.resolve())}
        assert node.get_parameter("use_sim_time").value is True
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    with pytest.raises(ValueError, match="mode"):
        node_params(scenario_file, 1, "fast", tmp_path)
    assert node_params(scenario_file, 1, "lockstep", tmp_path)["use_sim_time"] is False
    assert node_params(scenario_file, 1, "realtime", tmp_path)["use_sim_time"] is False  # 1x: the system clock
    assert node_params(scenario_file, None, "realtime", tmp_path, 2.0)["realtime_factor"] == 2.0
    assert "robot_id" not in node_params(scenario_file, None, "lockstep", tmp_path)


def test_start_time_is_the_system_time_only_in_realtime_at_1x() -> None:
    assert start_time_ns("realtime", 1.0, 1_765_000_000_123_456_789) == 1_765_000_000_123_456_789 + START_LEAD_NS
    assert start_time_ns("realtime", 2.0, 1_765_000_000_123_456_789) == 0
    assert start_time_ns("lockstep", 1.0, 1_765_000_000_123_456_789) == 0
