"""Robot loop cost (issue 6, item 1): CPU and memory of one robot node process in realtime at 50 Hz, broken down.

    python scripts/bench/bench_robot_loop.py                 # exponential vs periodic trigger, + fleet host + floor
    python scripts/bench/bench_robot_loop.py --rate 50 --duration 40 --repeats 3
    python scripts/bench/bench_robot_loop.py --no-fleet --no-floor

A realtime ``amphi run`` of ``config/paper_tuned.yaml`` with ``dt = 1/rate`` (the sim steps on the wall clock, the
robots answer each stereo cloud): robot 1 (the 8-eye robot, two edges of its own) is measured after a warm-up,
over a window of the run:

* CPU: user + sys seconds of the robot's process per wall second, from ``/proc/<pid>/stat`` (every thread); split
  into the Python main thread and Fast DDS's threads (``/proc/<pid>/task``);
* phases: the robot node's own counters (diagnostics ``receive_us``, ``math_us``, ``publish_us``: CPU time of its
  thread per computed sample — decode + checks of the cloud, controller + frames, publishing events and cmd_vel),
  times the rate; "other" is the rest of the main thread: the executor's wait-set loop, taking messages, the 5 Hz
  status timer (a realtime run at 1x is on the system clock, as on a robot: no ``/clock`` subscription);
* memory: RSS and PSS (shared libraries split among the processes mapping them) from ``/proc/<pid>``.

``periodic`` (every edge fires every sample: two events and a command per sample) is the time-driven comparison.
The ``fleet`` row is three robot nodes in one process (``--robots-per-process 3``): its CPU divided by three.
The ``floor`` rows (scripts/bench/_echo.py) are a node that takes the same cloud and answers with a command, no
computation, through rclpy's messages and through the raw bytes the robot node uses (and with the ``/clock``
subscription a sim-time robot adds): what rclpy and Fast DDS cost by themselves on this machine. Runs wait for a
quiet machine (``--max-busy``) and give best and median.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from _common import (
    add_src_to_path,
    format_table,
    machine_info,
    machine_line,
    markdown_table,
    scratch_dir,
    write_results,
)
from _ros import (
    CONFIG,
    amphi_run,
    busy_fraction,
    child_pids,
    cpu_seconds,
    free_domain,
    load1,
    median,
    pss_mb,
    ros_env,
    rss_mb,
    thread_cpu,
    wait_done,
    wait_for_quiet,
    wait_ready,
)

add_src_to_path()

TARGET_CORE = 0.03
HERE = Path(__file__).resolve().parent
COLUMNS = [("case", "case", ""), ("rate_hz", "Hz", ".0f"), ("core_best", "CPU best [core]", ".4f"),
           ("core_median", "median", ".4f"), ("main", "main thr", ".4f"), ("dds", "DDS thr", ".4f"),
           ("receive", "receive", ".4f"), ("math", "math", ".4f"), ("publish", "publish", ".4f"),
           ("other", "other", ".4f"), ("rss_mb", "RSS [MB]", ".0f"), ("pss_mb", "PSS [MB]", ".0f"),
           ("msgs_out", "msgs out/s", ".0f"), ("target", "target", ""), ("met", "met?", "")]


def measure(pid: int, window_s: float) -> dict[str, float]:
    c0, th0, t0 = cpu_seconds(pid), thread_cpu(pid), time.monotonic()
    time.sleep(window_s)
    c1, th1, t1 = cpu_seconds(pid), thread_cpu(pid), time.monotonic()
    span = t1 - t0
    threads = {k: (v - th0.get(k, 0.0)) / span for k, v in th1.items()}
    main = threads.get("python", 0.0) + threads.get("python3", 0.0) + threads.get("python3.11", 0.0)
    return {"core": (c1 - c0) / span, "main": main, "dds": sum(v for k, v in threads.items() if k.startswith("dds")),
            "rss_mb": rss_mb(pid), "pss_mb": pss_mb(pid) or float("nan")}


def robot_case(policy: str, rate: float, duration: float, warmup: float, fleet: bool) -> dict[str, Any]:
    extra = ["--mode", "realtime", "--set", f"dt={1.0 / rate!r}", "--duration", str(duration),
             "--ready-timeout", "180"]
    if policy == "periodic":
        extra += ["--set", "trigger.policy=periodic"]
    if fleet:
        extra += ["--robots-per-process", "3"]
    with amphi_run(CONFIG / "paper_tuned.yaml", *extra, workdir=scratch_dir("amphi_loop_")) as run:
        wait_ready(run, 240)
        time.sleep(warmup)  # the formation's transient and the first status ticks, not the steady loop
        pid = child_pids(run.run_dir)["robots1-3" if fleet else "robot1"]
        got = measure(pid, max(1.0, duration - warmup - 4.0))
        rc = wait_done(run, duration + 120)
        if rc != 0:
            raise RuntimeError(f"amphi run exited with {rc}:\n{run.stderr()[-3000:]}")
        summary = run.summary()
        statuses = [json.loads((run.run_dir / f"robot{i}.status.json").read_text()) for i in (1, 2, 3)]
    robots = 3 if fleet else 1
    st = statuses[:robots]
    phases = {key: sum(float(s.get(f"{key}_us", "nan")) for s in st) / robots * rate / 1e6
              for key in ("receive", "math", "publish")}
    per_robot = {k: v / robots for k, v in got.items() if k in ("core", "main", "dds")}
    samples = round(duration * rate)
    held = summary["extra"]["held_commands"]
    return {**per_robot, "rss_mb": got["rss_mb"] / robots, "pss_mb": got["pss_mb"] / robots, **phases,
            "other": per_robot["main"] - sum(phases.values()),
            "msgs_out": (statuses[0]["events_sent"] / duration + rate),
            "held_commands": held, "held_max_share": max(held.values()) / samples, "events_sent": st[0]["events_sent"],
            "rejected": st[0]["rejected"]}


def floor_case(rate: float, duration: float, warmup: float, raw: bool, sim_time: bool = False,
               every: int = 1) -> dict[str, Any]:
    """Echo robot 1's CPU (3 echo nodes and a cloud source at ``rate``): answering every ``every``-th cloud."""
    env = ros_env({"ROS_DOMAIN_ID": str(free_domain())})
    procs: list[subprocess.Popen[bytes]] = []
    try:
        flags = (["--sim-time"] if sim_time else []) + (["--raw"] if raw else []) + ["--every", str(every)]
        for rid in (1, 2, 3):
            procs.append(subprocess.Popen([sys.executable, str(HERE / "_echo.py"), "echo", str(rid), *flags],
                                          env=env))
        procs.append(subprocess.Popen([sys.executable, str(HERE / "_echo.py"), "source", str(rate), "3",
                                       str(duration + 30)], env=env))
        time.sleep(warmup + 5.0)  # imports and discovery, then warm-up (the source waits on the matches)
        got = measure(procs[0].pid, max(1.0, duration - warmup))
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(2)  # SIGINT, by PID
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
    return {**got, "receive": None, "math": None, "publish": None, "other": None, "msgs_out": rate / every}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate", type=float, default=50.0, help="control rate, Hz (scenario dt = 1/rate)")
    ap.add_argument("--duration", type=float, default=40.0, help="run length, s")
    ap.add_argument("--warmup", type=float, default=8.0, help="s after the start before measuring")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--policies", default="exponential,periodic")
    ap.add_argument("--no-fleet", action="store_true", help="skip the fleet-host row")
    ap.add_argument("--no-floor", action="store_true", help="skip the echo-node floor rows")
    ap.add_argument("--max-busy", type=float, default=0.15, help="wait for the machine below this CPU share")
    ap.add_argument("--max-load", type=float, default=1.5)
    ap.add_argument("--wait-s", type=float, default=180.0)
    ap.add_argument("--json", metavar="FILE", help="write here instead of scripts/bench/results/bench_robot_loop.json")
    args = ap.parse_args(argv)
    info = machine_info()
    print(f"machine: {machine_line(info)}")
    cases: list[tuple[str, Any]] = [
        (f"robot node, {p}", lambda p=p: robot_case(p, args.rate, args.duration, args.warmup, False))
        for p in args.policies.split(",")]
    if not args.no_fleet:
        cases.append(("fleet host K=3, exponential (per robot)",
                      lambda: robot_case("exponential", args.rate, args.duration, args.warmup, True)))
    if not args.no_floor:
        cases.append(("floor: echo node, rclpy messages",
                      lambda: floor_case(args.rate, args.duration, args.warmup, False)))
        cases.append(("floor: echo node, raw bytes", lambda: floor_case(args.rate, args.duration, args.warmup, True)))
        cases.append(("floor: echo node, raw bytes + /clock", lambda: floor_case(args.rate, args.duration, args.warmup,
                                                                                 True, sim_time=True)))
    rows = []
    for name, fn in cases:
        runs, loads, busy = [], [], []
        for r in range(args.repeats):
            loads.append(round(wait_for_quiet(args.max_load, args.wait_s, args.max_busy), 2))
            busy.append(round(busy_fraction(1.0), 3))
            runs.append(fn())
            print(f"  {name} run {r + 1}: {runs[-1]['core']:.4f} core (load {loads[-1]:.2f})", file=sys.stderr)
        best = min(runs, key=lambda x: x["core"])
        row = {"case": name, "rate_hz": args.rate, "core_best": best["core"],
               "core_median": median([x["core"] for x in runs]), "cores": [x["core"] for x in runs],
               **{k: best[k] for k in ("main", "dds", "receive", "math", "publish", "other", "rss_mb", "pss_mb",
                                       "msgs_out")},
               "loads": loads, "busy_before": busy, "runs": runs}
        is_robot = name.startswith("robot node")
        row["target"] = f"<= {TARGET_CORE:g}" if is_robot else "-"
        row["met"] = best["core"] <= TARGET_CORE if is_robot else None
        rows.append(row)
    print(format_table(rows, COLUMNS))
    print("\nmarkdown:\n" + markdown_table(rows, COLUMNS))
    path = write_results("bench_robot_loop", rows, info, {"load_final": round(load1(), 2), "target_core": TARGET_CORE},
                         Path(args.json) if args.json else None)
    print(f"\nreproduce: python scripts/bench/bench_robot_loop.py {' '.join(argv or sys.argv[1:])}".rstrip())
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
