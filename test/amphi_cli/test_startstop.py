"""``amphi start`` / ``amphi stop`` without the simulator's autostart: robot nodes (realtime, the default of
``amphi robot``) + the sim as plant only + ``amphi start --in 2s`` form the triangle."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor

from amphi_cli import startstop
from amphi_cli.common import CliError, stop_processes
from amphi_cli.main import main
from amphi_cli.orchestrator.dds import pick_domain_id
from amphi_cli.startstop import parse_delay
from amphi_msgs_py import qos, topics
from conftest import CONFIG, REPO

DURATION_S = 20.0


def test_parse_delay() -> None:
    assert [parse_delay(t) for t in ("2s", "500ms", "1.5", " 1min ")] == [2.0, 0.5, 1.5, 60.0]
    for bad in ("soon", "-2s", "2h", "7200"):
        with pytest.raises(CliError, match="--in"):
            parse_delay(bad)


@pytest.mark.parametrize("argv", [
    ["stop", "--timeout", "-1"], ["stop", "--timeout", "nan"], ["stop", "--wait", "-0.5"], ["stop", "--wait", "nan"],
    ["start", str(CONFIG / "paper_fig8.yaml"), "--timeout", "-1"],
    ["start", str(CONFIG / "paper_fig8.yaml"), "--timeout", "nan"],
])
def test_a_negative_or_nan_duration_is_refused_before_anything_is_published(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    def no_ros(*args: object) -> None:
        raise AssertionError("a ROS node was made: the stop or start would have been published")

    monkeypatch.setattr(startstop, "_Ros", no_ros)
    assert main([*argv, "--domain-id", "162"]) == 2
    err = capsys.readouterr().err
    option = argv[-2]
    assert err.startswith(f"amphi: error: {option}: must be >= 0 s, got {argv[-1]}") and err.count("\n") == 1, err


def test_realtime_robots_and_plant_only_sim_started_by_amphi_start(tmp_path: Path) -> None:
    domain = pick_domain_id()
    scratch = tmp_path / "tmp"  # the processes' TMPDIR: what they leave there is checked at the end
    scratch.mkdir()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=str(REPO / "src"),
               TMPDIR=str(scratch))
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    fig8 = str(CONFIG / "paper_fig8.yaml")
    common = ["--scenario", fig8, "--set", f"duration={DURATION_S}", "--domain-id", str(domain)]
    amphi = [sys.executable, "-m", "amphi_cli.main"]
    run_dir = tmp_path / "run"
    context = rclpy.context.Context()
    rclpy.init(args=[], context=context, domain_id=domain)
    node = rclpy.create_node("test_operator", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    states: dict[str, str] = {}
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                             lambda m: states.update({s.name: {kv.key: kv.value for kv in s.values}.get("state", "")
                                                      for s in m.status}), qos.diagnostics_qos())
    procs: list[subprocess.Popen[bytes]] = []
    logs = {name: tmp_path / f"{name}.log" for name in ("robot1", "robot2", "robot3", "sim", "start")}
    try:
        for rid in (1, 2, 3):
            with logs[f"robot{rid}"].open("wb") as log:
                # robot 1 says every 0.5 s what it waits for (default 10 s: the start may come sooner than that)
                report = ["--ros-args", "-p", "wait_report_s:=0.5"] if rid == 1 else []
                procs.append(subprocess.Popen([*amphi, "robot", *common, "--id", str(rid), *report], env=env,
                                              stdout=log, stderr=subprocess.STDOUT))
        with logs["sim"].open("wb") as log:
            sim = subprocess.Popen([*amphi, "sim", *common, "--mode", "realtime", "--no-autostart", "--run-dir",
                                    str(run_dir)], env=env, stdout=log, stderr=subprocess.STDOUT)
        procs.append(sim)
        names = [topics.sim_node(), *(topics.robot_node(i) for i in (1, 2, 3))]
        deadline = time.monotonic() + 120
        while not all(states.get(n) == "ready" for n in names):  # the operator starts a fleet that is up
            assert time.monotonic() < deadline and all(p.poll() is None for p in procs), states
            executor.spin_once(timeout_sec=0.05)
        # held (no --exit) until the run is over, as an operator would: a node that matches the latched start
        # only after `amphi start --exit` has left never gets it (seen: the plant-only sim on a loaded machine)
        with logs["start"].open("wb") as log:
            start = subprocess.Popen([*amphi, "start", fig8, "--in", "2s", "--domain-id", str(domain),
                                      "--set", f"duration={DURATION_S}"], env=env, stdout=log,
                                     stderr=subprocess.STDOUT)
        procs.append(start)
        sim.wait(timeout=DURATION_S + 60)
        assert sim.returncode == 0, logs["sim"].read_text()[-3000:]
        assert start.poll() is None, logs["start"].read_text()  # it held the start for the whole run
        said = logs["start"].read_text()
        assert "every robot runs (3)" in said and f"ROS_DOMAIN_ID {domain}" in said, said
        waiting = logs["robot1"].read_text()
        assert f"ROS_DOMAIN_ID {domain}," in waiting  # the banner names the domain
        assert f"on ROS_DOMAIN_ID={domain} for: {topics.START}" in waiting  # it said what it waited for, and who
    finally:
        stop_processes(procs)
        executor.shutdown(timeout_sec=0.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    # their temporary directories (parameters, profiles) are gone: `amphi start` left its profile's until 12-18
    assert sorted(p.name for p in scratch.iterdir()) == []
    summary = json.loads((run_dir / "summary.json").read_text())
    finals = [e["final_error_m"] for e in summary["edges"]]
    assert max(finals) < 0.01, finals  # the triangle formed
    assert summary["extra"]["mode"] == "realtime"
    positions = np.load(run_dir / "positions.npy")
    assert np.linalg.norm(positions[-1, 0] - positions[0, 0]) > 5.0  # robot 1 drove to the target's side
