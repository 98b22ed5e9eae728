"""The input bounds (amphi_formation.limits) where they are enforced: the YAML reader, the field readers, the
whole-scenario bounds, and the agreement of the bounds with what the nodes refuse."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from amphi_formation import limits
from amphi_formation.fields import ScenarioError, name, number
from amphi_formation.scenario import bounds, from_dict, load_scenario, load_yaml, read_text, run_bytes, sections
from amphi_formation.scenario import reader as reader_module
from conftest import CONFIG

BASE: dict[str, Any] = yaml.safe_load((CONFIG / "paper_tuned.yaml").read_text())


def scenario(**changes: Any) -> dict[str, Any]:
    d = copy.deepcopy(BASE)
    d.update(changes)
    return d


# ------------------------------------------------------------------------------------------------- the reader


def test_duplicate_keys_are_refused_with_both_lines() -> None:
    with pytest.raises(ScenarioError, match=r"line 3: duplicate key 'dt' \(first on line 1\)"):
        load_yaml("dt: 1\nx: 2\ndt: 3\n")
    with pytest.raises(ScenarioError, match="duplicate key 1"):
        load_yaml("{1: a, 1: b}")


def test_merge_keys_may_be_overridden() -> None:
    assert load_yaml("base: &b {x: 1, y: 2}\nc: {<<: *b, y: 3}\n")["c"] == {"x": 1, "y": 3}


def test_alias_bomb_is_refused_without_expanding_it() -> None:
    levels = ['&a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    levels += [f"&a{k} [" + ", ".join([f"*a{k - 1}"] * 10) + "]" for k in range(1, 10)]
    with pytest.raises(ScenarioError, match="aliases are expanded"):
        load_yaml("x: [" + ", ".join(levels) + "]")
    shared = load_yaml("a: &a [1, 2, 3]\nb: [*a, *a, *a]\n")  # a few aliases are fine
    assert shared["b"] == [[1, 2, 3]] * 3


def test_depth_and_recursion_are_refused() -> None:
    depth = limits.MAX_YAML_DEPTH - 1  # the top mapping is a level
    load_yaml("x: " + "[" * depth + "]" * depth)
    with pytest.raises(ScenarioError, match="nested deeper"):
        load_yaml("x: " + "[" * 40 + "]" * 40)
    with pytest.raises(ScenarioError, match="nest"):  # libyaml's own limit (1000) or ours
        load_yaml("x: " + "[" * 5000 + "]" * 5000)
    with pytest.raises(ScenarioError, match="contains itself"):
        load_yaml("x: &r [*r]")


def test_values_python_cannot_build_are_one_error() -> None:
    with pytest.raises(ScenarioError, match="digits"):
        load_yaml("x: " + "9" * 5000)
    with pytest.raises(ScenarioError, match="day"):
        load_yaml("x: 2001-02-30")
    with pytest.raises(ScenarioError, match="--set k"):
        load_yaml("[1,", "--set k")


def test_file_size_and_encoding(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(reader_module, "MAX_FILE_BYTES", 100)
    big = tmp_path / "big.yaml"
    big.write_text("x" * 101)
    with pytest.raises(ScenarioError, match="larger than"):
        read_text(big)
    with pytest.raises(ScenarioError, match="larger than"):  # a device reports size 0: read() bounds it
        read_text("/dev/zero")
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"name: caf\xe9\n")
    with pytest.raises(ScenarioError, match=r"not UTF-8 text \(byte 0xe9 at offset 9\)"):
        read_text(bad)
    bom = tmp_path / "bom.yaml"
    bom.write_bytes(b"\xef\xbb\xbfname: x\n")
    assert read_text(bom) == "name: x\n"


# ---------------------------------------------------------------------------------------------- the fields


@pytest.mark.parametrize("text", ["(-8)**0.5", "sqrt((-8)**0.5)", "cos((-1)**0.5)", "1e308*10", "10.0**400"])
def test_a_formula_must_stay_a_finite_real_number(text: str) -> None:
    with pytest.raises(ScenarioError, match="alpha"):
        number(text, "alpha")


def test_huge_integers_are_named_by_their_size_not_printed() -> None:
    with pytest.raises(ScenarioError, match="about 5001 digits"):
        number(10**5000, "duration")


@pytest.mark.parametrize("value", ["x" * 65, "", "a b", "a/b", "robot\u00f6", "a\nb", 7, None, ["a"]])
def test_names_are_short_ascii(value: Any) -> None:
    with pytest.raises(ScenarioError, match="name"):
        name(value, "name")
    assert name("paper_fig8-2", "name") == "paper_fig8-2"


def test_an_error_quoting_user_input_stays_one_short_line() -> None:
    err = ScenarioError("x" * 10_000, "y" * 10_000)
    assert len(str(err)) < 1000


# ------------------------------------------------------------------------------------------- the scenario


def test_robot_ids_and_counts(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ScenarioError, match=r"robots\[0\].id: expected a positive integer up to 65535"):
        from_dict(scenario(robots=[{**BASE["robots"][0], "id": 65536}, *BASE["robots"][1:]]))
    monkeypatch.setattr(sections, "MAX_ROBOTS", 3)
    with pytest.raises(ScenarioError, match="robots: at most 3 entries, got 4"):
        from_dict(scenario())


def test_timing_bounds(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ScenarioError, match="dt: must be at least 1e-06 s"):
        from_dict(scenario(dt=1e-7))
    with pytest.raises(ScenarioError, match="more than 10,000,000 samples"):
        from_dict(scenario(duration=1e300, dt=1e-3))

    assert run_bytes(400_000, 4, 3, 4) == 91_200_224  # paper_tuned for 4000 s: 91 MB (headings included)
    monkeypatch.setattr(bounds, "MAX_RUN_BYTES", 2**26)
    with pytest.raises(ScenarioError, match=r"duration: a run of 400,000 samples .* about 0.1 GiB, more than"):
        from_dict(scenario(duration=4000.0))


def test_a_streamed_batch_run_is_bounded_by_its_events_a_ros_run_by_everything(monkeypatch: pytest.MonkeyPatch) -> None:
    """The loader bounds what the batch engine would keep (a run whose trajectory exceeds KEEP_TRAJECTORY_BYTES
    streams its metrics and keeps the events: the 10,000-robot batch of issue 18); the ROS sim keeps everything and
    checks again (check_recording), as `amphi run` does before it starts anything."""
    monkeypatch.setattr(bounds, "KEEP_TRAJECTORY_BYTES", 2**20)
    monkeypatch.setattr(bounds, "MAX_RUN_BYTES", 2**22)
    sc = from_dict(scenario(duration=4000.0))  # 400,000 samples: trajectory 77 MB (streamed), events 1.6 MB
    assert not bounds.keeps_trajectory(sc)
    assert run_bytes(sc.samples, sc.n, len(sc.controlled), sc.m, keep_trajectory=False) == 400_000 * sc.m
    with pytest.raises(ScenarioError, match=r"duration: a run of 400,000 samples .* about 0.1 GiB, more than"):
        bounds.check_recording(sc)
    with pytest.raises(ScenarioError, match="duration: a run of 4,000,000 samples"):
        from_dict(scenario(duration=40000.0))  # even its events (16 MB) do not fit


def test_run_bytes_of_the_shipped_scenarios_are_small() -> None:
    for path in sorted(CONFIG.glob("*.yaml")):
        sc = load_scenario(path)
        assert run_bytes(sc.samples, sc.n, len(sc.controlled), sc.m) < 2**26, path.name


def test_the_scene_must_fit_in_half_the_wire_bound() -> None:
    far = copy.deepcopy(BASE)
    far["robots"][3]["position"] = [limits.MAX_RELATIVE_M / 2 + 10, 0.0, 0.0]
    with pytest.raises(ScenarioError, match=r"robots\[3\].position: the start positions span"):
        from_dict(far)
    moving = copy.deepcopy(BASE)
    moving["robots"][3]["path"] = {"kind": "linear", "velocity": [200.0, 0.0, 0.0]}  # 8 km in 40 s
    with pytest.raises(ScenarioError, match=r"robots\[3\].path"):
        from_dict(moving)
    wide = copy.deepcopy(BASE)
    wide["formation"]["links"][3]["beta"] = 6000.0
    with pytest.raises(ScenarioError, match=r"formation\.links: the starts and the target formation span"):
        from_dict(wide)


def test_the_first_command_must_be_one_the_simulator_accepts() -> None:
    far = copy.deepcopy(BASE)  # 2 km from the target: robot 1's first command is ω·|Σ Δe| = 1801 m/s
    far["robots"][3]["position"] = [2000.0, 0.0, 0.0]
    with pytest.raises(ScenarioError, match=r"u_max: robot 1 would start at 1801 m/s"):
        from_dict(far)
    assert from_dict({**far, "u_max": 1.0}).u_max == 1.0  # saturated: the simulator accepts every command


def test_bounds_agree_with_what_the_nodes_refuse() -> None:
    from amphi_msgs_py.convert import dt_to_ns
    from amphi_ros import robot_loop, sim_loop

    assert robot_loop.MAX_RELATIVE_M == sim_loop.MAX_RELATIVE_M == limits.MAX_RELATIVE_M  # one definition
    assert sim_loop.MAX_SPEED == limits.MAX_SPEED_M_S
    assert dt_to_ns(limits.MIN_DT_S) >= 1000  # the smallest dt a scenario may have is 1000 ns to the nodes
    with pytest.raises(ValueError, match="below 1 ns"):
        dt_to_ns(1e-10)  # what a node refuses, and the loader refused first (test_timing_bounds)
    assert np.iinfo(np.uint32).max > limits.MAX_ROBOT_ID  # ids travel as uint32 in the clouds


SPECIAL_YAML = ["a: 012", "a: 0x1F", "a: 1_000", "a: 1:30", "a: 1.5e+3", "a: .inf", "a: .nan", "a: yes", "a: ~",
                "a: 2001-02-03", "a: !!float 1e5", "a: !!str 12", "a: !!set {x, y}", "a: !!omap [b: 1, c: 2]",
                "base: &b {x: 1}\nc: {<<: *b, y: 2}", "a: [1, -0, +5, 1.0, -2.5, 3.]", "a: !!binary aGVsbG8=",
                "a: &x [1, 2]\nb: *x", "a: 1e5", "a: -1_0", "", "- 1\n- [2, {b: c}]"]


@pytest.mark.parametrize("text", SPECIAL_YAML)
def test_the_reader_builds_what_safe_load_builds(text: str) -> None:
    assert repr(load_yaml(text)) == repr(yaml.safe_load(text))


def test_the_shipped_scenarios_read_as_with_safe_load() -> None:
    for path in sorted(CONFIG.glob("*.yaml")):
        text = path.read_text()
        assert load_yaml(text) == yaml.safe_load(text), path.name


_leaves = st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8)
_values = st.recursive(_leaves, lambda inner: st.lists(inner, max_size=4)
                       | st.dictionaries(st.text(max_size=5), inner, max_size=4), max_leaves=20)


@settings(max_examples=60)
@given(_values, st.booleans())
def test_random_documents_read_as_with_safe_load(value: Any, flow: bool) -> None:
    text = yaml.safe_dump(value, default_flow_style=flow)
    assert repr(load_yaml(text)) == repr(yaml.safe_load(text))
