"""Event-driven actuation (amphi_formation.actuation, docs/design.md §21): the gate sends a changed command, the first
one and heartbeats; the batch engine's counter counts exactly what the gate lets through."""

from __future__ import annotations

import numpy as np
import pytest

from amphi_formation.actuation import CommandGate, CommandHold, SendCounter, heartbeat_samples


def test_heartbeat_in_samples() -> None:
    assert heartbeat_samples(0.5, 0.01) == 50
    assert heartbeat_samples(0.5, 0.02) == 25
    assert heartbeat_samples(0.001, 0.01) == 1  # at least one sample
    assert heartbeat_samples(0.0, 0.01) == 0  # every sample (time-driven)


def test_gate_sends_the_first_a_changed_command_and_heartbeats() -> None:
    gate = CommandGate(2, heartbeat=3)
    a, b = np.array([[0.1, 0.0, 0.0], [0.0, -0.0, 0.0]]), np.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert gate.due(0, a).tolist() == [True, True]  # the first command
    assert gate.due(1, b).tolist() == [False, False]  # unchanged (-0.0 == 0.0)
    assert gate.due(2, b, np.array([0.0, 0.2])).tolist() == [False, True]  # a turn rate is part of the command
    assert gate.due(3, b, np.array([0.0, 0.2])).tolist() == [True, False]  # robot 0's heartbeat: 3 samples silent
    assert gate.unchanged(1, b[1], 0.2) and not gate.unchanged(1, b[1], 0.0)
    gate.sent(1, 4, np.zeros(3), 0.0)  # a re-drive between samples restarts the heartbeat
    assert gate.due(6, b, np.array([0.0, 0.0])).tolist() == [True, False]
    assert gate.due(7, b, np.array([0.0, 0.0])).tolist() == [False, True]
    assert gate.messages.tolist() == [3, 4] and gate.changes.tolist() == [1, 3]
    cmd, rate = gate.last(1)
    assert cmd.tolist() == [0.0, 0.0, 0.0] and rate == 0.0


def test_gate_without_heartbeat_sends_every_sample() -> None:
    gate = CommandGate(1, heartbeat=0)
    cmd = np.array([[0.3, 0.1, 0.0]])
    assert all(gate.due(k, cmd)[0] for k in range(5))
    assert gate.messages.tolist() == [5] and gate.changes.tolist() == [1]


@pytest.mark.parametrize("heartbeat", [0, 1, 4, 50])
def test_counter_counts_what_the_gate_sends(heartbeat: int) -> None:
    rng = np.random.default_rng(heartbeat)
    K, B = 400, 5
    levels = rng.integers(0, 3, (K, B)).astype(float)  # commands that stay put for runs of samples
    hold = rng.random((K, B)) < 0.9
    for k in range(1, K):
        levels[k] = np.where(hold[k], levels[k - 1], levels[k])
    cmds = np.zeros((K, B, 3))
    cmds[:, :, 0] = levels
    rates = np.where(rng.random((K, B)) < 0.02, 0.1, 0.0)
    gate, counter = CommandGate(B, heartbeat), SendCounter(B, heartbeat)
    for k in range(K):
        gate.due(k, cmds[k], rates[k])
        counter.add(k, cmds[k], rates[k])
    assert counter.messages(K).tolist() == gate.messages.tolist()
    assert counter.changes.tolist() == gate.changes.tolist()
    if heartbeat > 1:  # (a heartbeat of one sample sends every sample)
        assert (gate.messages < K).all()


@pytest.mark.parametrize("heartbeat", [0, 1, 4])
def test_due_one_is_due_for_one_robot(heartbeat: int) -> None:
    """The robot node's scalar form gives the array form's answers and counts (NaN, -0.0 and rates included)."""
    rng = np.random.default_rng(7 + heartbeat)
    values = np.array([0.0, -0.0, 0.1, 0.2, np.nan])
    arrays, scalars = CommandGate(1, heartbeat), CommandGate(1, heartbeat)
    for k in range(300):
        cmd = values[rng.integers(0, len(values), 3)] if rng.random() < 0.3 else np.array([0.1, 0.0, -0.0])
        rate = float(values[rng.integers(0, 4)])
        assert scalars.due_one(0, k, cmd, rate) == bool(arrays.due(k, cmd[None], rate)[0]), k
        if k % 37 == 0:
            for g in (arrays, scalars):
                g.sent(0, k, np.zeros(3), 0.0)
    assert scalars.messages.tolist() == arrays.messages.tolist()
    assert scalars.changes.tolist() == arrays.changes.tolist()
    np.testing.assert_array_equal(scalars._last, arrays._last)


def test_hold_without_deadband_passes_every_command_as_it_is() -> None:
    hold = CommandHold(2, 0.0)
    u = np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    assert hold.apply(u) is u


def test_hold_keeps_a_command_until_the_new_one_moved_beyond_the_deadband() -> None:
    hold = CommandHold(2, 0.01)
    first = hold.apply(np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]]))
    assert first.tolist() == [[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]]  # the first command is always taken
    near = np.array([[0.106, 0.006, 0.0], [0.0, 0.195, 0.0]])  # 8.5 mm/s and 5 mm/s away: both held
    assert hold.apply(near) is first  # the same object: nothing moved
    moved = hold.apply(np.array([[0.111, 0.0, 0.0], [0.0, 0.199, 0.0]]))  # robot 0 is 11 mm/s away now
    assert moved is not first and moved.tolist() == [[0.111, 0.0, 0.0], [0.0, 0.2, 0.0]]
    assert not moved.flags.writeable  # shared with the caller's next samples
    forced = hold.apply(np.array([[0.111, 0.0, 0.0], [0.0, 0.199, 0.0]]), np.array([False, True]))
    assert forced.tolist() == [[0.111, 0.0, 0.0], [0.0, 0.199, 0.0]]  # a forced robot takes its command
    with pytest.raises(ValueError, match="deadband"):
        CommandHold(1, -0.01)


def test_hold_decides_one_robot_as_it_decides_it_among_many() -> None:
    """A robot node holds its own command (B = 1), the batch engine every robot's: the same decisions, bit for bit."""
    rng = np.random.default_rng(3)
    steps = np.cumsum(rng.normal(0.0, 0.004, (200, 5, 3)), axis=0)
    fleet = CommandHold(5, 0.01)
    alone = [CommandHold(1, 0.01) for _ in range(5)]
    for u in steps:
        together = fleet.apply(u)
        for b, hold in enumerate(alone):
            assert hold.apply(u[b:b + 1]).tobytes() == together[b:b + 1].tobytes()


def test_hold_never_holds_a_change_along_the_repulsion() -> None:
    """A change with a component along ``away`` (the APF's push from a neighbour) goes out however small: a held
    command must not push towards a neighbour harder than the computed one."""
    hold = CommandHold(2, 0.05)
    first = hold.apply(np.zeros((2, 3)))
    away = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    small = np.array([[0.001, 0.0, 0.0], [-0.001, 0.0, 0.0]])  # robot 0 pushes away more, robot 1 less
    second = hold.apply(small, away=away)
    assert second is not first and second.tolist() == [[0.001, 0.0, 0.0], [0.0, 0.0, 0.0]]
    nearby = np.array([[0.003, 0.0, 0.0], [0.0, 0.002, 0.0]])
    assert hold.apply(nearby, away=np.zeros((2, 3))) is second  # no field: the deadband decides, both held
    assert hold.apply(nearby, away=np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])).tolist() == \
        [[0.001, 0.0, 0.0], [0.0, 0.002, 0.0]]  # robot 1's change is along its push, robot 0's across it
