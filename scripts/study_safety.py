#!/usr/bin/env python3
"""Safety study (issue 16), batch engine only: how close robots come to each other and to obstacles with each APF
variant and with the safety filter, and what the filter costs in driving-frequency reduction and formation error.

``table`` runs every case (the crossing with 8-eye robots and ideal sensing, with 2-eye robots noise-free and with
pixel noise, fleet_v12, the pool) with the printed APF, the continuous one, the 2r barrier and the safety filter
(on the scenario's continuous APF), seed 0. ``seeds`` runs the noisy cases over ``--seeds`` seeds (0, 1, ...).
``tune`` compares filter parameters on seeds 100.. (the defaults were chosen there, the other parts report on seeds
0..); ``select`` compares turn rates, track memories, lost-edge times and re-anchoring times of the noisy look-ahead
case on seeds 100.. (where its ``selected`` case and the default ``safety.reacquire`` were chosen). Writes
docs/study/safety.json (the runs; parts not run keep their stored runs) and docs/study/safety.md (the tables of every
stored part); a progress bar goes to stderr.

    .venv/bin/python scripts/study_safety.py                     # table + seeds (20) + tune (10) + select (300)
    .venv/bin/python scripts/study_safety.py table --workers 2
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Iterable, Sequence
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from amphi_cli.common import progress  # noqa: E402
from amphi_formation.metrics import edge_error_norms  # noqa: E402
from amphi_formation.result import RunResult  # noqa: E402
from amphi_formation.safety import SafetyParams  # noqa: E402
from amphi_formation.scenario import load_scenario  # noqa: E402
from amphi_sim.engine import run_batch  # noqa: E402
from amphi_sim.sensing import make_sensing  # noqa: E402

CONFIG = REPO / "config"
# (label, scenario file, replay the sensing to find the pairs that never had each other in view)
# (a name "file?preset" is the file with the preset's keys on top: the 2-eye robots also turning to look where they
# drive, docs/design.md §16.2)
CASES = [("crossing, 8-eye, ideal", "crossing.yaml", False),
         ("crossing, 2-eye, noise-free", "crossing_eye2.yaml", True),
         ("crossing, 2-eye, noise-free, look-ahead", "crossing_eye2.yaml?look", True),
         ("crossing, 2-eye, pixel noise", "crossing_eye2_noisy.yaml", True),
         ("crossing, 2-eye, pixel noise, look-ahead", "crossing_eye2_noisy.yaml?look", True),
         ("crossing, 2-eye, pixel noise, look-ahead, selected", "crossing_eye2_noisy.yaml?look_selected", True),
         ("fleet_v12", "fleet_v12.yaml", False),
         ("pool", "pool.yaml", False)]
LOOK = {"heading.control": True, "heading.look_ahead": True}
# "selected": the look-ahead case with the turn rate, the filter's memory and the lost-edge rule chosen on seeds
# 100-399 (the ``select`` part: fewest seeds with a pair within 2r, then the largest worst-seed distance; seeds 0-19
# report): a 2 rad/s turn is within the X-layout jets' reach (docs/thrusters.md, "ahead + turn"), a track kept 4 s,
# and an edge its sensor missed for one sample (dt = 0.05 s) taken as lost, so that a robot does not drive on a stale
# formation term while its anchor is out of view (docs/design.md §17)
SELECTED = {"heading.max_rate": 2.0, "safety.memory": 4.0, "lost_edges.after": 0.05}
PRESETS: dict[str, dict[str, Any]] = {"look": LOOK, "look_selected": {**LOOK, **SELECTED}}
NOISY = ["crossing_eye2_noisy.yaml", "crossing_eye2_noisy.yaml?look", "crossing_eye2_noisy.yaml?look_selected",
         "fleet_v12.yaml", "pool.yaml"]
VARIANTS: dict[str, dict[str, Any]] = {
    "printed": {"apf.variant": "printed", "safety.filter": "none"},
    "continuous": {"apf.variant": "continuous", "safety.filter": "none"},
    "barrier": {"apf.variant": "barrier", "safety.filter": "none"},
    "filter": {"apf.variant": "continuous", "safety.filter": "cbf"},
}
TUNE = [{"safety.spread": s, "safety.gamma": g} for s in (0.0, 0.3, 0.6) for g in (1.0, 2.0, 4.0)]
TUNE_CASES = ["crossing_eye2_noisy.yaml", "pool.yaml"]
TUNE_SEED0 = 100
# every row names all four keys (a row matches its runs by its keys); safety.reacquire 0.5 s is the default, chosen
# in the last rows (4 s = the memory: a track is never re-anchored, the update before the re-anchoring existed)
REACQUIRE = SafetyParams().reacquire
SELECT = [*({"heading.max_rate": rate, "safety.memory": memory, "lost_edges.after": 1.0, "safety.reacquire": REACQUIRE}
            for rate in (0.5, 1.0, 2.0) for memory in (2.0, 3.0, 4.0)),
          *({"heading.max_rate": 2.0, "safety.memory": 4.0, "lost_edges.after": after, "safety.reacquire": REACQUIRE}
            for after in (0.05, 0.15, 0.25, 0.5)),
          *({"heading.max_rate": 2.0, "safety.memory": 4.0, "lost_edges.after": 0.05, "safety.reacquire": again}
            for again in (0.05, 0.25, 1.0, 4.0))]
SELECT_CASE = "crossing_eye2_noisy.yaml?look"


# ---- one run ----------------------------------------------------------------------------------------
def pair_minima(res: RunResult, views: bool) -> list[dict[str, Any]]:
    """Per pair of robots: the smallest distance and, with ``views``, whether either had the other in view at some
    sample up to then (the sensing replayed: it draws its noise independently of visibility, so the same positions
    and seed give the same detections)."""
    sc, P, yaws = res.scenario, res.positions, res.yaws
    assert P is not None  # _job keeps the trajectory
    seen = np.zeros((sc.n, sc.n), dtype=bool)
    first = np.full((sc.n, sc.n), -1)
    if views:
        sensing = make_sensing(sc)
        for k in range(sc.samples):
            valid = sensing.measure(P[k], None if yaws is None else yaws[k])[1]  # the headings the robots had
            for b, i in enumerate(sc.controlled):
                new = valid[b] & (first[i] < 0)
                first[i, new] = k
    out = []
    for a in range(sc.n):
        for b in range(a + 1, sc.n):
            d = np.sqrt(((P[:, a] - P[:, b]) ** 2).sum(axis=1))
            k = int(np.argmin(d))
            viewed = not views or bool((0 <= first[a, b] <= k) or (0 <= first[b, a] <= k))
            seen[a, b] = viewed
            out.append({"pair": [sc.ids[a], sc.ids[b]], "min_m": float(d[k]), "t_s": k * sc.dt, "in_view": viewed})
    return out


def run_metrics(res: RunResult, views: bool) -> dict[str, Any]:
    """What the tables need from one run (plain values, picklable)."""
    sc, s = res.scenario, res.summary
    es = sc.edge_set
    assert res.positions is not None
    err = edge_error_norms(res.positions, es.heads.tolist(), es.tails.tolist(), res.changes)
    N = sc.samples
    robots = []
    for b, i in enumerate(sc.controlled):
        updates = res.events[:, es.heads == i].any(axis=1)
        changed = res.filtered[:, b] if res.filtered is not None else np.zeros(N, dtype=bool)
        robots.append({"robot": sc.ids[i], "reduction": 1.0 - int(updates.sum()) / N,
                       "filter_samples": int(changed.sum()),
                       "reduction_with_filter": 1.0 - int((updates | changed).sum()) / N})
    oc = s.obstacle_clearance
    pairs = pair_minima(res, views)
    viewed = [p["min_m"] for p in pairs if p["in_view"]]
    return {"min_distance_m": s.min_distance_m, "pair": list(s.min_distance_pair), "t_s": s.min_distance_time_s,
            "clearance_m": None if oc is None else oc.clearance_m,
            "clearance_at": None if oc is None else [oc.robot, oc.obstacle, oc.kind, oc.time_s],
            "final_max_m": float(err[-1].max()), "final_rms_m": float(np.sqrt(np.mean(err[-1] ** 2))),
            "robots": robots, "pairs": pairs, "min_in_view_m": min(viewed) if viewed else None,
            "blind_pairs": [p["pair"] for p in pairs if not p["in_view"]], "two_r": 2 * sc.apf.r}


def _job(job: tuple[str, dict[str, Any], bool]) -> tuple[str, dict[str, Any], dict[str, Any]]:
    name, overrides, views = job
    file, _, preset = name.partition("?")
    res = run_batch(load_scenario(CONFIG / file, {**PRESETS.get(preset, {}), **overrides}), trajectory=True)
    return name, overrides, run_metrics(res, views)


def run_all(jobs: Sequence[tuple[str, dict[str, Any], bool]], workers: int, what: str) -> list[dict[str, Any]]:
    out = []
    t0 = time.monotonic()
    with Pool(workers) as pool:
        for k, (name, ov, metrics) in enumerate(pool.imap(_job, jobs)):
            out.append({"scenario": name, "overrides": ov, **metrics})
            progress(k + 1, len(jobs), t0, what)
    return out


# ---- formatting -------------------------------------------------------------------------------------
def fmt(v: float | None, spec: str = ".3f") -> str:
    return "—" if v is None else format(v, spec)


def verdict(r: dict[str, Any]) -> str:
    ok_pairs = r["min_distance_m"] > r["two_r"]
    ok_obst = r["clearance_m"] is None or r["clearance_m"] > 0.0
    return "clear" if ok_pairs and ok_obst else "**CONTACT**"


def table_part(runs: list[dict[str, Any]]) -> list[str]:
    lines = ["## Seed 0: every case, every variant", "",
             "min distance: centre distance over every pair and sample (2r = 0.3 m; the filter keeps 2r + 0.05 m); "
             "min clearance: surface distance minus r over every robot, obstacle and sample (≤ 0: touched); "
             "in view: the smallest distance over the pairs in which at least one robot had the other in view "
             "before their closest approach (2-eye cases); reduction: 1 − U/N per robot; filter samples: samples at "
             "which the filter changed the robot's command.", "",
             "| case | variant | min distance [m] (pair, t [s]) | in view [m] | min clearance [m] | outcome | "
             "max final ‖Δe‖ [m] | reduction per robot [%] | filter samples per robot |",
             "|---|---|---|---|---|---|---|---|---|"]
    for label, name, _ in CASES:
        for variant in VARIANTS:
            r = next(x for x in runs if x["scenario"] == name and x["variant"] == variant)
            red = " / ".join(f"{100 * x['reduction']:.1f}" for x in r["robots"])
            fs = " / ".join(str(x["filter_samples"]) for x in r["robots"]) if variant == "filter" else "—"
            lines.append(f"| {label} | {variant} | {r['min_distance_m']:.3f} ({r['pair'][0]}–{r['pair'][1]}, "
                         f"{r['t_s']:.2f}) | {fmt(r['min_in_view_m'])} | {fmt(r['clearance_m'])} | {verdict(r)} | "
                         f"{r['final_max_m']:.4f} | {red} | {fs} |")
    lines += ["", "What the filter costs against the continuous APF alone (seed 0): reduction 1 − U/N, and "
              "1 − |U ∪ F|/N counting also the samples F at which the filter changed the command.", "",
              "| case | robot | reduction, continuous [%] | reduction, filter [%] | "
              "counting the filter's changes [%] | filter samples |", "|---|---|---|---|---|---|"]
    for label, name, _ in CASES:
        base = next(x for x in runs if x["scenario"] == name and x["variant"] == "continuous")
        filt = next(x for x in runs if x["scenario"] == name and x["variant"] == "filter")
        for a, b in zip(base["robots"], filt["robots"], strict=True):
            lines.append(f"| {label} | {a['robot']} | {100 * a['reduction']:.1f} | {100 * b['reduction']:.1f} | "
                         f"{100 * b['reduction_with_filter']:.1f} | {b['filter_samples']} |")
        lines.append(f"| {label} | final max ‖Δe‖ [m] | {base['final_max_m']:.4f} | {filt['final_max_m']:.4f} | | |")
    return lines


def seeds_part(runs: list[dict[str, Any]], seeds: int) -> list[str]:
    lines = [f"## {seeds} seeds with noise (seeds 0–{seeds - 1})", "",
             "| case | variant | worst-seed min distance [m] | seeds with a pair ≤ 2r | "
             "worst seed, pairs in view [m] | worst-seed min clearance [m] | seeds touching an obstacle | "
             "mean max final ‖Δe‖ [m] |",
             "|---|---|---|---|---|---|---|---|"]
    labels = {name: label for label, name, _ in CASES}
    for name in NOISY:
        for variant in VARIANTS:
            rs = [x for x in runs if x["scenario"] == name and x["variant"] == variant]
            dmin = min(x["min_distance_m"] for x in rs)
            contact = sum(x["min_distance_m"] <= x["two_r"] for x in rs)
            views = [x["min_in_view_m"] for x in rs if x["min_in_view_m"] is not None]
            clear = [x["clearance_m"] for x in rs if x["clearance_m"] is not None]
            touched = sum(c <= 0.0 for c in clear)
            lines.append(f"| {labels[name]} | {variant} | {dmin:.3f} | {contact} of {len(rs)} | "
                         f"{fmt(min(views) if views else None)} | {fmt(min(clear) if clear else None)} | "
                         f"{touched if clear else '—'} | {np.mean([x['final_max_m'] for x in rs]):.4f} |")
    return lines


def tune_part(runs: list[dict[str, Any]], seeds: int) -> list[str]:
    lines = [f"## Filter parameters (seeds {TUNE_SEED0}–{TUNE_SEED0 + seeds - 1}, where the defaults were chosen)", "",
             "| case | spread [m/s] | gamma [1/s] | worst seed, pairs in view [m] | worst-seed min clearance [m] | "
             "mean max final ‖Δe‖ [m] | mean filter samples per robot |", "|---|---|---|---|---|---|---|"]
    labels = {name: label for label, name, _ in CASES}
    for name in TUNE_CASES:
        for ov in TUNE:
            rs = [x for x in runs if x["scenario"] == name and x["tune"] == ov]
            views = [x["min_in_view_m"] for x in rs if x["min_in_view_m"] is not None]
            clear = [x["clearance_m"] for x in rs if x["clearance_m"] is not None]
            fs = np.mean([np.mean([r["filter_samples"] for r in x["robots"]]) for x in rs])
            lines.append(f"| {labels[name]} | {ov['safety.spread']:g} | {ov['safety.gamma']:g} | "
                         f"{fmt(min(views) if views else None)} | {fmt(min(clear) if clear else None)} | "
                         f"{np.mean([x['final_max_m'] for x in rs]):.4f} | {fs:.0f} |")
    return lines


SLIM_KEYS = ("scenario", "overrides", "min_distance_m", "pair", "t_s", "final_max_m", "two_r")


def slim(run: dict[str, Any]) -> dict[str, Any]:
    """What the ``select`` table needs of a run (900 runs: the per-pair and per-robot lists would be megabytes)."""
    return {k: run[k] for k in SLIM_KEYS}


def select_part(runs: list[dict[str, Any]], seeds: int) -> list[str]:
    lines = [f"## Turn rate, memory, lost edges and re-anchoring of the noisy look-ahead case (seeds {TUNE_SEED0}–"
             f"{TUNE_SEED0 + seeds - 1}, where `selected` and the default `safety.reacquire` were chosen)", "",
             "The filter; contacts: seeds with a pair ≤ 2r. `safety.reacquire` 4 s (= the memory): a robot seen "
             "again is never re-anchored, the track update before re-anchoring existed.", "",
             "| heading.max_rate [rad/s] | safety.memory [s] | lost_edges.after [s] | safety.reacquire [s] | "
             "seeds with a pair ≤ 2r | worst-seed min distance [m] | five smallest [m] | "
             "seeds with max final ‖Δe‖ > 0.5 m |",
             "|---|---|---|---|---|---|---|---|"]
    for ov in SELECT:
        rs = [x for x in runs if all(x["overrides"].get(k) == v for k, v in ov.items())]
        d = sorted(x["min_distance_m"] for x in rs)
        contact = sum(x["min_distance_m"] <= x["two_r"] for x in rs)
        lost = sum(x["final_max_m"] > 0.5 for x in rs)
        lines.append(f"| {ov['heading.max_rate']:g} | {ov['safety.memory']:g} | {ov['lost_edges.after']:g} | "
                     f"{ov['safety.reacquire']:g} | {contact} of {len(rs)} | {d[0]:.3f} |"
                     f" {', '.join(f'{x:.3f}' for x in d[:5])} | {lost} |")
    return lines


# ---- parts ------------------------------------------------------------------------------------------
PARTS = ("table", "seeds", "tune", "select", "render")


def main(argv: Iterable[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    # no ``choices`` here: argparse (3.11) checks an empty ``nargs="*"`` against them and refuses no parts at all
    p.add_argument("parts", nargs="*", metavar="{table,seeds,tune,select,render}",
                   help="parts to run (default: all four); render: only rewrite safety.md from safety.json")
    p.add_argument("--seeds", type=int, default=20, help="seeds of the noisy cases")
    p.add_argument("--tune-seeds", type=int, default=10, help="seeds of the parameter comparison")
    p.add_argument("--select-seeds", type=int, default=300,
                   help="seeds of the selection (turn, memory, lost edges, re-anchoring)")
    p.add_argument("--workers", type=int, default=2, help="worker processes")
    p.add_argument("--out", default=str(REPO / "docs" / "study"), help="output directory")
    args = p.parse_args(list(argv) if argv is not None else None)
    unknown = sorted(set(args.parts) - set(PARTS))
    if unknown:
        p.error(f"unknown part {unknown[0]!r} (choose from {', '.join(PARTS)})")
    parts = args.parts or list(PARTS[:4])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = ("python scripts/study_safety.py " + " ".join(sys.argv[1:] if argv is None else list(argv))).strip()
    t0 = time.monotonic()
    stored = out / "safety.json"
    # parts not run now keep their stored runs, so the file always holds every part's tables
    data: dict[str, Any] = json.loads(stored.read_text()) if stored.exists() else {}
    data.setdefault("commands", {})
    views = {name: v for _, name, v in CASES}
    if "table" in parts:
        runs = run_all([(name, VARIANTS[v], views[name]) for _, name, _ in CASES for v in VARIANTS], args.workers,
                       "table")
        data["table"] = runs
    if "seeds" in parts:
        jobs = [(name, {**VARIANTS[v], "seed": s}, views[name]) for name in NOISY for v in VARIANTS
                for s in range(args.seeds)]
        data["seeds"] = run_all(jobs, args.workers, "seeds")
    if "tune" in parts:
        jobs = [(name, {**VARIANTS["filter"], **ov, "seed": TUNE_SEED0 + s}, views[name])
                for name in TUNE_CASES for ov in TUNE for s in range(args.tune_seeds)]
        data["tune"] = run_all(jobs, args.workers, "tune")
    if "select" in parts:
        jobs = [(SELECT_CASE, {**VARIANTS["filter"], **ov, "seed": TUNE_SEED0 + s}, False)
                for ov in SELECT for s in range(args.select_seeds)]
        data["select"] = [slim(r) for r in run_all(jobs, args.workers, "select")]
    wall = time.monotonic() - t0
    for part in (p for p in parts if p != "render"):
        data["commands"][part] = {"command": command, "wall_s": round(wall, 1), "workers": args.workers,
                                  "load_average_at_end": [round(x, 2) for x in os.getloadavg()]}
    stored.write_text(json.dumps(data, indent=1))
    text = render(data)
    (out / "safety.md").write_text(text)
    print(text)
    return 0


def _variant(overrides: dict[str, Any]) -> str:
    return next(v for v, ov in VARIANTS.items() if all(overrides.get(k) == x for k, x in ov.items()))


def render(data: dict[str, Any]) -> str:
    """docs/study/safety.md from the stored runs of every part."""
    lines = ["# Safety study: no contact (issue 16)", "",
             "Batch engine. Variants: `printed`, `continuous` and `barrier` are the APF alone (`safety.filter: "
             "none`, the scenario's η); `filter` is the continuous APF with `safety.filter: cbf` and the default "
             "filter parameters (docs/design.md §18); a case marked `selected` also sets "
             + ", ".join(f"`{k}: {v:g}`" for k, v in SELECTED.items())
             + " (chosen in the last part, as was the default `safety.reacquire`). Reproduce each part with the "
             "command given under it.", ""]
    for part, make in (("table", lambda r: table_part(r)), ("seeds", lambda r: seeds_part(r, _count(r))),
                       ("tune", lambda r: tune_part(r, _count(r, TUNE_SEED0))),
                       ("select", lambda r: select_part(r, _count(r, TUNE_SEED0)))):
        if part not in data:
            continue
        runs = data[part]
        for r in runs:
            r["variant"] = _variant(r["overrides"])
            r["tune"] = {k: r["overrides"].get(k) for k in TUNE[0]}
        info = data["commands"].get(part, {})
        load = info.get("load_average_at_end", info.get("load_average_at_start"))
        lines += [*make(runs), "", f"`{info.get('command', '?')}`: {info.get('wall_s', '?')} s on "
                  f"{info.get('workers', '?')} workers (load average {load}).", ""]
    return "\n".join(lines)


def _count(runs: list[dict[str, Any]], first: int = 0) -> int:
    return len({r["overrides"].get("seed", 0) for r in runs if r["overrides"].get("seed", 0) >= first})


if __name__ == "__main__":
    raise SystemExit(main())
