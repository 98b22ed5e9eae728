"""Cost of the live view (issue 14): lockstep speed of ``amphi run`` with and without ``--live`` and one client.

    python scripts/bench/bench_live.py                      # paper_tuned, 4 cases, 2 runs each
    python scripts/bench/bench_live.py --repeats 3 --max-load 1.0

Cases: ``off`` (no live view), ``live, no viewer`` (``--live``: the bridge runs, nobody connects), ``live + 1 client,
layout topics`` (``--live --live-wait``; one client watching what docs/foxglove/amphi.json shows: poses, /tf, the
scene, events, diagnostics) and ``live + 1 client, every topic`` (the same client subscribing every channel: the
stereo clouds and commands too). The client is the tests' independent one (test/amphi_live/fg_client.py: websockets
+ rosbags), run in a thread of this script; it decodes every message it gets. The figure is the sim's own
``sim_per_wall`` (startup excluded); every run is also checked against the batch engine bit for bit (the live
view must not change the run). Before each run the script waits for a quiet machine and records the load.
"""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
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
from _ros import CONFIG, amphi_run, load1, median, ros_env, wait_done, wait_for_quiet

add_src_to_path()
sys.path.insert(0, str(REPO / "test" / "amphi_live"))

from fg_client import FoxgloveClient  # noqa: E402

from amphi_formation.scenario import load_scenario  # noqa: E402
from amphi_live.address import free_port  # noqa: E402
from amphi_msgs_py import topics  # noqa: E402
from amphi_sim.engine import run_batch  # noqa: E402

CASES = ("off", "live", "layout", "all")
NAMES = {"off": "off", "live": "live, no viewer", "layout": "live + 1 client, layout topics",
         "all": "live + 1 client, every topic"}
COLUMNS = [("case", "case", ""), ("best", "best [x]", ".2f"), ("median", "median [x]", ".2f"),
           ("ms_per_sample", "ms/sample", ".2f"), ("vs_off", "vs off", ""), ("messages", "msgs to client", "d"),
           ("runs", "runs", "d"), ("equal", "= batch", ""), ("load", "load 1m", "")]


def layout_topics(sc: Any) -> set[str]:
    return ({topics.pose_topic(i) for i in sc.ids} | {topics.TF, topics.MARKERS, topics.DIAGNOSTICS}
            | {topics.event_topic(e.head, e.tail) for e in sc.edges})


def _client(url: str, watch: str, sc: Any, done: threading.Event, out: dict[str, int]) -> None:
    client = FoxgloveClient(url, timeout_s=120.0)
    wanted = layout_topics(sc)
    client.read_advertised(wanted)
    client.subscribe(set(client.got.channels) if watch == "all" else wanted)
    client.receive_until(lambda got: done.is_set(), 900.0)
    out["messages"] = sum(len(v) for v in client.got.messages.values())
    client.close()


def one_run(path: Path, case: str, sc: Any, work: Path) -> tuple[float, bool, int, Any]:
    port = free_port()
    extra = [] if case == "off" else ["--live", f"127.0.0.1:{port}"] + (["--live-wait"] if case != "live" else [])
    received: dict[str, int] = {}
    with amphi_run(path, *extra, env=ros_env(), workdir=work) as run:
        done = threading.Event()
        thread = None
        if case in ("layout", "all"):
            thread = threading.Thread(target=_client, args=(f"ws://127.0.0.1:{port}", case, sc, done, received))
            thread.start()
        rc = wait_done(run, 900.0)
        done.set()
        if thread is not None:
            thread.join(60.0)
        if rc != 0:
            raise RuntimeError(f"amphi run exited with {rc}:\n{run.stderr()[-3000:]}")
        summary = run.summary()
        return float(summary["extra"]["sim_per_wall"]), True, received.get("messages", 0), run.run_dir


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper_tuned", help="a config/ name")
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated: {', '.join(CASES)}")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--max-load", type=float, default=1.5, help="wait for a 1-min load average below this")
    ap.add_argument("--max-busy", type=float, default=0.15, help="... and for under this share of the CPU busy")
    ap.add_argument("--wait-s", type=float, default=60.0, help="... for at most this long before each run")
    ap.add_argument("--json", metavar="FILE", help="write here instead of scripts/bench/results/bench_live.json")
    args = ap.parse_args(argv)
    info = machine_info()
    print(f"machine: {machine_line(info)}")
    path = CONFIG / f"{args.scenario}.yaml"
    sc = load_scenario(path)
    batch = run_batch(sc)
    work = scratch_dir("amphi_bench_live_")
    rows: list[dict[str, Any]] = []
    for case in args.cases.split(","):
        speeds, loads, equal, messages = [], [], True, 0
        for r in range(args.repeats):
            loads.append(round(wait_for_quiet(args.max_load, args.wait_s, args.max_busy), 2))
            speed, _, got, run_dir = one_run(path, case, sc, work)
            speeds.append(speed)
            messages = max(messages, got)
            equal = equal and bool(np.array_equal(np.load(Path(run_dir) / "events.npy"), batch.events)
                                   and np.array_equal(np.load(Path(run_dir) / "positions.npy"), batch.positions))
            print(f"  {case} run {r + 1}: {speed:.2f}x, {got} messages to the client (load {loads[-1]:.2f})",
                  file=sys.stderr)
        rows.append({"case": NAMES[case], "key": case, "best": max(speeds), "median": median(speeds),
                     "speeds": speeds, "ms_per_sample": 1e3 * sc.dt / max(speeds), "messages": messages,
                     "runs": len(speeds), "equal": equal, "load": f"{min(loads):.2f}-{max(loads):.2f}",
                     "loads": loads, "command": f"amphi run config/{args.scenario}.yaml"
                     + {"off": "", "live": " --live", "layout": " --live --live-wait (+ client)",
                        "all": " --live --live-wait (+ client, every topic)"}[case]})
    off = next((r for r in rows if r["key"] == "off"), None)
    for r in rows:
        r["vs_off"] = f"{100 * (r['median'] / off['median'] - 1):+.0f} %" if off else "-"
    print(format_table(rows, COLUMNS))
    print("\nmarkdown:\n" + markdown_table(rows, COLUMNS))
    out = write_results("bench_live", rows, info, {"load_final": round(load1(), 2), "scenario": args.scenario},
                        Path(args.json) if args.json else None)
    print(f"\nreproduce: python scripts/bench/bench_live.py {' '.join(argv or sys.argv[1:])}".rstrip())
    print(f"wrote {out}")
    return 0 if all(r["equal"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
