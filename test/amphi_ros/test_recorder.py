"""The recorder in a real lockstep run (sim + robot processes + recorder process on localhost).

* the bag opens with rosbags and, file by file, with the independent ``mcap`` reader + mcap_ros2 decoding every
  message; per-topic counts match the run (poses = samples, events = the summary's events);
* every split after the start opens alone with the latched /formation/start;
* /sim/markers carry spheres of radius r, the edges (lit after events) and the target formation;
* ``amphi report BAG`` prints the run's summary table;
* a SIGKILLed recorder loses at most ~1 s: after ``amphi bag repair`` everything older is read back.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from ros_system import RECORDER, SIM, RosSystem, read_summary
from rosbags.rosbag2 import Reader
from std_msgs.msg import Header

from amphi_cli.orchestrator.dds import pick_domain_id
from amphi_formation.metrics import EdgeMetrics, RobotMetrics, RunSummary, format_table
from amphi_formation.scenario import Scenario, load_scenario
from amphi_msgs_py import qos, topics
from amphi_msgs_py.convert import pose_stamped, sample_index, stamp_to_ns, start_msg
from amphi_ros.bag import bag_info, read_messages
from amphi_ros.bag.typestore import jazzy_typestore
from conftest import CONFIG

SCENARIO = CONFIG / "paper_tuned.yaml"
SPLIT_SECONDS = 1.0
ALLOWED_LOSS_S = 1.3  # one split plus the time to close it, with margin for a loaded machine


def amphi(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "amphi_cli.main", *args], capture_output=True, text=True,
                          timeout=timeout, check=False)


def run_counts(sc: Scenario, summary: dict[str, Any]) -> dict[str, int]:
    """The messages a lockstep run's bag must hold, per topic: one ground-truth pose per sample (t_0 .. t_{N-1}) of
    every robot, a cloud and a command per sample of every controlled robot, each edge's events (the summary's), and
    the sim's 5 Hz (sim time) scene updates."""
    N = sc.samples
    counts = {topics.pose_topic(i): N for i in sc.ids}
    for k in sc.controlled:
        counts[topics.stereo_topic(sc.ids[k])] = counts[topics.cmd_vel_topic(sc.ids[k])] = N
    for edge, metrics in zip(sc.edges, summary["edges"], strict=True):
        counts[topics.event_topic(edge.head, edge.tail)] = metrics["events"]
    counts[topics.MARKERS] = N // round(1.0 / (5.0 * sc.dt))
    return counts


def summary_from_json(d: dict[str, Any]) -> RunSummary:
    """The run's summary.json as a RunSummary without its run-only extras (wall time, mode, ...)."""
    return RunSummary(d["scenario"], d["samples"], d["dt"], [EdgeMetrics(**e) for e in d["edges"]],
                      [RobotMetrics(**r) for r in d["robots"]], d["min_distance_m"], d["min_distance_time_s"],
                      tuple(d["min_distance_pair"]), d["radius_m"])


@dataclass
class Recorded:
    sc: Scenario
    run_dir: Path
    bag: Path
    summary: dict[str, Any]
    recorder_rc: int | None
    timing: dict[str, float]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Recorded]:
    run_dir = tmp_path_factory.mktemp("recorded")
    bag = run_dir / "bag"
    with RosSystem(SCENARIO, run_dir, bag_dir=bag) as system:
        t0 = time.monotonic()
        system.wait_ready()
        t_ready = time.monotonic()
        system.start()
        system.wait_sim()
        t_done = time.monotonic()
        rcs = system.stop(*(n for n in system.procs if n != SIM))
        assert all(rc == 0 for rc in rcs.values()), system.failure(f"exit statuses on SIGINT: {rcs}")
    summary = json.loads((run_dir / "summary.json").read_text())
    yield Recorded(system.sc, run_dir, bag, summary, rcs[RECORDER],
                   {"ready_s": t_ready - t0, "run_s": t_done - t_ready})


def test_bag_is_complete_and_counts_match_the_run(recorded: Recorded, record_property: pytest.RecordProperty) -> None:
    sc, s = recorded.sc, recorded.summary
    record_property("run_s", round(recorded.timing["run_s"], 2))
    info = bag_info(recorded.bag)
    assert not info.unfinished and not info.missing_files and not info.unlisted_files
    assert info.storage_id == "mcap" and info.ros_distro == "jazzy"
    assert len(info.files) >= 2  # split every second
    assert info.custom_data["scenario"] == SCENARIO.read_text()
    assert info.custom_data["amphi_version"]
    counts = {t.name: t.message_count for t in info.topics}
    expected = run_counts(sc, s)
    assert {name: counts.get(name, 0) for name in expected} == expected
    assert counts[topics.CLOCK] > 0 and counts[topics.DIAGNOSTICS] > 0
    # /formation/start: one message, repeated at the start of every later split
    starts = list(read_messages(recorded.bag, [topics.START]))
    assert len({(stamp_to_ns(x.msg.stamp), x.msg.frame_id) for x in starts}) == 1  # type: ignore[attr-defined]
    assert counts[topics.START] == len(starts) <= len(info.files)


def test_bag_opens_with_rosbags(recorded: Recorded) -> None:
    info = bag_info(recorded.bag)
    store = jazzy_typestore()
    per_topic: Counter[str] = Counter()
    with Reader(recorded.bag) as reader:
        assert reader.message_count == info.message_count
        for connection, _timestamp, data in reader.messages():
            store.deserialize_cdr(data, connection.msgtype)
            per_topic[connection.topic] += 1
    assert per_topic == Counter({t.name: t.message_count for t in info.topics if t.message_count})


def test_every_split_decodes_with_the_mcap_reader(recorded: Recorded) -> None:
    info = bag_info(recorded.bag)
    per_topic: Counter[str] = Counter()
    first_start = None
    for index, file_info in enumerate(info.files):
        file_topics: Counter[str] = Counter()
        with (recorded.bag / file_info.name).open("rb") as stream:
            reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
            for _schema, channel, _message, decoded in reader.iter_decoded_messages():
                assert decoded is not None
                file_topics[channel.topic] += 1
            assert {m.name for m in reader.iter_metadata()} == {"rosbag2"}
        assert sum(file_topics.values()) == file_info.message_count
        per_topic.update(file_topics)
        if first_start is None and file_topics[topics.START]:
            first_start = index
        if first_start is not None and file_info.message_count:
            assert file_topics[topics.START] == 1, f"{file_info.name} does not open alone (no /formation/start)"
    assert per_topic == Counter({t.name: t.message_count for t in info.topics if t.message_count})


def test_markers_show_spheres_edges_and_targets(recorded: Recorded) -> None:
    sc = recorded.sc
    lit_seen = 0
    arrays = list(read_messages(recorded.bag, [topics.MARKERS]))
    assert arrays
    for item in arrays:
        markers = item.msg.markers  # type: ignore[attr-defined]
        by_ns: dict[str, list[Any]] = {}
        for mk in markers:
            by_ns.setdefault(mk.ns, []).append(mk)
            assert mk.header.frame_id == topics.WORLD_FRAME
        robots = by_ns["robots"]
        assert sorted(mk.id for mk in robots) == sorted(sc.ids)
        for mk in robots + by_ns["targets"]:
            assert mk.type == 2 and mk.action == 0  # SPHERE, ADD
            assert mk.scale.x == mk.scale.y == mk.scale.z == pytest.approx(2 * sc.apf.r)  # diameter 2r
        (edges,) = by_ns["edges"]
        assert edges.type == 5 and len(edges.points) == 2 * sc.m == len(edges.colors)  # LINE_LIST
        lit_seen += any(c.a == 1.0 for c in edges.colors)  # just fired: opaque (fading to EDGE_ALPHA)
        assert len(by_ns["targets"]) == sc.n
    assert lit_seen >= 1, "no marker array shows an edge lit by an event"


def test_report_prints_the_run_summary_table(recorded: Recorded, tmp_path: Path) -> None:
    out = tmp_path / "plots"
    result = amphi("report", str(recorded.bag), "--out", str(out), "--json", str(tmp_path / "report.json"))
    assert result.returncode == 0, result.stderr
    expected = format_table(summary_from_json(recorded.summary))
    assert result.stdout == expected + "\n"
    got = json.loads((tmp_path / "report.json").read_text())
    run = dict(recorded.summary)
    run.pop("extra")
    got.pop("extra")
    assert got == run
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == sorted(f"{recorded.sc.name}_{k}.png" for k in
                          ("trajectories", "updates", "events", "threshold", "edge_error", "inter_event", "speed"))
    positions = np.load(recorded.run_dir / "positions.npy")
    assert np.isfinite(positions).all()


def test_bag_info_command(recorded: Recorded) -> None:
    result = amphi("bag", "info", str(recorded.bag))
    assert result.returncode == 0, result.stderr
    assert "Storage id:        mcap" in result.stdout
    assert f"Topic: {topics.pose_topic(1)}" in result.stdout
    missing = amphi("bag", "info", str(recorded.run_dir / "nope"))
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1


# ------------------------------------------------------------------------------------------- falling behind

BEHIND_SAMPLES = 80  # how far the frozen recorder falls behind the sim: within every writer's history (100 deep)
FREEZES_FROM = (100, 300, 500)  # the samples at which it is frozen, each time for BEHIND_SAMPLES


def _fall_behind(system: RosSystem, latest: list[int], samples: int) -> int:
    """Freeze the recorder (SIGSTOP) until the sim is ``samples`` samples further on, then continue it; how far it
    fell behind. A recorder frozen inside its shared-memory port's lock holds the sim as well (docs/reliability.md
    "A frozen robot and shared memory"), so then it is let go and frozen again a little later."""
    recorder = system.procs[RECORDER]
    behind = 0
    for _attempt in range(3):
        frozen_at = latest[0]
        os.kill(recorder.pid, signal.SIGSTOP)
        try:
            deadline = time.monotonic() + 5.0
            while latest[0] < frozen_at + samples and time.monotonic() < deadline:
                system.executor.spin_once(timeout_sec=0.05)
        finally:
            os.kill(recorder.pid, signal.SIGCONT)
        behind = latest[0] - frozen_at
        if behind >= samples:
            return behind
        goal = latest[0] + 20
        system.spin_until(lambda goal=goal: latest[0] >= goal, 30.0, "the sim going on")
    return behind


def test_a_recorder_that_falls_behind_the_sim_loses_nothing(tmp_path: Path) -> None:
    """Lockstep does not wait for the recorder, so under load it falls behind the sim (in CI: 11 samples behind;
    a loaded run lost 82 of 975 events and 9 of 200 scene updates from its bag). Its shared-memory port fills while
    it is starved, and a reliable reader gets the messages that did not fit only when it asks for them again, at the
    writer's next heartbeat, and only while the writer's keep-last history still holds them. Here the recorder of a
    lockstep paper_fig8 run (dt 0.05: events on most samples, a scene update every 4th), with the run's Fast DDS
    profile, is frozen three times while the sim runs BEHIND_SAMPLES samples on: the bag has every pose, cloud,
    command, event and scene update of the run. It failed with 10 events and 5 scene updates of history in 4 of 4
    runs, and with Fast DDS's 3 s heartbeat (poses, clouds and commands missing) in 3 of 6."""
    scenario = CONFIG / "paper_fig8.yaml"
    bag = tmp_path / "bag"
    dt = load_scenario(scenario).dt
    latest = [-1]  # the newest sample of /robot1/pose the test node has seen

    def on_pose(msg: PoseStamped) -> None:
        latest[0] = max(latest[0], sample_index(stamp_to_ns(msg.header.stamp), 0, dt))

    extra = {topics.pose_topic(1): (PoseStamped, on_pose)}
    with RosSystem(scenario, tmp_path, bag_dir=bag, extra_subscriptions=extra, run_profile=True) as system:
        system.wait_ready()
        system.start()
        behind = []
        for k in FREEZES_FROM:
            system.spin_until(lambda k=k: latest[0] >= k, 60.0, f"sample {k}")
            behind.append(_fall_behind(system, latest, BEHIND_SAMPLES))
        assert min(behind) >= BEHIND_SAMPLES, system.failure(f"the sim did not run on, recorder frozen: {behind}")
        system.wait_sim()
        rcs = system.stop(*(n for n in system.procs if n != SIM))
        assert all(rc == 0 for rc in rcs.values()), system.failure(f"exit statuses on SIGINT: {rcs}")
    counts = {t.name: t.message_count for t in bag_info(bag).topics}
    expected = run_counts(system.sc, read_summary(tmp_path))
    lost = {name: n - counts.get(name, 0) for name, n in expected.items() if counts.get(name, 0) != n}
    assert not lost, f"messages missing from the bag (samples behind: {behind}), per topic: {lost}"


# ------------------------------------------------------------------------------------------------ SIGKILL


def shm_cleanup(pid_files: set[str], pid: int) -> None:
    """Remove the Fast DDS /dev/shm files the killed recorder left (the orchestrator's own routine)."""
    try:
        from amphi_cli.orchestrator import remove_stale_shm
    except ImportError:
        return
    remove_stale_shm(pid_files, [pid])


def test_sigkilled_recorder_loses_at_most_one_split(tmp_path: Path, record_property: pytest.RecordProperty) -> None:
    bag = tmp_path / "bag"
    received: list[tuple[int, float]] = []  # (stamp of /robot1/pose, wall time the test node received it)

    def on_pose(msg: PoseStamped) -> None:
        received.append((stamp_to_ns(msg.header.stamp), time.monotonic()))

    extra = {topics.pose_topic(1): (PoseStamped, on_pose)}
    with RosSystem(SCENARIO, tmp_path, bag_dir=bag, extra_subscriptions=extra) as system:
        system.wait_ready()

        def files() -> int:
            return int(system.values.get(RECORDER, {}).get("files", 0))

        files_at_start = files()  # splits close every second before the start too
        system.start()
        system.spin_until(lambda: files() >= files_at_start + 2 and bool(received)
                          and time.monotonic() - received[0][1] >= 2.5, 60.0, "2.5 s of recording")
        try:
            from amphi_cli.orchestrator import shm_files_of
            shm = shm_files_of(system.procs[RECORDER].pid)
        except ImportError:
            shm = set()
        pid = system.procs[RECORDER].pid
        killed_at = time.monotonic()
        system.kill(RECORDER)
        system.spin_until(lambda: time.monotonic() > killed_at + 0.3, 5.0, "poses published before the kill",
                          watch=(SIM,))
        shm_cleanup(shm, pid)
    sc = system.sc
    before = [(stamp, t) for stamp, t in received if t <= killed_at]
    assert len(before) > 100

    crashed = bag_info(bag)
    assert crashed.unfinished  # the open split is still in .writing
    with Reader(bag) as reader:  # the closed splits are readable before any repair
        assert reader.message_count == crashed.message_count > 0

    result = amphi("bag", "repair", str(bag))
    assert result.returncode == 0, result.stderr
    info = bag_info(bag)
    assert not info.unfinished
    poses = [stamp_to_ns(x.msg.header.stamp) for x in read_messages(bag, [topics.pose_topic(1)])]  # type: ignore
    samples = [sample_index(x, 0, sc.dt) for x in poses]
    assert samples == list(range(len(samples))), "poses are missing in the middle"
    last = poses[-1]
    last_received = next(t for stamp, t in received if stamp == last)
    loss_s = max(0.0, killed_at - last_received)
    lost = sum(1 for stamp, _ in before if stamp > last)
    record_property("loss_s", round(loss_s, 3))
    record_property("lost_poses", lost)
    print(f"SIGKILL: lost the last {loss_s:.3f} s ({lost} of {len(before)} /robot1/pose messages received before "
          f"the kill)")
    assert loss_s <= ALLOWED_LOSS_S
    # every other topic is complete up to the last recovered sample (up to reordering at the split boundary)
    K = samples[-1]
    counts = Counter(x.topic for x in read_messages(bag, [topics.pose_topic(i) for i in sc.ids]
                                                    + [topics.cmd_vel_topic(sc.ids[k]) for k in sc.controlled]))
    for name, count in counts.items():
        assert count >= K - 1, f"{name}: {count} messages, expected about {K + 1}"
    with Reader(bag) as reader:
        assert reader.message_count == info.message_count
    for file_info in info.files:
        with (bag / file_info.name).open("rb") as stream:
            reader_ = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
            assert sum(1 for _ in reader_.iter_decoded_messages()) == file_info.message_count
    report = amphi("report", str(bag), "--no-plots")
    assert report.returncode == 0, report.stderr
    assert "the bag covers samples 0.." in report.stderr


# ------------------------------------------------------------------------------------- amphi record (standalone)


def test_amphi_record_discovers_topics_from_the_graph(tmp_path: Path) -> None:
    """``amphi record BAG`` without a scenario: every published topic, with its publishers' QoS, until SIGINT."""
    domain = pick_domain_id()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    node = Node("publisher", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    states: list[str] = []
    names: set[str] = set()

    def on_status(m: DiagnosticArray) -> None:
        states.extend(kv.value for s in m.status for kv in s.values if kv.key == "state")
        names.update(s.name for s in m.status)
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_status, qos.diagnostics_qos())
    start_pub = node.create_publisher(Header, topics.START, qos.latched_qos())
    pose_pub = node.create_publisher(PoseStamped, topics.pose_topic(1), qos.pose_qos())
    start_pub.publish(start_msg(0, "standalone"))  # latched: recorded although published before the recorder
    bag = tmp_path / "bag"
    log = (tmp_path / "record.log").open("wb")
    proc = subprocess.Popen([sys.executable, "-m", "amphi_cli.main", "record", str(bag)], env=env, stdout=log,
                            stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 30.0
        while "ready" not in states or pose_pub.get_subscription_count() < 1:
            assert time.monotonic() < deadline and proc.poll() is None, (tmp_path / "record.log").read_text()
            executor.spin_once(timeout_sec=0.05)
        for k in range(50):
            pose_pub.publish(pose_stamped(k * 10_000_000, [float(k), 0.0, 0.0], 0.0))
        os.kill(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=10) == 0, (tmp_path / "record.log").read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        log.close()
        executor.shutdown(timeout_sec=0.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    info = bag_info(bag)
    counts = {t.name: t.message_count for t in info.topics}
    assert counts == {topics.START: 1, topics.pose_topic(1): 50}  # the recorder's own /diagnostics left out
    xs = [x.msg.pose.position.x for x in read_messages(bag, [topics.pose_topic(1)])]  # type: ignore[attr-defined]
    assert xs == [float(k) for k in range(50)]
    output = (tmp_path / "record.log").read_text()
    assert "Topic information:" in output  # the bag summary at the end
    # a name of its own: a second /recorder beside `amphi run --record` was that run's recorder, forged (exit 5)
    assert names == {f"/recorder_{proc.pid}"}, names


# ---------------------------------------------------------------------------------------- amphi run --record


@pytest.mark.timeout(240)
def test_amphi_run_record_then_report(tmp_path: Path) -> None:
    """``amphi run paper_tuned --record BAG`` then ``amphi report BAG``: the same table, the same summary."""
    bag = tmp_path / "bag"
    run = amphi("run", str(SCENARIO), "--duration", "10", "--record", str(bag), "--run-dir", str(tmp_path / "run"),
                "--json", str(tmp_path / "run.json"), "--domain-id", str(pick_domain_id()), timeout=200)
    assert run.returncode == 0, run.stderr[-3000:]
    report = amphi("report", str(bag), "--json", str(tmp_path / "report.json"), "--no-plots")
    assert report.returncode == 0, report.stderr
    table = report.stdout.rstrip("\n")
    assert run.stdout.startswith(table + "\n"), "the report's table is the run's table without the run-only lines"
    ran = json.loads((tmp_path / "run.json").read_text())
    got = json.loads((tmp_path / "report.json").read_text())
    ran.pop("extra")
    got.pop("extra")
    assert got == ran
    sc_events = sum(e["events"] for e in ran["edges"])
    counts = {t.name: t.message_count for t in bag_info(bag).topics}
    assert sum(n for name, n in counts.items() if topics.parse_event_topic(name)) == sc_events
    assert counts[topics.pose_topic(1)] == ran["samples"]


@pytest.mark.timeout(240)
def test_amphi_run_record_images_then_perception_offline_measures_what_the_run_did(tmp_path: Path) -> None:
    """``amphi run images_triangle --record BAG --record-images``, then ``amphi perception --bag BAG``: the camera
    images are in the bag (without --record-images they are not) and the offline pipeline measures from them what
    the run's perception node measured and published (robot 2's recorded clouds, stamp by stamp)."""
    from amphi_msgs_py.convert import cloud_to_points

    bag, rid = tmp_path / "bag", 2
    run = amphi("run", str(CONFIG / "images_triangle.yaml"), "--duration", "0.25", "--record", str(bag),
                "--record-images", "--run-dir", str(tmp_path / "run"), "--domain-id", str(pick_domain_id()),
                "--allow-no-formation", timeout=200)
    assert run.returncode == 0, run.stderr[-3000:]
    cameras = {t.name: t.message_count for t in bag_info(bag).topics if "/stereo0/" in t.name}
    assert set(cameras) >= {topics.image_topic(rid, 0, "left"), topics.camera_info_topic(rid, 0, "right")}, cameras
    out = tmp_path / "det.json"
    offline = amphi("perception", "--scenario", str(tmp_path / "run" / "scenario.yaml"), "--id", str(rid), "--bag",
                    str(bag), "--out", str(out))
    assert offline.returncode == 0, offline.stderr
    data = json.loads(out.read_text())
    assert data["frames"] == cameras[topics.image_topic(rid, 0, "left")] > 0
    measured: dict[int, list[tuple[int, list[float]]]] = {}
    for d in data["detections"]:
        measured.setdefault(int(d["stamp_ns"]), []).append((int(d["id"]), [d["x"], d["y"], d["z"]]))
    clouds = {}
    for m in read_messages(bag, [topics.stereo_topic(rid)]):
        ids, xyz = cloud_to_points(m.msg)  # type: ignore[arg-type]
        clouds[stamp_to_ns(m.msg.header.stamp)] = list(zip(ids.tolist(), xyz.tolist(), strict=True))  # type: ignore[attr-defined]
    assert measured and all(clouds[stamp] == rows for stamp, rows in measured.items()), (measured, clouds)
    # the same run without --record-images: no camera topic in its bag
    plain = tmp_path / "plain"
    run = amphi("run", str(CONFIG / "images_triangle.yaml"), "--duration", "0.1", "--record", str(plain),
                "--run-dir", str(tmp_path / "run2"), "--domain-id", str(pick_domain_id()), "--allow-no-formation",
                timeout=200)
    assert run.returncode == 0, run.stderr[-3000:]
    assert not [t.name for t in bag_info(plain).topics if "image_rect" in t.name or "camera_info" in t.name]
