"""Every invalid scenario: one line on stderr naming the field and the reason, exit 2, no traceback."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from amphi_cli.main import main
from conftest import CONFIG

BASE: dict[str, Any] = yaml.safe_load((CONFIG / "paper_tuned.yaml").read_text())


def mutate(path: str, value: Any) -> dict[str, Any]:
    doc = copy.deepcopy(BASE)
    node: Any = doc
    parts = path.replace("]", "").replace("[", ".").split(".")
    for part in parts[:-1]:
        node = node[int(part)] if isinstance(node, list) else node[part]
    last = parts[-1]
    if value is DELETE:
        del node[int(last) if isinstance(node, list) else last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return doc


DELETE = object()
# (case id, scenario document or raw text, field expected in the message, words expected in the reason)
CASES: list[tuple[str, Any, str, str]] = [
    ("yaml-syntax", "name: [unclosed\n", "line", "YAML syntax"),
    ("not-a-mapping", "- 1\n- 2\n", "scenario", "mapping"),
    ("dt-negative", mutate("dt", -0.01), "dt", "> 0"),
    ("dt-string", mutate("dt", "fast"), "dt", "number"),
    ("dt-not-dividing", mutate("dt", 0.03), "dt", "whole number"),
    ("duration-missing", mutate("duration", DELETE), "duration", "required"),
    ("duration-nan", mutate("duration", float("nan")), "duration", "finite"),
    ("omega-above-1", mutate("omega", 1.5), "omega", "<= 1"),
    ("sigma-negative", mutate("trigger.sigma", -0.2), "trigger.sigma", "> 0"),
    ("sigma-wrong-length", mutate("trigger.sigma", [0.1, 0.2]), "trigger.sigma", "one value per edge"),
    ("gamma-inf", mutate("trigger.gamma", float("inf")), "trigger.gamma", "finite"),
    ("gamma-above-bound", mutate("trigger.gamma", 0.35), "trigger.gamma", "bound"),  # ω·λ₂ = 0.344 1/s
    ("policy-unknown", mutate("trigger.policy", "sometimes"), "trigger.policy", "one of"),
    ("mixed-without-c0", mutate("trigger.policy", "mixed"), "trigger.c0", "required"),
    ("nowzari-sigma-not-a-fraction", {**BASE, "trigger": {"policy": "nowzari_cortes", "sigma": 1.5}},
     "trigger.sigma", "< 1"),
    ("self-triggered-tau-max", {**BASE, "trigger": {"policy": "self_triggered", "sigma": 0.5, "tau_max": 0}},
     "trigger.tau_max", "> 0"),
    ("restart-threshold-not-bool", mutate("formation.restart_threshold", "yes please"),
     "formation.restart_threshold", "true or false"),
    ("deadband-negative", {**BASE, "actuation": {"deadband": -0.01}}, "actuation.deadband", ">= 0"),
    ("deadband-text", {**BASE, "actuation": {"deadband": "small"}}, "actuation.deadband", "number"),
    ("actuation-unknown-key", {**BASE, "actuation": {"dead_band": 0.01}}, "actuation.dead_band", "unknown"),
    ("radius-negative", mutate("apf.r", -0.15), "apf.r", "> 0"),
    ("d0-below-r", mutate("apf.d0", 0.1), "apf.d0", "exceed the radius"),
    ("apf-variant", mutate("apf.variant", "strong"), "apf.variant", "one of"),
    ("sensing-mode", mutate("sensing.mode", "lidar"), "sensing.mode", "one of"),
    ("empty-fleet", mutate("robots", []), "robots", "empty"),
    ("no-controlled", {**BASE, "robots": [{**r, "controlled": False} for r in BASE["robots"]]}, "robots",
     "no controlled robot"),
    ("duplicate-id", mutate("robots[1].id", 1), "robots[1].id", "duplicate"),
    ("position-2d", mutate("robots[0].position", [0, 0]), "robots[0].position", "3 numbers"),
    ("unknown-type", mutate("robots[0].type", "eye12"), "robots[0].type", "unknown robot type"),
    ("overlapping-start", mutate("robots[1].position", [0.1, 0, 0]), "robots[1].position", "closer than 2r"),
    ("unknown-robot-in-edge", mutate("edges[0].tail", 9), "edges[0].tail", "unknown robot id 9"),
    ("self-loop", mutate("edges[0].tail", 1), "edges[0]", "self-loop"),
    ("duplicate-edge", mutate("edges[1]", {"head": 1, "tail": 2}), "edges[1]", "duplicate edge"),
    ("scripted-head", mutate("edges[3]", {"head": 4, "tail": 1}), "edges[3].head", "scripted"),
    ("no-spanning-tree", mutate("edges", [{"head": 1, "tail": 2}, {"head": 2, "tail": 1}, {"head": 3, "tail": 4}]),
     "edges", "no directed spanning tree"),
    ("inconsistent-targets", mutate("formation.links[2].beta", 1.0), "formation.links", "cycle"),
    ("link-bad-side", mutate("formation.links[0].side", 0), "formation.links[0].side", "-1 (left) or +1"),
    ("link-expression", mutate("formation.links[0].alpha", "3*pie/4"), "formation.links[0].alpha", "expression"),
    ("unknown-key", {**BASE, "sigma": 0.2}, "sigma", "unknown key"),
    ("impossible-rig", {**mutate("sensing.mode", "stereo"), "robot_types": {"eye2": {"base": "eye2",
                                                                                    "rig": {"hfov": 4.0}}}},
     "robot_types.eye2.rig", "hfov"),
]


def write(tmp_path: Path, doc: Any) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize("command", ["check", "simulate"])
@pytest.mark.parametrize(("case", "doc", "field", "reason"), CASES, ids=[c[0] for c in CASES])
def test_invalid_scenario_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str,
                                          case: str, doc: Any, field: str, reason: str) -> None:
    if command == "check" and case == "gamma-above-bound":
        # check only warns about γ (it is a property to inspect, not an error); simulate/run refuse it
        assert main(["check", str(write(tmp_path, doc))]) == 0
        assert "warning: trigger.gamma" in capsys.readouterr().err
        return
    code = main([command, str(write(tmp_path, doc))])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("amphi: error: ")
    assert field in lines[0] and reason in lines[0], lines[0]
    assert "Traceback" not in err


def test_missing_file_and_bad_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(tmp_path / "nope.yaml")]) == 2
    assert "cannot read file" in capsys.readouterr().err
    assert main(["simulate", str(CONFIG / "paper_tuned.yaml"), "--set", "trigger.sigma"]) == 2
    assert "key=value" in capsys.readouterr().err
    assert main(["simulate", str(CONFIG / "paper_tuned.yaml"), "--sweep", "trigger.sigma=a:b"]) == 2


@pytest.mark.parametrize("text", ["", "# a scenario, some day\n", "---\n"])
def test_an_empty_file_says_it_is_empty(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str) -> None:
    path = tmp_path / "EMPTY.yaml"
    path.write_text(text)
    assert main(["check", str(path)]) == 2
    assert capsys.readouterr().err == f"amphi: error: {path}: the file is empty (a scenario is a YAML mapping: " \
                                      "docs/design.md §12)\n"


TUNED = str(CONFIG / "paper_tuned.yaml")
# (command line after the scenario, the start of the error line, words expected after it): an error an override
# caused names the override, not the file (which is fine)
OVERRIDE_ERRORS: list[tuple[list[str], str, str]] = [
    (["--set", "trigger.sigma=abc"], "--set trigger.sigma=abc: ", "expected a number"),
    (["--set", "=3"], "--set =3: ", "empty key"),
    (["--set", " =3"], "--set  =3: ", "empty key"),
    (["--set", "trigger.sigma=[1,"], "--set trigger.sigma=[1,: ", "YAML syntax error"),  # no "(line 2)"
    (["--set", "description=a: b: c"], "--set description=a: b: c: ", "YAML syntax error"),
    (["--set", "description=- a\n- [b"], "--set description=- a\\n- [b: ", "YAML syntax error"),  # 2 lines
    (["--set", "trigger.sigma=1", "--set", "trigger=[1, 2]"], "--set trigger=[1, 2]: ", "mapping"),
    (["--set", "robots[²].position=[0, 0, 0]"], "--set robots[²].position=[0, 0, 0]: ", "no list element"),
    (["--set", "trigger.sigma.x=1"], "--set trigger.sigma.x=1: ", "cannot set 'x'"),
    (["--set", "nosuch.key=1"], "--set nosuch.key=1: ", "nosuch: unknown key"),
    (["--set", "duration=2", "--set", "apf.r=0.5"], "--set apf.r=0.5: ", "robots[1].position: "),  # via another field
    (["--set", "robots.0.position=[5, 5, 0]", "--set", "robots[0].position=[0, 0]"],
     "--set robots[0].position=[0, 0]: ", "3 numbers"),  # the later of two overrides of one key
    (["--set", "trigger.gamma=0.5"], "--set trigger.gamma=0.5: ", "not below the bound"),  # simulate's γ check
    (["--sweep", "trigger.sigma=0.3:-1:2"], "--sweep trigger.sigma=-1: ", "> 0"),
    (["--set", "duration=2", "--sweep", "omega=0.9:0.1:2"], "--sweep omega=0.1: ", "trigger.gamma: "),
]


@pytest.mark.parametrize(("extra", "named", "reason"), OVERRIDE_ERRORS, ids=[" ".join(c[0]) for c in OVERRIDE_ERRORS])
def test_an_override_error_names_the_override(extra: list[str], named: str, reason: str,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", TUNED, *extra, "--jobs", "1"] if "--sweep" in extra else ["simulate", TUNED, *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("amphi: error: " + named), err
    assert reason in err.removeprefix("amphi: error: " + named), err
    assert "paper_tuned" not in err and "(line" not in err


def test_a_file_error_stays_the_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = write(tmp_path, mutate("dt", "fast"))
    assert main(["check", str(bad), "--set", "trigger.sigma=0.3", "--set", "omega=0.9"]) == 2
    assert capsys.readouterr().err == f"amphi: error: {bad}: dt: expected a number or expression like 3*pi/4, " \
        "got 'fast'\n"
    # an override can mend the file; an error after it is the override's, not the file's
    no_duration = write(tmp_path, mutate("duration", DELETE))
    assert main(["check", str(no_duration), "--set", "duration=40"]) == 0
    capsys.readouterr()
    assert main(["check", str(no_duration), "--set", "duration=40", "--set", "apf.r=0.5"]) == 2
    assert capsys.readouterr().err.startswith("amphi: error: --set apf.r=0.5: robots[1].position: ")
    assert main(["check", str(no_duration), "--set", "apf.r=0.5"]) == 2  # the file's error comes first
    assert capsys.readouterr().err == f"amphi: error: {no_duration}: duration: required (run length T in seconds)\n"


def test_real_process_prints_no_traceback(tmp_path: Path) -> None:
    bad = write(tmp_path, mutate("apf.d0", 0.1))
    proc = subprocess.run([sys.executable, "-m", "amphi_cli.main", "simulate", str(bad)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "apf.d0" in proc.stderr and "Traceback" not in proc.stderr
