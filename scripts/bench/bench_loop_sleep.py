"""Robot 1's per-sample work without ROS, back to back and with a sleep between samples: the cold-cache cost.

    python scripts/bench/bench_loop_sleep.py                  # pauses 0, 1 ms, 20 ms; 3 rounds (~1 min)
    python scripts/bench/bench_loop_sleep.py --rounds 5 --start 400 --samples 600

What runs is what the robot node does with each cloud, minus rclpy and DDS: the cloud's bytes as the sim encodes
them (amphi_msgs_py.rawcdr.encode_cloud, built beforehand from a batch run of config/paper_tuned.yaml at 50 Hz),
then ``rawcdr.decode_cloud``, ``validate.read_cloud`` and ``RobotLoop.cloud_sample`` + ``run_sample`` of robot 1
(realtime mode): the node's receive and math phases. Each sample's thread CPU time (``time.thread_time_ns``) is
taken around that work only, so the sleep itself costs nothing; the figure is µs of CPU per sample, median over
rounds, the pauses interleaved within each round. A node at 50 Hz sleeps 20 ms between clouds. Compare it with the
node's own counters (receive + math µs, bench_robot_cold.py) and, times 50 Hz, with what the robot CPU row of
bench_targets.py leaves above its floor. The control case runs the same schedule around plain Python arithmetic
that touches little memory: what the CPU itself (clock frequency, idle states) accounts for after a sleep.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from _common import REPO, add_src_to_path, publish_table

add_src_to_path()

from amphi_formation.scenario import load_scenario  # noqa: E402
from amphi_msgs_py import rawcdr, topics  # noqa: E402
from amphi_msgs_py.convert import sample_time_ns, stamp_to_ns  # noqa: E402
from amphi_msgs_py.validate import read_cloud  # noqa: E402
from amphi_ros.robot_loop import MAX_RELATIVE_M, RobotLoop, RobotOptions  # noqa: E402
from amphi_sim.engine import run_batch  # noqa: E402
from amphi_sim.sensing import make_sensing  # noqa: E402

PAUSES_S = (0.0, 0.001, 0.02)
CONTROL_ITERATIONS = 1500  # about as long as robot 1's sample back to back (~150 µs here)


def clouds(start: int, samples: int) -> tuple[Any, int, list[bytes]]:
    """paper_tuned at dt = 0.02 s: robot 1's cloud bytes of samples ``start`` to ``start + samples`` of the batch
    trajectory (the loop runs every sample from 0; only these are timed)."""
    sc = load_scenario(REPO / "config" / "paper_tuned.yaml", {"dt": 0.02})
    batch = run_batch(sc)
    sensing = make_sensing(sc)
    b = 0  # robot 1 is the first controlled robot
    rid = sc.ids[sc.controlled[b]]
    out = []
    for k in range(min(start + samples, sc.samples)):
        rel, valid = sensing.measure(batch.positions[k])
        ids = [i for i, v in zip(sc.ids, valid[b], strict=True) if v]
        out.append(rawcdr.encode_cloud(sample_time_ns(k, 0, sc.dt), topics.base_frame(rid), ids, rel[b][valid[b]]))
    return sc, rid, out


def run(sc: Any, rid: int, data: list[bytes], pause_s: float, start: int) -> float:
    """µs of thread CPU per sample over ``data[start:]``, sleeping ``pause_s`` before each of those samples (the
    samples before ``start`` run back to back, untimed: the formation's transient)."""
    now = [0]  # the robot's clock: each cloud arrives at its own sample time
    loop = RobotLoop(sc, rid, "realtime", RobotOptions(), now_ns=lambda: now[0])
    assert loop.start(0, sc.name)
    frame = topics.base_frame(rid)
    total = 0
    for k, raw in enumerate(data):
        now[0] = sample_time_ns(k, 0, sc.dt)
        if pause_s and k >= start:
            time.sleep(pause_s)
        t = time.thread_time_ns()
        msg = rawcdr.decode_cloud(raw)
        reason, ids, xyz = read_cloud(msg, frame, loop.known_ids, MAX_RELATIVE_M, rid, loop.rigs)
        stamp = stamp_to_ns(msg.header.stamp)  # as the robot node reads it
        k, stamp_reason = loop.cloud_sample(stamp)
        assert reason is None and stamp_reason is None, (reason, stamp_reason)
        loop.run_sample(k, stamp, ids, xyz)
        if k >= start:
            total += time.thread_time_ns() - t
    return total / (len(data) - start) / 1e3


def control(samples: int, pause_s: float) -> float:
    """The same schedule around a loop of plain Python integer arithmetic that touches little memory: how much of
    the slow-down after a sleep the CPU itself accounts for (clock frequency, idle states), rather than caches."""
    total = 0
    for _ in range(samples):
        if pause_s:
            time.sleep(pause_s)
        t = time.thread_time_ns()
        acc = 0
        for i in range(CONTROL_ITERATIONS):
            acc += i * i
        total += time.thread_time_ns() - t
    return total / samples / 1e3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--start", type=int, default=400,
                    help="first timed sample (8 s: bench_targets.py's robot CPU window starts there too)")
    ap.add_argument("--samples", type=int, default=300, help="timed samples per case and round")
    ap.add_argument("--json", metavar="FILE", help="write here instead of scripts/bench/results/bench_loop_sleep.json")
    args = ap.parse_args(argv)
    sc, rid, data = clouds(args.start, args.samples)
    run(sc, rid, data, 0.0, args.start)  # warm-up: first allocations
    cases = {"robot 1's sample": lambda pause: run(sc, rid, data, pause, args.start),
             "control: plain Python loop": lambda pause: control(args.samples, pause)}
    got: dict[tuple[str, float], list[float]] = {(c, p): [] for c in cases for p in PAUSES_S}
    for r in range(args.rounds):
        for pause in PAUSES_S if r % 2 == 0 else PAUSES_S[::-1]:
            for case, fn in cases.items():
                got[case, pause].append(fn(pause))
        print({f"{c[:7]} {p * 1e3:g} ms": round(v[-1], 1) for (c, p), v in got.items()}, file=sys.stderr, flush=True)
    rows = []
    for (case, pause), v in got.items():
        hot = statistics.median(got[case, 0.0])
        rows.append({"case": case, "pause_ms": pause * 1e3, "us_per_sample": statistics.median(v),
                     "runs_us": [round(x, 1) for x in v], "vs_back_to_back": statistics.median(v) / hot,
                     "core_at_50hz": statistics.median(v) * 50 / 1e6})
    columns = [("case", "case", ""), ("pause_ms", "sleep before each sample [ms]", "g"),
               ("us_per_sample", "CPU per sample [µs]", ".0f"),
               ("vs_back_to_back", "× back to back", ".2f"), ("core_at_50hz", "at 50 Hz [core]", ".4f")]
    publish_table("bench_loop_sleep", rows, columns, {"start": args.start, "samples": len(data) - args.start,
                                                      "rounds": args.rounds},
                  Path(args.json) if args.json else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
