"""``amphi report`` on bags written without ROS processes: a batch run serialized the way the nodes publish it.

The bag carries what a recorded lockstep run carries (start, poses of samples 0..N-1 stamped t_k, body-frame
commands, events, a formation change on /formation/links, its latched copies at the start of every split), so the
rebuilt run must give the batch engine's summary exactly.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rclpy.serialization import serialize_message

from amphi_cli.bagrun import load_run
from amphi_cli.main import main
from amphi_formation.actuation import DEFAULT_HEARTBEAT_S, CommandGate, heartbeat_samples
from amphi_formation.frames import command_to_body
from amphi_formation.metrics import format_table
from amphi_formation.result import RunResult
from amphi_formation.scenario import Scenario, parse_scenario
from amphi_msgs_py import topics
from amphi_msgs_py.convert import (
    clock_msg,
    links_msg,
    pose_stamped,
    sample_time_ns,
    start_msg,
    twist_stamped,
    vector3_stamped,
)
from amphi_ros.bag import BagWriter, TopicSpec
from amphi_ros.record_topics import profile_yaml, scenario_topics
from amphi_ros.recorder_node import REPEATED
from amphi_sim.engine import run_batch
from conftest import CONFIG

RESHAPE_AT_S = 20.0
SCALE = 1.5


def reshaping_scenario_text() -> str:
    """paper_fig8 whose formation grows by 1.5 at t = 20 s (uniform scaling keeps the targets consistent)."""
    raw = yaml.safe_load((CONFIG / "paper_fig8.yaml").read_text())
    sc = parse_scenario((CONFIG / "paper_fig8.yaml").read_text())
    states = [[float(a), SCALE * float(b)] for a, b in sc.link_states()]
    raw["formation"]["schedule"] = [{"time": RESHAPE_AT_S, "states": states}]
    return yaml.safe_dump(raw, sort_keys=False)


def write_bag(path: Path, text: str, result: RunResult, samples: int | None = None,
              rotate_every: int = 700, event_driven: bool = False) -> None:
    """The messages of ``result`` as the recorder stores them (receive time = the newest /clock); ``event_driven``:
    cmd_vel only when a command changes and for the heartbeat, as realtime robots send it (else every sample)."""
    sc = result.scenario
    gate = CommandGate(len(sc.controlled), heartbeat_samples(DEFAULT_HEARTBEAT_S, sc.dt) if event_driven else 0)
    specs = [TopicSpec(t.name, t.type_name, profile_yaml(t.qos)) for t in scenario_topics(sc, "lockstep")]
    yaw_all = sc.yaws()
    yaw = yaw_all[sc.controlled]
    es = sc.edge_set
    reshapes = {r.sample: r.states for r in sc.reshapes}
    with BagWriter(path, specs, {"scenario": text, "amphi_version": "test"}, split_seconds=3600,
                   repeat_latched=list(REPEATED)) as writer:
        written = 0

        def put(topic: str, stamp_ns: int, msg: object) -> None:
            nonlocal written
            writer.write(topic, stamp_ns, serialize_message(msg))
            written += 1
            if written % rotate_every == 0:
                writer.rotate()

        put(topics.START, 0, start_msg(0, sc.name))
        clock = 0
        targets = sc.target_edges()
        for k in range(sc.samples if samples is None else samples):
            t_k = sample_time_ns(k, 0, sc.dt)
            if k in reshapes:
                put(topics.LINKS, clock, links_msg(reshapes[k]))  # published before /clock = t_k
                targets = sc.target_edges(reshapes[k])
            clock = t_k
            put(topics.CLOCK, clock, clock_msg(t_k))
            p = result.positions[k]
            for j, rid in enumerate(sc.ids):
                put(topics.pose_topic(rid), clock, pose_stamped(t_k, p[j], yaw_all[j]))
            delta = p[es.heads] - p[es.tails] - targets
            for l in np.flatnonzero(result.events[k]).tolist():
                e = sc.edges[l]
                put(topics.event_topic(e.head, e.tail), clock,
                    vector3_stamped(t_k, topics.robot_name(e.sensed_by), delta[l]))
            body = command_to_body(result.commands[k], yaw)
            due = gate.due(k, body)
            for b, i in enumerate(sc.controlled):
                rid = sc.ids[i]
                if due[b]:
                    put(topics.cmd_vel_topic(rid), clock, twist_stamped(t_k, topics.base_frame(rid), body[b]))


@pytest.fixture(scope="module")
def reshaping() -> tuple[str, Scenario, RunResult]:
    text = reshaping_scenario_text()
    sc = parse_scenario(text)
    return text, sc, run_batch(sc)


@pytest.fixture(scope="module")
def full_bag(tmp_path_factory: pytest.TempPathFactory, reshaping: tuple[str, Scenario, RunResult]) -> Path:
    text, _sc, result = reshaping
    bag = tmp_path_factory.mktemp("report") / "bag"
    write_bag(bag, text, result)
    return bag


def test_rebuilt_run_equals_the_batch_run(full_bag: Path, reshaping: tuple[str, Scenario, RunResult]) -> None:
    _text, sc, result = reshaping
    run = load_run(full_bag)
    assert run.samples == sc.samples
    np.testing.assert_array_equal(run.positions, result.positions)  # p_N integrated exactly as the sim does
    np.testing.assert_array_equal(run.events, result.events)
    np.testing.assert_allclose(run.commands, result.commands, rtol=0, atol=1e-12)
    assert [c.start for c in run.changes] == [c.start for c in result.changes] == [0, round(RESHAPE_AT_S / sc.dt)]
    for got, want in zip(run.changes, result.changes, strict=True):
        np.testing.assert_array_equal(got.targets, want.targets)
    assert without_messages(run.summary.to_dict()) == without_messages(result.summary.to_dict())
    # a lockstep bag: a command every sample; as many changes as the batch engine's
    assert [r.command_messages for r in run.summary.robots] == [sc.samples] * len(sc.controlled)
    assert [r.command_changes for r in run.summary.robots] == [r.command_changes for r in result.summary.robots]
    assert run.notes == []


def without_messages(summary: dict[str, Any]) -> dict[str, Any]:
    for robot in summary["robots"]:
        robot.pop("command_messages")
    return summary


def test_event_driven_commands_are_held_between_messages(tmp_path: Path,
                                                         reshaping: tuple[str, Scenario, RunResult]) -> None:
    """A realtime bag's cmd_vel comes only at changes and heartbeats (docs/design.md §21): the report holds each
    robot's last command in between, so the run and every metric are the batch engine's, and it counts the
    messages the batch engine predicts."""
    text, sc, result = reshaping
    bag = tmp_path / "bag"
    write_bag(bag, text, result, event_driven=True)
    run = load_run(bag)
    np.testing.assert_array_equal(run.positions, result.positions)
    np.testing.assert_allclose(run.commands, result.commands, rtol=0, atol=1e-12)
    assert run.summary.to_dict() == result.summary.to_dict()
    assert all(r.command_messages is not None and r.command_messages < sc.samples for r in run.summary.robots)


def test_report_command_prints_the_table_and_writes_plots(full_bag: Path, tmp_path: Path,
                                                          reshaping: tuple[str, Scenario, RunResult],
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    _text, sc, result = reshaping
    out = tmp_path / "plots"
    assert main(["report", str(full_bag), "--out", str(out), "--json", str(tmp_path / "s.json")]) == 0
    captured = capsys.readouterr()
    lockstep = result.summary  # the bag holds a command of every sample (a lockstep recording)
    for robot in lockstep.robots:
        robot.command_messages = sc.samples
    assert captured.out == format_table(lockstep) + "\n"
    assert len(list(out.glob(f"{sc.name}_*.png"))) == 7
    assert (tmp_path / "s.json").read_text() == lockstep.to_json()


def test_truncated_bag_is_reported_over_what_it_covers(tmp_path: Path,
                                                       reshaping: tuple[str, Scenario, RunResult]) -> None:
    text, _sc, result = reshaping
    K = 300
    bag = tmp_path / "bag"
    write_bag(bag, text, result, samples=K)
    run = load_run(bag)
    assert run.samples == K
    np.testing.assert_array_equal(run.positions, result.positions[:K + 1])
    np.testing.assert_array_equal(run.events, result.events[:K])
    assert [c.start for c in run.changes] == [0]  # the reshape at sample 400 is after the end
    assert any("covers samples 0..299 of 800" in note for note in run.notes)


def test_bag_without_scenario_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "bag"
    BagWriter(bag, [TopicSpec(topics.START, "std_msgs/msg/Header")], {}).close()
    assert main(["report", str(bag)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no scenario" in err
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert main(["bag", "info", str(tmp_path / "missing")]) == 2
    assert main(["bag", "repair", str(tmp_path / "missing")]) == 2


@pytest.mark.parametrize("recorded", [False, True])
def test_a_run_directory_is_no_bag_and_says_where_its_bag_is(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                             recorded: bool) -> None:
    """What `amphi run --run-dir D` leaves: summary.json, positions.npy, logs/, no bag files; no repair helps."""
    run_dir = tmp_path / "run1"
    (run_dir / "logs").mkdir(parents=True)
    (run_dir / "summary.json").write_text("{}")
    (run_dir / "positions.npy").write_bytes(b"")
    if recorded:
        (run_dir / "params").mkdir()
        (run_dir / "params" / "recorder.yaml").write_text(yaml.safe_dump(
            {topics.recorder_node(): {"ros__parameters": {"bag_dir": str(tmp_path / "the_bag")}}}))
    before = sorted(p.name for p in run_dir.rglob("*"))
    for argv in (["report", str(run_dir)], ["bag", "info", str(run_dir)], ["bag", "repair", str(run_dir)]):
        assert main(argv) == 2
        line = capsys.readouterr().err
        assert line.count("\n") == 1 and f"{run_dir}: not a bag" in line and "repair" not in line, line
        assert "amphi run printed its summary table" in line, line
        assert (f"its bag is {tmp_path / 'the_bag'}" if recorded else "given to --record") in line, line
    assert sorted(p.name for p in run_dir.rglob("*")) == before  # no report/ folder, nothing repaired


def test_only_bag_files_without_metadata_suggest_a_repair(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "bag_0.mcap").write_bytes(b"")
    assert main(["report", str(bag)]) == 2
    line = capsys.readouterr().err
    assert line.count("\n") == 1 and line.endswith(f"metadata.yaml does not exist (amphi bag repair {bag})\n"), line
