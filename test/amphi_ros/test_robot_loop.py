"""The robot's loop without ROS (amphi_ros.robot_loop): fed the simulator's measurements it gives the batch engine's
commands bit for bit; stamps decide which sample a cloud runs and what is stale, future or held."""

from __future__ import annotations

import numpy as np
import pytest

from amphi_formation.actuation import DEFAULT_HEARTBEAT_S
from amphi_formation.frames import command_to_body
from amphi_formation.scenario import Scenario, load_scenario
from amphi_msgs_py.convert import sample_time_ns
from amphi_ros.robot_loop import DONE, RUNNING, RobotLoop, RobotOptions
from amphi_sim.engine import run_batch
from amphi_sim.sensing import make_sensing
from conftest import CONFIG


def loop_of(sc: Scenario, rid: int, mode: str = "lockstep", **options: object) -> RobotLoop:
    loop = RobotLoop(sc, rid, mode, RobotOptions(**options), now_ns=lambda: 0)  # type: ignore[arg-type]
    assert loop.start(0, sc.name) and loop.state == RUNNING
    return loop


def detections(sc: Scenario, rel: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One observer's measurement row as the cloud carries it: ids and body-frame positions of the robots seen."""
    ids = np.asarray(sc.ids, dtype=np.int64)
    return ids[valid], rel[valid]


RESHAPE_EARLY = {"formation.schedule": [{"time": 2.0, "states": [["pi/2", 1], ["pi/2", 2], ["pi/2", 1], [0, 1]]},
                                        {"time": 4.0, "states": [["3*pi/4", "sqrt(2)"], ["pi/2", 1],
                                                                 ["pi/4", "sqrt(2)"], [0, 1]]}]}


@pytest.mark.parametrize(("name", "sets"), [("paper_fig8.yaml", {}), ("stereo_triangle.yaml", {}),
                                           ("crossing.yaml", {"safety.filter": "cbf"}),
                                           ("reshape.yaml", RESHAPE_EARLY),
                                           # the deadband (docs/design.md §21.1) changes what the robots drive
                                           ("paper_tuned.yaml", {"actuation.deadband": 0.05}),
                                           ("crossing.yaml", {"safety.filter": "cbf", "actuation.deadband": 0.05})])
def test_loops_fed_the_sims_measurements_give_the_batch_commands(name: str, sets: dict[str, object]) -> None:
    sc = load_scenario(CONFIG / name, {"duration": 5.0, "allow_gamma_above_bound": True, **sets})
    batch = run_batch(sc)
    if sc.command_deadband:  # it holds commands back: the robots' loops must hold the same ones
        plain = run_batch(load_scenario(CONFIG / name, {"duration": 5.0, "allow_gamma_above_bound": True, **sets,
                                                        "actuation.deadband": 0.0}))
        assert batch.command_changes is not None and plain.command_changes is not None
        assert batch.command_changes.sum() < plain.command_changes.sum()
    sensing = make_sensing(sc)
    loops = [loop_of(sc, sc.ids[i]) for i in sc.controlled]
    yaw = sc.yaws()[sc.controlled]
    for k in range(sc.samples):
        if (reshape := sc.reshape_at.get(k)) is not None:  # /formation/links arrives before the sample's cloud
            assert all(loop.links(reshape.states) for loop in loops)
        rel, valid = sensing.measure(batch.positions[k])
        stamp = sample_time_ns(k, 0, sc.dt)
        for b, loop in enumerate(loops):
            kk, reason = loop.cloud_sample(stamp)
            assert (kk, reason) == (k, None)
            out = loop.run_sample(k, stamp, *detections(sc, rel[b], valid[b]))
            want = command_to_body(batch.commands[k, b:b + 1], yaw[b:b + 1])[0]
            assert out.cmd_body is not None and out.cmd_body.tobytes() == want.tobytes(), (k, b)
            assert sorted(e for e, _ in out.events) == np.flatnonzero(batch.events[k] & (sc.edge_set.sensors ==
                                                                                          sc.controlled[b])).tolist()
    assert all(loop.state == DONE for loop in loops)
    if batch.filtered is not None:  # the safety filter's interventions are counted per robot
        assert [loop.counters.safety_interventions for loop in loops] == batch.filtered.sum(axis=0).tolist()
        assert all(loop.status_values()["safety_interventions"] == loop.counters.safety_interventions for loop in loops)
        assert batch.filtered.any()


def test_stamps_decide_stale_future_and_held_samples() -> None:
    sc = load_scenario(CONFIG / "paper_fig8.yaml", {"allow_gamma_above_bound": True})
    loop = loop_of(sc, 1)
    ids, xyz = np.array([2, 3, 4]), np.array([[0.5, 0.0, 0.0], [0.25, -0.45, 0.0], [6.0, 6.0, 0.0]])
    dt_ns = sample_time_ns(1, 0, sc.dt)
    loop.run_sample(0, 0, ids, xyz)
    assert loop.cloud_sample(0) == (0, "stale")  # a sample already run
    assert loop.cloud_sample(-dt_ns) == (-1, "stale")  # before t0
    assert loop.cloud_sample(3 * dt_ns) == (3, "future")  # lockstep: the sim sends k + 1 only after k's command
    assert loop.cloud_sample(dt_ns) == (1, None)
    rt = loop_of(sc, 1, "realtime")
    rt.run_sample(0, 0, ids, xyz)
    rt.run_sample(4, 4 * dt_ns, ids, xyz)  # realtime: samples 1-3 never arrived: held
    assert rt.counters.held_samples == 3 and rt.status_values()["held_samples"] == 3


def test_a_remote_event_ahead_of_the_head_waits_for_its_next_sample() -> None:
    sc = load_scenario(CONFIG / "paper_fig8.yaml", {"edges[1].sensed_by": 1, "allow_gamma_above_bound": True})
    head = loop_of(sc, 3)  # heads edge 3<-2 (index 1), sensed by robot 1
    value = np.array([0.3, 0.1, 0.0])
    assert head.event(1, sample_time_ns(0, 0, sc.dt), "robot1", value) is None
    assert head.deferred and not head.controller._pending  # the head has not run sample 0 yet
    ids, xyz = np.array([1, 2, 4]), np.array([[-0.25, 0.45, 0.0], [0.25, 0.45, 0.0], [5.75, 6.45, 0.0]])
    head.run_sample(0, 0, ids, xyz)
    assert head.deferred and not head.controller.delta_hat[1].any()  # applies at sample 1, not 0
    head.run_sample(1, sample_time_ns(1, 0, sc.dt), ids, xyz)
    np.testing.assert_array_equal(head.controller.delta_hat[1], value)
    assert head.event(1, 0, "robot2", value) is None and head.rejects.as_dict() == {"bad_frame": 1}


def test_a_remote_event_before_the_heads_start_applies_at_its_next_sample_too() -> None:
    """The sensor got the start first and fired at sample 0 before the head had the start: the head keeps the event
    and, once started, applies it at sample 1 like any other (applied at once, it acted at sample 0: a loaded
    lockstep run left the batch engine from sample 1 on)."""
    sc = load_scenario(CONFIG / "paper_fig8.yaml", {"edges[1].sensed_by": 1, "allow_gamma_above_bound": True})
    head = RobotLoop(sc, 3, "lockstep", RobotOptions(), now_ns=lambda: 0)
    value = np.array([0.3, 0.1, 0.0])
    assert head.event(1, sample_time_ns(0, 0, sc.dt), "robot1", value) is None
    assert head.event(1, 0, "robot2", value) is None and head.rejects.as_dict() == {"bad_frame": 1}  # checked now
    assert not head.deferred and not head.controller.delta_hat[1].any()
    assert head.start(0, sc.name)
    assert [(k, e) for k, e, _ in head.deferred] == [(0, 1)] and head.counters.recovered_events == 0
    ids, xyz = np.array([1, 2, 4]), np.array([[-0.25, 0.45, 0.0], [0.25, 0.45, 0.0], [5.75, 6.45, 0.0]])
    head.run_sample(0, 0, ids, xyz)
    assert not head.controller.delta_hat[1].any()  # not at sample 0
    head.run_sample(1, sample_time_ns(1, 0, sc.dt), ids, xyz)
    np.testing.assert_array_equal(head.controller.delta_hat[1], value)


def test_a_restarted_head_takes_the_latched_events_before_its_start_as_recovered() -> None:
    """A restarted head matches the edge's latched history (10 deep) before the latched start: all of it is kept,
    and at its first sample the events older than that sample are the recovered last values, applied in order; one
    of that very sample waits for the next, as any other."""
    sc = load_scenario(CONFIG / "paper_fig8.yaml", {"edges[1].sensed_by": 1, "allow_gamma_above_bound": True})
    head = RobotLoop(sc, 3, "realtime", RobotOptions(redrive_on_event=False),  # (a re-drive would apply 20 at once)
                     now_ns=lambda: sample_time_ns(20, 0, sc.dt))
    values = {k: np.array([0.1 * k, 0.0, 0.0]) for k in (5, 7, 20)}
    for k, v in values.items():
        assert head.event(1, sample_time_ns(k, 0, sc.dt), "robot1", v) is None
    assert head.start(0, sc.name) and head.counters.recovered_events == 0
    ids, xyz = np.array([1, 2, 4]), np.array([[-0.25, 0.45, 0.0], [0.25, 0.45, 0.0], [5.75, 6.45, 0.0]])
    head.run_sample(20, sample_time_ns(20, 0, sc.dt), ids, xyz)
    assert head.counters.recovered_events == 2 and head.status_values()["first_sample"] == 20
    np.testing.assert_array_equal(head.controller.delta_hat[1], values[7])  # the newest older than sample 20
    head.run_sample(21, sample_time_ns(21, 0, sc.dt), ids, xyz)
    np.testing.assert_array_equal(head.controller.delta_hat[1], values[20])


def test_a_lost_cloud_in_lockstep_still_answers_with_the_held_command() -> None:
    sc = load_scenario(CONFIG / "paper_fig8.yaml", {"allow_gamma_above_bound": True})
    loop = loop_of(sc, 1, drop_measurements=1.0)
    out = loop.run_sample(0, 0, np.array([2]), np.array([[0.5, 0.0, 0.0]]))
    assert out.cmd_body is None and not out.events and loop.held_command_due(out)
    assert loop.counters.dropped_measurements == 1 and loop.last_k == 0


@pytest.mark.parametrize("heartbeat_s", [DEFAULT_HEARTBEAT_S, 0.0])
def test_realtime_sends_a_command_only_when_it_changes_and_its_hold_is_every_samples_command(
        heartbeat_s: float) -> None:
    """Event-driven actuation (docs/design.md §21): a realtime robot sends cmd_vel when its command changed and for
    the heartbeat; holding the last one sent (as the sim and the thrusters do) gives every sample's command of the
    batch engine, and the batch engine's count of the sends is exact. With heartbeat 0 every sample is sent."""
    sc = load_scenario(CONFIG / "paper_tuned.yaml", {"duration": 8.0})
    batch = run_batch(sc)
    sensing = make_sensing(sc)
    loops = [loop_of(sc, sc.ids[i], "realtime", cmd_heartbeat_s=heartbeat_s) for i in sc.controlled]
    yaw = sc.yaws()[sc.controlled]
    held: list[np.ndarray | None] = [None] * len(loops)
    sent = [0] * len(loops)
    longest_silence = 0
    last_sent = [0] * len(loops)
    for k in range(sc.samples):
        rel, valid = sensing.measure(batch.positions[k])
        for b, loop in enumerate(loops):
            out = loop.run_sample(k, sample_time_ns(k, 0, sc.dt), *detections(sc, rel[b], valid[b]))
            assert out.cmd_body is not None
            if out.cmd_due:
                held[b], sent[b] = out.cmd_body, sent[b] + 1
                longest_silence, last_sent[b] = max(longest_silence, k - last_sent[b]), k
            want = command_to_body(batch.commands[k, b:b + 1], yaw[b:b + 1])[0]
            assert held[b] is not None and np.array_equal(held[b], want), (k, b)
    assert [int(loop.status_values()["commands_sent"]) for loop in loops] == sent
    if heartbeat_s:
        assert sent == [r.command_messages for r in batch.summary.robots]
        assert all(s < 0.3 * sc.samples for s in sent)  # most samples change nothing
        assert longest_silence == round(heartbeat_s / sc.dt)
    else:
        assert sent == [sc.samples] * len(loops)
    changes = [int(loop.status_values()["command_changes"]) for loop in loops]
    assert changes == [r.command_changes for r in batch.summary.robots]


def test_lockstep_answers_every_sample() -> None:
    sc = load_scenario(CONFIG / "paper_tuned.yaml", {"duration": 2.0})
    batch = run_batch(sc)
    sensing = make_sensing(sc)
    loop = loop_of(sc, 1)  # lockstep: the sim's clock waits for a command of every sample
    for k in range(sc.samples):
        rel, valid = sensing.measure(batch.positions[k])
        assert loop.run_sample(k, sample_time_ns(k, 0, sc.dt), *detections(sc, rel[0], valid[0])).cmd_due
    assert loop.status_values()["commands_sent"] == sc.samples
