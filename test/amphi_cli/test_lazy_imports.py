"""Each command imports only what it uses (issue 18): what a fresh interpreter has loaded after the command ran."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from amphi_cli.main import COMMANDS

REPO = Path(__file__).resolve().parents[2]
PROBE = """
import contextlib, io, json, sys
from amphi_cli.main import main
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
    code = main(sys.argv[1:])
print(json.dumps({"code": code, "modules": sorted({m.split(".")[0] for m in sys.modules})}))
"""
HEAVY = {"scipy", "matplotlib", "cv2", "rclpy", "foxglove", "distributed", "dask", "serial", "multiprocessing"}


def loaded_after(*argv: str) -> set[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    out = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, cwd=REPO, env=env,
                         timeout=120, check=True)
    got = json.loads(out.stdout.splitlines()[-1])
    assert got["code"] == 0, out.stderr
    return set(got["modules"])


def test_help_imports_neither_numpy_nor_anything_heavy() -> None:
    loaded = loaded_after("--help")
    assert not loaded & (HEAVY | {"numpy", "yaml", "amphi_formation", "amphi_sim"}), loaded & (HEAVY | {"numpy"})


def test_simulate_imports_the_engine_but_no_plotting_ros_images_or_worker_pool() -> None:
    loaded = loaded_after("simulate", "config/paper_tuned.yaml")
    assert {"numpy", "amphi_sim", "amphi_formation"} <= loaded
    assert not loaded & HEAVY, loaded & HEAVY


@pytest.mark.parametrize("command", list(COMMANDS))
def test_command_help_imports_neither_numpy_yaml_nor_anything_heavy(command: str) -> None:
    """``amphi <command> --help`` builds one parser: argparse and light modules only, whatever the command runs."""
    loaded = loaded_after(command, "--help")
    heavy = HEAVY | {"numpy", "yaml", "amphi_sim"}
    assert not loaded & heavy, loaded & heavy


def test_report_reads_a_bag_without_rclpy(tmp_path: Path) -> None:
    """``amphi report BAG`` reads the bag with rosbags: the wire contract's names, conversions and checks come
    without rclpy (amphi_msgs_py re-exports its QoS profiles lazily), and so do the plots' numpy and matplotlib."""
    from test_report import reshaping_scenario_text, write_bag

    from amphi_formation.scenario import parse_scenario
    from amphi_sim.engine import run_batch

    text = reshaping_scenario_text()
    bag = tmp_path / "bag"
    write_bag(bag, text, run_batch(parse_scenario(text)))
    loaded = loaded_after("report", str(bag), "--out", str(tmp_path / "plots"))
    assert {"numpy", "rosbags", "matplotlib"} <= loaded
    assert "rclpy" not in loaded
