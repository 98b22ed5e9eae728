"""Where the 10,000-robot batch run's peak memory goes (issue 18's batch row: peak RSS ~410 MB).

    python scripts/bench/bench_batch_memory.py                      # 10,000 robots x 6000 samples (~1 min)
    python scripts/bench/bench_batch_memory.py --robots 1000 --samples 600

One fresh child process: resident memory (RSS, /proc/self/statm) after the imports, after building the fleet and its
derived structures, and after the run; tracemalloc's peak of the Python and numpy allocations (numpy reports its
buffers to tracemalloc) during ``run_batch`` and during its summary, and at the end the largest allocation sites
still held. The run is slower under
tracemalloc; its wall time here is not the batch row's figure.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from _common import REPO, publish_table

CHILD = r"""
import json, os, resource, sys, time, tracemalloc
sys.path.insert(0, sys.argv[3])

def rss_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

out = {"rss_start_mb": rss_mb()}
from amphi_sim.fleets import grid_fleet
from amphi_sim.engine import run_batch
out["rss_imports_mb"] = rss_mb()
sc = grid_fleet(int(sys.argv[1]), duration=int(sys.argv[2]) * 0.01)
_ = (sc.edge_set, sc.graph, sc.target_edges())  # the derived structures the engine builds first
out["rss_fleet_mb"] = rss_mb()
tracemalloc.start(8)
t = time.perf_counter()
result = run_batch(sc)
out["run_s"] = time.perf_counter() - t
current, peak = tracemalloc.get_traced_memory()
out["traced_peak_mb"], out["traced_run_end_mb"] = peak / 2**20, current / 2**20
tracemalloc.reset_peak()
summary = result.summary
current, peak = tracemalloc.get_traced_memory()
out["traced_summary_peak_mb"], out["traced_end_mb"] = peak / 2**20, current / 2**20
snap = tracemalloc.take_snapshot()
tracemalloc.stop()
sites = []
for stat in snap.statistics("traceback")[:8]:
    frames = [f for f in stat.traceback if "/amphi" in f.filename] or list(stat.traceback)
    f = frames[-1]  # the innermost amphi frame: which of our lines holds it
    sites.append({"mb": stat.size / 2**20, "where": f"{f.filename.split('/src/')[-1]}:{f.lineno}"})
out["held_sites"] = sites
out["rss_end_mb"] = rss_mb()
out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
out["events_mb"] = result.events.nbytes / 2**20
out["edges"] = int(sc.m)
print(json.dumps(out))
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, default=10000)
    ap.add_argument("--samples", type=int, default=6000)
    ap.add_argument("--json", metavar="FILE", help="write here instead of results/bench_batch_memory.json")
    args = ap.parse_args(argv)
    done = subprocess.run([sys.executable, "-c", CHILD, str(args.robots), str(args.samples), str(REPO / "src")],
                          capture_output=True, text=True, timeout=3600)
    if done.returncode != 0:
        print(done.stderr[-3000:], file=sys.stderr)
        return 1
    got: dict[str, Any] = json.loads(done.stdout.splitlines()[-1])
    rows = [
        {"part": "interpreter + imports (numpy, scipy, amphi)", "mb": got["rss_imports_mb"]},
        {"part": f"the fleet and its derived structures ({args.robots} robots, {got['edges']} edges)",
         "mb": got["rss_fleet_mb"] - got["rss_imports_mb"]},
        {"part": "run_batch: tracemalloc's peak of Python + numpy allocations", "mb": got["traced_peak_mb"]},
        {"part": f"  held after it (the events (N, m) bool alone {got['events_mb']:.0f} MB)",
         "mb": got["traced_run_end_mb"]},
        {"part": "its summary (the metrics of the events; the state metrics were streamed): peak",
         "mb": got["traced_summary_peak_mb"]},
        {"part": "  held at the end", "mb": got["traced_end_mb"]},
        {"part": "peak RSS of the process (ru_maxrss; with tracemalloc's own bookkeeping)", "mb": got["peak_rss_mb"]},
    ] + [{"part": f"  held: {s['where']}", "mb": s["mb"]} for s in got["held_sites"]]
    columns = [("part", "part", ""), ("mb", "MB", ".1f")]
    publish_table("bench_batch_memory", rows, columns, {"raw": got}, Path(args.json) if args.json else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
