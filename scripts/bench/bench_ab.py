"""This tree against another one (a git worktree of an earlier commit) or against itself under other environment
variables, alternating runs: lockstep speed and CPU, robot CPU in realtime. For a change that is a few per cent: the
machine drifts more than that between two benchmark sessions, so both sides run interleaved (ABBA order) under the
same load.

    git worktree add --detach /tmp/base <commit>
    python scripts/bench/bench_ab.py --base /tmp/base                       # 4 lockstep pairs, 2 realtime pairs
    python scripts/bench/bench_ab.py --base /tmp/base --pairs 6 --realtime-pairs 0
    python scripts/bench/bench_ab.py --base-env RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS --realtime-pairs 0

Rows per tree: ``lockstep``: ``amphi run config/paper_tuned.yaml`` (a process per robot): the sim's
``sim_per_wall`` and the CPU seconds of the whole run (user + sys of the orchestrator and every child, from
``RUSAGE_CHILDREN``; start-up included, the same for both trees). ``realtime``: robot 1's process CPU in a
realtime 50 Hz run (``bench_targets.realtime_run``, event-driven actuation), node thread and its sample callbacks'
own counters. Each tree's processes import that tree's ``src`` (``PYTHONPATH``), compiled once before the runs.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

from _common import REPO, publish_table
from _ros import CONFIG, load1, run_to_end
from bench_targets import realtime_run


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


ENV_KEYS: set[str] = set()  # every variable some side sets (unset for the other)


def _use(src: Path, env: dict[str, str]) -> None:
    """The run's processes inherit os.environ (ros_env copies it): this side's src and variables."""
    os.environ["PYTHONPATH"] = str(src)
    for key in ENV_KEYS:
        os.environ.pop(key, None)
    os.environ.update(env)


def lockstep_once(src: Path, env: dict[str, str]) -> dict[str, float]:
    _use(src, env)
    c0 = _children_cpu()
    summary = run_to_end(CONFIG / "paper_tuned.yaml", "--ready-timeout", "180")
    return {"speed": float(summary["extra"]["sim_per_wall"]), "cpu_s": _children_cpu() - c0, "load": load1()}


def realtime_once(src: Path, env: dict[str, str], duration: float) -> dict[str, float]:
    _use(src, env)
    got = realtime_run(0.02, 0.5, duration, 8.0)
    return {"core": got["core"], "main_thread_core": got["main_thread_core"],
            "callbacks_core": got["receive_core"] + got["math_core"] + got["publish_core"], "load": load1()}


def _commit(tree: Path) -> str:
    out = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    dirty = subprocess.run(["git", "-C", str(tree), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    return out.stdout.strip() + ("+changes" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", type=Path, default=REPO, help="the other source tree (its src/ is imported; default "
                    "this one)")
    ap.add_argument("--base-env", action="append", default=[], metavar="KEY=VALUE",
                    help="an environment variable of the base side's runs (repeatable)")
    ap.add_argument("--pairs", type=int, default=4, help="lockstep runs per tree (interleaved)")
    ap.add_argument("--realtime-pairs", type=int, default=2, help="realtime runs per tree (interleaved)")
    ap.add_argument("--duration", type=float, default=30.0, help="realtime run length, s")
    ap.add_argument("--json", metavar="FILE", help="write here instead of scripts/bench/results/bench_ab.json")
    args = ap.parse_args(argv)
    base_env = dict(item.split("=", 1) for item in args.base_env if "=" in item)
    if len(base_env) != len(args.base_env):
        ap.error("--base-env: expected KEY=VALUE")
    ENV_KEYS.update(base_env)
    if args.base.resolve() == REPO and not base_env:
        ap.error("--base: another tree, or --base-env for this one")
    trees = {"base": args.base.resolve(), "this": REPO}
    envs = {"base": base_env, "this": {}}
    for tree in set(trees.values()):
        if not (tree / "src" / "amphi_cli").is_dir():
            ap.error(f"--base: {tree} has no src/amphi_cli")
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(tree / "src")], check=True,
                       stdout=subprocess.DEVNULL)
    saved = {key: os.environ.get(key) for key in ("PYTHONPATH", *ENV_KEYS)}
    runs: dict[str, dict[str, list[dict[str, float]]]] = {t: {"lockstep": [], "realtime": []} for t in trees}
    try:
        for i in range(max(args.pairs, args.realtime_pairs)):
            order = list(trees) if i % 2 == 0 else list(reversed(trees))  # ABBA: drift cancels
            for name in order:
                if i < args.pairs:
                    runs[name]["lockstep"].append(lockstep_once(trees[name] / "src", envs[name]))
                    print(f"  {name} lockstep {runs[name]['lockstep'][-1]}", flush=True)
                if i < args.realtime_pairs:
                    runs[name]["realtime"].append(realtime_once(trees[name] / "src", envs[name], args.duration))
                    print(f"  {name} realtime {runs[name]['realtime'][-1]}", flush=True)
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value

    def med(rows: list[dict[str, float]], key: str) -> float | None:
        return statistics.median(r[key] for r in rows) if rows else None

    table: list[dict[str, Any]] = []
    for name, tree in trees.items():
        ls, rt = runs[name]["lockstep"], runs[name]["realtime"]
        label = f"{name} {_commit(tree)}" + "".join(f" {k}={v}" for k, v in envs[name].items())
        table.append({"tree": label, "speed": med(ls, "speed"),
                      "speeds": " ".join(f"{r['speed']:.2f}" for r in ls), "cpu_s": med(ls, "cpu_s"),
                      "core": med(rt, "core"), "thread": med(rt, "main_thread_core"),
                      "callbacks": med(rt, "callbacks_core")})
    columns = [("tree", "tree", ""), ("speed", "lockstep x (median)", ".2f"), ("speeds", "runs", ""),
               ("cpu_s", "run CPU s (median)", ".1f"), ("core", "robot 1 core, realtime 50 Hz", ".4f"),
               ("thread", "node thread", ".4f"), ("callbacks", "sample callbacks", ".4f")]
    publish_table("bench_ab", table, columns, {"runs": runs}, Path(args.json) if args.json else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
