#!/usr/bin/env python3
"""Beyond-the-paper scenarios, batch engine only (issue 5): the moving target with and without the velocity
feed-forward, the reshape, the crossing with both APF variants, fleet_v12. Writes docs/study/scenarios.md and
docs/study/scenarios.png. Runs go wherever ``--jobs N`` / ``--dask ADDRESS`` say; a progress bar goes to stderr.

    .venv/bin/python scripts/study_scenarios.py                 # 10 seeds, 2 worker processes
    .venv/bin/python scripts/study_scenarios.py --seeds 3 --dask local:2
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from numpy.typing import NDArray
from study_common import CONFIG, REPO, run_metrics, workers_of

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from amphi_cli.parallel import run_map
from amphi_formation.metrics import edge_error_norms
from amphi_formation.result import RunResult
from amphi_formation.scenario import load_scenario
from amphi_sim.engine import run_batch

STEREO = CONFIG / "stereo_triangle.yaml"


def pm(mean: float, std: float, fmt: str) -> str:
    return f"{mean:{fmt}} ± {std:{fmt}}"


# ---- scenarios --------------------------------------------------------------------------------------
CIRCLE = {"kind": "circle", "center": [3.0, 6.0, 0.0], "angular_speed": 0.05}


def tracking_lag(res: RunResult) -> list[dict[str, float]]:
    """Per controlled robot, over the last quarter: mean offset from its slot along the target's motion
    (positive = behind, m), mean ‖offset‖ (m) and the lag in seconds (along-track / target speed)."""
    sc = res.scenario
    target = next(k for k in range(sc.n) if k not in sc.controlled)
    slots = sc.target_positions()
    slots = slots - slots[target]
    pos = res.positions
    offset = pos - pos[:, target:target + 1] - slots[None]
    vel = np.gradient(pos[:, target], sc.dt, axis=0)
    tail = slice(3 * pos.shape[0] // 4, None)
    speed = np.linalg.norm(vel[tail], axis=1)
    vdir = vel[tail] / np.maximum(speed, 1e-12)[:, None]
    out = []
    for i in sc.controlled:
        along = -np.sum(offset[tail, i] * vdir, axis=1)
        out.append({"robot": sc.ids[i], "along_m": float(along.mean()),
                    "offset_m": float(np.linalg.norm(offset[tail, i], axis=1).mean()),
                    "lag_s": float(along.mean() / speed.mean())})
    return out


def _scenario_job(job: tuple[str, str, dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    kind, path, overrides = job
    sc = load_scenario(path, overrides)
    started = time.perf_counter()
    res = run_batch(sc)
    wall = time.perf_counter() - started
    m = run_metrics(res)
    m["wall_s"] = wall
    es = sc.edge_set
    err = edge_error_norms(res.positions, es.heads.tolist(), es.tails.tolist(), res.changes)
    m["max_final_m"] = float(err[-1].max())
    s = res.summary
    m["min_pair"] = list(s.min_distance_pair)
    m["min_time_s"] = s.min_distance_time_s
    if kind == "moving":
        m["lag"] = tracking_lag(res)
    if kind == "reshape":
        m["phases"] = reshape_phases(res, err)
    if kind in ("moving", "reshape", "crossing", "fleet", "stereo") and sc.seed == 0:
        m["positions"] = res.positions[::4].tolist()
    return json.dumps([kind, path, overrides], sort_keys=True), m


def reshape_phases(res: RunResult, err: NDArray[np.float64]) -> list[dict[str, Any]]:
    """Per formation phase: settling time (first sample after which every ‖Δe_l‖ stays below 10 cm), the max
    ‖Δe‖ at the end of the phase and the updates of every robot during the phase."""
    sc = res.scenario
    starts = [c.start for c in res.changes] + [sc.samples]
    es = sc.edge_set
    phases = []
    for a, b in itertools.pairwise(starts):
        worst = err[a:b if b < sc.samples else b + 1].max(axis=1)  # the last phase ends with the state at T
        above = np.flatnonzero(worst >= 0.10)
        settle = (above[-1] + 1 if len(above) else 0) * sc.dt
        ups = [int(res.events[a:b, es.heads == i].any(axis=1).sum()) for i in sc.controlled]
        phases.append({"from_s": a * sc.dt, "to_s": b * sc.dt, "settle_s": float(settle),
                       "settled": bool(len(above) == 0 or above[-1] < b - a),
                       "end_max_m": float(worst[-1]), "updates": ups, "samples": b - a})
    return phases


def study_scenarios(args: argparse.Namespace, out: Path, command: str) -> None:
    # Long on purpose (moved unchanged from the old study_triggers.py): it writes scenarios.md section by section,
    # in the order a reader meets them; splitting it would only scatter one report's layout.
    seeds = max(1, min(args.seeds, 10))
    moving = CONFIG / "moving_target.yaml"
    jobs: list[tuple[str, str, dict[str, Any]]] = []
    for path_kind in ("linear", "circle"):
        for mode in ("none", "targets", "all"):
            for s in range(seeds):
                ov: dict[str, Any] = {"feedforward.mode": mode, "seed": s}
                if path_kind == "circle":
                    ov["robots[3].path"] = CIRCLE
                jobs.append(("moving", str(moving), ov))
    jobs += [("reshape", str(CONFIG / "reshape.yaml"), {"seed": s}) for s in range(seeds)]
    for variant in ("printed", "continuous"):
        for eta in (0.05, 0.2, 0.5, 1.0):
            jobs.append(("crossing", str(CONFIG / "crossing.yaml"), {"apf.variant": variant, "apf.eta": eta}))
    jobs.append(("crossing", str(CONFIG / "crossing.yaml"), {"apf.variant": "off"}))
    jobs += [("fleet", str(CONFIG / "fleet_v12.yaml"), {"seed": s}) for s in range(min(seeds, 5))]
    jobs += [("stereo", str(STEREO), {"seed": 0})]
    started = time.monotonic()
    results = dict(run_map(_scenario_job, jobs, workers_of(args.jobs, args.dask), "scenarios"))
    wall = time.monotonic() - started

    def get(kind: str, path: Path, ov: dict[str, Any]) -> dict[str, Any]:
        return results[json.dumps([kind, str(path), ov], sort_keys=True)]

    lines = ["# Scenarios beyond the paper (batch engine)", "", f"Reproduce: `{command}`", "",
             f"{len(jobs)} runs in {wall:.0f} s. Every scenario validates with `amphi check` and runs with "
             "`amphi simulate`; the numbers below are the batch engine's.", ""]
    # stereo triangle
    st = get("stereo", STEREO, {"seed": 0})
    lines += ["## stereo_triangle", "",
              "The paper's triangle with the paper's trigger (`exponential`, σ = 0.5 m, γ = 0.15 1/s) under noisy "
              "stereo: robot 1 is 8-eye (four rigs, hfov 100°), robots 2 and 3 are 2-eye with one forward rig "
              "(hfov 90°) turned towards the robot they head (robot 2: yaw 45° to robot 1, robot 3: yaw 180° to "
              "robot 2), pixel noise 0.5 px, 1 px quantization, u_max = 0.6 m/s. The start is 1.2–2.4 m from the "
              "slots (robot 1 sees the target at 2.42 m, depth std 18 cm, falling to 3 cm at its 1 m slot), so "
              "every sensed robot stays in view and in range (max 10 m) during the approach: missing "
              f"measurements per edge {st['missing']}.", "",
              "| robot | reduction [%] | final RMS ‖Δe‖ [cm] | steady RMS [cm] | min distance [m] |",
              "|---|---|---|---|---|"]
    for r in st["robots"]:
        lines.append(f"| {r['robot']} | {100 * r['reduction']:.1f} | {100 * r['final_rms_m']:.1f} | "
                     f"{100 * r['tail_rms_m']:.1f} | {r['min_distance_m']:.3f} |")
    worst = max(r["final_rms_m"] for r in st["robots"])
    lines += ["", f"Converged (final RMS ≤ {100 * worst:.1f} cm) but the exponential threshold decays below the noise "
              "and the robots update at almost every sample by the end: see [triggers.md](triggers.md) for every "
              "policy, held out on 100 seeds.", ""]
    # moving target
    lines += ["## moving_target", "",
              "stereo_triangle's fleet behind a target moving at 0.15 m/s, trigger `stereo_dynamic` (k = 1). "
              "*Linear*: constant velocity (0.15, 0, 0) m/s (the file's default). *Circle*: "
              "`--set 'robots[3].path={kind: circle, center: [3.0, 6.0, 0.0], angular_speed: 0.05}'` (radius "
              "3 m, 0.15 m/s, turning 115° in 40 s). Feed-forward (`feedforward.mode`): `none` (the paper), "
              "`targets` (only the edge to the target), `all` (every robot feeds forward the estimated velocity "
              "of the robots it heads, τ = 1 s). Steady lag = mean offset from the slot along the target's "
              f"motion over the last 10 s (positive = behind); mean ± std over {seeds} seeds.", "",
              "| path | feed-forward | robot | lag along track [cm] | lag [s] | mean ‖offset‖ [cm] | "
              "reduction [%] | steady RMS ‖Δe‖ [cm] |", "|---|---|---|---|---|---|---|---|"]
    for path_kind in ("linear", "circle"):
        for mode in ("none", "targets", "all"):
            runs = []
            for s in range(seeds):
                ov = {"feedforward.mode": mode, "seed": s}
                if path_kind == "circle":
                    ov["robots[3].path"] = CIRCLE
                runs.append(get("moving", moving, ov))
            for b in range(len(runs[0]["lag"])):
                along = np.array([r["lag"][b]["along_m"] for r in runs])
                lag_s = np.array([r["lag"][b]["lag_s"] for r in runs])
                off = np.array([r["lag"][b]["offset_m"] for r in runs])
                red = np.array([r["robots"][b]["reduction"] for r in runs])
                tail = np.array([r["robots"][b]["tail_rms_m"] for r in runs])
                lines.append(f"| {path_kind} | {mode} | {runs[0]['lag'][b]['robot']} | "
                             f"{pm(100 * along.mean(), 100 * along.std(), '.1f')} | "
                             f"{pm(lag_s.mean(), lag_s.std(), '.2f')} | "
                             f"{pm(100 * off.mean(), 100 * off.std(), '.1f')} | "
                             f"{pm(100 * red.mean(), 100 * red.std(), '.1f')} | "
                             f"{pm(100 * tail.mean(), 100 * tail.std(), '.1f')} |")
    v = 0.15
    lines += ["", "Without feed-forward the lag is the one of first-order consensus tracking a ramp: in steady state "
              "robot 2 runs v/ω behind robot 1, which splits the pull between the target and robot 2, so robot 1 "
              f"trails by 2v/ω = {100 * 2 * v / 0.9:.0f} cm, robot 2 by 3v/ω = {100 * 3 * v / 0.9:.0f} cm and robot 3 "
              f"by 4v/ω = {100 * 4 * v / 0.9:.0f} cm (ω = 0.9); the events add little to it. `targets` helps robot "
              "1 only partly, since robot 2 still lags and pulls it back; `all` removes the lag (the residual "
              "offset on the circle is the radial error of the α-β estimate, which lags the turning velocity). The "
              "feed-forward is latched at the robot's update samples, so commands still change only at events "
              "(and while the APF is active); the reduction stays at the level without it.", ""]
    # reshape
    rs = [get("reshape", CONFIG / "reshape.yaml", {"seed": s}) for s in range(seeds)]
    rsc = load_scenario(CONFIG / "reshape.yaml")
    t1, t2 = (step.time for step in rsc.schedule)
    lines += ["## reshape", "",
              f"Triangle → line (robots 2, 1, 3 abreast, 1 m apart, 1 m behind the target) at t = {t1:g} s → "
              f"triangle at t = {t2:g} s (`formation.schedule`), stereo sensing (robot 2 turned to yaw 22.5° so that "
              "robot 1 stays in view in both shapes), trigger `stereo_dynamic` (k = 1), "
              f"T = {rsc.duration:g} s. Settling = time after the change until every ‖Δe_l‖ stays below 10 cm; mean "
              f"± std over {seeds} seeds.", "",
              "| phase | settling [s] | max ‖Δe‖ at the end [cm] | " +
              " | ".join(f"updates r{r['robot']} (of samples)" for r in rs[0]["robots"]) + " |",
              "|---|---|---|" + "---|" * len(rs[0]["robots"])]
    names = ["triangle (start)", "line", "triangle"]
    for p in range(len(rs[0]["phases"])):
        settle = np.array([r["phases"][p]["settle_s"] for r in rs])
        end = np.array([r["phases"][p]["end_max_m"] for r in rs])
        ups = np.array([r["phases"][p]["updates"] for r in rs])
        ph = rs[0]["phases"][p]
        lines.append(f"| {names[p]} {ph['from_s']:g}–{ph['to_s']:g} s | {pm(settle.mean(), settle.std(), '.1f')} | "
                     f"{pm(100 * end.mean(), 100 * end.std(), '.1f')} | " +
                     " | ".join(f"{u:.0f} ± {sd:.0f} (of {ph['samples']})" for u, sd in zip(ups.mean(0), ups.std(0),
                                                                                       strict=True)) + " |")
    red = np.array([[r["reduction"] for r in run["robots"]] for run in rs])
    lines += ["", "Whole-run reduction: " + ", ".join(f"robot {r['robot']} {100 * m:.1f} %" for r, m in
                                                     zip(rs[0]["robots"], red.mean(0), strict=True)) +
              f"; min distance {min(r['min_distance_m'] for r in rs):.3f} m; missing measurements "
              f"{rs[0]['missing']} (seed 0).", ""]
    # crossing
    lines += ["## crossing", "",
              "Four 8-eye robots swap places through a common centre (robot 1 ↔ 2 along x, 3 ↔ 4 along y, 0.1 m "
              "lateral offsets so that no pair is exactly head-on), each tied only to a static anchor 5 m away "
              "(edges i ← 5), ideal sensing, u_max = 0.6 m/s, ω = 0.9, exponential trigger. Only the APF keeps them "
              "apart. 2r = 0.3 m.", "",
              "| apf.variant | η | min distance [m] | pair | at t [s] | outcome | max final ‖Δe‖ [cm] |",
              "|---|---|---|---|---|---|---|"]
    for variant in ("printed", "continuous"):
        for eta in (0.05, 0.2, 0.5, 1.0):
            c = get("crossing", CONFIG / "crossing.yaml", {"apf.variant": variant, "apf.eta": eta})
            lines.append(f"| {variant} | {eta:g} | {c['min_distance_m']:.3f} | {c['min_pair'][0]}–{c['min_pair'][1]} "
                         f"| {c['min_time_s']:.2f} | {'clear' if c['min_distance_m'] > 0.3 else 'COLLISION'} | "
                         f"{100 * c['max_final_m']:.2f} |")
    c = get("crossing", CONFIG / "crossing.yaml", {"apf.variant": "off"})
    lines += [f"| off | — | {c['min_distance_m']:.3f} | {c['min_pair'][0]}–{c['min_pair'][1]} | {c['min_time_s']:.2f} "
              f"| {'clear' if c['min_distance_m'] > 0.3 else 'COLLISION'} | {100 * c['max_final_m']:.2f} |", "",
              "The scenario file uses η = 0.5 with the continuous APF.", ""]
    # fleet
    fl = [get("fleet", CONFIG / "fleet_v12.yaml", {"seed": s}) for s in range(min(seeds, 5))]
    red = np.array([[r["reduction"] for r in run["robots"]] for run in fl])
    fin = np.array([[r["final_rms_m"] for r in run["robots"]] for run in fl])
    closest = min(fl, key=lambda r: r["min_distance_m"])
    lines += ["## fleet_v12", "",
              "Twelve robots open a V (two arms of six, links β = 1 m at α = 45°) behind a static leader (robot 13, "
              "the main joint). Robots 1, 4, 7 and 10 are 8-eye: 1 and 7 (the front pair) see the leader and each "
              "other, 4 and 10 also see the robot behind them; the 2-eye robots face the robot they follow "
              "(yaw 45° on the left arm, 135° on the right). 16 edges, stereo sensing, trigger `stereo_dynamic` "
              f"(k = 1), T = 60 s. Start: a compressed, shifted V (0.7 scale), so every follower keeps its "
              f"predecessor in view. Mean over {len(fl)} seeds; batch wall time "
              f"{np.mean([r['wall_s'] for r in fl]):.1f} s per run.", "",
              "| robot | " + " | ".join(str(r["robot"]) for r in fl[0]["robots"]) + " |",
              "|---|" + "---|" * len(fl[0]["robots"]),
              "| reduction [%] | " + " | ".join(f"{100 * v:.1f}" for v in red.mean(0)) + " |",
              "| final RMS ‖Δe‖ [cm] | " + " | ".join(f"{100 * v:.1f}" for v in fin.mean(0)) + " |", "",
              f"Max final ‖Δe‖ over all edges {100 * np.mean([r['max_final_m'] for r in fl]):.1f} cm (mean over "
              f"seeds), min distance {min(r['min_distance_m'] for r in fl):.3f} m, missing measurements "
              f"{sum(sum(r['missing']) for r in fl)} in all runs. The closest pair "
              f"({'–'.join(map(str, closest['min_pair']))}, at t = {closest['min_time_s']:.2f} s) are arm neighbours "
              "while the V opens: the 8-eye robots 4 and 10 are pulled forward by the robot behind them and back "
              "by the one ahead, and the APF keeps them apart.", "",
              "![trajectories](scenarios.png)", ""]
    (out / "scenarios.md").write_text("\n".join(lines) + "\n")
    plot_scenarios({"stereo_triangle": (STEREO, st),
                    "moving_target, linear, feed-forward all": (moving, get("moving", moving, {
                        "feedforward.mode": "all", "seed": 0})),
                    "moving_target, circle, feed-forward all": (moving, get("moving", moving, {
                        "feedforward.mode": "all", "seed": 0, "robots[3].path": CIRCLE})),
                    "reshape (triangle → line → triangle)": (CONFIG / "reshape.yaml", rs[0]),
                    "crossing (continuous, η = 0.5)": (CONFIG / "crossing.yaml",
                                                       get("crossing", CONFIG / "crossing.yaml",
                                                           {"apf.variant": "continuous", "apf.eta": 0.5})),
                    "fleet_v12": (CONFIG / "fleet_v12.yaml", fl[0])}, out / "scenarios.png")


def plot_scenarios(runs: dict[str, tuple[Path, dict[str, Any]]], path: Path) -> None:
    fig, axes = plt.subplots(2, 3, figsize=(15, 10))
    for ax, (title, (scenario, m)) in zip(axes.flat, runs.items(), strict=True):
        sc = load_scenario(scenario)
        pos = np.array(m["positions"])  # (K, n, 3), every 4th sample
        for k in range(sc.n):
            ctrl = k in sc.controlled
            ax.plot(pos[:, k, 0], pos[:, k, 1], lw=1.2 if ctrl else 2, color=f"C{k % 10}" if ctrl else "k",
                    ls="-" if ctrl else "--")
            ax.plot(*pos[0, k, :2], marker="o", ms=4, color=f"C{k % 10}" if ctrl else "k", mfc="none")
            ax.plot(*pos[-1, k, :2], marker="o" if ctrl else "*", ms=6 if ctrl else 10,
                    color=f"C{k % 10}" if ctrl else "k")
            ax.annotate(str(sc.ids[k]), pos[-1, k, :2], textcoords="offset points", xytext=(5, 3), fontsize=8)
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
    handles = [plt.Line2D([], [], color="C0", marker="o", mfc="none", ls="", label="start"),
               plt.Line2D([], [], color="C0", marker="o", ls="", label="end (controlled)"),
               plt.Line2D([], [], color="k", marker="*", ms=10, ls="", label="scripted target / leader / anchor"),
               plt.Line2D([], [], color="C0", ls="-", label="controlled robot path")]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=9)
    fig.suptitle("Batch-engine trajectories (seed 0)")
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=10, help="seeds per configuration (at most 10)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    where.add_argument("--dask", metavar="ADDRESS", help="a dask.distributed scheduler, or local:N")
    p.add_argument("--out", default=str(REPO / "docs" / "study"), help="output directory")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.dask:
        import study_common

        study_common.prepare_dask(study_common)
    # the seeds the study runs (at most 10), so that the page's command reproduces it as written
    study_scenarios(args, out, f".venv/bin/python scripts/study_scenarios.py --seeds {max(1, min(args.seeds, 10))}")
    print(f"wrote {out / 'scenarios.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
