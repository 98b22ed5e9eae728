"""``amphi check`` and ``amphi simulate`` outputs on the paper scenarios."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from amphi_cli.main import main
from amphi_sim.engine import run_batch
from conftest import CONFIG, REPO


def test_check_paper_fig8(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(CONFIG / "paper_fig8.yaml")]) == 0
    out, err = capsys.readouterr()
    assert "eigenvalues of L: 0.000, 0.382, 1.000, 2.618" in out
    assert "gamma bound (omega*min Re(lambda_i>=2), the slowest mode): 0.344 1/s" in out
    assert "gamma bound as printed in the paper (max Re(lambda_i>=2)/2; for comparison, not checked): 1.309 1/s" in out
    assert "warning: trigger.gamma 0.4 is not below the bound omega*min Re(lambda_i>=2) = 0.344 1/s" in err


def test_check_paper_tuned_has_no_warning(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(CONFIG / "paper_tuned.yaml")]) == 0
    assert "warning" not in capsys.readouterr().err


def test_check_says_when_commands_are_held_in_a_deadband(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(CONFIG / "paper_tuned.yaml")]) == 0
    assert "deadband" not in capsys.readouterr().out  # off: nothing to say
    assert main(["check", str(CONFIG / "paper_tuned.yaml"), "--set", "actuation.deadband=0.05"]) == 0
    assert "actuation: commands held within a 50 mm/s deadband" in capsys.readouterr().out


def test_gamma_between_the_old_half_bound_and_the_bound_is_accepted(capsys: pytest.CaptureFixture[str]) -> None:
    # γ = 0.3 lies between ω·λ₂/2 = 0.172 (the old, wrong bound) and ω·λ₂ = 0.344: accepted without opt-in
    assert main(["check", str(CONFIG / "paper_tuned.yaml"), "--set", "trigger.gamma=0.3"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert main(["simulate", str(CONFIG / "paper_tuned.yaml"), "--set", "trigger.gamma=0.3", "--set",
                 "duration=2", "--allow-no-formation"]) == 0  # 2 s do not form it (exit 4 otherwise)
    # at the bound itself it is refused (γ must be strictly below ω·λ₂)
    assert main(["simulate", str(CONFIG / "paper_tuned.yaml"), "--set", "trigger.gamma=0.345", "--set",
                 "duration=2"]) == 2
    assert "0.344 1/s" in capsys.readouterr().err


def test_simulate_json_is_the_batch_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str], paper_fig8) -> None:  # type: ignore[no-untyped-def]
    out_json = tmp_path / "s.json"
    assert main(["simulate", str(CONFIG / "paper_fig8.yaml"), "--json", str(out_json)]) == 0
    table = capsys.readouterr().out
    data = json.loads(out_json.read_text())
    expected = run_batch(paper_fig8).summary
    assert [e["events"] for e in data["edges"]] == [e.events for e in expected.edges]
    assert [r["updates"] for r in data["robots"]] == [r.updates for r in expected.robots]
    for r in expected.robots:
        assert f"{100 * r.reduction:.1f}%" in table
    assert "min pairwise distance" in table


def test_gamma_opt_in_flag(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["simulate", str(CONFIG / "paper_fig8.yaml"), "--set", "allow_gamma_above_bound=false"]
    assert main(args) == 2
    assert "--allow-gamma-above-bound" in capsys.readouterr().err
    assert main([*args, "--allow-gamma-above-bound"]) == 0


def test_sweep_prints_grid(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out_json = tmp_path / "sweep.json"
    assert main(["simulate", str(CONFIG / "paper_fig8.yaml"), "--set", "duration=5", "--sweep",
                 "trigger.sigma=0.2:0.4:2", "--json", str(out_json)]) == 0
    captured = capsys.readouterr()
    assert "2/2 runs" in captured.err
    rows = json.loads(out_json.read_text())
    assert [r["trigger.sigma"] for r in rows] == [0.2, 0.4]


@pytest.mark.parametrize("scenario", ["paper_fig8", "paper_tuned"])
def test_the_readme_shows_what_simulate_prints(scenario: str, capsys: pytest.CaptureFixture[str]) -> None:
    # the README's example output is a copy: it must not drift from the table (only the wall time may differ)
    readme = (REPO / "README.md").read_text()
    start = readme.index(f"```\nscenario {scenario}:") + 4
    shown = readme[start:readme.index("```", start)].rstrip("\n").splitlines()
    assert main(["simulate", str(CONFIG / f"{scenario}.yaml")]) == 0
    printed = capsys.readouterr().out.rstrip("\n").splitlines()
    assert [line for line in shown if not line.startswith("wall time:")] == \
        [line for line in printed if not line.startswith("wall time:")]
