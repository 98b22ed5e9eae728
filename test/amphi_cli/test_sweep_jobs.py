"""``amphi simulate --sweep --jobs N``: worker processes give the same table as one process; every grid point is
validated before any runs."""

from __future__ import annotations

import json
from pathlib import Path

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


def test_gamma_opt_in_reaches_every_point(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", str(CONFIG / "paper_tuned.yaml"), "--set", "duration=1", "--sweep",
                 "trigger.gamma=0.3:0.5:2", "--jobs", "1", "--allow-gamma-above-bound"]) == 0
    assert "2/2 runs" in capsys.readouterr().err
