"""Shared pieces of the study scripts (scripts/study_*.py): one run's metrics, running a list of runs wherever
``--jobs``/``--dask`` say (``amphi_cli.parallel``), and the statistics of the tables.

Importable from a study script (its directory is on ``sys.path``); puts ``src`` on the path itself.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO / "src") not in sys.path:
    sys.path.insert(0, str(REPO / "src"))

from amphi_cli.parallel import Workers, run_map  # noqa: E402
from amphi_formation.metrics import edge_error_norms  # noqa: E402
from amphi_formation.result import RunResult  # noqa: E402
from amphi_formation.scenario import load_scenario  # noqa: E402
from amphi_sim.engine import run_batch  # noqa: E402

CONFIG = REPO / "config"
WINDOW_S = 2.0  # s, width of the windows of the per-window driving frequency
T_975 = {19: 2.093, 99: 1.984}  # Student t quantile 0.975 by degrees of freedom (n - 1)


def run_metrics(res: RunResult) -> dict[str, Any]:
    """Everything the study tables need from one batch run (plain floats and lists, picklable)."""
    sc = res.scenario
    es = sc.edge_set
    N, dt = sc.samples, sc.dt
    err = edge_error_norms(res.positions, es.heads.tolist(), es.tails.tolist(), res.changes)  # (N+1, m)
    tail = slice(3 * err.shape[0] // 4, None)
    pos = res.positions
    robots: list[dict[str, Any]] = []
    per_window = max(1, round(WINDOW_S / dt))
    assert res.commands is not None
    summary_of = {r.robot: r for r in res.summary.robots}
    for b, i in enumerate(sc.controlled):
        mine = es.heads == i
        updated = res.events[:, mine].any(axis=1)
        u = res.commands[:, b]
        prev = np.vstack([np.zeros((1, 3)), u[:-1]])
        others = [j for j in range(sc.n) if j != i]
        dist = np.linalg.norm(pos[:, others] - pos[:, i:i + 1], axis=2)
        windows = updated[: (N // per_window) * per_window].reshape(-1, per_window).mean(axis=1)
        robots.append({
            "robot": sc.ids[i],
            "reduction": 1.0 - float(updated.sum()) / N,
            "updates_per_s": float(updated.sum()) / (N * dt),
            "event_messages": int(res.events[:, es.sensors == i].sum()),
            "final_rms_m": float(np.sqrt(np.mean(err[-1, mine] ** 2))),
            "rms_m": float(np.sqrt(np.mean(err[:, mine] ** 2))),
            "tail_rms_m": float(np.sqrt(np.mean(err[tail][:, mine] ** 2))),
            "min_distance_m": float(dist.min()),
            "energy_m2_s": float(np.sum(u * u) * dt),
            "command_changes": int(np.count_nonzero((u != prev).any(axis=1))),
            "updates": summary_of[sc.ids[i]].updates,  # U_i
            "command_messages": None if res.command_messages is None else int(res.command_messages[b]),
            "window_drive": windows.tolist(),
        })
    s = res.summary
    return {
        "seed": sc.seed,
        "robots": robots,
        "events": [int(e.events) for e in s.edges],
        "min_gap_s": [e.min_inter_event_s for e in s.edges],
        "final_rms_m": float(np.sqrt(np.mean(err[-1] ** 2))),
        "max_final_m": float(err[-1].max()),
        "final_m": err[-1].tolist(),  # per edge
        "rms_m": [float(e.rms_error_m) for e in s.edges],  # per edge, over the run
        "tail_rms_m": float(np.sqrt(np.mean(err[tail] ** 2))),
        "min_distance_m": float(s.min_distance_m),
        "missing": [int(v) for v in (res.missing if res.missing is not None else [])],
    }


def job_key(path: str | Path, overrides: dict[str, Any]) -> str:
    return json.dumps([str(path), overrides], sort_keys=True)


def metrics_job(job: tuple[str, dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    """One run (scenario path, overrides) -> (its key, its metrics); a module function, so workers import it."""
    path, overrides = job
    return job_key(path, overrides), run_metrics(run_batch(load_scenario(path, overrides)))


def run_all(jobs: Sequence[tuple[str, dict[str, Any]]], where: Workers, what: str,
            cache: Path | None = None) -> dict[str, dict[str, Any]]:
    """Run the jobs (scenario path, overrides) wherever ``where`` says; results keyed by ``job_key``.

    With ``cache`` (a JSON-lines file) every result is appended as it arrives and the jobs already in it are not
    run again, so a study that was stopped resumes where it was (delete the file after changing the code)."""
    done: dict[str, dict[str, Any]] = {}
    if cache is not None and cache.exists():
        for line in cache.read_text().splitlines():
            if line.strip():
                key, metrics = json.loads(line)
                done[key] = metrics
    todo = [job for job in jobs if job_key(*job) not in done]
    if cache is None:
        return {**done, **dict(run_map(metrics_job, todo, where, what))}
    cache.parent.mkdir(parents=True, exist_ok=True)
    with cache.open("a") as f:
        for key, metrics in run_map(metrics_job, todo, where, what):
            done[key] = metrics
            f.write(json.dumps([key, metrics]) + "\n")
            f.flush()
    return done


def workers_of(jobs: int, dask: str | None) -> Workers:
    return Workers(dask=dask) if dask else Workers(jobs=jobs)


def prepare_dask(*modules: Any) -> None:
    """Before a study goes to Dask: worker processes that a local cluster spawns get this checkout's ``src`` and
    ``scripts`` through PYTHONPATH (else they would import whatever amphi their interpreter has installed), and the
    study modules travel by value (remote workers have no scripts/ directory; they must have the same amphi)."""
    import os

    import cloudpickle

    paths = [str(REPO / "src"), str(REPO / "scripts")]
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(paths + ([old] if old else []))
    for module in modules:
        cloudpickle.register_pickle_by_value(module)


def mean_ci(values: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    """Mean and its 95 % confidence interval (Student t; n = 20 or 100 use the tabulated quantile)."""
    a = np.asarray(values, dtype=float)
    n = len(a)
    m = float(a.mean())
    if n < 2:
        return m, m, m
    t = T_975.get(n - 1, 1.96)
    half = t * float(a.std(ddof=1)) / math.sqrt(n)
    return m, m - half, m + half


def wilson(successes: int, n: int) -> tuple[float, float, float]:
    """A proportion and its 95 % Wilson interval."""
    if n == 0:
        return 0.0, 0.0, 1.0
    z = 1.96
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return p, max(0.0, centre - half), min(1.0, centre + half)


def rounded(value: Any) -> Any:
    """``value`` with every float rounded to 6 significant digits (a smaller JSON file)."""
    if isinstance(value, float):
        return float(f"{value:.6g}")
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [rounded(v) for v in value]
    return value
