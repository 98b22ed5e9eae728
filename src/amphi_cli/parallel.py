"""Where a grid of independent runs executes: this process, a pool of local worker processes, or a Dask cluster.

``run_map(fn, tasks, where)`` calls ``fn`` on every task and yields ``fn``'s results in completion order (each result
says which task it answers), with the progress bar on stderr. ``where`` is ``Workers(jobs=N)`` (N = 1: in this
process; else a ``multiprocessing`` pool) or ``Workers(dask=ADDRESS)``: a running ``dask.distributed`` scheduler
(``tcp://host:8786``) or ``local:N`` for a local cluster of N single-threaded worker processes started for the run.
A task and ``fn`` must be picklable, and on a cluster ``fn`` must be importable on every worker (amphi installed
there, the same version): the work shipped is the task itself, so scenario files need not exist on the workers when
the task carries the scenario's text (``amphi simulate --sweep`` does). Ctrl-C (KeyboardInterrupt) reaches the caller
with the results yielded so far kept: the pool is terminated (its workers leave SIGINT and a group's SIGTERM to the
parent) or the pending Dask tasks cancelled.

``dask`` and ``distributed`` are imported only when a Dask address is given (the ``dask`` extra).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
from collections.abc import Callable, Generator, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from amphi_cli.common import CliError, clip, progress
from amphi_formation.limits import MAX_JOBS

if TYPE_CHECKING:
    import multiprocessing.context

T = TypeVar("T")
R = TypeVar("R")
LOCAL_PREFIX = "local:"
TCP_PREFIX = "tcp://"
DASK_CONNECT_TIMEOUT_S = 20.0  # Client(timeout=...): how long to wait for a scheduler to answer


@dataclass(frozen=True)
class Workers:
    """Where to run: ``jobs`` local processes, or the Dask scheduler ``dask`` (an address or ``local:N``)."""

    jobs: int = 1
    dask: str | None = None

    def describe(self) -> str:
        return f"dask {self.dask}" if self.dask else f"{self.jobs} local process(es)"


def default_jobs() -> int:
    """One worker per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def pool_context() -> multiprocessing.context.BaseContext:
    # fork starts workers in milliseconds with everything imported; spawn where there is no fork (multiprocessing is
    # imported here: with its socket and pickle machinery it costs every command's start-up, and only a pool needs it)
    import multiprocessing

    return multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")


def parse_dask(address: str) -> tuple[str, int]:
    """``local:N`` -> ("local", N); a scheduler address ``tcp://HOST:PORT`` or ``HOST:PORT`` -> (its tcp:// form, 0).
    Anything else is a ``CliError`` naming the accepted forms (dask.distributed would fail on it only when
    connecting, with a ValueError)."""
    if address.startswith(LOCAL_PREFIX):
        count = address[len(LOCAL_PREFIX):]
        # ASCII digits only ("²".isdigit() is true, and int("²") raises); as many workers as --jobs allows
        if not (count.isascii() and count.isdigit()) or len(count) > 6 or not 1 <= int(count) <= MAX_JOBS:
            raise _bad_address(address)
        return "local", int(count)
    rest = address.removeprefix(TCP_PREFIX)
    host, _, port = rest.rpartition(":")
    if not (_is_host(host) and port.isascii() and port.isdigit() and len(port) <= 5 and 1 <= int(port) <= 65535):
        raise _bad_address(address)
    return TCP_PREFIX + rest, 0


def _is_host(host: str) -> bool:
    """A host name or IPv4 address, or an IPv6 address in brackets (``[::1]``): nothing that could be a path, a
    user, a query or a second port."""
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1].replace(":", "")
    return bool(host) and host.isascii() and all(c.isalnum() or c in ".-_" for c in host)


def _bad_address(address: str) -> CliError:
    return CliError(f"--dask {clip(address)!r}: expected tcp://HOST:PORT or HOST:PORT (a scheduler, e.g. "
                    f"tcp://10.0.0.1:8786), or local:N (a local cluster of 1..{MAX_JOBS} workers)")


def run_map(fn: Callable[[T], R], tasks: Sequence[T], where: Workers, what: str = "",
            who: str = "amphi") -> Generator[R, None, None]:
    """``fn(task)`` for every task, yielded as each finishes, with a progress bar (``what`` labels it). The pool or
    the cluster is ready before the bar starts (``who`` names the program in the line saying a Dask scheduler is
    being reached). Leaving early (an error, Ctrl-C, a caller that closes the generator) stops the work at once:
    the pool is terminated, pending Dask tasks are cancelled, and the bar's line is ended."""
    total = len(tasks)
    if total == 0:
        return
    with contextlib.ExitStack() as cleanup:  # unwound on any exit: stops the pool or the cluster
        results = _start(fn, tasks, where, who, cleanup)
        started = time.monotonic()
        done = 0
        progress(0, total, started, what)
        try:
            for result in results:
                yield result
                # counted once the caller has it: a Ctrl-C after the bar says k loses none of those k
                done += 1
                progress(done, total, started, what)
        finally:
            if done < total:  # the bar's line is still open: what is printed next starts a line of its own
                _say("")


def _say(line: str) -> None:
    """One line on stderr (nothing if stderr is gone)."""
    with contextlib.suppress(OSError, ValueError):
        print(line, file=sys.stderr, flush=True)


def _start(fn: Callable[[T], R], tasks: Sequence[T], where: Workers, who: str,
           cleanup: contextlib.ExitStack) -> Iterator[R]:
    """Start the work where it runs; what stops it is pushed on ``cleanup``. The results in completion order."""
    if where.dask:
        return _dask_start(fn, tasks, where.dask, who, cleanup)
    jobs = min(where.jobs, len(tasks))
    if jobs <= 1:
        return map(fn, tasks)
    # leaving the ExitStack terminates the workers (Pool.__exit__), also on error or Ctrl-C; just before, the workers
    # are told that the SIGTERM coming is the pool's
    context = pool_context()
    stopping = context.Value("b", 0, lock=False)
    pool = cleanup.enter_context(context.Pool(jobs, initializer=_worker_signals, initargs=(stopping,)))
    cleanup.callback(setattr, stopping, "value", 1)
    return pool.imap_unordered(fn, tasks)


_STOPPING: Any = None  # a pool worker's flag: the pool is being terminated (set by the parent)


def _worker_signals(stopping: Any) -> None:
    """A pool worker's signals: Ctrl-C and a SIGTERM sent to the whole process group reach the parent, which alone
    stops the pool (a worker's own KeyboardInterrupt would print a traceback, and a worker killed while it waits for
    a task holds the pool's queue lock for ever: the parent's terminate then hangs). Only the pool's own terminate,
    once ``stopping`` is set, ends a worker."""
    global _STOPPING
    _STOPPING = stopping
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _worker_sigterm)


def _worker_sigterm(signum: int, frame: object) -> None:
    if _STOPPING is not None and _STOPPING.value:
        os._exit(128 + signum)


def _dask_start(fn: Callable[[T], R], tasks: Sequence[T], address: str, who: str,
                cleanup: contextlib.ExitStack) -> Iterator[R]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise CliError("--dask needs dask.distributed: pip install 'amphi[dask]' (or dask distributed)") from exc
    target, workers = parse_dask(address)
    try:
        if target == "local":
            _say(f"{who}: starting a local Dask cluster of {workers} worker process(es)…")
            # single-threaded worker processes: the batch engine is one numpy thread per run, as in the local pool
            cluster = cleanup.enter_context(LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                         dashboard_address=None))
            client = cleanup.enter_context(Client(cluster))
        else:
            # the wait can be long: say what it is, before it
            _say(f"{who}: connecting to the Dask scheduler at {target} (timeout {DASK_CONNECT_TIMEOUT_S:g} s)…")
            client = cleanup.enter_context(Client(target, timeout=DASK_CONNECT_TIMEOUT_S))
    except (OSError, TimeoutError) as exc:
        raise CliError(f"--dask {address}: cannot reach the scheduler ({exc})") from exc
    futures = client.map(fn, list(tasks), pure=False)  # pure=False: every task runs, none is deduplicated
    cleanup.callback(_cancel_pending, client, futures)  # unwound first: before the client closes
    return (future.result() for future in as_completed(futures))


def _cancel_pending(client: Any, futures: list[Any]) -> None:
    """Cancel the futures not yet done (an error or Ctrl-C stopped the collection): the cluster drops them."""
    pending = [f for f in futures if not f.done()]
    if pending:
        client.cancel(pending)
