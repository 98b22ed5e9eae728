"""``amphi simulate SCENARIO``: the batch engine, one run or a parameter sweep with a progress bar."""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from amphi_cli.common import (
    MAX_SET_KEY_CHARS,
    CliError,
    Override,
    add_outcome_options,
    check_outcome_options,
    clip,
    gamma_check,
    load,
    load_document,
    load_text,
    outcome_status,
    parse_sets,
    read_document,
)
from amphi_cli.main import EXIT_SIGNAL_BASE, say_error
from amphi_cli.outputs import output_dir, output_file
from amphi_cli.parallel import Workers, default_jobs, parse_dask, run_map
from amphi_formation.limits import MAX_JOBS, MAX_SWEEP_POINTS

if TYPE_CHECKING:
    import numpy as np


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "simulate", help="run a scenario in the batch engine (no ROS)",
        description="Run SCENARIO in the batch engine and print the summary table. Exit 0 when the formation formed "
                    "without contact, 3 if two robots came within 2r, 4 if the largest final |de| is above "
                    "--formation-tolerance, 2 on bad input (a sweep: every point is checked first; exit 0 once every "
                    "point ran; on Ctrl-C, 130 with the table and --json of the points that ran).")
    p.add_argument("scenario", help="scenario YAML file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scenario key, e.g. trigger.sigma=0.3")
    p.add_argument("--sweep", action="append", metavar="KEY=A:B:N",
                   help="sweep a key over N values from A to B (repeat for a grid)")
    p.add_argument("--json", metavar="FILE", help="write the summary (or the sweep table) as JSON")
    p.add_argument("--plots", metavar="DIR", help="write the run's PNG plots into DIR")
    p.add_argument("--allow-gamma-above-bound", action="store_true",
                   help="run even if trigger.gamma is not below the correct bound")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--jobs", type=int, default=None, metavar="N",
                       help="sweep: run the grid in N worker processes (default: one per core; 1 = in this process)")
    where.add_argument("--dask", metavar="ADDRESS",
                       help="sweep: run the grid on a dask.distributed scheduler (tcp://HOST:PORT or HOST:PORT), or "
                            "on a local cluster of N worker processes (local:N)")
    add_outcome_options(p)
    p.set_defaults(func=run)


def parse_sweep(items: list[str]) -> list[tuple[str, np.ndarray]]:
    """``key=a:b:n`` → (key, n values from a to b)."""
    import numpy as np  # imported here: `amphi simulate --help` loads no numpy

    out: list[tuple[str, np.ndarray]] = []
    points = 1
    for item in items:
        shown = clip(item)
        try:
            key, rng = item.split("=", 1)
            a, b, n = rng.split(":")
            start, stop, count = float(a), float(b), int(n)
        except ValueError as exc:
            raise CliError(f"--sweep {shown!r}: expected key=start:stop:count, e.g. trigger.sigma=0.1:0.5:5") from exc
        if not key.strip() or len(key.strip()) > MAX_SET_KEY_CHARS:
            raise CliError(f"--sweep {shown!r}: expected a scenario key of 1 to {MAX_SET_KEY_CHARS} characters")
        if not (np.isfinite(start) and np.isfinite(stop)):
            raise CliError(f"--sweep {shown!r}: start and stop must be finite numbers")
        if count < 1:
            raise CliError(f"--sweep {shown!r}: count must be at least 1")
        if key.strip() in (k for k, _ in out):  # two ranges of one key: a grid of duplicate points, mislabelled
            raise CliError(f"--sweep {key.strip()}: given twice (one range per key)")
        points *= count
        if points > MAX_SWEEP_POINTS:  # checked before any array is made: 100,000,000 values are 0.8 GB
            raise CliError(f"--sweep: a grid of more than {MAX_SWEEP_POINTS:,} points")
        out.append((key.strip(), np.linspace(start, stop, count)))
    return out


def run(args: argparse.Namespace) -> int:
    from amphi_formation.metrics import format_table  # imported here: `amphi simulate --help` loads no numpy
    from amphi_sim.engine import run_batch

    check_outcome_options(args)
    output_file(args.json, "--json")  # before the simulation, not after it
    if args.sweep:
        return run_sweep(args)
    plots = output_dir(args.plots, "--plots")  # before the simulation, not after it
    sc = load(args.scenario, args.set, gamma_check(args.allow_gamma_above_bound))
    started = time.perf_counter()
    # plots need the trajectory; a long run shows its progress, and Ctrl-C keeps the samples it ran
    progress = RunProgress(sc.samples, sc.dt)
    result = run_batch(sc, trajectory=True if plots is not None else None, progress=progress)
    progress.finish()
    interrupted = result.samples < sc.samples
    if interrupted:
        result.summary.extra["interrupted_at_sample"] = result.samples
    result.summary.extra["mode"] = "batch"  # the key the sim node writes (lockstep | realtime)
    if result.lost is not None:  # the lost-edge rule is on (docs/design.md §17): samples each edge spent lost
        result.summary.extra["lost_edge_samples"] = {e.edge: int(n) for e, n in zip(result.summary.edges,
                                                                                  result.lost, strict=True)}
    result.summary.extra["wall_time_s"] = round(time.perf_counter() - started, 2)
    print(format_table(result.summary))
    if args.json:
        Path(args.json).write_text(result.summary.to_json())
    if plots is not None:
        from amphi_cli.plots import write_all  # matplotlib only when asked for

        for path in write_all(result, plots):
            print(f"wrote {path}", file=sys.stderr)
    if interrupted:
        say_error(f"interrupted: the table covers the {result.samples} of {sc.samples} samples run "
                  f"({result.samples * sc.dt:g} of {sc.samples * sc.dt:g} s)", prefix="amphi: ")
        return EXIT_SIGNAL_BASE + int(signal.SIGINT)
    return outcome_status(result.summary, args)


class RunProgress:
    """A long single run's progress on stderr (``run_batch``'s ``progress``): nothing for its first
    ``QUIET_S`` seconds, then a line every ``EVERY_S`` (rewritten in place on a terminal)."""

    QUIET_S, EVERY_S = 2.0, 5.0

    def __init__(self, samples: int, dt: float) -> None:
        self.samples, self.dt = samples, dt
        self.started = self.shown = time.monotonic()
        self.tty = sys.stderr.isatty()
        self._open = False  # a terminal line without its newline yet

    def __call__(self, k: int) -> None:
        now = time.monotonic()
        if now - self.started < self.QUIET_S or now - self.shown < (1.0 if self.tty else self.EVERY_S):
            return
        self.shown = now
        line = (f"amphi simulate: t = {k * self.dt:.1f} / {self.samples * self.dt:g} s "
                f"({100 * k / self.samples:.0f} %), {now - self.started:.0f} s (Ctrl-C keeps the samples run)")
        sys.stderr.write(f"\r\x1b[K{line}" if self.tty else line + "\n")
        sys.stderr.flush()
        self._open = self.tty

    def finish(self) -> None:
        """End the terminal's progress line, if one is shown."""
        if self._open:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self._open = False


SweepTask = tuple[int, str, str, list[Override], bool, dict[str, float]]
"""(grid index, scenario source name, scenario YAML text, its overrides (--set, then the point's --sweep values),
allow γ above the bound, grid point)"""


def sweep_point(task: SweepTask) -> tuple[int, dict[str, Any] | str]:
    """One grid point (runs in a worker process, maybe on another machine: the task carries the scenario's text):
    (index, result row) or (index, error message)."""
    from amphi_formation.scenario import ScenarioError  # imported here: as in run
    from amphi_sim.engine import run_batch

    index, source, text, overrides, allow, point = task
    try:
        s = run_batch(load_text(source, text, overrides, gamma_check(allow))).summary
    except (CliError, ScenarioError) as exc:  # sent back as text: ScenarioError does not unpickle
        return index, str(exc)
    return index, {**point, "reduction": {r.robot: r.reduction for r in s.robots},
                   "updates_per_s": {r.robot: r.updates_per_s for r in s.robots}, "events": s.total_events,
                   "max_final_error_m": max(e.final_error_m for e in s.edges), "min_distance_m": s.min_distance_m}


def sweep_tasks(args: argparse.Namespace, axes: list[tuple[str, np.ndarray]]) -> list[SweepTask]:
    """One task per grid point (the full grid of ``--sweep`` axes over the ``--set`` base), in grid order."""
    import numpy as np  # imported here: as in parse_sweep

    from amphi_formation.scenario import read_text

    base = parse_sets(args.set)
    text = read_text(args.scenario)  # bounded UTF-8, as load reads it
    grid = np.stack(np.meshgrid(*[v for _, v in axes], indexing="ij"), axis=-1).reshape(-1, len(axes))
    tasks = []
    for index, values in enumerate(grid):
        point = {key: float(v) for (key, _), v in zip(axes, values, strict=True)}
        tasks.append((index, args.scenario, text, [*base, *(sweep_override(k, v) for k, v in point.items())],
                      bool(args.allow_gamma_above_bound), point))
    return tasks


def sweep_override(key: str, value: float) -> Override:
    """A grid point's value of a ``--sweep`` key: a whole number as an integer, so that integer keys (seed) can be
    swept too."""
    return Override("--sweep", key, int(value) if value.is_integer() else value, f"{value:.12g}")


def check_tasks(tasks: list[SweepTask]) -> None:
    """Validate every grid point here, as its run would, before any run starts: a bad point fails now, not after
    the points before it ran. The YAML is read once; each point costs one validation (~1 ms; ~13 ms with
    thrusters, whose reach is checked)."""
    if not tasks:
        return
    _, source, text, _, allow, _ = tasks[0]
    document = read_document(source, text)
    check = gamma_check(allow)
    for task in tasks:
        load_document(source, lambda: copy.deepcopy(document), task[3], check)


class SweepResult(NamedTuple):
    """The rows of the points that ran (grid order) and the signal (SIGINT, SIGTERM) that stopped the sweep first."""

    rows: list[dict[str, Any]]
    interrupted: signal.Signals | None


class _Terminated(KeyboardInterrupt):
    """SIGTERM during a sweep: stopped as Ctrl-C is, keeping the points that ran."""


@contextlib.contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """SIGTERM raises ``_Terminated`` in this process while the sweep runs (its pool workers reset it)."""
    def on_term(signum: int, frame: object) -> None:
        raise _Terminated

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_tasks(tasks: list[SweepTask], where: Workers) -> SweepResult:
    """The rows of every task, in grid order, wherever they ran (results arrive in any order); stop at an error.
    On Ctrl-C: the rows that finished (the workers are stopped, what is pending cancelled)."""
    rows: dict[int, dict[str, Any]] = {}
    try:
        with _sigterm_interrupts(), contextlib.closing(run_map(sweep_point, tasks, where,
                                                               who="amphi simulate")) as results:
            for index, row in results:
                if isinstance(row, str):
                    raise CliError(row)
                rows[index] = row
    except KeyboardInterrupt as exc:
        stopped_by = signal.SIGTERM if isinstance(exc, _Terminated) else signal.SIGINT
        return SweepResult([rows[i] for i in sorted(rows)], interrupted=stopped_by)
    return SweepResult([rows[i] for i in range(len(tasks))], interrupted=None)


def format_sweep(rows: list[dict[str, Any]], keys: list[str]) -> str:
    """The sweep table: one line per grid point."""
    robots = list(rows[0]["reduction"]) if rows else []
    lines = [" ".join(f"{k:>16}" for k in keys) + " " + " ".join(f"{'red. r' + str(r):>9}" for r in robots)
             + f" {'events':>7} {'max final |de| [m]':>18} {'min dist [m]':>12}"]
    for row in rows:
        lines.append(" ".join(f"{row[k]:>16.4g}" for k in keys) + " "
                     + " ".join(f"{100 * row['reduction'][r]:>8.1f}%" for r in robots)
                     + f" {row['events']:>7} {row['max_final_error_m']:>18.3e} {row['min_distance_m']:>12.3f}")
    return "\n".join(lines)


def sweep_workers(args: argparse.Namespace) -> Workers:
    """Where the grid runs: ``--dask`` or ``--jobs`` (checked before any work)."""
    if args.dask is not None:
        parse_dask(args.dask)  # a malformed address fails before any work
        return Workers(dask=args.dask)
    jobs = default_jobs() if args.jobs is None else args.jobs
    if not 1 <= jobs <= MAX_JOBS:
        raise CliError(f"--jobs: must be 1..{MAX_JOBS}, got {jobs}")
    return Workers(jobs=jobs)


def run_sweep(args: argparse.Namespace) -> int:
    axes = parse_sweep(args.sweep)
    if args.plots:
        raise CliError("--plots: not with --sweep (plot one point with --set)")
    where = sweep_workers(args)
    tasks = sweep_tasks(args, axes)
    check_tasks(tasks)  # every point, before the progress bar
    started = time.perf_counter()
    result = run_tasks(tasks, where)
    report_sweep(result, [k for k, _ in axes], len(tasks), args.json,
                 f"on {where.describe()} in {time.perf_counter() - started:.1f} s")
    return 0 if result.interrupted is None else EXIT_SIGNAL_BASE + int(result.interrupted)


def report_sweep(result: SweepResult, keys: list[str], points: int, json_path: str | None, took: str) -> None:
    """The table on stdout, a summary line on stderr, the ``--json`` file: of the points that ran, marked as partial
    when Ctrl-C stopped the sweep (``took``: where and how long, for the summary)."""
    rows = result.rows
    print(format_sweep(rows, keys))
    if result.interrupted is not None:
        print(f"interrupted: {len(rows)} of {points} points ran")  # with the table: it is partial
        say_error(f"interrupted: {len(rows)} of {points} runs {took}", prefix="amphi: ")
    else:
        print(f"{len(rows)} runs {took}", file=sys.stderr)
    if json_path:
        table: Any = {"partial": True, "points_ran": len(rows), "points": points, "rows": rows} \
            if result.interrupted is not None else rows  # complete: the list of rows, as before
        Path(json_path).write_text(json.dumps(table, indent=2))
