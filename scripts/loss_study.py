#!/usr/bin/env python3
"""Message loss study (docs/reliability.md): seeded loss of event and measurement messages in the robot nodes'
input path, 0 / 10 / 30 %, without and with the periodic re-send of the last event value after a silence.

Each run is a lockstep ROS run of real processes (sim + one robot node per robot, ``ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST``, a free ROS domain of its own); loss decisions are a fixed function of (seed, robot, edge, sample), so
every number here is reproducible. Every edge of the scenario is sensed by a robot other than its head, so every
event travels over the network and can be lost.

    python scripts/loss_study.py                       # paper_fig8 and paper_tuned, writes the table below
    python scripts/loss_study.py --scenario config/paper_fig8.yaml --losses 0 0.3 --resend 0 1

It prints a Markdown table and, with ``--write-doc``, replaces the table between the ``loss-table`` markers of
docs/reliability.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "test" / "reliability"))

from rel_harness import NodeRun, edge_errors, first_time_below, scenario_file  # noqa: E402

# every edge sensed by another robot than its head (ideal sensing: anyone measures any pair)
ALL_REMOTE = {"edges[0].sensed_by": 2, "edges[1].sensed_by": 1, "edges[2].sensed_by": 3, "edges[3].sensed_by": 2}
DOC = REPO / "docs" / "reliability.md"
BEGIN, END = "<!-- loss-table:begin -->", "<!-- loss-table:end -->"
TOLERANCE_M = 0.05


def one_run(base: str, loss: float, resend_s: float, seed: int, tmp: Path) -> dict[str, object]:
    sc_file = scenario_file(tmp, base, ALL_REMOTE)
    params = {"drop_measurements": loss, "drop_events": loss, "drop_seed": seed, "event_resend_s": resend_s}
    t0 = time.monotonic()
    with NodeRun(sc_file, tmp / "run", robot_params=params) as run:
        run.wait_sim(600)
        statuses = [run.robot_status(rid) for rid in run.sc.ids if run.sc.robots[run.sc.index(rid)].controlled]
    wall = time.monotonic() - t0
    s = run.summary()
    err = edge_errors(sc_file, np.load(run.run_dir / "positions.npy"))
    dt = float(s["dt"])
    return {
        "scenario": s["scenario"], "loss": loss, "resend_s": resend_s, "seed": seed,
        "reduction_pct": [round(100 * float(r["reduction"]), 1) for r in s["robots"]],
        "updates": [int(r["updates"]) for r in s["robots"]],
        "events": int(sum(int(e["events"]) for e in s["edges"])),
        "final_error_m": float(err[-1]),
        "rms_error_m": float(np.sqrt(np.mean(err ** 2))),
        "settle_s": first_time_below(err, dt, TOLERANCE_M),
        "dropped_measurements": sum(int(st["dropped_measurements"]) for st in statuses),
        "dropped_events": sum(int(st["dropped_events"]) for st in statuses),
        "resent_events": sum(int(st["resent_events"]) for st in statuses),
        "late_remote_events": sum(int(st["late_remote_events"]) for st in statuses),
        "events_complete": s["extra"]["events_complete"],
        "wall_s": round(wall, 1),
    }


def table(rows: list[dict[str, object]]) -> str:
    out = ["| scenario | loss | re-send | reduction per robot | events | dropped meas. / events | re-sent "
           "| final error [m] | rms error [m] | settles < 5 cm at |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        settle = "never" if r["settle_s"] is None else f"{r['settle_s']:.1f} s"
        resend = "off" if not r["resend_s"] else f"{r['resend_s']:g} s"
        red = " / ".join(f"{x:.1f}%" for x in r["reduction_pct"])  # type: ignore[attr-defined]
        out.append(f"| {r['scenario']} | {100 * float(r['loss']):.0f} % | {resend} | {red} | {r['events']} | "
                   f"{r['dropped_measurements']} / {r['dropped_events']} | {r['resent_events']} | "
                   f"{float(r['final_error_m']):.2e} | {float(r['rms_error_m']):.3f} | {settle} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", action="append", help="config scenario file(s) (default paper_fig8, paper_tuned)")
    p.add_argument("--losses", type=float, nargs="+", default=[0.0, 0.1, 0.3])
    p.add_argument("--resend", type=float, nargs="+", default=[0.0, 1.0], help="event_resend_s values (0 = off)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", type=Path, help="also write every row as JSON")
    p.add_argument("--write-doc", action="store_true", help=f"replace the table in {DOC.relative_to(REPO)}")
    args = p.parse_args(argv)
    scenarios = [Path(s).name for s in (args.scenario or ["paper_fig8.yaml", "paper_tuned.yaml"])]
    rows = []
    for base in scenarios:
        for loss in args.losses:
            for resend in args.resend:
                with tempfile.TemporaryDirectory(prefix="amphi-loss-") as tmp:
                    row = one_run(base, loss, resend, args.seed, Path(tmp))
                rows.append(row)
                print(json.dumps(row), file=sys.stderr, flush=True)
    text = table(rows)
    print(text)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    if args.write_doc:
        doc = DOC.read_text()
        if BEGIN not in doc or END not in doc:
            raise SystemExit(f"{DOC}: no {BEGIN} ... {END} markers")
        head, rest = doc.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        DOC.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
