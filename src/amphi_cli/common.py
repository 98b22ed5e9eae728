"""Shared CLI plumbing: one-line errors with exit status 2, scenario loading with --set overrides, and the exit
status of a finished run (contact, no formation).

Light to import (every command's parser uses it, issue 18): the scenario code (numpy, yaml) is imported by the
functions that read a scenario, when they run."""

from __future__ import annotations

import argparse
import contextlib
import functools
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, NoReturn

from amphi_cli.main import EXIT_CONTACT, EXIT_NO_FORMATION, EXIT_OK, EXIT_USAGE, say_error
from amphi_formation.limits import MAX_REALTIME_FACTOR

if TYPE_CHECKING:
    from amphi_formation.metrics import RunSummary
    from amphi_formation.scenario import Scenario, ScenarioError

    Check = Callable[[Scenario], None]
    """A check of a loaded scenario beyond the loader's (the γ bound): raises ScenarioError."""

__all__ = ["EXIT_USAGE", "CliError", "Override", "add_outcome_options", "check_outcome_options",
           "check_realtime_factor", "clip", "fail", "load", "load_document", "load_text", "outcome_status",
           "parse_sets", "process_running", "progress", "read_document", "stop_processes"]

MAX_SET_KEY_CHARS = 200  # a dotted key: robots[12].path.center is 22
MAX_SHOWN_CHARS = 80  # of an option's value quoted in a message
DEFAULT_FORMATION_TOLERANCE_M = 0.5  # largest final |de| of a formed run (half a typical 1 m link)


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


def fail(message: str) -> NoReturn:
    say_error(message)
    raise SystemExit(EXIT_USAGE)


class Override(NamedTuple):
    """One override of a scenario key: ``OPTION KEY=TEXT`` (``--set trigger.sigma=0.3``, or a ``--sweep`` point),
    with TEXT's value."""

    option: str
    key: str
    value: Any
    text: str

    def __str__(self) -> str:
        """How a message names it: as given, clipped (it may be long)."""
        return f"{self.option} {clip(f'{self.key}={self.text}')}"


def clip(text: str, limit: int = MAX_SHOWN_CHARS) -> str:
    """``text``, cut to ``limit`` characters with an ellipsis (a message quotes what the user typed)."""
    return text if len(text) <= limit else text[:limit - 1] + "…"


def parse_sets(items: Sequence[str] | None, option: str = "--set") -> list[Override]:
    """``--set key=value`` pairs, in order; values are parsed as YAML scalars/lists (``0.3``, ``[1, 2, 0]``,
    ``null``), within the same bounds as a scenario file (``amphi_formation.scenario.reader``)."""
    return [_parse_set(item, option) for item in items or []]


def _parse_set(item: str, option: str) -> Override:
    from amphi_formation.scenario import ScenarioError, load_yaml  # imported here: a parser needs no yaml

    given = f"{option} {clip(item)}"
    if "=" not in item:
        raise CliError(f"{given}: expected key=value, e.g. trigger.sigma=0.3")
    key, text = item.split("=", 1)
    key = key.strip()
    if not key:
        raise CliError(f"{given}: empty key (expected key=value, e.g. trigger.sigma=0.3)")
    if len(key) > MAX_SET_KEY_CHARS:
        raise CliError(f"{given}: the key is longer than {MAX_SET_KEY_CHARS} characters")
    try:
        value = load_yaml(text)
    except ScenarioError as exc:  # the field is a YAML line number (past the end at the end): the value is quoted
        raise CliError(f"{given}: {exc.reason}") from None
    return Override(option, key, value, text)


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


def gamma_check(allow: bool) -> Check:
    """The γ-bound check ``simulate`` and ``run`` make of every scenario they run (``allow``:
    --allow-gamma-above-bound), as ``load``'s ``check``: an override that raised γ is named."""
    from amphi_formation.scenario import require_gamma_ok  # imported here: a parser needs no numpy

    return functools.partial(require_gamma_ok, allow=allow)


def load(path: str, sets: Sequence[str] | None = None, check: Check | None = None) -> Scenario:
    """Load and validate a scenario with its ``--set`` overrides (and ``check``, e.g. the γ bound), or fail with the
    field that is wrong, blaming the file or the override that is at fault (``load_document``)."""
    from amphi_formation.scenario import ScenarioError, read_text  # imported here: a parser needs no numpy

    overrides = parse_sets(sets)
    try:
        text = read_text(path)
    except ScenarioError as exc:  # the field is the file's name
        raise CliError(str(exc)) from exc
    return load_text(path, text, overrides, check)


def load_text(source: str, text: str, overrides: Sequence[Override] = (), check: Check | None = None) -> Scenario:
    """``load`` for a scenario file's text already read (``source``: the file's name, for the messages and the
    default scenario name): what a sweep worker on another machine gets."""
    return load_document(source, lambda: read_document(source, text), overrides, check)


def read_document(source: str, text: str) -> Any:
    """The YAML value of a scenario file's text (not yet validated), or a ``CliError`` naming the file."""
    from amphi_formation.scenario import ScenarioError, load_yaml  # imported here: a parser needs no yaml

    try:
        return load_yaml(text)
    except ScenarioError as exc:
        raise CliError(f"{source}: {exc}") from exc


def load_document(source: str, document: Callable[[], Any], overrides: Sequence[Override] = (),
                  check: Check | None = None) -> Scenario:
    """Validate the scenario ``document()`` returns (a fresh copy on every call: the overrides are set in it) with
    ``overrides`` applied, then ``check`` it. An error is blamed on the override that set the field named, else on
    the first override after which it appears, else on the file ``source``."""
    from amphi_formation.scenario import ScenarioError, with_overrides  # imported here: a parser needs no numpy

    def attempt(given: Sequence[Override]) -> Scenario:
        sc = with_overrides(document(), [(o.key, o.value) for o in given], str(Path(source)))
        if check is not None:
            check(sc)
        return sc

    try:
        return attempt(overrides)
    except ScenarioError as exc:
        raise _blame(exc, source, overrides, attempt) from exc


def _blame(exc: ScenarioError, source: str, overrides: Sequence[Override],
           attempt: Callable[[Sequence[Override]], Scenario]) -> CliError:
    """The one-line error for ``exc``, naming the override or the file at fault."""
    from amphi_formation.scenario import key_path

    culprit = _setter(exc.field, overrides)
    if culprit is None:
        culprit = _first_breaking(str(exc), overrides, attempt)
    if culprit is None:  # the file's own error (one whose field is the file itself is named once)
        return CliError(str(exc) if exc.field == str(Path(source)) else f"{source}: {exc}")
    if key_path(exc.field) == key_path(culprit.key):  # the override names the field already
        return CliError(f"{culprit}: {exc.reason}")
    return CliError(f"{culprit}: {exc}")


def _setter(field: str, overrides: Sequence[Override]) -> Override | None:
    """The last override whose value holds ``field`` (the field or a part of it came from the override)."""
    from amphi_formation.scenario import key_path

    parts = key_path(field)
    for override in reversed(overrides):  # a later override replaces an earlier one
        key = key_path(override.key)
        if parts[:len(key)] == key:
            return override
    return None


def _first_breaking(message: str, overrides: Sequence[Override],
                    attempt: Callable[[Sequence[Override]], Scenario]) -> Override | None:
    """The override after which ``message`` first appears, applying them one by one (None: the file alone has it).
    Only on an error, and each attempt costs one scenario load (~ms)."""
    from amphi_formation.scenario import ScenarioError

    for count in range(len(overrides)):
        try:
            attempt(overrides[:count])
        except ScenarioError as exc:
            if str(exc) == message:
                return overrides[count - 1] if count else None
    return overrides[-1] if overrides else None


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
