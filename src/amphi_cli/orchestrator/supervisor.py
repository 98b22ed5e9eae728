"""Starting, watching and stopping the children of a run, each by its PID and nothing else.

Every child runs in a session of its own with its stdout and stderr in ``logs/<child>.log``, and gets SIGTERM
if the orchestrator dies, even by SIGKILL (PDEATHSIG). ``pids.json`` names them: ``{"orchestrator": pid,
"children": {"sim": pid, "robot1": pid, ...}}``.

Stopping: SIGINT, after 2 s SIGTERM, after 2 more s SIGKILL (a normal end asks one child at a time first). Fast
DDS shared-memory files in /dev/shm that a child owned and that nobody alive holds any more (a SIGKILLed child
cannot remove its own) are removed (:mod:`amphi_cli.orchestrator.shm`).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from amphi_cli.common import process_running
from amphi_cli.orchestrator.plan import ChildSpec
from amphi_cli.orchestrator.shm import remove_stale_shm, shm_owned_by

STOP_STEP_S = 2.0  # SIGINT -> SIGTERM -> SIGKILL spacing
SEQUENTIAL_STOP_S = 1.0  # normal end: each robot gets this long to leave before the next one is asked
LOG_TAIL_LINES = 20
SHM_SNAPSHOT_EVERY_S = 0.5  # /proc/locks + one /dev/shm listing: cheap

_PR_SET_PDEATHSIG = 1
_prctl: Any = None
with contextlib.suppress(OSError, AttributeError):  # not Linux: no PDEATHSIG
    _prctl = ctypes.CDLL(None, use_errno=True).prctl  # resolved here: the child only calls it


def _die_with_parent() -> None:
    """In the child between fork and exec: get SIGTERM if the orchestrator dies (even by SIGKILL)."""
    if _prctl is not None:
        _prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def describe_status(returncode: int | None) -> str:
    if returncode is None:
        return "running"
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit status {returncode}"


@dataclass
class Child:
    spec: ChildSpec
    proc: subprocess.Popen[bytes]
    started: float
    shm: set[str] = field(default_factory=set)  # Fast DDS objects it owns (seen while alive)
    stopping: bool = False  # we asked it to stop
    signals: list[str] = field(default_factory=list)  # signals we sent

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def name(self) -> str:
        return self.spec.name


def log_tail(path: Path, lines: int = LOG_TAIL_LINES) -> list[str]:
    try:
        with path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 64 * 1024))
            text = f.read().decode("utf-8", errors="replace")
    except OSError:
        return []
    return text.splitlines()[-lines:]


class Supervisor:
    """Starts, watches and stops the children (each by PID, nothing else)."""

    def __init__(self, specs: Sequence[ChildSpec], env: Mapping[str, str], cwd: Path | None = None) -> None:
        self.specs = list(specs)
        self.env = dict(env)
        self.cwd = cwd
        self.children: list[Child] = []
        self.restarts: dict[str, int] = {}  # child name -> how often it was restarted
        self._reported: set[int] = set()
        self._last_snapshot = 0.0

    def _spawn(self, spec: ChildSpec, mode: str, header: str) -> Child:
        """Start ``spec``'s process with its output in its log (opened with ``mode``, after ``header``)."""
        with spec.log.open(mode) as log:
            log.write(f"# amphi run: {header}\n".encode())
            log.flush()
            proc = subprocess.Popen(spec.argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                    env={**self.env, **spec.env}, cwd=self.cwd, start_new_session=True,
                                    preexec_fn=_die_with_parent)
        child = Child(spec, proc, time.monotonic())
        self.children.append(child)
        return child

    def start(self) -> None:
        for spec in self.specs:
            spec.log.parent.mkdir(parents=True, exist_ok=True)
            self._spawn(spec, "wb", " ".join(spec.argv))

    def restart(self, dead: Child) -> Child:
        """Start ``dead``'s process again (same command, same log, appended); its stale /dev/shm files go first."""
        remove_stale_shm(dead.shm, [dead.pid])
        return self._spawn(dead.spec, "ab", f"restart after {describe_status(dead.proc.returncode)}")

    def write_pids(self, path: Path) -> None:
        data = {"orchestrator": os.getpid(), "children": {c.name: c.pid for c in self.children}}
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(data, indent=2))
        tmp.replace(path)

    def get(self, name: str) -> Child:
        return next(c for c in self.children if c.name == name)

    def alive(self) -> list[Child]:
        return [c for c in self.children if c.proc.poll() is None]

    def newly_exited(self) -> list[Child]:
        """Children that exited since the last call."""
        out = []
        for c in self.children:
            if c.pid not in self._reported and c.proc.poll() is not None:
                self._reported.add(c.pid)
                out.append(c)
        return out

    def snapshot_shm(self, force: bool = False) -> None:
        """Remember which Fast DDS /dev/shm objects each live child owns (a SIGKILLed child cannot say later)."""
        now = time.monotonic()
        if not force and now - self._last_snapshot < SHM_SNAPSHOT_EVERY_S:
            return
        self._last_snapshot = now
        alive = self.alive()
        owned = shm_owned_by([c.pid for c in alive])
        for c in alive:
            c.shm |= owned.get(c.pid, set())

    def _signal(self, children: Iterable[Child], sig: signal.Signals) -> None:
        for c in children:
            if c.proc.poll() is None:
                try:
                    c.proc.send_signal(sig)
                    c.signals.append(sig.name)
                    c.stopping = True
                except ProcessLookupError:
                    pass

    @staticmethod
    def _wait(children: Sequence[Child], timeout: float) -> list[Child]:
        """Wait until all ``children`` exited or ``timeout``; returns those still alive."""
        deadline = time.monotonic() + timeout
        while True:
            left = [c for c in children if c.proc.poll() is None]
            if not left or time.monotonic() >= deadline:
                return left
            time.sleep(0.02)

    def stop(self, sequential: bool = False, interrupted: Callable[[], bool] = lambda: False) -> None:
        """SIGINT, after STOP_STEP_S SIGTERM, after STOP_STEP_S more SIGKILL; every child by its PID.

        ``sequential`` (a normal end): ask one child at a time first, because Fast DDS participants that leave
        together can deadlock in their teardown; ``interrupted()`` turning true switches to all at once.
        """
        targets = list(self.children)
        self.snapshot_shm(force=True)
        if sequential:
            for c in targets:
                if interrupted():
                    break
                self._signal([c], signal.SIGINT)
                self._wait([c], SEQUENTIAL_STOP_S)
        self._signal([c for c in targets if not c.signals], signal.SIGINT)
        left = self._wait(targets, STOP_STEP_S)
        if left:
            self._signal(left, signal.SIGTERM)
            left = self._wait(left, STOP_STEP_S)
        if left:
            self.snapshot_shm(force=True)
            self._signal(left, signal.SIGKILL)
            left = self._wait(left, 1.0)
        for c in left:
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=5.0)  # SIGKILL cannot be ignored: only an uninterruptible sleep delays it

    def forced(self) -> list[Child]:
        """Children that needed SIGTERM or SIGKILL."""
        return [c for c in self.children if {"SIGTERM", "SIGKILL"} & set(c.signals)]

    def cleanup_shm(self, record: Path | None = None) -> list[str]:
        """Remove Fast DDS /dev/shm files of our (exited) children that nobody uses any more.

        ``record``: also write what each child owned and what was removed there (JSON), for diagnosis.
        """
        if any(c.proc.poll() is None for c in self.children):
            return []  # only once everything is gone
        candidates = set().union(*(c.shm for c in self.children)) if self.children else set()
        removed = remove_stale_shm(candidates, [c.pid for c in self.children])
        if record is not None:
            with contextlib.suppress(OSError):
                record.write_text(json.dumps({"owned": {c.name: sorted(c.shm) for c in self.children},
                                              "removed": removed}, indent=2))
        return removed


def read_child_pids(run_dir: str | Path) -> dict[str, int]:
    """The children of a run from its ``pids.json`` ({} while there is none): child name -> PID."""
    try:
        return json.loads((Path(run_dir) / "pids.json").read_text())["children"]
    except (OSError, ValueError, KeyError):
        return {}


def kill_children(run_dir: str | Path) -> list[int]:
    """Last-resort cleanup for tests and scripts: SIGKILL every child of the run still running, by PID (the
    orchestrator normally stops them itself). Returns the PIDs killed."""
    killed = []
    for pid in read_child_pids(run_dir).values():
        if process_running(pid):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
    return killed
