"""An adversarial corpus of bad inputs for every command, and what a clean answer to each is (issue 17).

Each case writes its files into a directory and returns the command line; ``grade`` says whether an answer was clean:
the documented exit status, no traceback, nothing spawned, and for bad input exactly one line
``amphi: error: ...`` that names the field or option. The cases are of the kinds an attacker tries: bytes that are
not text, files too large to read, YAML nested deep or with alias bombs and duplicate keys, formulas that are
complex, huge or code, magnitudes past float range, robot ids that make a node allocate gigabytes, periods and
durations past what a node or the memory holds, scenes past the wire's bound, names and output paths the file
system refuses, ``--set``/``--sweep`` abuse, and valid scenarios that cannot work (warnings, exit statuses 3/4).

Used by ``test_hostile_inputs.py`` (in-process, every case) and ``scripts/hostile_inputs.py`` (each case in its own
process with a memory limit and a deadline, against any source tree: the before/after counts).
"""

from __future__ import annotations

import copy
import random
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
TUNED: dict[str, Any] = yaml.safe_load((CONFIG / "paper_tuned.yaml").read_text())
STEREO: dict[str, Any] = yaml.safe_load((CONFIG / "stereo_triangle.yaml").read_text())
LONG = "x" * 300  # a name or path component longer than any file system allows (255)


@dataclass(frozen=True)
class Case:
    """One input: ``build(dir)`` writes its files and returns the argv after ``amphi``."""

    id: str
    kind: str
    build: Callable[[Path], list[str]]
    expect: int  # the exit status of a clean answer
    needle: str = ""  # bad input: the line names this; 3/4: the reason line contains it; 0: a warning contains it
    slow: bool = False  # takes seconds even when clean (a large file to parse)


@dataclass(frozen=True)
class Answer:
    code: int
    stderr: str
    spawned: bool = False  # amphi run started a process
    wrote_run_dir: bool = False  # amphi run created its run directory


def grade(case: Case, ans: Answer) -> str | None:
    """None if the answer is clean, else why not (one short line)."""
    if "Traceback" in ans.stderr:
        return "traceback"
    if ans.spawned:
        return "spawned processes"
    if ans.code != case.expect:
        last = ans.stderr.strip().splitlines()[-1:] or [""]
        return f"exit {ans.code}, expected {case.expect}: {last[0][:150]}"
    lines = [line for line in ans.stderr.splitlines() if line.strip()]
    if case.expect == 2:
        if ans.wrote_run_dir:
            return "wrote a run directory"
        if len(lines) != 1 or not lines[0].startswith("amphi: error: "):
            return f"{len(lines)} lines on stderr: {' | '.join(lines)[:200]}"
        if case.needle not in lines[0]:
            return f"does not name {case.needle!r}: {lines[0][:150]}"
    elif case.needle and not any(case.needle in line for line in lines):
        return f"no line with {case.needle!r}: {' | '.join(lines)[-200:]}"
    return None


# ---------------------------------------------------------------------------------------------- file builders


def _doc(base: dict[str, Any], **paths: Any) -> dict[str, Any]:
    """A copy of ``base`` with dotted paths set (``robots.0.id``)."""
    d = copy.deepcopy(base)
    for path, value in paths.items():
        parts = path.split("__")
        node: Any = d
        for part in parts[:-1]:
            node = node[int(part)] if isinstance(node, list) else node[part]
        last = parts[-1]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return d


def _renumber(base: dict[str, Any], old: int, new: int) -> dict[str, Any]:
    """``base`` with robot id ``old`` renamed ``new`` everywhere (robots, edges, links, main joint)."""
    d = copy.deepcopy(base)
    for item in [*d["robots"], *d["edges"], *d["formation"]["links"]]:
        for key in ("id", "head", "tail", "sensed_by", "parent", "child"):
            if item.get(key) == old:
                item[key] = new
    if d["formation"].get("main_joint") == old:
        d["formation"]["main_joint"] = new
    return d


def _file(d: Path, content: str | bytes | dict[str, Any], name: str = "s.yaml") -> str:
    p = d / name
    if isinstance(content, dict):
        content = yaml.safe_dump(content, sort_keys=False)
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content)
    return str(p)


def _tuned_text(d: Path) -> str:
    return (CONFIG / "paper_tuned.yaml").read_text()


def _with(text: str, key: str, value: str) -> str:
    """``text`` with the value of its top-level ``key:`` line replaced by ``value`` (YAML source)."""
    lines = text.splitlines()
    k = next(k for k, line in enumerate(lines) if line.startswith(f"{key}:"))
    lines[k] = f"{key}: {value}"
    return "\n".join(lines) + "\n"


def _flow_bomb() -> str:
    """An alias bomb in one flow value: 9 levels of 10 aliases (10⁹ strings once expanded: ``str`` or ``repr`` of it,
    as an error message quoting the value does, never ends)."""
    parts = ['&a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    parts += [f"&a{k} [" + ", ".join([f"*a{k - 1}"] * 10) + "]" for k in range(1, 10)]
    return "[" + ", ".join(parts) + "]"


def _grid_yaml(n: int, name: str = "grid", duration: float = 1.0) -> str:
    """A valid n-robot scenario (a grid, a chain of links and edges), written compactly in flow style."""
    cols = max(1, int(n ** 0.5))
    lines = [f"name: {name}", f"duration: {duration!r}", "dt: 0.05", "omega: 0.9",
             "trigger: {policy: exponential, sigma: 0.2, gamma: 0.01}", "apf: {r: 0.15, d0: 0.6}", "robots:"]
    for k in range(n):
        lines.append(f"  - {{id: {k + 1}, position: [{k % cols}.0, {-(k // cols)}.0, 0.0]}}")
    lines.append("edges:")
    lines += [f"  - {{head: {k + 1}, tail: {k if k % cols else k + 1 - cols}}}" for k in range(1, n)]
    lines.append("formation:\n  main_joint: 1\n  links:")
    for k in range(1, n):
        if k % cols:
            lines.append(f"    - {{parent: {k}, child: {k + 1}, alpha: pi/2, beta: 1.0, side: 1}}")
        else:
            lines.append(f"    - {{parent: {k + 1 - cols}, child: {k + 1}, alpha: 0, beta: 1.0, side: 1}}")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------- the cases


def _scenario_cases() -> list[tuple[Any, ...]]:
    """(id, kind, file builder, expected status, needle[, slow]) of the scenario-file cases (run by check and
    simulate)."""
    rnd = random.Random(17)
    random_bytes = b"\xff\xfe" + bytes(rnd.randrange(256) for _ in range(4096))
    tuned = _tuned_text
    return [
        ("random-bytes", "bytes", lambda d: _file(d, random_bytes), 2, "not UTF-8"),
        ("latin1-byte", "bytes", lambda d: _file(d, tuned(d).encode().replace(b"name:", b"# caf\xe9\nname:")),
         2, "not UTF-8"),
        ("utf16-file", "bytes", lambda d: _file(d, tuned(d).encode("utf-16")), 2, "not UTF-8"),
        ("nul-bytes", "bytes", lambda d: _file(d, tuned(d).replace("name:", "\x00\x00name:")), 2, "YAML"),
        ("dev-zero", "size", lambda d: "/dev/zero", 2, "larger than"),
        ("list-50MB", "size", lambda d: _file(d, "robots:\n" + "  - 1\n" * 9_000_000), 2, "larger than"),
        ("empty-file", "bytes", lambda d: _file(d, ""), 2, "the file is empty"),
        ("a-directory", "bytes", lambda d: str(d), 2, "cannot read"),
        ("missing-file", "bytes", lambda d: str(d / "nope.yaml"), 2, "cannot read"),
        ("nested-block-10000", "yaml", lambda d: _file(d, _with(tuned(d), "description", "\n  " + "- " * 10_000
                                                                + "1")), 2, "nest"),
        ("nested-flow-10000", "yaml", lambda d: _file(d, _with(tuned(d), "description", "[" * 10_000
                                                               + "]" * 10_000)), 2, "nest"),
        ("nested-maps-500", "yaml", lambda d: _file(d, _with(tuned(d), "description", "{a: " * 500 + "1"
                                                             + "}" * 500)), 2, "nest"),
        ("alias-bomb-description", "yaml", lambda d: _file(d, _with(tuned(d), "description", _flow_bomb())),
         2, "alias"),
        ("alias-bomb-name", "yaml", lambda d: _file(d, _with(tuned(d), "name", _flow_bomb())), 2, "alias"),
        ("alias-bomb-position", "yaml", lambda d: _file(d, tuned(d).replace("position: [0.0, 0.0, 0.0]",
                                                                            "position: " + _flow_bomb())),
         2, "alias"),
        ("duplicate-top-key", "yaml", lambda d: _file(d, tuned(d) + "dt: 0.02\n"), 2, "duplicate key 'dt'"),
        ("duplicate-nested-key", "yaml", lambda d: _file(d, tuned(d).replace("{id: 1,", "{id: 1, id: 7,")),
         2, "duplicate key 'id'"),
        ("python-tag", "yaml", lambda d: _file(d, _with(tuned(d), "description",
                                                        "!!python/object/apply:os.system ['true']")), 2, "line"),
        ("top-level-list", "yaml", lambda d: _file(d, "- 1\n- 2\n"), 2, "scenario"),
        ("top-level-scalar", "yaml", lambda d: _file(d, "42\n"), 2, "scenario"),
        ("unhashable-key", "yaml", lambda d: _file(d, tuned(d) + "? [a, b]\n: 1\n"), 2, "line"),
        ("int-5000-digits", "magnitude", lambda d: _file(d, _with(tuned(d), "duration", "9" * 5000)), 2, "digits"),
        ("int-400-digits", "magnitude", lambda d: _file(d, _doc(TUNED, duration=int("9" * 400))), 2, "duration"),
        ("bad-date", "yaml", lambda d: _file(d, _with(tuned(d), "description", "2001-02-30")), 2, "day"),
        ("description-list", "names", lambda d: _file(d, _doc(TUNED, description=[1, 2])), 2, "description"),
        ("description-20k", "names", lambda d: _file(d, _doc(TUNED, description="x" * 20_000)), 2, "description"),
        ("expr-100000-terms", "expression", lambda d: _file(d, _doc(TUNED, formation__links__0__alpha="+".join(
            ["1"] * 100_000))), 2, "formation.links[0].alpha"),
        ("expr-complex", "expression", lambda d: _file(d, _doc(TUNED, formation__links__0__alpha="(-8)**0.5")),
         2, "formation.links[0].alpha"),
        ("expr-complex-inside", "expression", lambda d: _file(d, _doc(TUNED, formation__links__0__alpha=(
            "sqrt((-8)**0.5)"))), 2, "formation.links[0].alpha"),
        ("expr-cos-complex", "expression", lambda d: _file(d, _doc(TUNED, formation__links__0__alpha=(
            "cos((-1)**0.5)"))), 2, "formation.links[0].alpha"),
        ("expr-overflow", "expression", lambda d: _file(d, _doc(TUNED, formation__links__0__alpha="10.0**10**10")),
         2, "formation.links[0].alpha"),
        ("expr-inf", "expression", lambda d: _file(d, _doc(TUNED, formation__links__0__beta="1e308*10")),
         2, "formation.links[0].beta"),
        ("expr-import", "expression", lambda d: _file(d, _doc(TUNED, formation__links__0__alpha=(
            "__import__('os').system('true')"))), 2, "formation.links[0].alpha"),
        ("expr-lambda", "expression", lambda d: _file(d, _doc(TUNED, formation__links__0__alpha="(lambda: 1)()")),
         2, "formation.links[0].alpha"),
        ("expr-div0", "expression", lambda d: _file(d, _doc(TUNED, formation__links__0__alpha="1/0")),
         2, "formation.links[0].alpha"),
        ("expr-150-minus", "expression", lambda d: _file(d, _doc(TUNED, formation__links__0__alpha="-" * 150 + "1")),
         2, "formation.links[0].alpha"),
        ("dt-1e-10-duration-1e300", "timing", lambda d: _file(d, _doc(TUNED, duration=1e300, dt=1e-10)), 2, "dt"),
        ("dt-1e-10", "timing", lambda d: _file(d, _doc(TUNED, dt=1e-10)), 2, "dt"),
        ("duration-1e9", "timing", lambda d: _file(d, _doc(TUNED, duration=1e9)), 2, "duration"),
        # its events alone (4e6 samples x 999 edges) exceed the 2 GiB bound (a long batch run streams its trajectory)
        ("samples-past-memory", "timing", lambda d: _file(d, _grid_yaml(1000, duration=200_000.0)), 2, "duration"),
        ("rig-width-400-digits", "magnitude", lambda d: _file(d, _doc(STEREO, robot_types={
            "eye2s": {"base": "eye2", "rig": {"width": int("9" * 400)}}, "eye8s": {"base": "eye8"}})),
         2, "robot_types.eye2s.rig"),
        ("position-1e300", "distance", lambda d: _file(d, _doc(TUNED, robots__1__position=[1e300, 0.0, 0.0])),
         2, "robots[1].position"),
        ("positions-1e200-apart", "distance", lambda d: _file(d, _doc(TUNED, robots__0__position=[-1e200, 0, 0],
                                                                       robots__1__position=[1e200, 0, 0])),
         2, "position"),
        ("yaw-1e308", "magnitude", lambda d: _file(d, _doc(TUNED, robots__0__yaw=1e308)), 2, "robots[0].yaw"),
        ("omega-nan", "magnitude", lambda d: _file(d, _doc(TUNED, omega=float("nan"))), 2, "omega"),
        ("gamma-400-digits", "magnitude", lambda d: _file(d, _doc(TUNED, trigger__gamma=int("9" * 400))),
         2, "trigger.gamma"),
        ("id-2^32+3", "ids", lambda d: _file(d, _renumber(TUNED, 1, 2**32 + 3)), 2, "robots[0].id"),
        ("id-10^12", "ids", lambda d: _file(d, _renumber(TUNED, 1, 10**12)), 2, "robots[0].id"),
        ("id-0", "ids", lambda d: _file(d, _doc(TUNED, robots__0__id=0)), 2, "robots[0].id"),
        ("id-true", "ids", lambda d: _file(d, _doc(TUNED, robots__0__id=True)), 2, "robots[0].id"),
        ("id-string", "ids", lambda d: _file(d, _doc(TUNED, robots__0__id="1")), 2, "robots[0].id"),
        ("edge-tail-10^30", "ids", lambda d: _file(d, _doc(TUNED, edges__0__tail=10**30)), 2, "edges[0].tail"),
        ("robots-10001", "size", lambda d: _file(d, _grid_yaml(10_001)), 2, "robots", True),
        ("name-300", "names", lambda d: _file(d, _doc(TUNED, name=LONG)), 2, "name"),
        ("name-slash", "names", lambda d: _file(d, _doc(TUNED, name="../../etc")), 2, "name"),
        ("name-newline", "names", lambda d: _file(d, _doc(TUNED, name="a\nb")), 2, "name"),
        ("target-20-km", "distance", lambda d: _file(d, _doc(TUNED, robots__3__position=[20_000.0, 0.0, 0.0])),
         2, "robots[3]"),
        ("target-2-km-no-u_max", "distance", lambda d: _file(d, _doc(TUNED, robots__3__position=[2000.0, 0.0, 0.0])),
         2, "u_max"),
        ("link-beta-20-km", "distance", lambda d: _file(d, _doc(TUNED, formation__links__3__beta=20_000.0)),
         2, "formation"),
        ("path-40-km", "distance", lambda d: _file(d, _doc(TUNED, robots__3__path={
            "kind": "linear", "velocity": [1000.0, 0.0, 0.0]})), 2, "robots[3].path"),
        ("dz-100-km", "distance", lambda d: _file(d, _doc(TUNED, formation__links__0__dz=1e5)), 2, "formation"),
        ("two-components", "graph", lambda d: _file(d, _doc(TUNED, edges=[
            {"head": 1, "tail": 2}, {"head": 2, "tail": 1}, {"head": 3, "tail": 4}])), 2, "spanning tree"),
        ("sensing-mode-list", "yaml", lambda d: _file(d, _doc(TUNED, sensing={"mode": [1]})), 2, "sensing.mode"),
        ("policy-mapping", "yaml", lambda d: _file(d, _doc(TUNED, trigger__policy={"a": 1})), 2, "trigger.policy"),
    ]


def _blind_stereo(d: Path) -> str:
    """stereo_triangle with robot 2 turned away from robot 1, the tail of the edge it heads and senses."""
    return _file(d, _doc(STEREO, robots__1__yaw="pi/4 + pi"))


def _command_cases() -> list[Case]:
    tuned = str(CONFIG / "paper_tuned.yaml")
    fig8 = str(CONFIG / "paper_fig8.yaml")
    crossing = str(CONFIG / "crossing.yaml")

    def regular_file(d: Path) -> str:
        return _file(d, "not a directory\n", "afile")

    def garbage_bag(d: Path) -> str:
        bag = d / "bag"
        bag.mkdir()
        (bag / "metadata.yaml").write_bytes(bytes(random.Random(3).randrange(256) for _ in range(2000)))
        (bag / "bag_0.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(random.Random(4).randrange(256) for _ in range(999)))
        return str(bag)

    def run(*extra: str) -> Callable[[Path], list[str]]:
        return lambda d: ["run", *[a.format(d=d, f=regular_file(d) if "{f}" in a else "") for a in extra],
                          "--run-dir", str(d / "run"), "--domain-id", "0"]

    return [
        Case("simulate-json-missing-dir", "paths", lambda d: ["simulate", tuned, "--json", "/nonexistent/x.json"],
             2, "--json"),
        Case("simulate-plots-regular-file", "paths", lambda d: ["simulate", tuned, "--plots", "/etc/hostname"],
             2, "--plots"),
        Case("simulate-json-a-directory", "paths", lambda d: ["simulate", tuned, "--json", str(d)], 2, "--json"),
        Case("simulate-json-300-chars", "paths", lambda d: ["simulate", tuned, "--json", str(d / (LONG + ".json"))],
             2, "--json"),
        Case("run-record-under-regular-file", "paths", run(tuned, "--record", "{f}/bag"), 2, "--record"),
        Case("run-record-300-chars", "paths", run(tuned, "--record", f"{{d}}/{LONG}"), 2, "--record"),
        Case("run-json-missing-dir", "paths", run(tuned, "--json", "/nonexistent/x.json"), 2, "--json"),
        Case("run-run-dir-under-regular-file", "paths",
             lambda d: ["run", tuned, "--run-dir", regular_file(d) + "/run", "--domain-id", "0"], 2, "--run-dir"),
        Case("report-garbage-bag", "bag", lambda d: ["report", garbage_bag(d), "--no-plots"], 2, "bag"),
        Case("bag-info-garbage-bag", "bag", lambda d: ["bag", "info", garbage_bag(d)], 2, "bag"),
        Case("bag-info-regular-file", "bag", lambda d: ["bag", "info", "/etc/hostname"], 2, "hostname"),
        Case("set-no-equals", "set", lambda d: ["simulate", tuned, "--set", "trigger.sigma"], 2, "--set"),
        Case("set-unicode-index", "set", lambda d: ["check", tuned, "--set", "robots[²].position=[0, 0, 0]"],
             2, "robots"),
        Case("set-alias-bomb", "set", lambda d: ["check", tuned, "--set", "description=" + _flow_bomb()], 2, "--set"),
        Case("set-nested-10000", "set", lambda d: ["check", tuned, "--set", "description=" + "[" * 10_000],
             2, "--set"),
        Case("set-duplicate-key", "set", lambda d: ["check", tuned, "--set", "trigger={sigma: 1, sigma: 2}"],
             2, "duplicate key"),
        Case("set-key-10000-parts", "set", lambda d: ["check", tuned, "--set", "a." * 5000 + "b=1"], 2, ""),
        Case("set-huge-index", "set", lambda d: ["check", tuned, "--set", "edges[99999999999999999999].head=1"],
             2, "edges"),
        Case("set-unclosed-list", "set", lambda d: ["check", tuned, "--set", "trigger.sigma=[1,"], 2, "--set"),
        Case("set-trigger-a-list", "set", lambda d: ["check", tuned, "--set", "trigger=[1, 2]"], 2, "trigger"),
        Case("sweep-100000000", "sweep", lambda d: ["simulate", tuned, "--sweep", "trigger.sigma=0.1:0.5:100000000"],
             2, "--sweep"),
        Case("sweep-grid-10^6", "sweep", lambda d: ["simulate", tuned, "--sweep", "trigger.sigma=0.1:0.5:1000",
                                                    "--sweep", "trigger.gamma=0.01:0.1:1000"], 2, "--sweep"),
        Case("sweep-count-0", "sweep", lambda d: ["simulate", tuned, "--sweep", "trigger.sigma=0.1:0.5:0"],
             2, "--sweep"),
        Case("sweep-dask-local-10^6", "sweep", lambda d: ["simulate", tuned, "--sweep", "trigger.sigma=0.1:0.5:2",
                                                         "--dask", "local:1000000"], 2, "--dask"),
        Case("sweep-dask-local-superscript", "sweep", lambda d: ["simulate", tuned, "--sweep",
                                                                 "trigger.sigma=0.1:0.5:2", "--dask", "local:²"],
             2, "--dask"),
        Case("sweep-jobs-0", "sweep", lambda d: ["simulate", tuned, "--sweep", "trigger.sigma=0.1:0.5:2",
                                                 "--jobs", "0"], 2, "--jobs"),
        Case("run-id-2^32+3", "ids", lambda d: ["run", _file(d, _renumber(TUNED, 1, 2**32 + 3)), "--run-dir",
                                                   str(d / "run"), "--domain-id", "0"], 2, "robots[0].id"),
        Case("run-dt-1e-10", "timing", lambda d: ["run", _file(d, _doc(TUNED, dt=1e-10)), "--run-dir",
                                                  str(d / "run"), "--domain-id", "0"], 2, "dt"),
        Case("run-duration-1e9", "timing", run(tuned, "--duration", "1e9"), 2, "duration"),
        Case("run-target-20-km", "distance", lambda d: ["run", _file(d, _doc(TUNED, robots__3__position=[
            20_000.0, 0.0, 0.0])), "--run-dir", str(d / "run"), "--domain-id", "0"], 2, "robots[3]"),
        Case("run-name-300", "names", lambda d: ["run", _file(d, _doc(TUNED, name=LONG)), "--run-dir",
                                                 str(d / "run"), "--domain-id", "0"], 2, "name"),
        Case("run-200-processes", "size", lambda d: ["run", _file(d, _grid_yaml(200)), "--run-dir", str(d / "run"),
                                                     "--domain-id", "0"], 2, "--robots-per-process"),
        Case("run-realtime-factor-nan", "magnitude", run(tuned, "--realtime-factor", "nan"), 2,
             "--realtime-factor"),
        Case("check-sensed-by-blind", "warning", lambda d: ["check", _blind_stereo(d)], 0, "cannot see"),
        Case("check-strict-blind-but-turning", "warning", lambda d: ["check", "--strict", _file(d, _doc(
            STEREO, robots__1__yaw="pi/4 + pi", heading={"control": True}))], 0),  # it turns toward its edges
        Case("check-strict-sensed-by-blind", "warning", lambda d: ["check", "--strict", _blind_stereo(d)],
             5, "cannot see"),
        Case("simulate-sensed-by-blind", "status", lambda d: ["simulate", _blind_stereo(d)], 4, "no formation"),
        Case("simulate-contact", "status", lambda d: ["simulate", crossing, "--set", "apf.variant=printed"],
             3, "contact"),
        Case("simulate-contact-allowed", "status", lambda d: ["simulate", crossing, "--set", "apf.variant=printed",
                                                              "--allow-contact"], 0),
        Case("simulate-no-formation", "status", lambda d: ["simulate", fig8, "--set", "duration=2"], 4,
             "no formation"),
        Case("simulate-no-formation-allowed", "status", lambda d: ["simulate", fig8, "--set", "duration=2",
                                                                   "--allow-no-formation"], 0),
        Case("check-10000-robots", "size", lambda d: ["check", _file(d, _grid_yaml(10_000))], 0, slow=True),
    ]


def cases() -> list[Case]:
    """Every case: the scenario files under ``check`` and ``simulate``, then the command-line cases."""
    out = []
    for cid, kind, build, expect, needle, *slow in _scenario_cases():
        for command in ("check", "simulate"):
            out.append(Case(f"{cid}/{command}", kind, lambda d, b=build, c=command: [c, b(d)], expect, needle,
                            bool(slow)))
    return out + _command_cases()
