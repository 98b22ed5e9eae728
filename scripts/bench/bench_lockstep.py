"""Lockstep speed (issue 6, item 3): sim seconds per wall second of ``amphi run`` in lockstep, per process layout.

    python scripts/bench/bench_lockstep.py                    # paper_tuned + fleet_v12, 3 layouts, 3 runs each
    python scripts/bench/bench_lockstep.py --repeats 5 --max-load 1.0
    python scripts/bench/bench_lockstep.py --scenarios paper_tuned --layouts process --executors lean,single
    python scripts/bench/bench_lockstep.py --profile          # one run per layout under cProfile (CPU), top calls

Layouts: ``process`` (a process per robot, the default of ``amphi run``), ``fleet`` (every robot in one fleet host
process: ``--robots-per-process n``), ``single`` (the sim and every robot in one process: ``--single-process``).
The figure is the sim's own ``sim_per_wall`` (summary.json: simulated time over the wall time from the first
sample to the last integration, startup excluded). Each run is also checked against the batch engine (events and
trajectory bit for bit). The machine is shared: before each run the script waits (up to ``--wait-s``) for the
machine to be quiet (``--max-busy``: share of the CPU busy over 2 s; ``--max-load``: 1-minute load
average) and records the load; the table gives best and median of the runs.
``AMPHI_EXECUTOR`` (``--executors``) selects the nodes' executor (lean wait-set loop, rclpy's
SingleThreadedExecutor, rclpy.experimental.EventsExecutor).
"""

from __future__ import annotations

import argparse
import io
import pstats
import sys
from pathlib import Path
from typing import Any

import numpy as np
from _common import (
    add_src_to_path,
    format_table,
    machine_info,
    machine_line,
    markdown_table,
    scratch_dir,
    write_results,
)
from _ros import CONFIG, load1, median, ros_env, run_to_end, wait_for_quiet

add_src_to_path()

from amphi_formation.scenario import load_scenario  # noqa: E402
from amphi_sim.engine import run_batch  # noqa: E402

TARGETS = {"paper_tuned": 10.0, "fleet_v12": 2.0}
LAYOUTS = ("process", "fleet", "single")
COLUMNS = [("scenario", "scenario", ""), ("layout", "layout", ""), ("executor", "executor", ""),
           ("processes", "procs", "d"), ("best", "best [x]", ".2f"), ("median", "median [x]", ".2f"),
           ("ms_per_sample", "ms/sample", ".2f"), ("runs", "runs", "d"), ("target", "target", ""),
           ("met", "met?", ""), ("equal", "= batch", ""), ("load", "load 1m", "")]


def layout_args(layout: str, robots: int) -> list[str]:
    if layout == "fleet":
        return ["--robots-per-process", str(robots)]
    if layout == "single":
        return ["--single-process"]
    return []


def processes(layout: str, robots: int) -> int:
    return {"process": 1 + robots, "fleet": 2, "single": 1}[layout]


def equals_batch(run_dir: Path, batch: Any) -> bool:
    return bool(np.array_equal(np.load(run_dir / "events.npy"), batch.events)
                and np.array_equal(np.load(run_dir / "positions.npy"), batch.positions))


def print_profiles(directory: Path, top: int, clock: str) -> None:
    for path in sorted(directory.glob("*.prof")):
        out = io.StringIO()
        pstats.Stats(str(path), stream=out).sort_stats("tottime").print_stats(top)
        lines = [ln for ln in out.getvalue().splitlines() if ln.strip()]
        print(f"\n--- cProfile {path.name} ({clock} time of the node's thread, by own time) ---")
        print("\n".join(lines[lines.index(next(ln for ln in lines if "ncalls" in ln)):]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", default="paper_tuned,fleet_v12", help="comma-separated config/ names")
    ap.add_argument("--layouts", default=",".join(LAYOUTS), help="comma-separated: process, fleet, single")
    ap.add_argument("--executors", default="lean,single,events",
                    help="comma-separated AMPHI_EXECUTOR values (lean: the default; single; events)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-load", type=float, default=1.5, help="wait for a 1-min load average below this")
    ap.add_argument("--max-busy", type=float, default=0.15, help="... and for under this share of the CPU busy")
    ap.add_argument("--wait-s", type=float, default=120.0, help="... for at most this long before each run")
    ap.add_argument("--profile", action="store_true", help="one run per case under cProfile (AMPHI_PROFILE_DIR)")
    ap.add_argument("--profile-clock", choices=("wall", "cpu"), default="cpu",
                    help="--profile: the node thread's CPU time (default) or wall time")
    ap.add_argument("--top", type=int, default=18, help="--profile: functions shown per process")
    ap.add_argument("--json", metavar="FILE", help="write here instead of scripts/bench/results/bench_lockstep.json")
    args = ap.parse_args(argv)
    info = machine_info()
    print(f"machine: {machine_line(info)}")
    rows = []
    work = scratch_dir("amphi_bench_lockstep_")
    for name in args.scenarios.split(","):
        path = CONFIG / f"{name}.yaml"
        sc = load_scenario(path)
        batch = run_batch(sc)
        robots = len(sc.controlled)
        for layout in args.layouts.split(","):
            for executor in args.executors.split(","):
                if layout == "fleet" and executor != args.executors.split(",")[0]:
                    continue  # executor comparisons: process and single layouts
                speeds, loads, equal = [], [], True
                repeats = 1 if args.profile else args.repeats
                for r in range(repeats):
                    loads.append(round(wait_for_quiet(args.max_load, args.wait_s, args.max_busy), 2))
                    extra_env = {"AMPHI_EXECUTOR": executor}
                    prof_dir = work / f"prof_{name}_{layout}_{executor}"
                    if args.profile:
                        extra_env["AMPHI_PROFILE_DIR"] = str(prof_dir)
                        extra_env["AMPHI_PROFILE_CLOCK"] = args.profile_clock
                    summary = run_to_end(path, *layout_args(layout, robots), env=ros_env(extra_env),
                                         workdir=work)
                    speeds.append(float(summary["extra"]["sim_per_wall"]))
                    equal = equal and equals_batch(Path(summary["_run_dir"]), batch)
                    print(f"  {name} {layout} {executor} run {r + 1}: {speeds[-1]:.2f}x (load {loads[-1]:.2f})",
                          file=sys.stderr)
                    if args.profile:
                        print_profiles(prof_dir, args.top, args.profile_clock)
                target = TARGETS.get(name)
                best = max(speeds)
                rows.append({"scenario": name, "layout": layout, "executor": executor,
                             "processes": processes(layout, robots), "robots": robots, "samples": sc.samples,
                             "dt": sc.dt, "best": best, "median": median(speeds), "runs": len(speeds),
                             "speeds": speeds, "ms_per_sample": 1e3 * sc.dt / best,
                             "target": f">= {target:g}x" if target else "-", "target_x": target,
                             "met": (best >= target) if target and not args.profile else None, "equal": equal,
                             "load": f"{min(loads):.2f}-{max(loads):.2f}", "loads": loads,
                             "command": f"amphi run config/{name}.yaml {' '.join(layout_args(layout, robots))}"
                                        .strip()})
    print(format_table(rows, COLUMNS))
    print("\nmarkdown:\n" + markdown_table(rows, COLUMNS))
    path = write_results("bench_lockstep", rows, info, {"load_final": round(load1(), 2)},
                         Path(args.json) if args.json else None)
    print(f"\nreproduce: python scripts/bench/bench_lockstep.py {' '.join(argv or sys.argv[1:])}".rstrip())
    print(f"wrote {path}")
    return 0 if all(r["equal"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
