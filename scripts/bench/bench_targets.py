"""The targets table of issue 18 (performance), each row measured side by side with its reference in one run.

    python scripts/bench/bench_targets.py                          # every row (~8 min on a quiet 2-core machine)
    python scripts/bench/bench_targets.py --rows startup,simulate  # some rows
    python scripts/bench/bench_targets.py --batch-samples 600      # a shorter 10,000-robot batch

Rows (the figure, and what it is measured against in the same run):

* ``commands``: ``cmd_vel`` messages per robot of a realtime ``amphi run config/paper_tuned.yaml`` at 1x (the sim's
  count of accepted commands), event-driven (``--cmd-heartbeat 0.5``) next to time-driven (``--cmd-heartbeat 0``,
  the old behaviour: one per sample); the target is U_i + heartbeats (N·dt / 0.5 s), U_i from the same run.
* ``robot_cpu``: CPU (user + sys per wall second, /proc) of robot 1's process in a realtime paper_tuned run at
  50 Hz (dt = 0.02 s), event-driven next to time-driven; split into the node's thread (and, within it, the sample
  callbacks' own counters) and Fast DDS's threads; and the floor in the same run: robot 1 of three echo nodes
  (scripts/bench/_echo.py --raw: the same cloud at 50 Hz taken as raw bytes, no computation) answering every cloud,
  and answering as often as robot 1 sent commands in the event-driven run.
* ``simulate``: ``amphi simulate config/paper_tuned.yaml``, the whole process, against the independent plain-numpy
  script of the same run (scripts/bench/_plain_numpy.py), alternating; median wall and peak RSS (GNU time); both
  with the bytecode cache (``side_by_side``).
* ``startup``: ``amphi --help``, the whole process, next to ``python -c pass`` (the interpreter with the venv's
  site hooks: the floor), and ``amphi <command> --help`` of every command (the range of their medians).
* ``lockstep``: sim seconds per wall second of a lockstep ``amphi run config/paper_tuned.yaml`` (a process per
  robot), and the floor measured right after: the round trip of the sim's per-sample exchange alone (a cloud to
  each of 3 echo nodes, wait for the 3 answers; scripts/bench/_echo.py ping), as a real-time factor dt / p50.
* ``batch``: ``run_batch`` of a 10,000-robot grid fleet (amphi_sim.fleets.grid_fleet, k-d tree path) over 6000
  samples in a fresh process (building the scenario included), wall and peak RSS; it streams its state metrics.

The machine is shared: every row records the 1-minute load average before and after; ratios are what counts.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from _common import (
    REPO,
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
    child_pids,
    cpu_seconds,
    free_domain,
    load1,
    ros_env,
    thread_cpu,
    wait_done,
    wait_ready,
)

add_src_to_path()

HERE = Path(__file__).resolve().parent
PY = sys.executable
ROWS = ("commands", "robot_cpu", "simulate", "startup", "lockstep", "batch")
COLUMNS = [("figure", "figure", ""), ("today", "today (issue)", ""), ("measured", "measured", ""),
           ("reference", "side by side", ""), ("target", "target", ""), ("met", "met?", ""),
           ("load", "load 1m", "")]


def timed(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float]:
    """Wall seconds and peak RSS (MB) of a whole child process. The RSS comes from GNU time (``/usr/bin/time``):
    a child forked from this process would count this process's pages in its maximum resident set (Linux keeps the
    high-water mark across exec), GNU time forks from a small process."""
    with tempfile.NamedTemporaryFile("r", suffix=".rss") as rss:
        t = time.perf_counter()
        out = subprocess.run(["/usr/bin/time", "-f", "%M", "-o", rss.name, *cmd], stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, env=env, cwd=REPO, check=False)
        wall = time.perf_counter() - t
        if out.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} exited with {out.returncode}: {out.stderr.decode()[-2000:]}")
        return wall, int(rss.read().split()[-1]) / 1024.0


def side_by_side(cmds: dict[str, list[str]], repeats: int) -> dict[str, dict[str, float]]:
    """Each command ``repeats`` times, alternating (so both see the same load); median wall, peak RSS.

    With Python's bytecode cache as an installed package has it (pip compiles at install): PYTHONDONTWRITEBYTECODE
    is dropped and each command runs once untimed first. (Set in this machine's environment, it made every run
    compile the ~55 amphi modules it imports again: ~0.1 s of a 0.6 s `amphi simulate`.)"""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(REPO / "src")
    for cmd in cmds.values():
        timed(cmd, env)  # warm: writes the bytecode cache
    walls: dict[str, list[float]] = {k: [] for k in cmds}
    rss: dict[str, list[float]] = {k: [] for k in cmds}
    for _ in range(repeats):
        for key, cmd in cmds.items():
            w, r = timed(cmd, env)
            walls[key].append(w)
            rss[key].append(r)
    return {k: {"wall_median_s": statistics.median(walls[k]), "wall_best_s": min(walls[k]),
                "rss_mb": max(rss[k]), "walls": [round(w, 3) for w in walls[k]]} for k in cmds}


def row_startup(args: argparse.Namespace) -> dict[str, Any]:
    from amphi_cli.main import COMMANDS

    load0 = load1()
    cmds = {"amphi": [PY, "-m", "amphi_cli.main", "--help"], "python": [PY, "-c", "pass"]}
    cmds.update({f"{c} --help": [PY, "-m", "amphi_cli.main", c, "--help"] for c in COMMANDS})
    got = side_by_side(cmds, args.repeats)
    a, p = got["amphi"], got["python"]
    subs = {c: got[f"{c} --help"]["wall_median_s"] for c in COMMANDS}
    slowest = max(subs, key=lambda c: subs[c])
    return {"figure": "`amphi --help`, whole process", "today": "0.78 s",
            "measured": f"{a['wall_median_s']:.2f} s ({a['rss_mb']:.0f} MB); every `amphi <command> --help` "
                        f"{min(subs.values()):.2f}-{subs[slowest]:.2f} s (slowest: {slowest})",
            "reference": f"`python -c pass` {p['wall_median_s']:.2f} s",
            "target": "<= 0.25 s", "met": a["wall_median_s"] <= 0.25, "load": f"{load0:.1f}/{load1():.1f}",
            "command": "amphi --help", "data": got}


def row_simulate(args: argparse.Namespace) -> dict[str, Any]:
    load0 = load1()
    scenario = str(CONFIG / "paper_tuned.yaml")
    got = side_by_side({"amphi": [PY, "-m", "amphi_cli.main", "simulate", scenario],
                        "plain": [PY, str(HERE / "_plain_numpy.py"), scenario]}, args.repeats)
    a, p = got["amphi"], got["plain"]
    ratio = a["wall_median_s"] / p["wall_median_s"]
    return {"figure": "`amphi simulate config/paper_tuned.yaml` / plain numpy, whole process", "today": "x2.9",
            "measured": f"x{ratio:.2f} ({a['wall_median_s']:.2f} s, {a['rss_mb']:.0f} MB)",
            "reference": f"plain numpy {p['wall_median_s']:.2f} s, {p['rss_mb']:.0f} MB",
            "target": "<= x1.0", "met": ratio <= 1.0, "load": f"{load0:.1f}/{load1():.1f}",
            "command": "amphi simulate config/paper_tuned.yaml", "ratio": ratio, "data": got}


def realtime_run(dt: float, heartbeat_s: float, duration: float, warmup: float,
                 on_ready: Callable[[dict[str, int]], None] | None = None, deadband: float = 0.0) -> dict[str, Any]:
    """A realtime paper_tuned run at 1x; robot 1's CPU over the run after ``warmup`` s, and the summary.
    ``on_ready(pids)``: called with the run's child PIDs once every node is ready (e.g. to pin them); ``deadband``
    (m/s): the scenario's ``actuation.deadband``."""
    extra = ["--mode", "realtime", "--set", f"dt={dt!r}", "--duration", str(duration), "--ready-timeout", "180",
             "--cmd-heartbeat", str(heartbeat_s), "--set", f"actuation.deadband={deadband!r}"]
    with amphi_run(CONFIG / "paper_tuned.yaml", *extra) as run:
        wait_ready(run, 240)
        pids = child_pids(run.run_dir)
        if on_ready is not None:
            on_ready(pids)
        time.sleep(warmup)
        pid = pids["robot1"]
        c0, th0, t0 = cpu_seconds(pid), thread_cpu(pid), time.monotonic()
        time.sleep(max(1.0, duration - warmup - 3.0))
        th1, c1, elapsed = thread_cpu(pid), cpu_seconds(pid), time.monotonic() - t0
        core = (c1 - c0) / elapsed
        # where it goes: the node's own thread (rclpy, every callback) against Fast DDS's threads (dds.*)
        threads = {name: (th1[name] - th0.get(name, 0.0)) / elapsed for name in th1}
        rc = wait_done(run, duration + 120)
        if rc != 0:
            raise RuntimeError(f"amphi run exited with {rc}:\n{run.stderr()[-3000:]}")
        summary = run.summary()
        status = json.loads((run.run_dir / "robot1.status.json").read_text())
    rate = 1.0 / dt  # the node's own per-sample CPU counters (µs per computed sample) as cores at this rate
    phases_us = {f"{key}_us": float(status.get(f"{key}_us", "nan")) for key in ("receive", "math", "publish")}
    phases = {key.replace("_us", "_core"): us * rate / 1e6 for key, us in phases_us.items()}
    main_thread = threads.get("python", 0.0)
    return {"core": core, "main_thread_core": main_thread, "dds_threads_core": core - main_thread,
            "threads_core": threads, "samples": summary["samples"], **phases, **phases_us,
            "commands_sent": status.get("commands_sent"),
            "messages": [r["command_messages"] for r in summary["robots"]],
            "updates": [r["updates"] for r in summary["robots"]],
            "changes": [r["command_changes"] for r in summary["robots"]],
            "held": summary["extra"].get("held_commands"), "final_error_m": max(e["final_error_m"]
                                                                                 for e in summary["edges"])}


def study_deadband() -> float:
    """The deadband that scripts/study_deadband.py selected (docs/study/deadband.json), m/s."""
    return float(json.loads((REPO / "docs" / "study" / "deadband.json").read_text())["chosen"])


def row_commands(args: argparse.Namespace) -> dict[str, Any]:
    load0 = load1()
    deadband = study_deadband()
    on = realtime_run(0.01, 0.5, args.duration, 8.0)
    off = realtime_run(0.01, 0.0, args.duration, 8.0)
    band = realtime_run(0.01, 0.5, args.duration, 8.0, deadband=deadband)

    def bound(run: dict[str, Any]) -> list[int]:
        heartbeats = round(run["samples"] * 0.01 / 0.5)
        return [u + heartbeats for u in run["updates"]]

    def within(run: dict[str, Any]) -> bool:
        return all(m <= b for m, b in zip(run["messages"], bound(run), strict=True))

    return {"figure": "command messages per robot, paper_tuned realtime (robots 1/2/3)",
            "today": f"N = {off['samples']}",
            "measured": f"{'/'.join(map(str, on['messages']))}; with the studied deadband {1000 * deadband:g} mm/s "
                        f"{'/'.join(map(str, band['messages']))} (within the bound: "
                        f"{'yes' if within(band) else 'no'})",
            "reference": f"time-driven {'/'.join(map(str, off['messages']))}; U_i + heartbeat "
                         f"{'/'.join(map(str, bound(on)))} (deadband run {'/'.join(map(str, bound(band)))}); changes "
                         f"{'/'.join(map(str, on['changes']))}; max final error {1000 * on['final_error_m']:.2f} mm "
                         f"(deadband run {1000 * band['final_error_m']:.2f} mm)",
            "target": "<= U_i + heartbeat", "met": within(on), "met_with_deadband": within(band),
            "load": f"{load0:.1f}/{load1():.1f}",
            "command": f"amphi run config/paper_tuned.yaml --mode realtime --duration {args.duration:g} "
                       f"--cmd-heartbeat 0.5 (and 0; and 0.5 with --set actuation.deadband={deadband:g})",
            "event_driven": on, "time_driven": off, "deadband": band}


def row_robot_cpu(args: argparse.Namespace) -> dict[str, Any]:
    from bench_robot_loop import floor_case

    load0 = load1()
    on = realtime_run(0.02, 0.5, args.duration, 8.0)
    off = realtime_run(0.02, 0.0, args.duration, 8.0)
    # the floor: a node that takes the same 50 Hz cloud and computes nothing, answering every cloud (as the
    # time-driven robot does) and answering as often as robot 1 sent a command in the event-driven run
    every = max(1, round(on["samples"] / max(1, on["messages"][0])))
    floor_all = floor_case(50.0, args.duration, 8.0, raw=True)
    floor_event = floor_case(50.0, args.duration, 8.0, raw=True, every=every)
    return {"figure": "robot node CPU, realtime 50 Hz, paper_tuned robot 1", "today": "0.064 core",
            "measured": f"{on['core']:.3f} core: node thread {on['main_thread_core']:.3f} (its sample callbacks "
                        f"{on['receive_core'] + on['math_core'] + on['publish_core']:.3f}, publish phase "
                        f"{on['publish_core']:.4f}), Fast DDS threads {on['dds_threads_core']:.3f}",
            "reference": f"time-driven {off['core']:.3f} core (publish phase {off['publish_core']:.4f}); floor, a "
                         f"node that takes the cloud and computes nothing (_echo.py --raw): {floor_event['core']:.3f} "
                         f"core answering every {every}th cloud (robot 1's rate), {floor_all['core']:.3f} every cloud",
            "target": "<= 0.03 core", "met": on["core"] <= 0.03, "load": f"{load0:.1f}/{load1():.1f}",
            "command": f"amphi run config/paper_tuned.yaml --mode realtime --set dt=0.02 --duration "
                       f"{args.duration:g} --cmd-heartbeat 0.5 (and 0); scripts/bench/_echo.py echo ID --raw "
                       f"--every {every} (and 1)", "event_driven": on, "time_driven": off,
            "floor_every": every, "floor_event_driven": floor_event, "floor_time_driven": floor_all}


def ping_floor(robots: int, rounds: int) -> dict[str, float]:
    """The round trip of a lockstep sample's exchange alone: ms per round (p50, p99) to ``robots`` echo nodes."""
    env = ros_env({"ROS_DOMAIN_ID": str(free_domain()), "PYTHONPATH": str(REPO / "src")})
    out = scratch_dir("amphi_ping_") / "rtt.json"
    echoes = [subprocess.Popen([PY, str(HERE / "_echo.py"), "echo", str(i), "--raw", "--lockstep"], env=env)
              for i in range(1, robots + 1)]
    try:
        subprocess.run([PY, str(HERE / "_echo.py"), "ping", str(robots), str(rounds), str(out)], env=env,
                       check=True, timeout=300)
    finally:
        for p in echoes:
            p.send_signal(2)  # SIGINT, by PID
        for p in echoes:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
    rtt = sorted(json.loads(out.read_text()))
    return {"p50_ms": rtt[len(rtt) // 2], "p99_ms": rtt[min(len(rtt) - 1, int(0.99 * len(rtt)))]}


def row_lockstep(args: argparse.Namespace) -> dict[str, Any]:
    load0 = load1()
    speeds, floors = [], []
    for _ in range(args.lockstep_repeats):  # run and floor interleaved: both under the same load
        with amphi_run(CONFIG / "paper_tuned.yaml", "--ready-timeout", "180") as run:
            if wait_done(run, 600) != 0:
                raise RuntimeError(run.stderr()[-3000:])
            speeds.append(float(run.summary()["extra"]["sim_per_wall"]))
        floors.append(ping_floor(3, 2000))
    speed = statistics.median(speeds)
    p50 = statistics.median(f["p50_ms"] for f in floors)
    floor = 10.0 / p50  # dt = 10 ms per sample at one exchange per sample
    one = ping_floor(1, 2000)
    return {"figure": "lockstep paper_tuned, process per robot (sim s / wall s)", "today": "8.9-9.4x",
            "measured": f"{speed:.1f}x (runs {', '.join(f'{s:.1f}' for s in speeds)}); {speed / floor:.2f} of floor",
            "reference": f"floor {floor:.1f}x (3-robot exchange p50 {p50:.2f} ms, p99 "
                         f"{statistics.median(f['p99_ms'] for f in floors):.2f} ms; 1 robot p50 "
                         f"{one['p50_ms']:.2f} ms); {10.0 / speed / p50:.2f} exchanges per sample",
            "target": ">= 12x", "met": speed >= 12.0, "load": f"{load0:.1f}/{load1():.1f}",
            "command": "amphi run config/paper_tuned.yaml", "speeds": speeds, "floors": floors, "one_robot": one}


BATCH_CHILD = """
import resource, sys, time
sys.path.insert(0, sys.argv[3])
t = time.perf_counter()
from amphi_sim.fleets import grid_fleet
from amphi_sim.engine import run_batch
sc = grid_fleet(int(sys.argv[1]), duration=int(sys.argv[2]) * 0.01)
built = time.perf_counter()
result = run_batch(sc)
summary = result.summary
done = time.perf_counter()
print(done - t, done - built, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
      int(result.events.sum()), summary.min_distance_m, result.positions is None)
"""


def row_batch(args: argparse.Namespace) -> dict[str, Any]:
    load0 = load1()
    out = subprocess.run([PY, "-c", BATCH_CHILD, "10000", str(args.batch_samples), str(REPO / "src")],
                         capture_output=True, text=True, check=True, timeout=3600)
    total, engine, rss, events, dmin, streamed = out.stdout.split()
    total_s, engine_s = float(total), float(engine)
    return {"figure": f"batch 10,000 robots x {args.batch_samples} samples", "today": "-",
            "measured": f"{total_s:.1f} s, peak {float(rss):.0f} MB",
            "reference": f"engine + metrics {engine_s:.1f} s; {events} events, min distance {float(dmin):.3f} m, "
                         f"metrics streamed: {streamed}",
            "target": "<= 60 s", "met": total_s <= 60.0 if args.batch_samples >= 6000 else None,
            "load": f"{load0:.1f}/{load1():.1f}",
            "command": f"python -c 'run_batch(grid_fleet(10000, duration={args.batch_samples * 0.01:g}))'",
            "wall_s": total_s, "engine_s": engine_s, "peak_rss_mb": float(rss)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", default=",".join(ROWS), help=f"comma-separated: {', '.join(ROWS)}")
    ap.add_argument("--repeats", type=int, default=7, help="startup/simulate: runs of each command")
    ap.add_argument("--lockstep-repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=40.0, help="realtime rows: run length, s")
    ap.add_argument("--batch-samples", type=int, default=6000)
    ap.add_argument("--json", metavar="FILE", help="write here instead of scripts/bench/results/bench_targets.json")
    args = ap.parse_args(argv)
    rows = []
    for name in args.rows.split(","):
        if name not in ROWS:
            ap.error(f"--rows: unknown row {name!r} (one of {', '.join(ROWS)})")
        row = globals()[f"row_{name}"](args)
        row["row"] = name
        print(f"[{name}] {row['measured']}  |  {row['reference']}  (load {row['load']})", flush=True)
        rows.append(row)
    info = machine_info()
    print(f"\n{machine_line(info)}\n")
    print(format_table(rows, COLUMNS))
    print("\n" + markdown_table(rows, COLUMNS))
    for row in rows:
        print(f"  {row['row']}: {row['command']}")
    path = write_results("bench_targets", rows, info, path=Path(args.json) if args.json else None)
    print(f"\nreproduce: {' '.join(['python', 'scripts/bench/bench_targets.py', *(argv or sys.argv[1:])])}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
