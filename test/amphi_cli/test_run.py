"""``amphi run`` (the orchestrator) and ``amphi robot``/``amphi sim``: end to end with the real node processes.

Every ``amphi`` process runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a ``--domain-id`` of its own
(a free one, probed as the orchestrator does). Each test stops what it started by PID in ``finally``: the
``amphi run`` process and every child PID listed in its run directory's ``pids.json``.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

import numpy as np
import pytest

from amphi_cli import orchestrator
from amphi_cli.common import load
from amphi_formation.actuation import DEFAULT_HEARTBEAT_S
from amphi_formation.metrics import RunSummary
from amphi_msgs_py import topics
from amphi_sim.engine import run_batch

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
LONG_S = 400.0  # --duration for runs that are interrupted (never reached)
READY_WAIT_S = 120.0  # generous: 5 python processes importing rclpy on 2 busy cores


# ---------------------------------------------------------------------------------------------- helpers


def env() -> dict[str, str]:
    e = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    e.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    return e


def amphi(*args: str) -> list[str]:
    return [sys.executable, "-m", "amphi_cli.main", *args]


def domain() -> int:
    return orchestrator.pick_domain_id()


child_pids = orchestrator.read_child_pids
alive = orchestrator.process_running


def kill_all(run_dir: Path, proc: subprocess.Popen[bytes] | None) -> None:
    """Last-resort cleanup: SIGKILL the ``amphi run`` process and its children, each by PID."""
    if proc is not None and proc.poll() is None:
        with suppress(ProcessLookupError):
            proc.kill()
        with suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=10)
    orchestrator.kill_children(run_dir)


def wait_for(cond, timeout: float, what: str, proc: subprocess.Popen[bytes] | None = None,
             err: Path | None = None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"amphi run exited ({proc.returncode}) while waiting for {what}:\n"
                        + (err.read_text() if err else ""))
        time.sleep(0.05)
    pytest.fail(f"timed out after {timeout:g} s waiting for {what}:\n" + (err.read_text() if err else ""))


@contextmanager
def background_run(tmp_path: Path, scenario: str, *extra: str) -> Iterator[tuple[subprocess.Popen[bytes], Path, Path]]:
    """``amphi run`` in the background until its nodes are ready; yields (process, run dir, stderr file)."""
    run_dir = tmp_path / "run"
    err = tmp_path / "stderr.txt"
    with err.open("wb") as err_f:
        proc = subprocess.Popen(amphi("run", str(CONFIG / scenario), "--domain-id", str(domain()),
                                      "--run-dir", str(run_dir), *extra),
                                stdout=subprocess.DEVNULL, stderr=err_f, env=env(), cwd=tmp_path)
    try:
        wait_for(lambda: "/formation/start sent" in err.read_text(), READY_WAIT_S, "readiness", proc, err)
        assert set(child_pids(run_dir)) == {"sim", "robot1", "robot2", "robot3"}
        yield proc, run_dir, err
    finally:
        kill_all(run_dir, proc)


def owned_shm_left(run_dir: Path) -> list[str]:
    """Stale Fast DDS /dev/shm files (nobody alive uses them) of the objects the children owned."""
    owned = json.loads((run_dir / "logs" / "shm_cleanup.json").read_text())["owned"]
    bases = {b for names in owned.values() for b in names}
    assert bases, "the orchestrator recorded no Fast DDS object of its children"
    return orchestrator.stale_shm(bases)


# ----------------------------------------------------------------------------------- (a) end to end


# reshape: the threshold restarts at the last change (t = 35 s, docs/design.md §4.4), so at T = 50 s it is still
# σe^{-γ·15 s} = 5.3 cm above its stereo floor; the batch engine ends at 6.0 cm
FORMED_WITHIN_M = {"paper_fig8.yaml": 1e-3, "paper_tuned.yaml": 0.01, "stereo_triangle.yaml": 0.05,
                   "moving_target.yaml": 0.7, "reshape.yaml": 0.08, "crossing.yaml": 0.01, "fleet_v12.yaml": 0.1,
                   "drag_triangle.yaml": 0.01, "pool.yaml": 0.1}
# run only this long, to keep the suite short: the pool past the first buoy, where the safety filter acts;
# paper_tuned (4000 samples at 100 Hz) and the 13-process fleet_v12 for 20 s, formed to 7 mm and 8 cm by then
SHORTER_S = {"pool.yaml": 22.0, "paper_tuned.yaml": 20.0, "fleet_v12.yaml": 20.0}


# The paper scenarios (issue 3) and the scenarios beyond the paper (issue 5: stereo noise, a moving target, a
# reshape through /formation/links, an APF-decided crossing, the 12-robot V in 13 processes), the triangle on the
# thruster/drag plant (issue 13: the sim node's plant is the batch engine's) and the pool with obstacles and the
# safety filter (issue 16).
# paper_tuned with the deadband of event-driven actuation (docs/design.md §21.1): it changes what the robots drive, and
# the sim must integrate the very commands the batch engine does
@pytest.mark.parametrize("scenario, extra", [(name, []) for name in (
    "paper_fig8.yaml", "paper_tuned.yaml", "stereo_triangle.yaml", "moving_target.yaml", "reshape.yaml",
    "crossing.yaml", "fleet_v12.yaml", "drag_triangle.yaml", "pool.yaml")] + [
    ("paper_tuned.yaml", ["actuation.deadband=0.05"])], ids=lambda v: v if isinstance(v, str) else "-".join(v))
def test_lockstep_run_equals_batch_engine(tmp_path: Path, scenario: str, extra: list[str]) -> None:
    out_json = tmp_path / "summary.json"
    run_dir = tmp_path / "run"
    proc = None
    shorter = ["--duration", str(SHORTER_S[scenario])] if scenario in SHORTER_S else []
    sets = ([f"duration={SHORTER_S[scenario]}"] if scenario in SHORTER_S else []) + extra
    try:
        proc = subprocess.run(amphi("run", str(CONFIG / scenario), "--mode", "lockstep", "--domain-id", str(domain()),
                                    "--run-dir", str(run_dir), "--json", str(out_json), *shorter,
                                    *(a for kv in extra for a in ("--set", kv))),
                              capture_output=True, text=True, env=env(), cwd=tmp_path, timeout=280)
    finally:
        kill_all(run_dir, None)
    assert proc.returncode == 0, proc.stderr
    assert "updates U" in proc.stdout and "reduction" in proc.stdout  # the format_table summary
    ros = RunSummary.from_dict(json.loads(out_json.read_text()))
    # the last progress line is the finished run's (it was the sim's last status that had come in: 0-95 %)
    last = [line for line in proc.stderr.splitlines() if line.startswith("sim t = ")][-1]
    assert "(100.0%)" in last and last.endswith(f"events {ros.total_events}"), last
    batch = run_batch(load(str(CONFIG / scenario), sets))
    ref = batch.summary
    assert ros.scenario == ref.scenario and ros.samples == ref.samples and ros.dt == ref.dt
    assert [(e.edge, e.sensed_by, e.events, e.back_to_back, e.min_inter_event_s) for e in ros.edges] == \
        [(e.edge, e.sensed_by, e.events, e.back_to_back, e.min_inter_event_s) for e in ref.edges]
    assert [(r.robot, r.updates, r.periodic_updates, r.reduction, r.event_messages) for r in ros.robots] == \
        [(r.robot, r.updates, r.periodic_updates, r.reduction, r.event_messages) for r in ref.robots]
    # what event-driven actuation would send (the sim counts it from the commands it integrates, §21)
    assert [(r.command_changes, r.command_messages) for r in ros.robots] == \
        [(r.command_changes, r.command_messages) for r in ref.robots]
    assert ros.min_distance_pair == ref.min_distance_pair
    assert abs(ros.min_distance_m - ref.min_distance_m) <= 1e-9
    assert ros.min_distance_time_s == pytest.approx(ref.min_distance_time_s, abs=1e-12)
    for a, b in zip(ros.edges, ref.edges, strict=True):
        assert abs(a.final_error_m - b.final_error_m) <= 1e-9
        assert abs(a.rms_error_m - b.rms_error_m) <= 1e-9
    positions = np.load(run_dir / "positions.npy")
    assert np.max(np.abs(positions - batch.positions)) <= 1e-9
    assert ros.obstacle_clearance == ref.obstacle_clearance  # None without obstacles
    if scenario == "pool.yaml":  # the safety filter's run: the very same bits
        assert positions.tobytes() == batch.positions.tobytes()
    assert ros.extra["events_complete"] is True
    # the formation is reached (moving_target: within the consensus ramp lag it reports, no feed-forward)
    assert max(e.final_error_m for e in ros.edges) < FORMED_WITHIN_M[scenario]
    assert ros.min_distance_m > 2 * ros.radius_m
    # everything stopped, the run directory is complete
    assert all(not alive(pid) for pid in child_pids(run_dir).values())
    for name in ("scenario.yaml", "fastdds_profile.xml", "params/sim.yaml", "params/robot1.yaml",
                 "logs/sim.log", "logs/robot3.log", "summary.json"):
        assert (run_dir / name).is_file(), name
    assert owned_shm_left(run_dir) == []


# Image sensing (issue 12): the sim renders every rig's pair, one perception node per robot turns them into its cloud.
# Short runs (20 samples, 10 camera frames): rendering and perceiving at scale belong to the benchmarks.
@pytest.mark.parametrize("scenario", ["images_triangle.yaml", "images_underwater.yaml"])
def test_image_mode_lockstep_run_equals_batch_engine(tmp_path: Path, scenario: str) -> None:
    out_json = tmp_path / "summary.json"
    run_dir = tmp_path / "run"
    proc = None
    try:
        # 0.5 s do not form the triangle: without --allow-no-formation the run would end in exit 4
        proc = subprocess.run(amphi("run", str(CONFIG / scenario), "--duration", "0.5", "--domain-id", str(domain()),
                                    "--run-dir", str(run_dir), "--json", str(out_json), "--allow-no-formation"),
                              capture_output=True, text=True, env=env(), cwd=tmp_path, timeout=200)
    finally:
        kill_all(run_dir, None)
    assert proc.returncode == 0, proc.stderr
    assert "3 perception processes" in proc.stderr
    ref = run_batch(load(str(CONFIG / scenario), ["duration=0.5"]))
    assert np.array_equal(np.load(run_dir / "positions.npy"), ref.positions)  # bit for bit
    assert np.array_equal(np.load(run_dir / "events.npy"), ref.events)
    ros = RunSummary.from_dict(json.loads(out_json.read_text()))
    assert ros.extra["events_complete"] is True and ros.extra["rejected_inputs"] == {}
    assert set(child_pids(run_dir)) == {"sim", "robot1", "robot2", "robot3", "perception1", "perception2",
                                        "perception3"}
    assert all(not alive(pid) for pid in child_pids(run_dir).values())
    for name in ("calibration/robot1/stereo3_right.yaml", "params/perception2.yaml", "logs/perception3.log"):
        assert (run_dir / name).is_file(), name
    for rid in (1, 2, 3):  # 20 samples, 10 camera frames: every sample got a cloud, 10 of them held
        status = json.loads((run_dir / f"robot{rid}.perception.status.json").read_text())
        assert (status["clouds"], status["frames"], status["held_clouds"]) == (20, 10, 10), status
        assert status["state"] == "done" and status["detections"] >= 10
    assert owned_shm_left(run_dir) == []


# ------------------------------------------------------------------------------- (b) interrupted


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_stops_every_child_within_5_s(tmp_path: Path, sig: signal.Signals, status: int) -> None:
    with background_run(tmp_path, "paper_tuned.yaml", "--duration", str(LONG_S)) as (proc, run_dir, err):
        pids = child_pids(run_dir)
        assert all(alive(p) for p in pids.values())
        t0 = time.monotonic()
        proc.send_signal(sig)
        wait_for(lambda: not any(alive(p) for p in pids.values()), 5.0, "every child to exit", None, err)
        children_s = time.monotonic() - t0
        rc = proc.wait(timeout=max(0.1, 5.0 - (time.monotonic() - t0)))
        exit_s = time.monotonic() - t0
    assert rc == status, err.read_text()
    assert children_s <= 5.0 and exit_s <= 5.0
    assert f"interrupted by {sig.name}" in err.read_text()
    assert owned_shm_left(run_dir) == []


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_run_interrupted_before_it_starts_exits_with_the_signal(tmp_path: Path, sig: signal.Signals,
                                                                   status: int) -> None:
    # the sim had written nothing: its missing summary was an internal error (exit 70) after "interrupted by"
    run_dir, err = tmp_path / "run", tmp_path / "stderr.txt"
    with err.open("wb") as err_f:
        proc = subprocess.Popen(amphi("run", str(CONFIG / "paper_fig8.yaml"), "--domain-id", str(domain()),
                                      "--run-dir", str(run_dir), "--json", str(tmp_path / "s.json")),
                                stdout=subprocess.DEVNULL, stderr=err_f, env=env(), cwd=tmp_path)
    try:
        wait_for(lambda: (run_dir / "pids.json").exists(), READY_WAIT_S, "the children", proc, err)
        proc.send_signal(sig)
        rc = proc.wait(timeout=10)
    finally:
        kill_all(run_dir, proc)
    text = err.read_text()
    assert rc == status and "internal error" not in text and f"interrupted by {sig.name}" in text, text
    assert not (tmp_path / "s.json").exists()


def test_an_interrupted_run_leaves_the_samples_it_ran(tmp_path: Path) -> None:
    # nothing lost on Ctrl-C: the sim writes the samples it integrated, amphi run prints their table and --json
    out_json = tmp_path / "summary.json"
    with background_run(tmp_path, "paper_tuned.yaml", "--duration", str(LONG_S), "--json", str(out_json)) \
            as (proc, run_dir, err):
        def progressed() -> bool:  # a progress line past the start (one every 5 s without a terminal)
            times = re.findall(r"^sim t = ([0-9.]+) /", err.read_text(), re.MULTILINE)
            return bool(times) and float(times[-1]) > 0.0
        wait_for(progressed, 60.0, "a progress line past sample 0", proc, err)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=10)
    assert rc == 130, err.read_text()
    summary = RunSummary.from_dict(json.loads(out_json.read_text()))
    k = summary.extra["interrupted_at_sample"]
    assert 0 < k < round(LONG_S / summary.dt) and summary.samples == k, summary.extra
    assert f"the table covers the {k} samples run before the interrupt" in err.read_text()
    positions = np.load(run_dir / "positions.npy")
    batch = run_batch(load(str(CONFIG / "paper_tuned.yaml"), [f"duration={k * summary.dt!r}"]), trajectory=True)
    assert batch.samples == k and np.array_equal(positions, batch.trajectory())  # lockstep: the batch engine's bits


# ------------------------------------------------------------------------------- (c) a child dies


def test_dead_child_is_reported_by_name(tmp_path: Path) -> None:
    with background_run(tmp_path, "paper_tuned.yaml", "--duration", str(LONG_S)) as (proc, run_dir, err):
        pids = child_pids(run_dir)
        os.kill(pids["robot2"], signal.SIGKILL)
        rc = proc.wait(timeout=20)
        text = err.read_text()
    assert rc == 1, text
    assert "robot2" in text and "SIGKILL" in text and "logs/robot2.log" in text
    assert all(not alive(p) for p in pids.values())
    assert owned_shm_left(run_dir) == []  # the SIGKILLed robot's segment and ports included


def test_readiness_timeout_names_the_missing_nodes(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    try:
        proc = subprocess.run(amphi("run", str(CONFIG / "paper_fig8.yaml"), "--domain-id", str(domain()),
                                    "--run-dir", str(run_dir), "--ready-timeout", "0.2"),
                              capture_output=True, text=True, env=env(), cwd=tmp_path, timeout=60)
    finally:
        kill_all(run_dir, None)
    assert proc.returncode == 1
    assert "not every node became ready within 0.2 s" in proc.stderr and "robot1" in proc.stderr
    assert all(not alive(p) for p in child_pids(run_dir).values())


# ------------------------------------------------------------------------------ (d) bad input


@pytest.mark.parametrize("args, words", [
    (["{bad}"], ["robots[1].position"]),
    (["{missing}"], ["cannot read file"]),
    (["{fig8}", "--set", "trigger.gamma=0.5", "--set", "allow_gamma_above_bound=false"], ["trigger.gamma", "bound"]),
    (["{fig8}", "--domain-id", "999"], ["--domain-id"]),
    (["{fig8}", "--mode", "fast"], ["--mode"]),
    (["{fig8}", "--record-images"], ["--record-images", "--record"]),
    (["{fig8}", "--record", "{bag}", "--record-images"], ["--record-images", "not images"]),
])
def test_bad_input_is_one_line_exit_2(tmp_path: Path, args: list[str], words: list[str]) -> None:
    bad = tmp_path / "bad.yaml"
    text = (CONFIG / "paper_fig8.yaml").read_text().replace("position: [0.5, 0.0, 0.0]", "position: [0.5, 0.0]")
    assert text != (CONFIG / "paper_fig8.yaml").read_text()
    bad.write_text(text)
    paths = {"bad": str(bad), "missing": str(tmp_path / "nope.yaml"), "fig8": str(CONFIG / "paper_fig8.yaml"),
             "bag": str(tmp_path / "bag")}
    run_dir = tmp_path / "run"
    proc = subprocess.run(amphi("run", *[a.format(**paths) for a in args], "--run-dir", str(run_dir)),
                          capture_output=True, text=True, env=env(), cwd=tmp_path, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("amphi: error:"), proc.stderr
    assert all(w in lines[0] for w in words), lines[0]
    assert not run_dir.exists()  # nothing written, nothing started


@pytest.mark.parametrize("args, words", [
    (["robot", "--scenario", "{fig8}", "--id", "4"], ["--id 4", "scripted"]),
    (["robot", "--scenario", "{fig8}", "--id", "7"], ["--id 7", "not a robot"]),
    (["robot", "--scenario", "{missing}", "--id", "1"], ["cannot read file"]),
    (["sim", "--scenario", "{fig8}", "--realtime-factor", "0"], ["--realtime-factor"]),
    # a reliable reader never matches the best-effort clouds of a realtime run: the mode is not guessed
    (["record", "{bag}", "--scenario", "{fig8}"], ["--mode", "required"]),
    (["record", "{bag}", "--images"], ["--images", "--scenario"]),
])
def test_single_node_bad_input_is_one_line_exit_2(tmp_path: Path, args: list[str], words: list[str]) -> None:
    paths = {"missing": str(tmp_path / "nope.yaml"), "fig8": str(CONFIG / "paper_fig8.yaml"),
             "bag": str(tmp_path / "bag")}
    proc = subprocess.run(amphi(*[a.format(**paths) for a in args], "--domain-id", str(domain())),
                          capture_output=True, text=True, env=env(), cwd=tmp_path, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("amphi: error:"), proc.stderr
    assert all(w in lines[0] for w in words), lines[0]


# --------------------------------------------------------------------- amphi sim + amphi robot by hand


def test_single_nodes_by_hand(tmp_path: Path) -> None:
    """``amphi sim`` (autostart) and three ``amphi robot`` in one domain: the same result as the batch engine."""
    d = str(domain())
    fig8 = str(CONFIG / "paper_fig8.yaml")
    procs: list[subprocess.Popen[str]] = []
    try:
        robots = [subprocess.Popen(amphi("robot", "--scenario", fig8, "--id", str(i), "--set", "duration=5",
                                         "--domain-id", d, "--mode", "lockstep"), stdout=subprocess.DEVNULL,
                                   stderr=subprocess.PIPE, text=True, env=env(), cwd=tmp_path) for i in (1, 2, 3)]
        procs += robots
        sim = subprocess.Popen(amphi("sim", "--scenario", fig8, "--set", "duration=5", "--domain-id", d,
                                     "--run-dir", str(tmp_path / "run")),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env(), cwd=tmp_path)
        procs.append(sim)
        out, sim_err = sim.communicate(timeout=150)
        assert sim.returncode == 0, sim_err
        assert "updates U" in out
        for r in robots:
            r.send_signal(signal.SIGINT)
        for r in robots:
            r.wait(timeout=10)
            assert r.returncode == 0, r.stderr.read() if r.stderr else ""
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    ros = RunSummary.from_dict(json.loads((tmp_path / "run" / "summary.json").read_text()))
    ref = run_batch(load(fig8, ["duration=5"])).summary
    assert [e.events for e in ros.edges] == [e.events for e in ref.edges]
    assert [r.updates for r in ros.robots] == [r.updates for r in ref.robots]


# ---------------------------------------------------------------------------------- pieces, no ROS


def test_prepare_writes_the_run_directory(tmp_path: Path) -> None:
    opts = orchestrator.RunOptions(str(CONFIG / "paper_fig8.yaml"), mode="realtime", duration=3.0, seed=7,
                                   sets=["trigger.sigma=0.3"], domain_id=17, run_dir=str(tmp_path / "r"))
    plan = orchestrator.prepare(opts, base_env={"PATH": "/bin"}, python="/py")
    assert plan.domain_id == 17 and plan.mode == "realtime"
    assert [c.name for c in plan.children] == ["sim", "robot1", "robot2", "robot3"]
    assert [c.node for c in plan.children] == [topics.sim_node(), *(topics.robot_node(i) for i in (1, 2, 3))]
    assert plan.children[2].argv[:3] == ["/py", "-m", "amphi_ros.robot_node"]
    assert plan.children[2].argv[-2:] == ["-r", f"__ns:={topics.robot_namespace(2)}"]
    assert plan.env["ROS_DOMAIN_ID"] == "17" and plan.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert plan.env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(plan.run_dir / "fastdds_profile.xml")
    assert plan.env["PATH"] == "/bin"
    resolved = load(str(plan.scenario_file))
    assert resolved.duration == 3.0 and resolved.seed == 7 and resolved.trigger.sigma.tolist() == [0.3] * 4
    import yaml

    from amphi_cli.orchestrator.plan import use_roster

    params = yaml.safe_load((plan.run_dir / "params" / "robot2.yaml").read_text())
    # the participants the orchestrator pins, and the start from it alone (docs/reliability.md)
    roster = {"roster_file": str(plan.run_dir / "roster.json"),
              "start_publishers": topics.orchestrator_node()} if use_roster() else {}
    assert params == {topics.robot_node(2): {"ros__parameters": {
        "scenario_file": str(plan.scenario_file), "mode": "realtime", "run_dir": str(plan.run_dir),
        "robot_id": 2, "use_sim_time": False,  # realtime at 1x: the system clock, as on a robot
        "cmd_heartbeat_s": DEFAULT_HEARTBEAT_S, **roster}}}  # event-driven actuation (docs/design.md §21)
    assert "<initialAnnouncements>" in (plan.run_dir / "fastdds_profile.xml").read_text()


@pytest.mark.parametrize(("exported", "given", "noted"), [("173", None, True), ("", None, False), ("173", 17, False)])
def test_the_banner_says_when_the_run_is_not_on_the_exported_domain(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                    exported: str, given: int | None,
                                                                    noted: bool) -> None:
    import io

    from amphi_cli.orchestrator.session import _announce

    monkeypatch.setenv("ROS_DOMAIN_ID", exported)
    opts = orchestrator.RunOptions(str(CONFIG / "paper_fig8.yaml"), domain_id=given, run_dir=str(tmp_path / "r"))
    plan = orchestrator.prepare(opts, base_env={"PATH": "/bin"}, python="/py")
    err = io.StringIO()
    _announce(plan, opts, err)
    note = f"not $ROS_DOMAIN_ID=173 (--domain-id 173 to run there); join it with --domain-id {plan.domain_id}"
    assert (note in err.getvalue()) == noted, err.getvalue()


def test_prepare_keeps_a_users_dds_profile_and_refuses_a_used_run_dir(tmp_path: Path) -> None:
    opts = orchestrator.RunOptions(str(CONFIG / "paper_fig8.yaml"), domain_id=5, run_dir=str(tmp_path / "r"))
    plan = orchestrator.prepare(opts, base_env={"FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"})
    assert plan.profile_file is None and plan.env["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/mine.xml"
    with pytest.raises(orchestrator.CliError, match="not empty"):
        orchestrator.prepare(opts)


LOOPBACK_LOCATOR = "<locator><udpv4><address>127.0.0.1</address></udpv4></locator>"
EVERY_INTERFACE_LOCATOR = "<locator><udpv4></udpv4></locator>"  # Fast DDS: every interface's address


@pytest.mark.parametrize(("scenario", "mode", "env", "locator"), [
    ("paper_fig8.yaml", "realtime", {}, LOOPBACK_LOCATOR),  # one host: no shared-memory port a frozen robot could hold
    ("paper_fig8.yaml", "lockstep", {}, None),  # a frozen robot stops the clock anyway: shared memory's speed
    # other machines take part: UDP on every interface, which they can reach
    ("paper_fig8.yaml", "realtime", {"ROS_STATIC_PEERS": "192.168.50.11"}, EVERY_INTERFACE_LOCATOR),
    ("images_triangle.yaml", "realtime", {}, LOOPBACK_LOCATOR),  # the image readers alone keep shared memory (below)
    ("images_triangle.yaml", "lockstep", {}, None),
])
def test_prepare_puts_realtime_user_data_on_udp_only(tmp_path: Path, scenario: str, mode: str, env: dict[str, str],
                                                     locator: str | None) -> None:
    opts = orchestrator.RunOptions(str(CONFIG / scenario), mode=mode, domain_id=5, run_dir=str(tmp_path / "r"))
    plan = orchestrator.prepare(opts, base_env=env)
    xml = plan.profile_file.read_text()  # type: ignore[union-attr]
    images = scenario.startswith("images")
    assert ("<defaultUnicastLocatorList>" in xml) == (locator is not None)
    assert locator is None or locator in xml
    assert ("<segment_size>33554432</segment_size>" in xml) == images  # the sim sends images from a 32 MB segment
    assert "<leaseDuration>" in xml
    # in a realtime image run the perception nodes, which read the images, get a profile with a shared-memory port
    own = {c.name: c.env.get("FASTRTPS_DEFAULT_PROFILES_FILE") for c in plan.children}
    readers = {name for name in own if name.startswith("perception")}
    assert len(readers) == (3 if images else 0)
    assert {name for name, f in own.items() if f} == (readers if images and locator else set())
    for name in readers & {name for name, f in own.items() if f}:
        reader_xml = Path(own[name]).read_text()  # type: ignore[arg-type]
        assert "<segment_size>33554432</segment_size>" in reader_xml and "<defaultUnicastLocatorList>" not in reader_xml


@pytest.mark.parametrize(("mode", "peers", "reader", "locator"), [
    ("realtime", "", False, LOOPBACK_LOCATOR),  # `amphi robot`, `amphi sim`, `amphi thrusters` on one host
    ("realtime", "10.0.0.2", False, EVERY_INTERFACE_LOCATOR),  # on a robot of a fleet: the others reach it
    ("lockstep", "", False, None),
    ("realtime", "", True, None),  # `amphi perception`: it reads images over shared memory
])
def test_hand_started_nodes_take_the_runs_transport_rule(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, mode: str,
                                                         peers: str, reader: bool, locator: str | None) -> None:
    import argparse

    from amphi_cli.nodes import _set_environment

    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    monkeypatch.setenv("ROS_STATIC_PEERS", peers)
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID"):
        monkeypatch.setenv(key, os.environ.get(key, ""))  # restored after the test: _set_environment sets them
    args = argparse.Namespace(mode=mode, discovery_range="LOCALHOST", domain_id=None)
    _set_environment(args, tmp_path, large_data=reader, image_reader=reader)
    xml = Path(os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"]).read_text()
    assert ("<defaultUnicastLocatorList>" in xml) == (locator is not None) and (locator is None or locator in xml)
    assert ("<segment_size>33554432</segment_size>" in xml) == reader


def test_one_host_needs_localhost_discovery_and_no_static_peers() -> None:
    from amphi_cli.orchestrator.dds import one_host

    assert one_host("LOCALHOST", {}) and one_host("LOCALHOST", {"ROS_STATIC_PEERS": " "})
    assert not one_host("SUBNET", {}) and not one_host("SYSTEM_DEFAULT", {})
    assert not one_host("LOCALHOST", {"ROS_STATIC_PEERS": "10.0.0.2;10.0.0.3"})


def test_udp_user_data_is_on_loopback_on_one_host_else_on_every_interface() -> None:
    from xml.etree import ElementTree

    from amphi_cli.orchestrator.dds import EVERY_INTERFACE, LOOPBACK, fastdds_profile, udp_user_data_address

    assert udp_user_data_address("LOCALHOST", {}) == LOOPBACK
    assert udp_user_data_address("LOCALHOST", {"ROS_STATIC_PEERS": "192.168.50.11"}) == EVERY_INTERFACE
    assert udp_user_data_address("SUBNET", {}) == EVERY_INTERFACE
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    for address in (LOOPBACK, EVERY_INTERFACE):  # one UDP locator; without an address Fast DDS takes every interface
        root = ElementTree.fromstring(fastdds_profile(udp_user_data=address))
        locators = root.findall(".//f:rtps/f:defaultUnicastLocatorList/f:locator/f:udpv4", ns)
        assert len(locators) == 1, address
        assert [a.text for a in locators[0].findall("f:address", ns)] == ([address] if address else [])
    assert "defaultUnicastLocatorList" not in fastdds_profile() + fastdds_profile(large_data=True)


def test_pick_domain_id_skips_domains_in_use() -> None:
    busy = {5, 6, 7}
    assert orchestrator.pick_domain_id(lambda d: d in busy, start=4) == 8
    assert orchestrator.pick_domain_id(lambda d: False, start=231) == 232
    assert orchestrator.pick_domain_id(lambda d: False, start=232) == 1
    assert 1 <= orchestrator.pick_domain_id() <= 232
    with pytest.raises(orchestrator.CliError, match="no free ROS domain"):
        orchestrator.pick_domain_id(lambda d: True)


def test_shm_names() -> None:
    assert orchestrator.shm_base("sem.fastrtps_port7411_mutex") == "fastrtps_port7411"
    assert orchestrator.shm_base("fastrtps_port7411_el") == "fastrtps_port7411"
    assert orchestrator.shm_base("fastrtps_0a1b2c") == "fastrtps_0a1b2c"
    assert orchestrator.shm._shm_name("/dev/shm/fastrtps_0a1b (deleted)") == "fastrtps_0a1b"
    assert orchestrator.shm._shm_name("/dev/shm/lttng-ust-wait-6") is None


def test_run_summary_round_trips_through_json(paper_fig8) -> None:
    s = run_batch(paper_fig8).summary
    s.extra["mode"] = "lockstep"
    back = RunSummary.from_dict(json.loads(s.to_json()))
    assert back == s


def test_progress_line() -> None:
    line = orchestrator.Progress.line({"sample": "200", "samples": "800", "sim_time_s": "10.000",
                                       "sim_per_wall": "12.34", "events": "57", "held_commands": "0"}, 40.0)
    assert line == "sim t = 10.000 / 40 s ( 25.0%)  12.3x real time  events 57"
    assert "real-time factor -" in orchestrator.Progress.line({"sim_per_wall": "none"}, 40.0)
