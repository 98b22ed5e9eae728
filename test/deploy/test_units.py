"""deploy/: the systemd units and their environment file mean what they say (docs/deploy.md "systemd")."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from conftest import REPO

DEPLOY = REPO / "deploy"
UNITS = ["amphi-robot@.service", "amphi-thrusters@.service"]


def systemd_environment(text: str) -> dict[str, str]:
    """What systemd's ``EnvironmentFile=`` sets: ``KEY=VALUE`` lines, the value everything after ``=`` with the
    surrounding blanks and one pair of quotes removed (an inline ``# ...`` stays part of it); lines starting with
    ``#`` or ``;`` are comments (systemd.exec(5))."""
    env = {}
    for line in text.splitlines():
        line = line.strip()
        if not line or line[0] in "#;" or "=" not in line:
            continue
        key, value = (part.strip() for part in line.split("=", 1))
        if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
            value = value[1:-1]
        env[key] = value
    return env


def shell_environment(path: Path) -> dict[str, str]:
    """What a shell sourcing the file sets (only the file's own keys)."""
    out = subprocess.run(["bash", "-c", 'set -a; source "$1"; env -0', "bash", str(path)], env={},
                         capture_output=True, check=True).stdout.decode()
    return dict(item.split("=", 1) for item in out.split("\0") if "=" in item)


def test_robot_env_means_the_same_to_systemd_and_to_a_shell() -> None:
    # systemd keeps an inline comment in the value: `--domain-id "42   # the fleet's domain"` was exit 2, and
    # Restart=on-failure would have restarted it for ever
    path = DEPLOY / "robot.env"
    systemd = systemd_environment(path.read_text())
    shell = shell_environment(path)
    assert systemd, "robot.env sets nothing"
    assert {k: shell.get(k) for k in systemd} == systemd
    assert not [k for k, v in systemd.items() if "#" in v], systemd


@pytest.mark.parametrize("unit", UNITS)
def test_units_use_only_what_robot_env_sets_and_stay_failed_on_bad_input(unit: str) -> None:
    text = (DEPLOY / unit).read_text()
    assert "EnvironmentFile=/etc/amphi/robot.env" in text
    used = set(re.findall(r"\$(AMPHI_[A-Z_]+|ROS_[A-Z_]+)", text))
    assert used <= set(systemd_environment((DEPLOY / "robot.env").read_text())), used
    assert "RestartPreventExitStatus=2" in text  # bad input: a restart cannot fix it
