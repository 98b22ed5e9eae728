"""Heading and lost edges (issue 13; docs/design.md §16, §17): the lost-edge case before and after, and realtime runs
with IMU heading, heading control on the 2-eye robots and yaw noise next to the fixed-yaw runs.

    python scripts/bench/bench_heading.py                  # batch table + 4 realtime runs (about 5 minutes)
    python scripts/bench/bench_heading.py --skip-realtime  # the batch table only (seconds)
    python scripts/bench/bench_heading.py --max-load 1.5 --wait-s 600   # wait for a quieter machine first

Part 1 (batch engine, `amphi simulate`): `config/stereo_triangle.yaml --set 'robots[2].yaw=pi-0.75' --set
duration=80`, where robot 3 starts looking past robot 2: as it is (the paper's fixed yaw, no rule), with the lost-edge
rule (`lost_edges.after=1`), with heading control (`heading.control=true`), and with both. Robot 3's path is the
length of its trajectory, its displacement the distance from its start to its end.

Part 2 (`amphi run --mode realtime`, 1x, every node on the system clock): `stereo_triangle.yaml` (fixed yaw, exact
heading) next to `stereo_heading.yaml` (each robot's yaw from its simulated IMU: 0.02 rad noise, ±0.03 rad bias on the
2-eye robots, 0.002 rad/√s bias walk; heading control; lost edges after 1 s), from the scenario's start (40 s) and
with robot 3 turned to pi - 0.75 (80 s). The batch engine's result of the same scenario is given beside each run
(realtime differs from it by held commands and timing, not by design).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
from _common import add_src_to_path, format_table, machine_info, machine_line, scratch_dir, write_results
from _ros import CONFIG, load1, run_to_end, wait_for_quiet

add_src_to_path()

from amphi_formation.scenario import load_scenario  # noqa: E402
from amphi_sim.engine import run_batch  # noqa: E402

TURNED = {"robots[2].yaw": "pi-0.75", "duration": 80.0}
BATCH_CASES: list[tuple[str, dict[str, Any]]] = [
    ("fixed yaw, no rule (today)", {}),
    ("lost_edges.after=1", {"lost_edges": {"after": 1.0}}),
    ("heading.control=true", {"heading": {"control": True}}),
    ("heading.control + lost_edges.after=1", {"heading": {"control": True}, "lost_edges": {"after": 1.0}}),
]
BATCH_COLUMNS = [("case", "case", ""), ("final_32", "final |de| 3<-2 [m]", ".4g"),
                 ("final_max", "max final [m]", ".4g"), ("path3", "robot 3 path [m]", ".2f"),
                 ("disp3", "robot 3 start->end [m]", ".2f"), ("unseen", "3<-2 unmeasured", "d"),
                 ("lost", "3<-2 lost", ""), ("yaw3", "robot 3 yaw end [rad]", ".3f"), ("red3", "reduction r3", ".1%")]
REALTIME_CASES: list[tuple[str, str, dict[str, Any]]] = [
    ("fixed yaw", "stereo_triangle.yaml", {}),
    ("IMU + heading control", "stereo_heading.yaml", {}),
    ("fixed yaw, robot 3 at pi-0.75", "stereo_triangle.yaml", TURNED),
    ("IMU + heading control, robot 3 at pi-0.75", "stereo_heading.yaml", TURNED),
]
RT_COLUMNS = [("case", "case", ""), ("how", "run", ""), ("final_max", "max final |de| [m]", ".4f"),
              ("tail_rms", "max tail RMS [m]", ".4f"), ("red", "reduction r1 / r2 / r3", ""),
              ("held", "held cmds", ""), ("turned3", "robot 3 turned [rad]", ".3f"), ("load", "load 1m", "")]


def robot3_motion(positions: np.ndarray) -> tuple[float, float]:
    p3 = positions[:, 2]
    return float(np.linalg.norm(np.diff(p3, axis=0), axis=1).sum()), float(np.linalg.norm(p3[-1] - p3[0]))


def batch_rows() -> list[dict[str, Any]]:
    rows = []
    for name, extra in BATCH_CASES:
        sc = load_scenario(CONFIG / "stereo_triangle.yaml", {**TURNED, **extra})
        r = run_batch(sc)
        s = r.summary
        path, disp = robot3_motion(r.positions)
        assert r.missing is not None and r.yaws is not None
        rows.append({"case": name, "final_32": s.edges[1].final_error_m,
                     "final_max": max(e.final_error_m for e in s.edges), "path3": path, "disp3": disp,
                     "unseen": int(r.missing[1]), "lost": "-" if r.lost is None else int(r.lost[1]),
                     "yaw3": float(r.yaws[-1, 2]), "red3": s.robots[2].reduction})
        print(f"  batch {name}: done", file=sys.stderr)
    return rows


def summary_row(case: str, how: str, s: dict[str, Any], yaws: np.ndarray | None, load: float | None) -> dict[str, Any]:
    held = s.get("extra", {}).get("held_commands")
    return {"case": case, "how": how, "final_max": max(e["final_error_m"] for e in s["edges"]),
            "tail_rms": max(e["rms_tail_error_m"] for e in s["edges"]),
            "red": " / ".join(f"{100 * r['reduction']:.1f}%" for r in s["robots"]),
            "held": "-" if held is None else " / ".join(str(v) for v in held.values()),
            "turned3": None if yaws is None else float(np.abs(yaws[:, 2] - yaws[0, 2]).max()),
            "load": "-" if load is None else f"{load:.2f}"}


def realtime_rows(args: argparse.Namespace, work: Path) -> list[dict[str, Any]]:
    rows = []
    for case, scenario, over in REALTIME_CASES:
        sc = load_scenario(CONFIG / scenario, over)
        ref = run_batch(sc)
        rows.append(summary_row(case, "batch", json.loads(ref.summary.to_json()), ref.yaws, None))
        load = wait_for_quiet(args.max_load, args.wait_s)
        sets = [a for k, v in over.items() for a in ("--set", f"{k}={v}")]
        s = run_to_end(CONFIG / scenario, "--mode", "realtime", *sets, workdir=work, timeout_s=sc.duration + 600)
        yaw_file = Path(s["_run_dir"]) / "yaws.npy"
        rows.append(summary_row(case, "realtime", s, np.load(yaw_file) if yaw_file.exists() else None, load))
        print(f"  realtime {case}: done (load {load:.2f})", file=sys.stderr)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skip-realtime", action="store_true", help="the batch table only")
    ap.add_argument("--max-load", type=float, default=100.0, help="wait for a 1-min load average below this")
    ap.add_argument("--wait-s", type=float, default=0.0, help="... for at most this long before each realtime run")
    ap.add_argument("--workdir", default="", help="where the run directories go (default: a temporary directory)")
    args = ap.parse_args(argv)
    info = machine_info()
    print(machine_line(info))
    rows = batch_rows()
    print("\nLost-edge case: amphi simulate config/stereo_triangle.yaml --set 'robots[2].yaw=pi-0.75' "
          "--set duration=80 [--set ...]")
    print(format_table(rows, BATCH_COLUMNS))
    rt: list[dict[str, Any]] = []
    if not args.skip_realtime:
        work = Path(args.workdir) if args.workdir else scratch_dir("amphi_heading_")
        rt = realtime_rows(args, work)
        print("\nRealtime (amphi run --mode realtime) next to the batch engine on the same scenario:")
        print(format_table(rt, RT_COLUMNS))
    info["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    path = write_results("bench_heading", rows, info, {"realtime": rt, "load_1m_end": round(load1(), 2)})
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
