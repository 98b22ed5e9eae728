"""Batch engine throughput (issue 6, item 5): robot-samples per second from 4 to 1000 robots, and sweeps.

    python scripts/bench/bench_batch.py            # full run (~1 min), writes scripts/bench/results/bench_batch.json
    python scripts/bench/bench_batch.py --quick    # shorter runs, no targets judged
    python scripts/bench/bench_batch.py --profile  # also print the cProfile top functions of each case

A case's wall time is the best of its repeats of ``run_batch(scenario)`` (simulation and metrics; building the
scenario is not counted), robot-samples/s = robots × samples / wall time (robots includes scripted ones). Grid
fleets come from ``amphi_sim.fleets.grid_fleet`` (dt = 0.01 s, ideal sensing; n > 64 takes the k-d tree
neighbour path). The sweep rows time ``amphi simulate --sweep`` in process with --jobs 1 and with one job per
core.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import pstats
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from _common import (
    add_src_to_path,
    best_of,
    format_table,
    machine_info,
    machine_line,
    markdown_table,
    usable_cores,
    write_results,
)

add_src_to_path()

from amphi_cli.main import main as amphi_main  # noqa: E402
from amphi_formation.scenario import Scenario, load_scenario  # noqa: E402
from amphi_sim.engine import run_batch, uses_neighbour_search  # noqa: E402
from amphi_sim.fleets import grid_fleet  # noqa: E402

CONFIG = Path(__file__).resolve().parents[2] / "config"
COLUMNS = [("case", "case", ""), ("n", "n", "d"), ("samples", "samples", "d"), ("path", "path", ""),
           ("wall_s", "wall [s]", ".3f"), ("cpu_s", "cpu [s]", ".3f"),
           ("robot_samples_per_s", "robot-samples/s", ",.0f"), ("target", "target", ""), ("met", "met?", "")]


def scenario_cases(quick: bool) -> list[dict[str, Any]]:
    """(name, scenario builder, target wall seconds or None, repeats)."""
    samples = 600 if quick else 6000
    return [
        {"case": "paper_fig8", "build": lambda: load_scenario(CONFIG / "paper_fig8.yaml"), "target_s": None,
         "repeats": 5},
        {"case": "paper_tuned", "build": lambda: load_scenario(CONFIG / "paper_tuned.yaml"), "target_s": 0.3,
         "repeats": 7},
        {"case": "grid12", "build": lambda: grid_fleet(12, duration=samples * 0.01), "target_s": None, "repeats": 3},
        {"case": "grid100", "build": lambda: grid_fleet(100, duration=samples * 0.01), "target_s": None,
         "repeats": 3},
        {"case": "grid1000", "build": lambda: grid_fleet(1000, duration=samples * 0.01),
         "target_s": 30.0 * samples / 6000, "repeats": 2},
    ]


def run_case(case: dict[str, Any], profile: bool) -> dict[str, Any]:
    sc: Scenario = case["build"]()
    timing, result = best_of(lambda: run_batch(sc), case["repeats"])
    robot_samples = sc.n * sc.samples
    target = case["target_s"]
    row = {"case": case["case"], "n": sc.n, "controlled": len(sc.controlled), "samples": sc.samples,
           "path": "k-d tree" if uses_neighbour_search(sc) else "dense", "wall_s": timing.wall_s,
           "cpu_s": timing.cpu_s, "walls_s": timing.walls, "robot_samples_per_s": robot_samples / timing.wall_s,
           "target": f"<= {target:g} s" if target else "-", "target_s": target,
           "met": timing.wall_s <= target if target else None,
           "events": result.summary.total_events,
           "max_final_error_m": max(e.final_error_m for e in result.summary.edges)}
    if profile:
        print_profile(case["case"], lambda: run_batch(sc))
    return row


def sweep_rows(quick: bool) -> list[dict[str, Any]]:
    """The same sweep of paper_tuned in one process and over every core."""
    points = 4 if quick else 8
    args = ["simulate", str(CONFIG / "paper_tuned.yaml"), "--sweep", f"trigger.sigma=0.1:0.4:{points}"]
    rows = []
    for jobs in sorted({1, usable_cores()}):
        def sweep(jobs: int = jobs) -> None:
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                if amphi_main([*args, "--jobs", str(jobs)]) != 0:
                    raise RuntimeError("sweep failed")
        timing, _ = best_of(sweep, 2)
        rows.append({"case": f"sweep x{points} jobs={jobs}", "n": 4, "samples": 4000 * points, "path": "dense",
                     "wall_s": timing.wall_s, "cpu_s": timing.cpu_s, "walls_s": timing.walls,
                     "robot_samples_per_s": 4 * 4000 * points / timing.wall_s, "target": "-", "target_s": None,
                     "met": None, "runs_per_s": points / timing.wall_s})
    return rows


def print_profile(name: str, fn: Callable[[], Any], top: int = 15) -> None:
    prof = cProfile.Profile()
    prof.runcall(fn)
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(top)
    print(f"\n--- profile: {name} (cProfile, sorted by own time) ---")
    print("\n".join(line for line in out.getvalue().splitlines() if line.strip())[:6000])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="600-sample grid runs, a 4-point sweep, no targets judged")
    ap.add_argument("--profile", action="store_true", help="print a cProfile of each scenario case")
    ap.add_argument("--no-sweep", action="store_true", help="skip the sweep rows")
    ap.add_argument("--json", metavar="FILE", help="write here instead of scripts/bench/results/bench_batch.json")
    args = ap.parse_args(argv)
    info = machine_info()
    print(f"machine: {machine_line(info)}")
    rows = []
    for case in scenario_cases(args.quick):
        row = run_case(case, args.profile)
        if args.quick:
            row["met"] = None
        rows.append(row)
        print(f"  {row['case']}: {row['wall_s']:.3f} s", file=sys.stderr)
    if not args.no_sweep:
        rows += sweep_rows(args.quick)
    print(format_table(rows, COLUMNS))
    print("\nmarkdown:\n" + markdown_table(rows, COLUMNS))
    path = write_results("bench_batch", rows, info, {"quick": args.quick},
                         Path(args.json) if args.json else None)
    print(f"\nwrote {path}")
    return 0 if all(r["met"] is not False for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
