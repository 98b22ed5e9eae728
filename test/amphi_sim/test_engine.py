"""The batch engine against closed forms and the paper scenario's symmetries."""

from __future__ import annotations

import numpy as np
import pytest

from amphi_formation.scenario import Scenario, load_scenario
from amphi_sim.engine import run_batch
from conftest import CONFIG


def periodic_no_apf(**sets: object) -> Scenario:
    return load_scenario(CONFIG / "paper_fig8.yaml",
                         {"trigger.policy": "periodic", "apf.variant": False, **sets})


def test_periodic_without_apf_is_the_affine_map() -> None:
    sc = periodic_no_apf()
    g, ee, dt, omega = sc.graph, sc.target_edges(), sc.dt, sc.omega
    Dbar3 = np.kron(g.in_incidence, np.eye(3))
    DT3 = np.kron(g.incidence.T, np.eye(3))
    p = sc.initial_positions().reshape(-1)
    expected = [p]
    for _ in range(sc.samples):
        p = p - dt * omega * Dbar3 @ (DT3 @ p - ee.reshape(-1))
        expected.append(p)
    result = run_batch(sc)
    np.testing.assert_allclose(result.positions.reshape(sc.samples + 1, -1), np.array(expected), atol=1e-12)
    assert result.events.all()  # periodic: every edge, every sample
    assert all(r.reduction == 0.0 for r in result.summary.robots)


def test_paper_fig8_antisymmetric_edges_fire_together(paper_fig8: Scenario) -> None:
    result = run_batch(paper_fig8)
    # edge 1 = 1<-2, edge 3 = 2<-1: Δe are exact negatives, so ‖δ‖ is identical and so are the events
    np.testing.assert_array_equal(result.events[:, 0], result.events[:, 2])
    assert result.events[0].all()  # every edge fires at its first sample
    s = result.summary
    assert max(e.final_error_m for e in s.edges) < 1e-3
    assert s.min_distance_m > 2 * paper_fig8.apf.r


def test_paper_tuned_converges_and_saves(paper_tuned: Scenario) -> None:
    s = run_batch(paper_tuned).summary
    assert max(e.final_error_m for e in s.edges) < 1e-3
    assert s.min_distance_m > 2 * paper_tuned.apf.r
    assert all(r.reduction > 0.9 for r in s.robots)


def test_reduction_definition_matches_event_log(paper_fig8: Scenario) -> None:
    result = run_batch(paper_fig8)
    heads = paper_fig8.edge_set.heads
    for r, i in zip(result.summary.robots, paper_fig8.controlled, strict=True):
        U = int(result.events[:, heads == i].any(axis=1).sum())
        assert r.updates == U and r.reduction == 1 - U / paper_fig8.samples


def test_table1_order_delays_the_command_one_sample() -> None:
    design = run_batch(periodic_no_apf())
    table1 = run_batch(periodic_no_apf(order="table1"))
    np.testing.assert_array_equal(table1.commands[0], 0.0)  # no event value yet when the first command goes out
    np.testing.assert_allclose(table1.commands[1], design.commands[0], atol=1e-15)


def test_remote_sensing_arrives_one_sample_later() -> None:
    local = run_batch(periodic_no_apf())
    remote = run_batch(periodic_no_apf(**{"edges[1].sensed_by": 1}))  # 3<-2 measured by robot 1
    assert remote.summary.edges[1].sensed_by == 1
    b3 = 2  # robot 3's row among controlled robots
    np.testing.assert_array_equal(remote.commands[0, b3], 0.0)  # the event is still on the wire at k = 0
    assert not np.allclose(remote.positions[-1], local.positions[-1] + 1.0)
    assert max(e.final_error_m for e in remote.summary.edges) < 1e-3
    assert remote.summary.robots[0].event_messages == local.summary.robots[0].event_messages + remote.summary.samples


def test_scripted_linear_target_moves() -> None:
    sc = load_scenario(CONFIG / "paper_tuned.yaml",
                       {"robots[3].path": {"kind": "linear", "velocity": [0.05, 0.0, 0.0]}})
    result = run_batch(sc)
    np.testing.assert_allclose(result.positions[-1, 3], [6.0 + 0.05 * sc.duration, 6.0, 0.0])


def test_reshape_restarts_the_threshold_unless_told_not_to() -> None:
    line = [[np.pi / 2, 1], [np.pi / 2, 2], [np.pi / 2, 1], [0, 1]]
    runs = {}
    for restart in (True, False):
        sc = load_scenario(CONFIG / "paper_tuned.yaml", {"formation.schedule": [{"time": 20.0, "states": line}],
                                                         "formation.restart_threshold": restart})
        assert sc.threshold_origin(1999) == 0 and sc.threshold_origin(2500) == (2000 if restart else 0)
        runs[restart] = run_batch(sc)
    on, off = runs[True], runs[False]
    np.testing.assert_array_equal(on.events[:2000], off.events[:2000])  # the same run up to the reshape
    np.testing.assert_array_equal(on.positions[:2001], off.positions[:2001])
    # after it the restarted threshold (σ at the change) lets δ grow further between events: fewer events than
    # against the old threshold, σe^{-γ·20 s} = 0.05σ, which is 20 times smaller at the change
    after_on, after_off = int(on.events[2000:].sum()), int(off.events[2000:].sum())
    assert 0 < after_on < after_off
    assert max(e.final_error_m for e in on.summary.edges) < 1e-2  # the new shape is still reached
    sc0 = load_scenario(CONFIG / "paper_tuned.yaml", {"formation.schedule": [{"time": 20.0, "states": line}]})
    assert sc0.restart_threshold  # on by default


def test_reshape_schedule_changes_targets() -> None:
    # triangle -> line 2, 1, 3 (1 m spacing) at t = 20 s; link states [alpha, beta] in link order
    line = [[np.pi / 2, 1], [np.pi / 2, 2], [np.pi / 2, 1], [0, 1]]
    sc = load_scenario(CONFIG / "paper_tuned.yaml", {"formation.schedule": [{"time": 20.0, "states": line}]})
    result = run_batch(sc)
    assert len(result.changes) == 2 and result.changes[1].start == 2000
    np.testing.assert_allclose(result.changes[1].targets[:3], [[1, 0, 0], [2, 0, 0], [-1, 0, 0]], atol=1e-12)
    assert max(e.final_error_m for e in result.summary.edges) < 1e-2
    assert result.events[2000].any()  # the new shape fires events at once


@pytest.mark.parametrize("name", ["paper_tuned", "reshape", "stereo_heading"])
def test_streamed_metrics_equal_the_kept_trajectory(name: str) -> None:
    """A run that streams its state metrics (the 10,000-robot path) reports the same summary, events and final
    state, bit for bit, as one that keeps its trajectory."""
    sc = load_scenario(CONFIG / f"{name}.yaml")
    kept, streamed = run_batch(sc, trajectory=True), run_batch(sc, trajectory=False)
    assert streamed.positions is None and streamed.commands is None
    assert streamed.yaws is None and kept.yaws is not None  # the heading history is trajectory too (480 MB there)
    assert kept.positions is not None and streamed.final_positions is not None
    assert np.array_equal(kept.positions[-1], streamed.final_positions)
    assert np.array_equal(kept.events, streamed.events)
    assert kept.summary.to_json() == streamed.summary.to_json()
    with pytest.raises(ValueError, match="kept no trajectory"):
        streamed.trajectory()


@pytest.mark.parametrize("remote, order", [(False, "design"), (True, "design"), (False, "table1"),
                                           (True, "table1")])
def test_a_deadband_holds_the_field_term_but_never_an_event(remote: bool, order: str) -> None:
    """docs/design.md §21.1: with a deadband wider than any command change, a robot's command still changes at every
    sample where its formation term does (an event of an edge it heads: its own, or, sensed by another robot, the
    sample after); in between it changes only while the APF acts (another robot within d0: a change along the
    repulsion is never held), and less often than without the deadband."""
    sets: dict[str, object] = {"duration": 10.0, "actuation.deadband": 10.0, "order": order}
    if remote:
        sets["edges[1].sensed_by"] = 1  # 3 <- 2 sensed by robot 1: robot 3 applies its events a sample late
    sc = load_scenario(CONFIG / "paper_tuned.yaml", sets)
    held = run_batch(sc)
    assert held.commands is not None and held.positions is not None
    es = sc.edge_set
    d = np.linalg.norm(held.positions[:, :, None] - held.positions[:, None, :], axis=3)  # (N+1, n, n)
    np.einsum("kii->ki", d)[:] = np.inf
    plain = run_batch(load_scenario(CONFIG / "paper_tuned.yaml", {**sets, "actuation.deadband": 0.0}))
    assert plain.commands is not None
    for b, i in enumerate(sc.controlled):
        mine = es.heads == i
        # an event sensed elsewhere applies at the next sample; with table1 every event does (the command comes first)
        delay = np.ones(sc.m, dtype=int) if order == "table1" else (es.sensors != es.heads).astype(int)
        updates = np.zeros(sc.samples + 1, dtype=bool)
        updates[0] = True  # the first command
        for edge in np.flatnonzero(mine):
            updates[np.flatnonzero(held.events[:, edge]) + delay[edge]] = True
        updates = updates[:sc.samples]
        changed = np.r_[True, np.any(held.commands[1:, b] != held.commands[:-1, b], axis=1)]
        near = d[:sc.samples, i].min(axis=1) < sc.apf.d0
        assert not np.any(updates & ~changed), sc.ids[i]  # an event is never held
        assert not np.any(changed & ~updates & ~near), sc.ids[i]  # nor anything changed without the APF
        plain_changed = np.r_[True, np.any(plain.commands[1:, b] != plain.commands[:-1, b], axis=1)]
        assert changed.sum() < plain_changed.sum(), sc.ids[i]  # the APF did change the commands in between


def test_ctrl_c_during_the_samples_keeps_those_run() -> None:
    # amphi simulate's Ctrl-C: the result of the samples completed, the same bits as a run of just that many
    sc = load_scenario(CONFIG / "paper_tuned.yaml")
    calls: list[int] = []

    def progress(k: int) -> None:
        calls.append(k)
        if k == 64:
            raise KeyboardInterrupt

    cut = run_batch(sc, trajectory=True, progress=progress)
    assert calls == [0, 16, 32, 48, 64] and cut.samples == 64
    whole = run_batch(load_scenario(CONFIG / "paper_tuned.yaml", {"duration": 64 * sc.dt}), trajectory=True)
    assert whole.samples == 64
    assert np.array_equal(cut.trajectory(), whole.trajectory()) and np.array_equal(cut.events, whole.events)
    assert cut.commands is not None and whole.commands is not None and np.array_equal(cut.commands, whole.commands)
    assert [(e.events, e.final_error_m) for e in cut.summary.edges] == \
        [(e.events, e.final_error_m) for e in whole.summary.edges]


def test_ctrl_c_of_a_streamed_run_or_before_any_sample_is_not_swallowed() -> None:
    sc = load_scenario(CONFIG / "paper_tuned.yaml")

    def at(stop: int):  # type: ignore[no-untyped-def]
        def progress(k: int) -> None:
            if k == stop:
                raise KeyboardInterrupt
        return progress

    with pytest.raises(KeyboardInterrupt):
        run_batch(sc, trajectory=True, progress=at(0))  # no sample done: nothing to keep
    with pytest.raises(KeyboardInterrupt):
        run_batch(sc, trajectory=False, progress=at(32))  # streamed metrics cover whole runs only
