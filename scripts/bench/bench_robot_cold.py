"""Robot 1's per-sample CPU by the node's own counters (receive, math, publish: µs of its thread per computed
sample): back to back in lockstep, every 20 ms in realtime at 50 Hz, and in realtime with robot 1 pinned alone on
CPU 1 and every other process of the run on CPU 0 (as on a robot computer, where the sim and the other robots do
not share its cores). Same code in the three cases.

    python scripts/bench/bench_robot_cold.py               # 2 repeats of each case (~4 min)
    python scripts/bench/bench_robot_cold.py --repeats 3

Needs ``taskset`` (util-linux) and at least 2 CPUs for the pinned case. Pins only this run's own children, by PID.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

from _common import publish_table, scratch_dir
from _ros import CONFIG, amphi_run, wait_done
from bench_targets import realtime_run

PHASES = ("receive_us", "math_us", "publish_us")


def _phases(run_dir: Path) -> dict[str, float]:
    status = json.loads((run_dir / "robot1.status.json").read_text())
    return {key: float(status[key]) for key in PHASES}


def lockstep_case() -> dict[str, float]:
    with amphi_run(CONFIG / "paper_tuned.yaml", "--set", "dt=0.02", "--ready-timeout", "180",
                   workdir=scratch_dir("amphi_cold_")) as run:
        if wait_done(run, 600) != 0:
            raise RuntimeError(run.stderr()[-3000:])
        return _phases(run.run_dir)


def realtime_case(pin: bool, duration: float = 30.0) -> dict[str, float]:
    def pin_robot1(pids: dict[str, int]) -> None:  # robot 1 alone on CPU 1, the rest of the run on CPU 0
        for name, pid in pids.items():
            subprocess.run(["taskset", "-a", "-p", "-c", "1" if name == "robot1" else "0", str(pid)],
                           check=True, capture_output=True)

    got = realtime_run(0.02, 0.5, duration, 8.0, on_ready=pin_robot1 if pin else None)
    return {"core": got["core"], **{key: got[key] for key in PHASES}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", metavar="FILE", help="write here instead of scripts/bench/results/bench_robot_cold.json")
    args = ap.parse_args(argv)
    pinnable = shutil.which("taskset") is not None and len(os.sched_getaffinity(0)) >= 2
    cases: dict[str, list[dict[str, float]]] = {"lockstep": [], "realtime": [], "realtime, pinned": []}
    for _ in range(args.repeats):
        cases["lockstep"].append(lockstep_case())
        cases["realtime"].append(realtime_case(pin=False))
        if pinnable:
            cases["realtime, pinned"].append(realtime_case(pin=True))
        print({k: v[-1] for k, v in cases.items() if v}, flush=True)
    rows: list[dict[str, Any]] = []
    for name, runs in cases.items():
        if not runs:
            continue
        row: dict[str, Any] = {"case": name, "runs": len(runs)}
        for key in (*PHASES, "core"):
            if key in runs[0]:
                row[key] = statistics.median(r[key] for r in runs)
        row["sample_us"] = sum(row[k] for k in PHASES)
        rows.append(row)
    columns = [("case", "case", ""), ("runs", "runs", ""), ("receive_us", "receive µs", ".0f"),
               ("math_us", "math µs", ".0f"), ("publish_us", "publish µs", ".0f"),
               ("sample_us", "sample callbacks µs", ".0f"), ("core", "robot 1 process, core", ".4f")]
    publish_table("bench_robot_cold", rows, columns, {"runs": cases}, Path(args.json) if args.json else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
