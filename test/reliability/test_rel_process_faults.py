"""Fault 4: processes die or freeze during ``amphi run``.

* SIGKILL of a robot (realtime) -> the orchestrator restarts it (bounded, with backoff); the new process takes t0
  and the last event values of its remote edges from the latched topics; the formation gets back under tolerance.
* A robot that keeps dying -> the run fails after ``--max-restarts``, naming it.
* SIGKILL of the sim -> the run stops with a clear message; the bag being recorded is closed and readable.
* SIGSTOP/SIGCONT of a robot for 2 s (realtime) -> the sim holds and counts its commands; the run recovers.
* A realtime image run: only the perception nodes (the image readers) listen on shared memory.
* SIGTERM to the orchestrator while a robot is being restarted -> exit within 5 s, no process, no /dev/shm file left.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from rel_harness import (
    AmphiRun,
    alive,
    dds_receive_threads,
    edge_errors,
    first_time_below,
    observer,
    scenario_file,
    wait_for,
)
from rosgraph_msgs.msg import Clock

from amphi_cli import orchestrator
from amphi_msgs_py import topics

TOLERANCE_M = 0.05  # "formation back": max edge error under this
FINAL_M = 0.01
# paper_fig8 with edge 3<-2 sensed by robot 1: robot 3 steers only by the events robot 1 sends it, so a restarted
# robot 3 knows where to go only if it gets the last event back from the latched event topic
REMOTE = {"edges[1].sensed_by": 1}


def sim_time(obs: object) -> float:
    clocks = obs.msgs[topics.CLOCK]  # type: ignore[attr-defined]
    if not clocks:
        return -1.0
    c = clocks[-1].clock
    return c.sec + c.nanosec * 1e-9


def shm_left(run_dir: Path) -> list[str]:
    owned = json.loads((run_dir / "logs" / "shm_cleanup.json").read_text())["owned"]
    return orchestrator.stale_shm({b for names in owned.values() for b in names})


@pytest.mark.timeout(90)
def test_sigkill_robot_is_restarted_and_formation_recovers(tmp_path: Path,
                                                           record_property: pytest.RecordProperty) -> None:
    sc_file = scenario_file(tmp_path, "paper_fig8.yaml", {**REMOTE, "duration": 36.0})
    kill_at_s = 14.0
    with AmphiRun(tmp_path, sc_file, "--mode", "realtime", "--realtime-factor", "2") as run, \
            observer(run.domain_id, {topics.CLOCK: Clock}) as obs:
        run.wait_ready()
        wait_for(lambda: sim_time(obs) >= kill_at_s, 40, f"sim time {kill_at_s} s", run.failure, obs.spin)
        victim = run.pids()["robot3"]
        os.kill(victim, signal.SIGKILL)
        t_kill = sim_time(obs)
        wall_kill = time.monotonic()
        run.wait_err("restarted robot3 as pid")
        wall_restart = time.monotonic() - wall_kill
        assert run.pids()["robot3"] != victim
        rc = run.wait_exit(60)
        assert rc == 0, run.failure(f"exit {rc}")
    s = run.summary()
    assert s["extra"]["restarts"] == {"robot3": 1}
    k_restart = s["extra"]["restarted_at_sample"]["3"]
    assert k_restart * s["dt"] > t_kill
    assert s["extra"]["events_complete"] is True  # the restarted robot's count is checked from its first sample
    status3 = json.loads((run.run_dir / "robot3.status.json").read_text())
    assert int(status3["first_sample"]) == k_restart
    # the latched last events of edge 3<-2 from robot 1: older than the new process's first sample (recovered), or,
    # when the subscription matched later than that, newer ones from the same 10-deep history (late). Robot 1 fires
    # that edge every 1-2 samples while robot 3 is down (seen: first sample 344, history then held k >= 344 only)
    assert int(status3["recovered_events"]) + int(status3["late_remote_events"]) >= 1, status3
    err = edge_errors(sc_file, np.load(run.run_dir / "positions.npy"))
    back = first_time_below(err, s["dt"], TOLERANCE_M, after_k=int(t_kill / s["dt"]))
    assert back is not None, f"never back under {TOLERANCE_M} m: {err[-5:]}"
    assert err[-1] < FINAL_M
    assert all(not alive(p) for p in run.seen_pids)
    record_property("restart_wall_s", round(wall_restart, 2))
    record_property("down_sim_s", round(k_restart * s["dt"] - t_kill, 2))
    record_property("back_under_tolerance_after_kill_s", round(back - t_kill, 2))
    record_property("peak_error_after_kill_m", round(float(err[int(t_kill / s["dt"]):].max()), 4))
    (tmp_path.parent / "restart_report.json").write_text(json.dumps({
        "t_kill_s": t_kill, "restarted_at_s": k_restart * s["dt"], "back_under_tol_s": back,
        "peak_error_after_kill_m": float(err[int(t_kill / s["dt"]):].max()), "final_error_m": float(err[-1])}))


@pytest.mark.timeout(90)
def test_robot_that_keeps_dying_fails_the_run_after_max_restarts(tmp_path: Path) -> None:
    sc_file = scenario_file(tmp_path, "paper_fig8.yaml", {"duration": 400.0})
    with AmphiRun(tmp_path, sc_file, "--mode", "realtime", "--max-restarts", "1") as run:
        run.wait_ready()
        first = run.pids()["robot2"]
        os.kill(first, signal.SIGKILL)
        run.wait_err("restarted robot2 as pid")
        second = run.pids()["robot2"]
        assert second != first
        wait_for(lambda: "robot2" in "".join(f for f in os.listdir(run.run_dir / "logs")), 5, "logs")
        os.kill(second, signal.SIGKILL)
        rc = run.wait_exit(30)
        err = run.err
    assert rc == 1, err
    assert "robot2" in err and "killed by SIGKILL" in err and "after 1 restart (--max-restarts 1)" in err
    assert all(not alive(p) for p in run.seen_pids)
    assert shm_left(run.run_dir) == []


def test_restart_is_refused_in_lockstep(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from amphi_cli.main import main

    assert main(["run", str(Path(__file__).parents[2] / "config" / "paper_fig8.yaml"), "--restart",
                 "--run-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--restart: only in realtime mode" in err
    assert not (tmp_path / "r").exists()


@pytest.mark.timeout(90)
def test_sigkill_sim_stops_the_run_and_leaves_a_readable_bag(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Reader

    from amphi_ros.bag import bag_info

    bag = tmp_path / "bag"
    sc_file = scenario_file(tmp_path, "paper_fig8.yaml", {"duration": 400.0})
    with AmphiRun(tmp_path, sc_file, "--record", str(bag)) as run, observer(run.domain_id) as obs:
        run.wait_ready()
        wait_for(lambda: int(obs.values.get(topics.sim_node(), {}).get("sample", "0")) >= 200, 60, "sample 200",
                 run.failure, obs.spin)
        sim = run.pids()["sim"]
        os.kill(sim, signal.SIGKILL)
        t0 = time.monotonic()
        rc = run.wait_exit(30)
        stop_s = time.monotonic() - t0
        err = run.err
    assert rc == 1, err
    assert f"sim (pid {sim}) exited unexpectedly (killed by SIGKILL)" in err
    assert f"the bag {bag} was closed" in err
    assert stop_s < 15.0
    assert all(not alive(p) for p in run.seen_pids)
    info = bag_info(bag)
    assert not info.unfinished
    counts = {t.name: t.message_count for t in info.topics}
    assert counts[topics.stereo_topic(1)] >= 200 and counts[topics.cmd_vel_topic(2)] >= 200
    with Reader(bag) as reader:
        assert reader.message_count == info.message_count > 0


@pytest.mark.timeout(90)
def test_sigstop_robot_2_s_realtime_holds_commands_then_recovers(tmp_path: Path,
                                                                 record_property: pytest.RecordProperty) -> None:
    sc_file = scenario_file(tmp_path, "paper_fig8.yaml", {"duration": 32.0})
    factor = 2.0
    with AmphiRun(tmp_path, sc_file, "--mode", "realtime", "--realtime-factor", str(factor)) as run, \
            observer(run.domain_id, {topics.CLOCK: Clock}) as obs:
        run.wait_ready()
        wait_for(lambda: sim_time(obs) >= 12.0, 40, "sim time 12 s", run.failure, obs.spin)
        victim = run.pids()["robot2"]
        # a process frozen while it holds its own shared-memory port's mutex blocks every writer to that port (the
        # sim: docs/reliability.md "A frozen robot and shared memory"); a realtime run's nodes listen on none
        threads = {name: dds_receive_threads(pid) for name, pid in run.pids().items()}
        assert all(any(t.startswith("dds.udp.") for t in ts) for ts in threads.values()), threads  # read them
        assert not any(t.startswith("dds.shm.") for ts in threads.values() for t in ts), threads
        t_stop = sim_time(obs)
        os.kill(victim, signal.SIGSTOP)
        try:
            # the fault itself lasts 2 s of wall time (not a wait for a condition)
            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                obs.spin(0.05)
        finally:
            os.kill(victim, signal.SIGCONT)
        rc = run.wait_exit(60)
        assert rc == 0, run.failure(f"exit {rc}")
    s = run.summary()
    held = s["extra"]["held_commands"]
    expected = 2.0 * factor / s["dt"]  # samples the sim integrated while robot 2 was stopped
    assert held["2"] >= 0.6 * expected, held
    # the others hold nothing (0 / 74-76 / 0); with shared-memory user data every robot was sometimes held ~80
    # samples: the sim had stalled for the stop (fixed, see above; the logs say whether it fell behind the clock)
    assert held["2"] > 3 * max(held["1"], held["3"]) or held["2"] - max(held["1"], held["3"]) >= 0.5 * expected, \
        run.failure(f"held {held}")
    status2 = json.loads((run.run_dir / "robot2.status.json").read_text())
    assert int(status2["held_samples"]) >= 0.5 * expected, status2  # its clouds were lost or too old
    err = edge_errors(sc_file, np.load(run.run_dir / "positions.npy"))
    back = first_time_below(err, s["dt"], TOLERANCE_M, after_k=int(t_stop / s["dt"]))
    assert back is not None and err[-1] < FINAL_M, err[-5:]
    record_property("held_commands_robot2", held["2"])
    record_property("back_under_tolerance_after_stop_s", round(back - t_stop, 2))


@pytest.mark.timeout(150)
def test_realtime_image_run_only_the_perception_nodes_listen_on_shared_memory(tmp_path: Path) -> None:
    # the image readers need shared memory (a burst of images over UDP fragments took seconds to repair); every other
    # node listens on UDP only, so a frozen robot or sim holds no port another node writes to (docs/reliability.md)
    sc_file = scenario_file(tmp_path, "images_triangle.yaml", {"duration": 1.0})
    # factor 0.05: this machine renders images_triangle's frames ~30 times slower than real time (docs/ros_protocol.md)
    with AmphiRun(tmp_path, sc_file, "--mode", "realtime", "--realtime-factor", "0.05", "--allow-no-formation") as run:
        run.wait_ready()
        threads = {name: dds_receive_threads(pid) for name, pid in run.pids().items()}
        assert all(any(t.startswith("dds.udp.") for t in ts) for ts in threads.values()), threads  # read them
        shm = {name for name, ts in threads.items() if any(t.startswith("dds.shm.") for t in ts)}
        assert shm == {"perception1", "perception2", "perception3"}, threads
        rc = run.wait_exit(120)
        assert rc == 0, run.failure(f"exit {rc}")
    summary = json.loads(run.json_path.read_text())
    # the images reached the perception nodes and their clouds the robots: every edge fired, nothing was rejected
    assert all(e["events"] > 0 for e in summary["edges"]), summary["edges"]
    assert summary["extra"]["rejected_inputs"] == {}, summary["extra"]


@pytest.mark.timeout(90)
def test_sigterm_during_a_restart_exits_clean_within_5_s(tmp_path: Path) -> None:
    sc_file = scenario_file(tmp_path, "paper_fig8.yaml", {"duration": 400.0})
    with AmphiRun(tmp_path, sc_file, "--mode", "realtime") as run:
        run.wait_ready()
        os.kill(run.pids()["robot1"], signal.SIGKILL)
        run.wait_err("restarted robot1 as pid")
        pids = run.pids()
        live = [p for p in run.seen_pids if alive(p)]
        assert pids["robot1"] in live
        assert run.proc is not None
        t0 = time.monotonic()
        run.proc.send_signal(signal.SIGTERM)
        rc = run.wait_exit(5.0)
        exit_s = time.monotonic() - t0
        err = run.err
    assert rc == 143, err
    assert exit_s <= 5.0
    assert "interrupted by SIGTERM" in err
    assert all(not alive(p) for p in run.seen_pids)
    assert shm_left(run.run_dir) == []
