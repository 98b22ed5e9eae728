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


def test_real_process_prints_no_traceback(tmp_path: Path) -> None:
    bad = write(tmp_path, mutate("apf.d0", 0.1))
    proc = subprocess.run([sys.executable, "-m", "amphi_cli.main", "simulate", str(bad)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "apf.d0" in proc.stderr and "Traceback" not in proc.stderr
