"""Fleet scale (issue 6, item 4): the largest fleet that holds 20 Hz in realtime, process-per-robot and fleet mode.

    python scripts/bench/bench_fleet.py                          # both layouts, growing grid fleets
    python scripts/bench/bench_fleet.py --layouts fleet --sizes 32,64,96,128 --hosts 2
    python scripts/bench/bench_fleet.py --duration 30 --repeats 2

Each case is a realtime ``amphi run`` of ``amphi_sim.fleets.grid_fleet(n)`` (ideal sensing, exponential trigger,
dt = 0.05 s: 20 Hz) for ``--duration`` seconds. A robot holds the rate if its commands reach the sim in time:
the sim counts, per robot, the samples it integrated with a held command (``held_commands``: the robot's answer
for the sample just ended had not arrived), so robot i's command rate is ``(N - held_i) / wall time`` over the
N samples; the run holds 20 Hz if every robot's rate is >= 19.5 Hz and the sim itself kept the pace
(``sim_per_wall`` >= 0.975). Layouts: ``process`` (a process per robot, ``amphi run``'s default) and ``fleet``
(``--robots-per-process ceil(n / hosts)``, one executor per host process). Sizes grow until a size fails
(``--repeats`` runs each; a size passes if one of its runs does, and the table shows that run). The machine is
shared: each run waits for a quiet machine first (``--max-busy``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import yaml
from _common import (
    add_src_to_path,
    format_table,
    machine_info,
    machine_line,
    markdown_table,
    scratch_dir,
    write_results,
)
from _ros import amphi_run, busy_fraction, load1, wait_done, wait_for_quiet, wait_ready

add_src_to_path()

from amphi_sim.fleets import grid_fleet_dict  # noqa: E402

RATE_HZ, MIN_HZ = 20.0, 19.5
TARGET_FLEET = 32
COLUMNS = [("layout", "layout", ""), ("robots", "robots", "d"), ("processes", "procs", "d"),
           ("min_rate_hz", "min cmd rate [Hz]", ".2f"), ("mean_rate_hz", "mean [Hz]", ".2f"),
           ("held_max", "held max", "d"), ("late_total", "late", "d"), ("sim_per_wall", "sim/wall", ".3f"),
           ("ready_s", "ready [s]", ".1f"), ("busy", "CPU busy", ".2f"), ("holds", "holds 20 Hz?", ""),
           ("load", "load 1m", ".2f")]


def scenario_file(n: int, duration: float, work: Path) -> Path:
    raw = grid_fleet_dict(n, dt=1.0 / RATE_HZ, duration=duration, name=f"grid{n}")
    path = work / f"grid{n}.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def one_run(n: int, layout: str, hosts: int, duration: float, work: Path) -> dict[str, Any]:
    extra = ["--mode", "realtime", "--ready-timeout", "600"]
    k = math.ceil(n / hosts)
    if layout == "fleet":
        extra += ["--robots-per-process", str(k)]
    processes = 1 + (math.ceil(n / k) if layout == "fleet" else n)
    t0 = time.monotonic()
    with amphi_run(scenario_file(n, duration, work), *extra, workdir=work) as run:
        wait_ready(run, 620)
        ready_s = time.monotonic() - t0
        busy = busy_fraction(min(10.0, duration / 2))
        rc = wait_done(run, duration + 180)
        if rc != 0:
            raise RuntimeError(f"amphi run exited with {rc}:\n{run.stderr()[-3000:]}")
        s = run.summary()
    extra_s = s["extra"]
    samples, wall = int(s["samples"]), float(extra_s["wall_time_s"])
    held = {int(r): int(h) for r, h in extra_s["held_commands"].items()}
    rates = [(samples - h) / wall for h in held.values()]
    spw = float(extra_s["sim_per_wall"])
    return {"layout": layout, "robots": n, "processes": processes, "per_process": k if layout == "fleet" else 1,
            "min_rate_hz": min(rates), "mean_rate_hz": sum(rates) / len(rates), "held_max": max(held.values()),
            "late_total": sum(int(v) for v in extra_s["late_commands"].values()), "sim_per_wall": spw,
            "ready_s": ready_s, "busy": busy, "holds": min(rates) >= MIN_HZ and spw >= 0.975,
            "events_complete": extra_s.get("events_complete"), "samples": samples, "wall_s": wall}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--layouts", default="process,fleet")
    ap.add_argument("--sizes-process", default="8,16,24,32,40,48", help="robots, ascending (process layout)")
    ap.add_argument("--sizes-fleet", default="16,32,48,64,96,128", help="robots, ascending (fleet layout)")
    ap.add_argument("--sizes", help="the same sizes for every layout")
    ap.add_argument("--hosts", type=int, default=2, help="fleet layout: robot host processes")
    ap.add_argument("--duration", type=float, default=20.0, help="s of each realtime run")
    ap.add_argument("--repeats", type=int, default=2, help="runs per size (it passes if one run does)")
    ap.add_argument("--max-busy", type=float, default=0.15)
    ap.add_argument("--max-load", type=float, default=2.0)
    ap.add_argument("--wait-s", type=float, default=180.0)
    ap.add_argument("--json", metavar="FILE", help="write here instead of scripts/bench/results/bench_fleet.json")
    args = ap.parse_args(argv)
    info = machine_info()
    print(f"machine: {machine_line(info)}")
    work = scratch_dir("amphi_bench_fleet_")
    rows: list[dict[str, Any]] = []
    largest: dict[str, int] = {}
    for layout in args.layouts.split(","):
        sizes = args.sizes or (args.sizes_fleet if layout == "fleet" else args.sizes_process)
        for n in (int(x) for x in sizes.split(",")):
            tries = []
            for r in range(args.repeats):
                load = wait_for_quiet(args.max_load, args.wait_s, args.max_busy)
                try:
                    got = one_run(n, layout, args.hosts, args.duration, work)
                except RuntimeError as exc:
                    got = {"layout": layout, "robots": n, "holds": False, "error": str(exc)[-500:]}
                got["load"] = round(load, 2)
                tries.append(got)
                print(f"  {layout} n={n} run {r + 1}: min rate {got.get('min_rate_hz', float('nan')):.2f} Hz, "
                      f"sim/wall {got.get('sim_per_wall', float('nan')):.3f}, holds {got['holds']} "
                      f"(load {load:.2f})", file=sys.stderr)
                if got["holds"]:
                    break
            best = max(tries, key=lambda t: (t["holds"], t.get("min_rate_hz", 0.0)))
            best["runs"] = len(tries)
            best["all_runs"] = [{k: v for k, v in t.items() if k != "all_runs"} for t in tries]
            rows.append(best)
            if not best["holds"]:
                break
            largest[layout] = n
    print(format_table(rows, COLUMNS))
    print("\nmarkdown:\n" + markdown_table(rows, COLUMNS))
    summary = [{"layout": layout, "largest_holding_20hz": largest.get(layout),
                "target": f">= {TARGET_FLEET}" if layout == "fleet" else "-",
                "met": (largest.get(layout, 0) >= TARGET_FLEET) if layout == "fleet" else None}
               for layout in args.layouts.split(",")]
    print("\n" + format_table(summary, [("layout", "layout", ""), ("largest_holding_20hz", "largest at 20 Hz", ""),
                                        ("target", "target", ""), ("met", "met?", "")]))
    path = write_results("bench_fleet", rows, info, {"largest": summary, "hosts": args.hosts,
                                                     "duration_s": args.duration, "load_final": round(load1(), 2)},
                         Path(args.json) if args.json else None)
    print(f"\nreproduce: python scripts/bench/bench_fleet.py {' '.join(argv or sys.argv[1:])}".rstrip())
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
