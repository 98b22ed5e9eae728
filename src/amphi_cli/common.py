"""Shared CLI plumbing: one-line errors with exit status 2, scenario loading with --set overrides, and the exit
status of a finished run (contact, no formation).

Light to import (every command's parser uses it, issue 18): the scenario code (numpy, yaml) is imported by the
functions that read a scenario, when they run."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from amphi_cli.main import EXIT_CONTACT, EXIT_NO_FORMATION, EXIT_OK, EXIT_USAGE, say_error
from amphi_formation.limits import MAX_REALTIME_FACTOR

if TYPE_CHECKING:
    from amphi_formation.metrics import RunSummary
    from amphi_formation.scenario import Scenario

__all__ = ["EXIT_USAGE", "CliError", "add_outcome_options", "check_outcome_options", "check_realtime_factor", "fail",
           "load", "load_text", "outcome_status", "parse_sets", "process_running", "progress", "stop_processes"]

MAX_SET_KEY_CHARS = 200  # a dotted key: robots[12].path.center is 22
DEFAULT_FORMATION_TOLERANCE_M = 0.5  # largest final |de| of a formed run (half a typical 1 m link)


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


def fail(message: str) -> NoReturn:
    say_error(message)
    raise SystemExit(EXIT_USAGE)


def parse_sets(items: Sequence[str] | None) -> dict[str, Any]:
    """``--set key=value`` pairs; values are parsed as YAML scalars/lists (``0.3``, ``[1, 2, 0]``, ``null``), within
    the same bounds as a scenario file (``amphi_formation.scenario.reader``)."""
    from amphi_formation.scenario import ScenarioError, load_yaml  # imported here: a parser needs no yaml

    out: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise CliError(f"--set {item[:60]!r}: expected key=value")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key or len(key) > MAX_SET_KEY_CHARS:
            raise CliError(f"--set {key[:60]!r}: expected a scenario key of 1 to {MAX_SET_KEY_CHARS} characters")
        try:
            out[key] = load_yaml(value, f"--set {key}")
        except ScenarioError as exc:
            raise CliError(str(exc)) from None
    return out


def check_realtime_factor(factor: float) -> None:
    """``--realtime-factor``: finite, in (0, MAX_REALTIME_FACTOR]."""
    if not 0 < factor <= MAX_REALTIME_FACTOR:  # NaN and inf fail too
        raise CliError(f"--realtime-factor: must be in (0, {MAX_REALTIME_FACTOR:g}], got {factor:g}")


def add_outcome_options(p: argparse.ArgumentParser) -> None:
    """``--allow-contact``, ``--allow-no-formation``, ``--formation-tolerance`` (simulate, run)."""
    p.add_argument("--allow-contact", action="store_true",
                   help=f"exit 0 even if two robots came within 2r (default: exit {EXIT_CONTACT})")
    p.add_argument("--allow-no-formation", action="store_true",
                   help=f"exit 0 even if the formation did not form (default: exit {EXIT_NO_FORMATION})")
    p.add_argument("--formation-tolerance", type=float, default=DEFAULT_FORMATION_TOLERANCE_M, metavar="M",
                   help="formed: the largest final |de| is at most M metres (default "
                        f"{DEFAULT_FORMATION_TOLERANCE_M:g})")


def check_outcome_options(args: argparse.Namespace) -> None:
    tol = args.formation_tolerance
    if not (math.isfinite(tol) and tol > 0):
        raise CliError(f"--formation-tolerance: must be a positive number of metres, got {tol:g}")


def outcome_status(summary: RunSummary, args: argparse.Namespace) -> int:
    """EXIT_CONTACT if two robots came within 2r, else EXIT_NO_FORMATION if the largest final |de| is above the
    tolerance, else EXIT_OK (each unless allowed); says why on stderr."""
    if summary.min_distance_m <= 2 * summary.radius_m and not args.allow_contact:
        a, b = summary.min_distance_pair
        say_error(f"contact: robots {a} and {b} came {summary.min_distance_m:.3f} m apart at t = "
                  f"{summary.min_distance_time_s:.2f} s (2r = {2 * summary.radius_m:g} m); exit {EXIT_CONTACT} "
                  "(--allow-contact: 0)", prefix="amphi: ")
        return EXIT_CONTACT
    worst = max((e.final_error_m for e in summary.edges), default=0.0)
    if not worst <= args.formation_tolerance and not args.allow_no_formation:
        say_error(f"no formation: the largest final |de| is {worst:.3g} m, above --formation-tolerance "
                  f"{args.formation_tolerance:g} m; exit {EXIT_NO_FORMATION} (--allow-no-formation: 0)",
                  prefix="amphi: ")
        return EXIT_NO_FORMATION
    return EXIT_OK


def load(path: str, sets: Sequence[str] | None = None) -> Scenario:
    """Load and validate a scenario (with overrides), or fail with the field that is wrong."""
    from amphi_formation.scenario import ScenarioError, load_scenario  # imported here: a parser needs no numpy

    try:
        return load_scenario(Path(path), parse_sets(sets))
    except ScenarioError as exc:
        raise CliError(str(exc) if exc.field == str(Path(path)) else f"{path}: {exc}") from exc


def load_text(source: str, text: str, sets: Sequence[str] | None = None) -> Scenario:
    """``load`` for a scenario file's text already read (``source``: the file's name, for the messages and the
    default scenario name): what a sweep worker on another machine gets."""
    from amphi_formation.scenario import ScenarioError, parse_scenario  # imported here: a parser needs no numpy

    try:
        return parse_scenario(text, parse_sets(sets), source=str(Path(source)))
    except ScenarioError as exc:
        raise CliError(f"{source}: {exc}") from exc


def progress(done: int, total: int, started: float, what: str = "") -> None:
    """A one-line progress bar on stderr: ``[###...] done/total runs, elapsed, ~left`` (``started``: monotonic)."""
    width = 30
    filled = int(width * done / total)
    elapsed = time.monotonic() - started
    eta = elapsed / done * (total - done) if done else 0.0
    label = f"{what}: " if what else ""
    sys.stderr.write(f"\r{label}[{'#' * filled}{'.' * (width - filled)}] {done}/{total} runs, "
                     f"{elapsed:.1f} s elapsed, ~{eta:.1f} s left ")
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def process_running(pid: int) -> bool:
    """A live process with this PID that is not a zombie (``/proc/<pid>/stat`` state)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def stop_processes(procs: Sequence[subprocess.Popen[bytes]], grace_s: float = 3.0,
                   step_s: float = 1.0) -> dict[int, str]:
    """Stop child processes by their PIDs: SIGINT one at a time, each given up to ``step_s`` to leave before the
    next is asked (DDS participants that leave at the same moment can deadlock or crash Fast DDS 2.14's teardown;
    ``amphi run`` stops its robots the same way), then the rest of ``grace_s`` for the SIGINTed, SIGTERM (2 s),
    SIGKILL (2 s). Returns pid -> what ended it and when (``"SIGINT after 0.4 s"``)."""
    ended: dict[int, str] = {}
    t0 = time.monotonic()

    def note(proc: subprocess.Popen[bytes], sig: signal.Signals) -> None:
        if proc.poll() is not None and proc.pid not in ended:
            ended[proc.pid] = f"{sig.name} after {time.monotonic() - t0:.1f} s"

    for proc in procs:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=step_s)
        note(proc, signal.SIGINT)
    for sig, grace in ((signal.SIGINT, grace_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
        live = [proc for proc in procs if proc.poll() is None]
        if not live:
            break
        if sig != signal.SIGINT:  # SIGINT was sent above
            for proc in live:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(proc.pid, sig)
        deadline = time.monotonic() + grace
        for proc in live:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            note(proc, sig)
    return ended
