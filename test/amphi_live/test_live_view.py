"""The live view end to end, seen by an independent client (``fg_client``: the ``websockets`` library speaking the
Foxglove protocol, rosbags decoding from the advertised schemas; nothing of the server's code).

One ``amphi run config/paper_fig8.yaml --live 127.0.0.1:PORT --live-wait --record BAG`` (lockstep; --live-wait holds
the start until the client watches, so it sees every sample) serves the run tests; its bag
serves the ``amphi play`` test, so the suite pays for one ROS run. Each test stops what it started by PID.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fg_client import ENDED, FoxgloveClient, Received
from rosbags.rosbag2 import Reader

from amphi_cli import orchestrator
from amphi_formation.scenario import Scenario, load_scenario
from amphi_live.address import free_port
from amphi_msgs_py import topics
from amphi_msgs_py.rawcdr import decode_pose_stamped
from amphi_ros.markers import EDGE_ALPHA, PAPER_RGB, TARGET_RGB

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "config" / "paper_fig8.yaml"
RUN_TIMEOUT_S = 240.0  # a whole run on 2 busy cores
WATCHED = {topics.pose_topic(1), topics.pose_topic(4), topics.MARKERS, topics.TF, topics.DIAGNOSTICS,
           topics.event_topic(1, 2)}


def _env() -> dict[str, str]:
    e = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    e.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    return e


def _amphi(*args: str) -> list[str]:
    return [sys.executable, "-m", "amphi_cli.main", *args]


def _stop(proc: subprocess.Popen[bytes], run_dir: Path | None = None) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        with suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=10)
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)
    if run_dir is not None:
        orchestrator.kill_children(run_dir)


@dataclass
class LiveRun:
    sc: Scenario
    got: Received
    run_dir: Path
    bag: Path
    returncode: int
    stderr: str


@pytest.fixture(scope="module")
def live_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveRun]:
    tmp = tmp_path_factory.mktemp("live")
    port = free_port()
    run_dir, bag, err = tmp / "run", tmp / "bag", tmp / "stderr.txt"
    with err.open("wb") as err_f:
        proc = subprocess.Popen(_amphi("run", str(SCENARIO), "--live", f"127.0.0.1:{port}", "--live-wait",
                                       "--record", str(bag), "--run-dir", str(run_dir),
                                       "--domain-id", str(orchestrator.pick_domain_id())),
                                stdout=subprocess.DEVNULL, stderr=err_f, env=_env(), cwd=tmp)
    try:
        client = FoxgloveClient(f"ws://127.0.0.1:{port}", timeout_s=RUN_TIMEOUT_S)
        client.read_advertised(WATCHED)
        client.subscribe(WATCHED)
        client.receive_until(lambda got: proc.poll() is not None, RUN_TIMEOUT_S)  # the server closes at the end
        client.close()
        proc.wait(timeout=RUN_TIMEOUT_S)
        yield LiveRun(load_scenario(SCENARIO), client.got, run_dir, bag, proc.returncode, err.read_text())
    finally:
        _stop(proc, run_dir)


def _stamps_ns(messages: list[tuple[int, Any]]) -> list[int]:
    return [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in messages]


def _has_last_sample(got: Any, sc: Any) -> bool:
    """Robot 1's pose and transform of the scenario's last sample are in."""
    last = sc.samples - 1
    poses = got.messages[topics.pose_topic(1)]
    if not poses or _samples(_stamps_ns(poses[-1:]), sc.dt)[0] != last:
        return False
    stamps = [tr.header.stamp.sec * 10**9 + tr.header.stamp.nanosec for _, m in got.messages[topics.TF][-8:]
              for tr in m.transforms if tr.child_frame_id == topics.base_frame(1)]
    return bool(stamps) and last in _samples(stamps, sc.dt).tolist()


def _first_stamp_received_from(bag: Path, topic: str, t_ns: int) -> int:
    """The header stamp of the bag's first ``topic`` PoseStamped received at or after ``t_ns`` (read with rosbags)."""
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        for _, _, data in reader.messages(connections=connections, start=t_ns):
            return decode_pose_stamped(bytes(data))[0]
    raise AssertionError(f"no {topic} message received at or after {t_ns / 1e9} s in {bag}")


def _bag_samples(bag: Path, dt: float) -> dict[str, list[int]]:
    """The samples of robot 1's poses and of the scene updates in the bag, in the bag's order (read with rosbags)."""
    from amphi_ros.bag import read_messages

    got: dict[str, list[int]] = {topics.pose_topic(1): [], topics.MARKERS: []}
    for item in read_messages(bag, list(got)):
        msg: Any = item.msg
        header = msg.header if item.topic == topics.pose_topic(1) else msg.markers[0].header
        got[item.topic].append(header.stamp.sec * 10**9 + header.stamp.nanosec)
    return {topic: _samples(stamps, dt).tolist() for topic, stamps in got.items()}


def _samples(stamps_ns: list[int], dt: float) -> np.ndarray:
    return np.rint(np.asarray(stamps_ns) / (dt * 1e9)).astype(int)


def test_live_run_advertises_every_topic_with_its_ros2_schema(live_run: LiveRun) -> None:
    assert live_run.returncode == 0, live_run.stderr
    sc, got = live_run.sc, live_run.got
    expected = {t.name: t.type_name for t in topics.all_topics(sc.ids, [(e.head, e.tail) for e in sc.edges])}
    expected[topics.TF] = topics.TF_TYPE
    advertised = {topic: ch["schemaName"] for topic, ch in got.channels.items()}
    scripted = {topics.stereo_topic(4), topics.cmd_vel_topic(4)}  # robot 4 is scripted: nobody publishes these
    assert advertised == {k: v for k, v in expected.items() if k not in scripted}
    assert all(ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg" for ch in got.channels.values())
    assert "time" in got.server_info["capabilities"]
    assert "live view" in live_run.stderr and "sim + 3 robot processes + recorder + live view" in live_run.stderr


def test_live_run_streams_poses_scene_and_transforms_at_their_rates(live_run: LiveRun) -> None:
    sc, got = live_run.sc, live_run.got
    N, dt = sc.samples, sc.dt
    positions = np.load(live_run.run_dir / "positions.npy")
    # poses: every sample (1/dt in sim time) from the first (--live-wait), decoded = ground truth
    for rid in (1, 4):
        poses = got.messages[topics.pose_topic(rid)]
        ks = _samples(_stamps_ns(poses), dt)
        assert ks.tolist() == list(range(N)), ks[:5]
        assert all(m.header.frame_id == topics.WORLD_FRAME for _, m in poses)
        last = poses[-1][1].pose.position
        assert [last.x, last.y, last.z] == positions[N - 1, sc.index(rid)].tolist()
        assert [t for t, _ in poses] == _stamps_ns(poses)  # log time = header stamp: the run's one clock
    # transforms: world -> robot{i}/base_link with each pose (the same rate), equal to it
    tf_by_child: dict[str, list[Any]] = {}
    for _, msg in got.messages[topics.TF]:
        for tr in msg.transforms:
            assert tr.header.frame_id == topics.WORLD_FRAME
            tf_by_child.setdefault(tr.child_frame_id, []).append(tr)
    assert set(tf_by_child) == {topics.base_frame(i) for i in sc.ids}
    trs = tf_by_child[topics.base_frame(1)]
    ks = _samples([t.header.stamp.sec * 10**9 + t.header.stamp.nanosec for t in trs], dt)
    assert ks.tolist() == list(range(N))
    assert trs[-1].transform.translation.x == got.messages[topics.pose_topic(1)][-1][1].pose.position.x
    # the scene: every 4th sample (5 Hz sim time at dt = 0.05 s)
    scenes = got.messages[topics.MARKERS]
    ks = _samples([t for t, _ in scenes], dt)
    assert ks.tolist() == list(range(0, N, 4))
    # events and diagnostics decode; the server's time announcements follow the run's clock
    assert len(got.messages[topics.event_topic(1, 2)]) == 201  # every event of edge 1<-2 (amphi simulate: 201)
    assert got.messages[topics.DIAGNOSTICS] and got.times and max(got.times) <= N * dt * 1e9


def test_live_scene_is_drawn_in_the_plots_colours_with_labels_and_flashing_edges(live_run: LiveRun) -> None:
    sc = live_run.sc
    flashed = 0
    for _, array in live_run.got.messages[topics.MARKERS]:
        by_ns: dict[str, list[Any]] = {}
        for mk in array.markers:
            by_ns.setdefault(mk.ns, []).append(mk)
        robots = {mk.id: mk for mk in by_ns["robots"]}
        assert sorted(robots) == sorted(sc.ids)
        for rid, rgb in zip((1, 2, 3, 4), (*PAPER_RGB, TARGET_RGB), strict=True):  # red, green, blue; target black
            c = robots[rid].color
            assert (c.r, c.g, c.b) == pytest.approx(rgb, abs=1e-6)
            assert robots[rid].scale.x == pytest.approx(2 * sc.apf.r)
        assert sorted(mk.text for mk in by_ns["labels"]) == ["1", "2", "3", "4 (target)"]
        (edges,) = by_ns["edges"]
        assert edges.type == 5 and edges.color.a == 1.0 and len(edges.colors) == 2 * sc.m  # LINE_LIST, opaque
        alphas = [c.a for c in edges.colors]
        assert min(alphas) >= EDGE_ALPHA - 1e-6
        flashed += max(alphas) > EDGE_ALPHA + 0.3
        assert len(by_ns["targets"]) == sc.n and "fov" not in by_ns  # ideal sensing: no camera wedges
    assert flashed >= 1, "no scene shows an edge flashing on an event"


def test_diagnostics_of_a_lockstep_run_are_on_sim_time(live_run: LiveRun) -> None:
    """Every node's /diagnostics header stamp in the bag is sim time (0..T), lockstep robots included."""
    from amphi_ros.bag import read_messages

    names: dict[str, float] = {}
    for item in read_messages(live_run.bag, [topics.DIAGNOSTICS]):
        msg: Any = item.msg
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        for status in msg.status:
            names[status.name] = max(names.get(status.name, 0.0), t)
    assert {topics.robot_node(1), topics.sim_node(), topics.recorder_node(), topics.live_node()} <= names.keys()
    assert max(names.values()) <= live_run.sc.duration + 1.0, names


def test_play_serves_the_bag_with_seek_and_pacing(live_run: LiveRun, tmp_path: Path) -> None:
    sc = live_run.sc
    port = free_port()
    proc = subprocess.Popen(_amphi("play", str(live_run.bag), "--rate", "10", "--live", f"127.0.0.1:{port}"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=_env(), cwd=tmp_path)
    try:
        client = FoxgloveClient(f"ws://127.0.0.1:{port}", timeout_s=60.0)
        watched = {topics.pose_topic(1), topics.MARKERS, topics.TF}
        client.read_advertised(watched)
        assert "playbackControl" in client.got.server_info["capabilities"]
        client.subscribe(watched)
        # the SDK takes a subscription on its own task: a pass started at once can log a channel's first messages
        # before that channel's subscription is in (seen under load: 193 of 200 scene updates). Play until every
        # watched channel has delivered, so that the pass below is served whole
        client.playback_control(True, 10.0, None, "prime")
        client.receive_until(lambda got: all(got.messages[t] for t in watched), 60.0)
        client.playback_control(True, 10.0, 0, "from-the-start")  # seek to the start, play at 10x
        started = time.monotonic()
        client.receive_until(lambda got: any(p[0] == ENDED for p in got.playback), 120.0)
        wall = time.monotonic() - started
        got = client.got
        # the SDK queues playback states apart from message data (control and data plane), so "ended" can
        # overtake the last messages sent before it: read on until robot 1's last pose and transform are in
        client.receive_until(lambda got: _has_last_sample(got, sc), 10.0)
        seek = next(i for i, p in enumerate(got.playback) if p[3] and p[4] == "from-the-start")
        assert got.playback[seek][1] == 0  # the state after the seek: at the start
        # what the pass must serve: every message of the bag once, in order (test_recorder.py holds that the bag
        # has every message of the run; here a loaded run's bag once lacked 9 scene updates, which the player
        # rightly did not serve)
        in_bag = _bag_samples(live_run.bag, sc.dt)
        poses = got.messages[topics.pose_topic(1)]
        ks = _samples(_stamps_ns(poses), sc.dt)
        start = int(np.flatnonzero(ks == 0)[-1])  # the replay from the seek on
        assert ks[start:].tolist() == in_bag[topics.pose_topic(1)]  # every pose once, in order
        tfs = got.messages[topics.TF]
        assert sum(tr.child_frame_id == topics.base_frame(1) for _, m in tfs for tr in m.transforms) >= sc.samples
        scenes = _samples([a.markers[0].header.stamp.sec * 10**9 + a.markers[0].header.stamp.nanosec
                           for _, a in got.messages[topics.MARKERS]], sc.dt)
        first = int(np.flatnonzero(scenes == 0)[-1])  # the scene updates of the replay from the seek on
        assert scenes[first:].tolist() == in_bag[topics.MARKERS]  # every one in the bag, once, in order
        assert wall >= 0.8 * sc.duration / 10  # paced at 10x the bag's speed, not faster
        n_before = len(poses)
        client.playback_control(True, 10.0, int(30e9), "to-30-s")  # seek into the bag after the end
        client.receive_until(lambda got: len(got.messages[topics.pose_topic(1)]) > n_before + 5, 60.0)
        first = _stamps_ns(got.messages[topics.pose_topic(1)][n_before:])[0]
        # the player seeks by the bag's receive times, as ros2 bag play does: the first pose served is the bag's
        # first one received at or after the target. Its header stamp precedes the target by the recording lag,
        # which load sets (0.15 s seen, 0.55 s in CI: the recorder is outside lockstep's handshake)
        expected = _first_stamp_received_from(live_run.bag, topics.pose_topic(1), int(30e9))
        assert first == expected, f"served from {first / 1e9} s, the bag's first at 30 s: {expected / 1e9} s"
        client.close()
    finally:
        _stop(proc)
    assert proc.returncode == 0


def test_player_loops(live_run: LiveRun) -> None:
    """``--loop``: at the end the player starts over (here at 200x, in this process)."""
    from amphi_live.player import open_player

    player = open_player(live_run.bag, "127.0.0.1", 0, rate=200.0, loop=True)
    try:
        player.start()
        deadline = time.monotonic() + 60.0
        while player.passes < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert player.passes >= 2
    finally:
        player.stop()
