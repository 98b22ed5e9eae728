"""Where a grid of independent runs executes: this process, a pool of local worker processes, or a Dask cluster.

``run_map(fn, tasks, where)`` calls ``fn`` on every task and yields ``fn``'s results in completion order (each result
says which task it answers), with the progress bar on stderr. ``where`` is ``Workers(jobs=N)`` (N = 1: in this
process; else a ``multiprocessing`` pool) or ``Workers(dask=ADDRESS)``: a running ``dask.distributed`` scheduler
(``tcp://host:8786``) or ``local:N`` for a local cluster of N single-threaded worker processes started for the run.
A task and ``fn`` must be picklable, and on a cluster ``fn`` must be importable on every worker (amphi installed
there, the same version): the work shipped is the task itself, so scenario files need not exist on the workers when
the task carries the scenario's text (``amphi simulate --sweep`` does).

``dask`` and ``distributed`` are imported only when a Dask address is given (the ``dask`` extra).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from amphi_cli.common import CliError, progress
from amphi_formation.limits import MAX_JOBS

if TYPE_CHECKING:
    import multiprocessing.context

T = TypeVar("T")
R = TypeVar("R")
LOCAL_PREFIX = "local:"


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
    """``local:N`` -> ("local", N); anything else is a scheduler address -> (address, 0)."""
    if address.startswith(LOCAL_PREFIX):
        count = address[len(LOCAL_PREFIX):]
        # ASCII digits only ("²".isdigit() is true, and int("²") raises); as many workers as --jobs allows
        if not (count.isascii() and count.isdigit()) or len(count) > 6 or not 1 <= int(count) <= MAX_JOBS:
            raise CliError(f"--dask {address[:80]!r}: expected local:N with 1..{MAX_JOBS} workers, or a scheduler "
                           "address")
        return "local", int(count)
    if not address.strip():
        raise CliError("--dask: empty scheduler address")
    return address, 0


def run_map(fn: Callable[[T], R], tasks: Sequence[T], where: Workers, what: str = "") -> Iterator[R]:
    """``fn(task)`` for every task, yielded as each finishes, with a progress bar (``what`` labels it)."""
    started = time.monotonic()
    total = len(tasks)
    if total == 0:
        return
    progress(0, total, started, what)
    if where.dask:
        results: Iterator[R] = _dask_map(fn, tasks, where.dask)
    elif min(where.jobs, total) <= 1:
        results = iter(map(fn, tasks))
    else:
        results = _pool_map(fn, tasks, min(where.jobs, total))
    try:
        for done, result in enumerate(results, start=1):
            progress(done, total, started, what)
            yield result
    finally:  # a caller that stops early (an error row) stops the workers now, not when this is collected
        close = getattr(results, "close", None)
        if close is not None:
            close()


def _pool_map(fn: Callable[[T], R], tasks: Sequence[T], jobs: int) -> Iterator[R]:
    with pool_context().Pool(jobs) as pool:  # leaving the block terminates the workers, also on error
        yield from pool.imap_unordered(fn, tasks)


def _dask_map(fn: Callable[[T], R], tasks: Sequence[T], address: str) -> Iterator[R]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise CliError("--dask needs dask.distributed: pip install 'amphi[dask]' (or dask distributed)") from exc
    target, workers = parse_dask(address)
    cluster: Any = None
    try:
        if target == "local":
            # single-threaded worker processes: the batch engine is one numpy thread per run, as in the local pool
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        else:
            client = Client(target, timeout="20s")
    except (OSError, TimeoutError) as exc:
        if cluster is not None:
            cluster.close()
        raise CliError(f"--dask {address}: cannot reach the scheduler ({exc})") from exc
    try:
        futures = client.map(fn, list(tasks), pure=False)  # pure=False: every task runs, none is deduplicated
        for future in as_completed(futures):
            yield future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
