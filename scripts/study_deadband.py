#!/usr/bin/env python3
"""Deadband study (issue 18's commands row), batch engine only: how large a send-on-delta deadband
(``actuation.deadband``, docs/design.md §21.1) must be for every robot to send at most U_i + heartbeats command
messages, and what it costs in formation error, events and spacing.

The hold is the controller's (``amphi_formation.actuation.CommandHold``): an event's or the safety filter's change and
a change along the APF's repulsion always go out at once, everything else waits for the deadband.

The family: config/paper_tuned.yaml with the controlled robots' start positions moved by up to ±5 cm in x and y, drawn
from the seed (ideal sensing: the seed changes nothing else). The deadband is *selected* on seeds 0-19 and *reported*
on seeds 2000-2099, each run paired with the same seed's run without a deadband; the nominal paper_tuned (no jitter)
is reported too. The rule, fixed before the first run:

1. admissible: on every selection seed, against the same seed without a deadband, no edge's final error moves by more
   than 1 mm, no edge's RMS error (over the run) by more than 1 %, and the closest approach not down by more than 1 mm;
2. selected: the smallest admissible deadband with which every robot of every selection seed meets
   messages <= U_i + heartbeats (U_i of the same run); if none does, the admissible one meeting it most often.

Writes docs/study/deadband.md and docs/study/deadband.json; a progress bar goes to stderr.

    .venv/bin/python scripts/study_deadband.py                 # 7 deadbands x 20 seeds, then 2 x 100 (2 workers)
    .venv/bin/python scripts/study_deadband.py --quick         # 2 + 2 seeds: a smoke test of the script
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np
from study_common import CONFIG, REPO, job_key, mean_ci, rounded, run_all, wilson, workers_of

from amphi_formation.heartbeat import DEFAULT_HEARTBEAT_S
from amphi_formation.scenario import load_scenario

SCENARIO = CONFIG / "paper_tuned.yaml"
SELECTION_SEEDS = list(range(20))
# fresh report seeds for the hold with its repulsion guard: seeds 1000-1099 reported the first version (no guard;
# selected 10 mm/s, 80 % of robots within the bound there; docs/study/deadband.md, "History")
REPORT_SEEDS = list(range(2000, 2100))
DEADBANDS = [0.0, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05]  # m/s; 0: the reference every pair is compared with
JITTER_M = 0.05  # ± in x and y: the start positions stay more than 2r apart
FINAL_TOL_M, RMS_TOL, DISTANCE_TOL_M = 1e-3, 0.01, 1e-3  # the admissibility rule (docstring, 1.)


def overrides(seed: int | None, deadband: float) -> dict[str, Any]:
    """The scenario keys of one run: seed None is the nominal paper_tuned."""
    out: dict[str, Any] = {"actuation.deadband": deadband}
    if seed is None:
        return out
    sc = load_scenario(SCENARIO)
    shift = np.random.default_rng(seed).uniform(-JITTER_M, JITTER_M, (len(sc.controlled), 2))
    for (dx, dy), i in zip(shift, sc.controlled, strict=True):
        p = sc.robots[i].position
        out[f"robots[{i}].position"] = [float(p[0] + dx), float(p[1] + dy), float(p[2])]
    out["seed"] = seed
    return out


def heartbeats(samples: int, dt: float) -> int:
    """Heartbeats in a run that sends nothing else: the bound's second term (bench_targets' row, N dt / 0.5 s)."""
    return round(samples * dt / DEFAULT_HEARTBEAT_S)


def compare(run: dict[str, Any], ref: dict[str, Any], beats: int) -> dict[str, Any]:
    """One run against the same seed without a deadband: the paired differences and the target per robot."""
    return {"d_final_m": max(abs(a - b) for a, b in zip(run["final_m"], ref["final_m"], strict=True)),
            "d_rms_rel": max(abs(a - b) / b for a, b in zip(run["rms_m"], ref["rms_m"], strict=True)),
            "d_distance_m": ref["min_distance_m"] - run["min_distance_m"],
            "d_events": sum(run["events"]) - sum(ref["events"]),
            "messages": [r["command_messages"] for r in run["robots"]],
            "bound": [r["updates"] + beats for r in run["robots"]],
            "met": [r["command_messages"] <= r["updates"] + beats for r in run["robots"]]}


def admissible(pairs: list[dict[str, Any]]) -> bool:
    return all(p["d_final_m"] <= FINAL_TOL_M and p["d_rms_rel"] <= RMS_TOL and p["d_distance_m"] <= DISTANCE_TOL_M
               for p in pairs)


def select(table: dict[float, list[dict[str, Any]]]) -> float:
    """The selection rule (docstring, 2.) on the selection seeds' pairs per deadband."""
    ok = [d for d in DEADBANDS[1:] if admissible(table[d])]
    if not ok:
        return 0.0
    full = [d for d in ok if all(all(p["met"]) for p in table[d])]
    if full:
        return min(full)
    return max(ok, key=lambda d: (sum(sum(p["met"]) for p in table[d]), -d))


def pairs_of(results: dict[str, dict[str, Any]], seeds: list[int | None], deadband: float,
             beats: int) -> list[dict[str, Any]]:
    key = str(SCENARIO)
    return [compare(results[job_key(key, overrides(s, deadband))], results[job_key(key, overrides(s, 0.0))], beats)
            for s in seeds]


def row(label: str, pairs: list[dict[str, Any]]) -> str:
    met = sum(sum(p["met"]) for p in pairs)
    n = sum(len(p["met"]) for p in pairs)
    share, lo, hi = wilson(met, n)
    msgs = np.array([p["messages"] for p in pairs], dtype=float)  # (seeds, robots)
    bound = np.array([p["bound"] for p in pairs], dtype=float)
    per_robot = "/".join(f"{m:.0f}" for m in msgs.mean(axis=0))
    bounds = "/".join(f"{b:.0f}" for b in bound.mean(axis=0))
    d_ev = mean_ci([p["d_events"] for p in pairs])
    return (f"| {label} | {per_robot} | {bounds} | {100 * share:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}] | "
            f"{1000 * max(p['d_final_m'] for p in pairs):.3f} | {100 * max(p['d_rms_rel'] for p in pairs):.3f} | "
            f"{1000 * max(p['d_distance_m'] for p in pairs):.3f} | {d_ev[0]:+.1f} [{d_ev[1]:+.1f}, {d_ev[2]:+.1f}] |")


FAMILY = (f"The family: config/paper_tuned.yaml with the controlled robots' start positions moved by up to "
          f"±{100 * JITTER_M:g} cm in x and y, drawn from the seed (ideal sensing: the seed changes nothing else). "
          "The deadband is selected on the selection seeds and reported on the report seeds; the nominal paper_tuned "
          "(no jitter) is reported too.")
RULE = (f"(1) admissible: on every selection seed, against the same seed without a deadband, no edge's final error "
        f"moves by more than {1000 * FINAL_TOL_M:g} mm, no edge's RMS error by more than {100 * RMS_TOL:g} %, and the "
        f"closest approach is not down by more than {1000 * DISTANCE_TOL_M:g} mm; (2) selected: the smallest "
        "admissible deadband with which every robot of every selection seed sends at most U_i + heartbeats command "
        "messages; if none does, the admissible one that meets it most often.")
HISTORY = ("## History\n\nThe first version of the hold (commit e0fd382) had no repulsion guard: a change along "
           "the APF's push could be held too. Under the same rule it was admissible up to 10 mm/s (20 mm/s lost "
           "1.02 mm of closest approach on a selection seed), selected 10 mm/s, and on report seeds 1000-1099 kept "
           "80 % [75, 84] of the robots within U_i + heartbeats (33 % without a deadband), at most 0.38 mm of final "
           "error and 0.52 mm of closest approach lost; on the nominal paper_tuned 164/129/118 messages against "
           "193/135/114. The guard was added for the closest approach the selection seeds showed; its report seeds "
           "are fresh.")
HEADER = ["| deadband | messages r1/r2/r3 (mean) | U_i + heartbeats (mean) | robots within the bound [95 % CI] | "
          "max Δ final error [mm] | max Δ RMS [%] | max closest approach lost [mm] | Δ events (mean [95 % CI]) |",
          "|---|---|---|---|---|---|---|---|"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="2 selection + 2 report seeds (a smoke test)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--dask", metavar="ADDRESS", help="run on a Dask scheduler instead (local:N for a local one)")
    args = ap.parse_args(argv)
    sel = SELECTION_SEEDS[:2] if args.quick else SELECTION_SEEDS
    rep = REPORT_SEEDS[:2] if args.quick else REPORT_SEEDS
    sc = load_scenario(SCENARIO)
    beats = heartbeats(sc.samples, sc.dt)
    where = workers_of(args.jobs, args.dask)
    t0 = time.monotonic()
    key = str(SCENARIO)
    results = run_all([(key, overrides(s, d)) for d in DEADBANDS for s in sel], where, "selection runs")
    selection = {d: pairs_of(results, list(sel), d, beats) for d in DEADBANDS}
    chosen = select(selection)
    results |= run_all([(key, overrides(s, d)) for d in sorted({0.0, chosen}) for s in [None, *rep]], where,
                       "report runs")
    report = pairs_of(results, list(rep), chosen, beats)
    nominal = pairs_of(results, [None], chosen, beats)
    wall = time.monotonic() - t0
    command = "python scripts/study_deadband.py" + (" --quick" if args.quick else "")
    lines = ["# Deadband of event-driven actuation (issue 18, docs/design.md §21.1)", "",
             f"Generated by `{command}` ({wall:.0f} s). {FAMILY}", "", f"Selection rule: {RULE}", "",
             f"Every figure is paired with the same seed's run without a deadband; the bound is U_i + {beats} "
             f"heartbeats ({sc.samples} samples of {sc.dt:g} s, one every {DEFAULT_HEARTBEAT_S:g} s).", "",
             f"## Selection seeds {sel[0]}-{sel[-1]} ({len(sel)} seeds)", "", *HEADER]
    lines += [row(f"{1000 * d:g} mm/s" + (" (admissible)" if d and admissible(selection[d]) else ""), selection[d])
              for d in DEADBANDS]
    lines += ["", f"Selected: **{1000 * chosen:g} mm/s**.", "",
              f"## Report seeds {rep[0]}-{rep[-1]} ({len(rep)} seeds) and the nominal paper_tuned", "", *HEADER,
              row(f"0 (seeds {rep[0]}-{rep[-1]})", pairs_of(results, list(rep), 0.0, beats)),
              row(f"{1000 * chosen:g} mm/s (seeds {rep[0]}-{rep[-1]})", report),
              row("0 (nominal paper_tuned)", pairs_of(results, [None], 0.0, beats)),
              row(f"{1000 * chosen:g} mm/s (nominal paper_tuned)", nominal), "", HISTORY, ""]
    out = REPO / "docs" / "study"
    if not args.quick:
        (out / "deadband.md").write_text("\n".join(lines))
        (out / "deadband.json").write_text(json.dumps(rounded({
            "command": command, "selection_seeds": list(sel), "report_seeds": list(rep), "deadbands": DEADBANDS,
            "chosen": chosen, "heartbeats": beats, "selection": {str(d): v for d, v in selection.items()},
            "report": report, "nominal": nominal}), indent=1) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
