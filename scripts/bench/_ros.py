"""Helpers of the ROS benchmarks: ``amphi run`` as a child process, process CPU and memory from /proc, load.

Every ``amphi run`` gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a domain id of its own (a free one, as
the orchestrator probes it); the orchestrator gives its children the same. What a benchmark starts it stops by
PID in ``finally``: the ``amphi run`` process (SIGINT, then SIGKILL) and, as a last resort, every child listed in
its run directory's ``pids.json``. No fixed sleeps for discovery: runs wait on the orchestrator's own readiness
line, measurements on the run's state.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from _common import REPO, add_src_to_path, scratch_dir

add_src_to_path()

CONFIG = REPO / "config"
CLK_TCK = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")
READY_LINE = "/formation/start sent"


def ros_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)  # the run writes its own profile
    env.pop("ROS_DOMAIN_ID", None)
    env.update(extra or {})
    return env


def free_domain() -> int:
    from amphi_cli.orchestrator import pick_domain_id

    return pick_domain_id()


def load1() -> float:
    return os.getloadavg()[0]


def _cpu_times() -> tuple[int, int]:
    """(busy, total) jiffies of all CPUs since boot (/proc/stat)."""
    f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    idle = f[3] + (f[4] if len(f) > 4 else 0)
    return sum(f) - idle, sum(f)


def busy_fraction(window_s: float = 2.0) -> float:
    """Share of the machine's CPU time (all cores) that was busy over the next ``window_s`` seconds."""
    b0, t0 = _cpu_times()
    time.sleep(window_s)
    b1, t1 = _cpu_times()
    return (b1 - b0) / max(1, t1 - t0)


def wait_for_quiet(max_load: float, timeout_s: float, max_busy: float = 0.15) -> float:
    """Wait (up to ``timeout_s``) until the machine is quiet: under ``max_busy`` of its CPU busy over 2 s (other
    sessions' tests) and a 1-minute load average below ``max_load``. Returns the load average then."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if busy_fraction() <= max_busy and load1() <= max_load:
            break
    return load1()


def amphi_cmd(scenario: str | Path, run_dir: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "amphi_cli.main", "run", str(scenario), "--domain-id", str(free_domain()),
            "--run-dir", str(run_dir), "--json", str(run_dir.parent / f"{run_dir.name}.summary.json"), *extra]


def child_pids(run_dir: Path) -> dict[str, int]:
    from amphi_cli.orchestrator import read_child_pids

    return read_child_pids(run_dir)


def kill_leftovers(run_dir: Path) -> None:
    """SIGKILL every child of the run still alive (the orchestrator normally stopped them), by PID."""
    from amphi_cli.orchestrator import kill_children

    kill_children(run_dir)


def stop_process(proc: subprocess.Popen[Any], grace_s: float = 10.0) -> None:
    """SIGINT (the orchestrator then stops its children), SIGKILL after ``grace_s``; by PID."""
    if proc.poll() is None:
        with suppress(ProcessLookupError):
            proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            with suppress(ProcessLookupError):
                proc.kill()
            proc.wait(timeout=10)


@dataclass
class Run:
    proc: subprocess.Popen[bytes]
    run_dir: Path
    err: Path

    @property
    def summary_file(self) -> Path:
        return self.run_dir.parent / f"{self.run_dir.name}.summary.json"

    def summary(self) -> dict[str, Any]:
        return json.loads(self.summary_file.read_text())

    def stderr(self) -> str:
        return self.err.read_text(errors="replace") if self.err.exists() else ""


@contextmanager
def amphi_run(scenario: str | Path, *extra: str, env: dict[str, str] | None = None,
              workdir: Path | None = None) -> Iterator[Run]:
    """``amphi run`` in the background; yields the Run; stops it and every leftover child on exit."""
    base = workdir or scratch_dir("amphi_bench_")
    run_dir = base / f"run{time.monotonic_ns()}"
    err = base / f"{run_dir.name}.stderr"
    with err.open("wb") as err_f:
        proc = subprocess.Popen(amphi_cmd(scenario, run_dir, *extra), stdout=subprocess.DEVNULL, stderr=err_f,
                                env=env or ros_env(), cwd=base)
    run = Run(proc, run_dir, err)
    try:
        yield run
    finally:
        stop_process(proc)
        kill_leftovers(run_dir)


def wait_ready(run: Run, timeout_s: float) -> None:
    """Until the orchestrator sent /formation/start (every node ready); RuntimeError if it exits or times out."""
    deadline = time.monotonic() + timeout_s
    while READY_LINE not in run.stderr():
        if run.proc.poll() is not None:
            raise RuntimeError(f"amphi run exited with {run.proc.returncode}:\n{run.stderr()[-3000:]}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"not ready after {timeout_s:g} s:\n{run.stderr()[-3000:]}")
        time.sleep(0.05)


def wait_done(run: Run, timeout_s: float) -> int:
    try:
        return run.proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"amphi run did not finish in {timeout_s:g} s:\n{run.stderr()[-3000:]}") from None


def run_to_end(scenario: str | Path, *extra: str, timeout_s: float = 900.0, env: dict[str, str] | None = None,
               workdir: Path | None = None) -> dict[str, Any]:
    """``amphi run`` to its end; the summary (RuntimeError with its stderr if it failed)."""
    with amphi_run(scenario, *extra, env=env, workdir=workdir) as run:
        rc = wait_done(run, timeout_s)
        if rc != 0:
            raise RuntimeError(f"amphi run exited with {rc}:\n{run.stderr()[-3000:]}")
        out = run.summary()
        out["_run_dir"] = str(run.run_dir)
        return out


# ------------------------------------------------------------------------------------------------ /proc


def cpu_seconds(pid: int) -> float:
    """user + sys CPU seconds of a process (all its threads) so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds per thread name (threads of the same name summed)."""
    out: dict[str, float] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            st = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        except OSError:
            continue
        name = st[st.index("(") + 1:st.rindex(")")]
        f = st.rsplit(")", 1)[1].split()
        out[name] = out.get(name, 0.0) + (int(f[11]) + int(f[12])) / CLK_TCK
    return out


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def pss_mb(pid: int) -> float | None:
    """Proportional set size (shared library pages split among the processes that map them), if readable."""
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100), nearest rank."""
    s = sorted(values)
    if not s:
        return float("nan")
    k = max(0, min(len(s) - 1, round(q / 100.0 * len(s) + 0.5) - 1))
    return s[k]


def median(values: Sequence[float]) -> float:
    s = sorted(values)
    n = len(s)
    if not n:
        return float("nan")
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])
