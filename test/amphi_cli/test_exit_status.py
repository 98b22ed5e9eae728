"""The guarded entry and the exit statuses (amphi_cli.main.EXIT_STATUSES): every failure one line and a documented
status; ``run`` ends in 3 (contact) or 4 (no formation) like ``simulate``; the README documents every status and
every input bound."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from amphi_cli import check
from amphi_cli import main as main_module
from amphi_cli.main import EXIT_CONTACT, EXIT_INTERNAL, EXIT_NO_FORMATION, EXIT_STATUSES, EXIT_USAGE, main
from amphi_cli.orchestrator import session
from amphi_cli.orchestrator.session import RunOutcome
from amphi_formation import limits
from amphi_formation.scenario import load_scenario
from amphi_sim.engine import run_batch
from conftest import CONFIG, REPO


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize(("exc", "code", "words"), [
    (ZeroDivisionError("boom"), EXIT_INTERNAL, "internal error, please report it: ZeroDivisionError: boom"),
    (MemoryError(), EXIT_USAGE, "out of memory"),
    (RecursionError(), EXIT_USAGE, "nested too deeply"),
    (PermissionError(13, "Permission denied", "/x/y"), EXIT_USAGE, "/x/y: Permission denied"),
])
def test_any_failure_is_one_line_and_a_status(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
                                              exc: Exception, code: int, words: str) -> None:
    def explode(args: argparse.Namespace) -> int:
        raise exc

    monkeypatch.setattr(check, "run", explode)
    assert main(["check", str(CONFIG / "paper_fig8.yaml")]) == code
    assert words in one_line(capsys.readouterr().err)


def test_amphi_debug_shows_the_traceback_of_a_bug(monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    def explode(args: argparse.Namespace) -> int:
        raise KeyError("k")

    monkeypatch.setattr(check, "run", explode)
    monkeypatch.setenv("AMPHI_DEBUG", "1")
    assert main(["check", str(CONFIG / "paper_fig8.yaml")]) == EXIT_INTERNAL
    assert "Traceback" in capsys.readouterr().err


def test_a_message_with_newlines_stays_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    main_module.say_error("a\nb\x1b[31m" + "c" * 5000)
    line = one_line(capsys.readouterr().err)
    assert "a\\nb\\x1b[31m" in line and len(line) <= main_module.MAX_MESSAGE_CHARS + len("amphi: error: ")


@pytest.mark.parametrize(("argv", "hint"), [
    (["bag", "info"], "amphi bag info --help"),
    (["bag", "repair"], "amphi bag repair --help"),
    (["bag"], "amphi bag --help"),
    (["bag", "info", "B", "--bogus"], "amphi bag info --help"),
    (["check", "S.yaml", "--bogus"], "amphi check --help"),
    (["stop", "--bogus"], "amphi stop --help"),
    (["report"], "amphi report --help"),
    (["--bogus"], "amphi --help"),
])
def test_a_usage_error_points_at_the_help_of_its_own_command(capsys: pytest.CaptureFixture[str], argv: list[str],
                                                             hint: str) -> None:
    assert main(argv) == EXIT_USAGE
    line = one_line(capsys.readouterr().err)
    assert line.startswith("amphi: error: ") and line.endswith(f"(see {hint})") and "bag_command" not in line, line


@pytest.mark.parametrize(("scenario", "sets", "flag", "code"), [
    ("crossing.yaml", {"apf.variant": "printed"}, "--allow-contact", EXIT_CONTACT),
    ("paper_fig8.yaml", {"duration": 2.0}, "--allow-no-formation", EXIT_NO_FORMATION),
])
def test_run_exits_like_simulate_on_contact_and_no_formation(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str], scenario: str,
                                                            sets: dict[str, object], flag: str, code: int) -> None:
    summary = run_batch(load_scenario(CONFIG / scenario, sets)).summary  # what the ROS run would end with

    monkeypatch.setattr(session, "run", lambda opts: RunOutcome(0, summary=summary))
    argv = ["run", str(CONFIG / scenario), "--run-dir", str(tmp_path / "run")]
    assert main(argv) == code
    assert ("contact" if code == EXIT_CONTACT else "no formation") in capsys.readouterr().err
    assert main([*argv, flag]) == 0


def test_readme_documents_every_status_and_every_bound() -> None:
    readme = (REPO / "README.md").read_text()
    section = readme[readme.index("## Bad input and limits"):]
    section = section[:section.index("\n## ", 1)]
    for status in EXIT_STATUSES:
        assert f"| {status} |" in section, f"exit status {status} is not in README 'Bad input and limits'"
    for name in dir(limits):
        if name.startswith(("MAX_", "MIN_")):
            assert f"`{name}`" in section, f"limits.{name} is not in README 'Bad input and limits'"
