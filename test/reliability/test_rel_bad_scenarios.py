"""Fault 1: every invalid scenario of ``test/amphi_cli/test_invalid_scenarios.py`` given to ``amphi run``.

The same one-line contract as ``check`` and ``simulate`` (that file tests those two): one line on stderr naming the
field and the reason, exit status 2, no traceback, no run directory, no process spawned.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from amphi_cli import orchestrator
from amphi_cli.main import main

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("_amphi_invalid_cases", HERE.parent / "amphi_cli" /
                                               "test_invalid_scenarios.py")
assert _spec is not None and _spec.loader is not None
_cases = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_cases)
CASES: list[tuple[str, Any, str, str]] = _cases.CASES
write = _cases.write


def test_at_least_25_distinct_cases() -> None:
    assert len({c[0] for c in CASES}) >= 25


@pytest.mark.parametrize(("case", "doc", "field", "reason"), CASES, ids=[c[0] for c in CASES])
def test_run_refuses_invalid_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                      monkeypatch: pytest.MonkeyPatch, case: str, doc: Any, field: str,
                                      reason: str) -> None:
    def no_spawn(self: orchestrator.Supervisor) -> None:
        raise AssertionError(f"{case}: amphi run started processes for an invalid scenario")

    monkeypatch.setattr(orchestrator.Supervisor, "start", no_spawn)
    run_dir = tmp_path / "run"
    code = main(["run", str(write(tmp_path, doc)), "--run-dir", str(run_dir), "--domain-id", "0"])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("amphi: error: ")
    assert field in lines[0] and reason in lines[0], lines[0]
    assert "Traceback" not in err
    assert not run_dir.exists(), "a run directory was written for an invalid scenario"


def test_run_process_prints_one_line(tmp_path: Path) -> None:
    """The real ``amphi run`` process (no in-process shortcut): one line, exit 2, nothing written."""
    case = next(c for c in CASES if c[0] == "no-spanning-tree")
    run_dir = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "amphi_cli.main", "run", str(write(tmp_path, case[1])),
                           "--run-dir", str(run_dir)], capture_output=True, text=True, timeout=60,
                          env={**__import__("os").environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and case[2] in proc.stderr and "Traceback" not in proc.stderr
    assert not run_dir.exists()
