"""``amphi simulate --sweep --jobs N``: worker processes give the same table as one process; every grid point is
validated before any runs; Ctrl-C keeps the points that ran."""

from __future__ import annotations

import contextlib
import json
import os
import re
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import IO

import pytest

from amphi_cli import simulate
from amphi_cli.main import main
from conftest import CONFIG

SWEEP = [str(CONFIG / "paper_fig8.yaml"), "--set", "duration=4", "--sweep", "trigger.sigma=0.2:0.5:3",
         "--sweep", "omega=0.8:0.9:2"]


def test_parallel_sweep_equals_serial(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    tables = []
    for jobs in ("1", "2"):
        out = tmp_path / f"sweep{jobs}.json"
        assert main(["simulate", *SWEEP, "--jobs", jobs, "--json", str(out)]) == 0
        captured = capsys.readouterr()
        assert "6/6 runs" in captured.err  # the progress bar reached the end
        tables.append((captured.out, json.loads(out.read_text())))
    assert tables[0] == tables[1]
    rows = tables[1][1]
    assert [(r["trigger.sigma"], r["omega"]) for r in rows] == [(s, o) for s in (0.2, 0.35, 0.5) for o in (0.8, 0.9)]


def test_parallel_sweep_reports_a_bad_point(capsys: pytest.CaptureFixture[str]) -> None:
    # gamma = 0.5 is above the bound: the worker's refusal becomes the usual one-line error
    assert main(["simulate", str(CONFIG / "paper_tuned.yaml"), "--set", "duration=2",
                 "--sweep", "trigger.gamma=0.1:0.5:3", "--jobs", "2"]) == 2
    assert "trigger.gamma" in capsys.readouterr().err
    assert main(["simulate", *SWEEP, "--jobs", "0"]) == 2
    assert "--jobs" in capsys.readouterr().err


@pytest.mark.parametrize(("sweep", "named", "reason"), [
    ("trigger.gamma=0.1:0.5:3", "--sweep trigger.gamma=0.5: ", "not below the bound"),  # above ω·λ₂ = 0.344 1/s
    ("nosuch.key=0:1:2", "--sweep nosuch.key=0: ", "unknown key"),
    ("apf.d0=0.6:0.1:3", "--sweep apf.d0=0.1: ", "must exceed the radius"),  # the last point: d0 ≤ r
])
def test_every_point_is_checked_before_any_runs(sweep: str, named: str, reason: str, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str],
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    ran: list[int] = []
    real = simulate.sweep_point
    monkeypatch.setattr(simulate, "sweep_point", lambda task: (ran.append(task[0]), real(task))[1])
    out = tmp_path / "sw.json"
    assert main(["simulate", str(CONFIG / "paper_tuned.yaml"), "--set", "duration=2", "--sweep", sweep,
                 "--jobs", "1", "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("amphi: error: ") and err.count("\n") == 1, err  # no progress bar: nothing ran
    assert named in err and reason in err, err
    assert ran == [] and not out.exists()


def test_a_key_swept_twice_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    # it ran a grid of duplicate points under two columns of the same key (seeds 5, 6, 5, 6; never 0 or 1)
    assert main(["simulate", str(CONFIG / "paper_fig8.yaml"), "--sweep", "seed=0:1:2", "--sweep", "seed=5:6:2"]) == 2
    assert capsys.readouterr().err == "amphi: error: --sweep seed: given twice (one range per key)\n"


def test_gamma_opt_in_reaches_every_point(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", str(CONFIG / "paper_tuned.yaml"), "--set", "duration=1", "--sweep",
                 "trigger.gamma=0.3:0.5:2", "--jobs", "1", "--allow-gamma-above-bound"]) == 0
    assert "2/2 runs" in capsys.readouterr().err


def _wait_for(stream: IO[bytes], pattern: str, timeout_s: float) -> str:
    """What ``stream`` said until ``pattern`` matched it (the progress bar ends no line: read bytes as they come)."""
    seen = b""
    deadline = time.monotonic() + timeout_s
    with selectors.DefaultSelector() as sel:
        sel.register(stream, selectors.EVENT_READ)
        while not re.search(pattern, seen.decode(errors="replace")):
            left = deadline - time.monotonic()
            assert left > 0, f"no {pattern!r} within {timeout_s} s: {seen[-300:]!r}"
            if sel.select(left):
                chunk = os.read(stream.fileno(), 4096)
                assert chunk, f"stderr closed before {pattern!r}: {seen[-300:]!r}"
                seen += chunk
    return seen.decode(errors="replace")


@pytest.mark.parametrize(("jobs", "sig", "group"), [
    ("1", signal.SIGINT, True), ("2", signal.SIGINT, True),  # Ctrl-C
    ("2", signal.SIGTERM, False), ("2", signal.SIGTERM, True)])  # kill PID, and a stop of the whole group
def test_ctrl_c_keeps_the_points_that_ran(jobs: str, sig: signal.Signals, group: bool, tmp_path: Path) -> None:
    # 30 points of ~0.5 s each: SIGINT once one is done, long before the last
    out = tmp_path / "sw.json"
    cmd = [sys.executable, "-m", "amphi_cli.main", "simulate", str(CONFIG / "paper_fig8.yaml"), "--set",
           "duration=200", "--sweep", "trigger.sigma=0.1:0.5:30", "--jobs", jobs, "--json", str(out)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    # Ctrl-C as a terminal sends it: SIGINT to the process group (amphi and its pool workers), the child in a group
    # of its own, handling SIGINT (a shell's background job starts with it ignored)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert proc.stderr is not None
        err = _wait_for(proc.stderr, r"\] [1-9][0-9]*/30 runs", timeout_s=60)
        (os.killpg if group else os.kill)(proc.pid, sig)
        seen = max(int(n) for n in re.findall(r"\] ([0-9]+)/30 runs", err))
        stdout, rest = proc.communicate(timeout=30)
    finally:
        with contextlib.suppress(ProcessLookupError):  # the group: amphi and any worker it left behind
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    err += rest.decode()
    table = stdout.decode().splitlines()
    assert proc.returncode == 128 + int(sig), err
    ran = int(re.fullmatch(r"interrupted: (\d+) of 30 points ran", table[-1])[1])  # type: ignore[index]
    assert seen <= ran < 30 and len(table) == 1 + ran + 1  # the header, the points, the partial mark
    said = [line for line in re.split(r"[\r\n]", err) if line.strip() and not line.startswith("[")]  # no bar
    assert len(said) == 1 and said[0].startswith(f"amphi: interrupted: {ran} of 30 runs"), said  # workers: nothing
    data = json.loads(out.read_text())
    assert data["partial"] is True and data["points_ran"] == ran and data["points"] == 30
    assert [f"{r['trigger.sigma']:.4g}" for r in data["rows"]] == [line.split()[0] for line in table[1:-1]]


def test_ctrl_c_of_one_long_run_keeps_its_samples(tmp_path: Path) -> None:
    # a single `amphi simulate` of ~40 s showed nothing and Ctrl-C kept nothing; now its progress from 2 s on and,
    # on Ctrl-C, the table and --json of the samples run
    out = tmp_path / "run.json"
    cmd = [sys.executable, "-m", "amphi_cli.main", "simulate", str(CONFIG / "paper_tuned.yaml"), "--set",
           "duration=4000", "--json", str(out)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert proc.stderr is not None
        err = _wait_for(proc.stderr, r"amphi simulate: t = [0-9.]+ / 4000 s", timeout_s=60)
        os.killpg(proc.pid, signal.SIGINT)
        stdout, rest = proc.communicate(timeout=30)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    err += rest.decode()
    assert proc.returncode == 130, err
    data = json.loads(out.read_text())
    k = data["extra"]["interrupted_at_sample"]
    assert 0 < k == data["samples"] < 400_000 and f"interrupted at sample: {k}" in stdout.decode()
    assert f"amphi: interrupted: the table covers the {k} of 400000 samples run" in err, err
