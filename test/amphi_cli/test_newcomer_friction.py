"""The newcomer's friction of issue 14, each fixed and kept fixed: what a first session with amphi ran into."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from amphi_cli import orchestrator
from amphi_cli.orchestrator.plan import RunOptions, prepare
from amphi_cli.orchestrator.session import describe_layout

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"


def amphi(*args: str, timeout: float = 120.0, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    return subprocess.run([sys.executable, "-m", "amphi_cli.main", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=cwd)


def one_error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if "error" in line.lower()]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


def test_sourcing_env_sh_leaves_the_users_shell_options_alone(tmp_path: Path) -> None:
    """``source scripts/env.sh; false; echo still here`` prints: no ``set -euo pipefail`` left behind. The script
    runs in a copy of the repository layout whose environment is already installed (nothing is installed here)."""
    (tmp_path / "scripts").mkdir()
    (tmp_path / "scripts" / "env.sh").write_text((REPO / "scripts" / "env.sh").read_text())
    (tmp_path / "pyproject.toml").write_text("")
    venv_bin = tmp_path / ".venv" / "bin"
    venv_bin.mkdir(parents=True)
    (venv_bin / "python").write_text("#!/bin/sh\nexit 0\n")
    (venv_bin / "python").chmod(0o755)
    stamp = tmp_path / ".venv" / ".amphi-installed"
    stamp.write_text("")
    os.utime(stamp, (time.time() + 10, time.time() + 10))  # newer than pyproject.toml: installed
    out = subprocess.run(["bash", "-c", f"source {tmp_path}/scripts/env.sh; false; echo still here $-; "
                          "set -o | grep -E '^(errexit|nounset|pipefail)'; echo $ROS_AUTOMATIC_DISCOVERY_RANGE"],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert "still here" in out.stdout
    assert all(line.split()[-1] == "off" for line in out.stdout.splitlines() if line.startswith(
        ("errexit", "nounset", "pipefail"))), out.stdout
    assert out.stdout.splitlines()[-1] == "LOCALHOST"


def test_amphi_without_arguments_points_to_help() -> None:
    out = amphi()
    assert out.returncode == 2
    line = one_error_line(out.stderr)
    assert line.endswith("(see amphi --help)") and "amphi amphi" not in line


def test_simulate_plots_into_a_file_is_refused_before_the_simulation(tmp_path: Path) -> None:
    target = tmp_path / "plots.png"
    target.write_text("not a folder")
    out = amphi("simulate", str(CONFIG / "paper_fig8.yaml"), "--plots", str(target))
    assert out.returncode == 2 and out.stdout == ""  # no table: refused before simulating
    assert "--plots" in one_error_line(out.stderr) and "is a file" in out.stderr


def test_bag_info_and_repair_refuse_a_folder_that_is_no_bag(tmp_path: Path) -> None:
    folder = tmp_path / "not_a_bag"
    folder.mkdir()
    (folder / "notes.txt").write_text("hello")
    for command in ("info", "repair"):
        out = amphi("bag", command, str(folder))
        assert out.returncode == 2, (command, out.stdout, out.stderr)
        assert "not a bag" in one_error_line(out.stderr) and "Repaired" not in out.stdout
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt"]  # repair wrote nothing


def test_banner_counts_only_robot_processes(tmp_path: Path) -> None:
    opts = RunOptions(scenario=str(CONFIG / "paper_fig8.yaml"), run_dir=str(tmp_path / "run"),
                      record=str(tmp_path / "bag"), allow_gamma_above_bound=True)
    assert describe_layout(prepare(opts), single_process=False) == "sim + 3 robot processes + recorder"


@pytest.mark.parametrize(("command", "parameter"), [
    (["robot", "--id", "1"], "typo:=1"), (["robot", "--id", "1"], "measurement_timeout_s:=abc"),
    (["sim", "--run-dir", "{run}"], "command_timeout_s:=-1"), (["perception", "--id", "1"], "typo:=1")])
def test_a_bad_ros_parameter_is_one_line_and_exit_2(tmp_path: Path, command: list[str], parameter: str) -> None:
    # the whole stderr: once the banner came first and the node's own "error: ..." (no "amphi:") after it
    scenario = CONFIG / ("images_triangle.yaml" if command[0] == "perception" else "paper_fig8.yaml")
    out = amphi(*[a.format(run=tmp_path / "run") for a in command], "--scenario", str(scenario),
                "--allow-gamma-above-bound", "--domain-id", str(orchestrator.pick_domain_id()), "--ros-args", "-p",
                parameter)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"amphi: error: {parameter.split(':=')[0]}"), out.stderr


def test_robot_alone_on_its_domain_says_whom_it_waits_for_then_gives_up() -> None:
    """A robot started with a domain id nobody else uses: it names the topics and the peers it waits for, and
    gives up after wait_timeout_s with exit 1 instead of waiting in silence."""
    domain = orchestrator.pick_domain_id()
    started = time.monotonic()
    out = amphi("robot", "--scenario", str(CONFIG / "paper_fig8.yaml"), "--id", "1", "--allow-gamma-above-bound",
                "--domain-id", str(domain), "--ros-args", "-p", "wait_timeout_s:=3.0", "-p", "wait_report_s:=1.0")
    assert out.returncode == 1, out.stderr
    assert time.monotonic() - started < 60
    assert f"ROS_DOMAIN_ID={domain}" in out.stderr and "/robot1/stereo/points" in out.stderr
    assert "a publisher: the sim /sim" in out.stderr and "a subscriber: the sim /sim" in out.stderr  # who, by name
    assert "Giving up (wait_timeout_s)" in out.stderr and "Traceback" not in out.stderr


def test_record_topics_may_follow_the_options() -> None:
    # the README's order, `amphi record DIR --scenario S TOPIC ...`, was "unrecognized arguments: TOPIC"
    from amphi_cli.main import build_parser

    parser = build_parser("record")
    args = parser.parse_args(["record", "bag", "/robot1/pose", "--scenario", "s.yaml", "--mode", "realtime", "/clock"])
    assert (args.bag, args.topics, args.scenario, args.mode) == ("bag", ["/robot1/pose", "/clock"], "s.yaml",
                                                                  "realtime")
    with pytest.raises(SystemExit) as exc:  # an unknown option is still one
        parser.parse_args(["record", "bag", "--scenario", "s.yaml", "--nope", "/clock"])
    assert exc.value.code == 2
