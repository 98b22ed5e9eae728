"""Shared helpers of the benchmark scripts: machine description, timing, table printing, JSON results.

Every benchmark prints a table and writes ``scripts/bench/results/<name>.json`` holding the rows, the machine
it ran on (CPU model, cores, Python, numpy/scipy versions, load average) and the command that reproduces it.
Import it from a script in this directory with ``from _common import ...`` (the script's directory is on
``sys.path`` when it is run as ``python scripts/bench/<script>.py``).
"""

from __future__ import annotations

import atexit
import datetime as _dt
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
RESULTS = Path(__file__).resolve().parent / "results"


def scratch_dir(prefix: str) -> Path:
    """A temporary directory for a benchmark's runs, removed when the script exits (on Ctrl-C too): every run
    left its directory in /tmp before (36 from one session's benchmarks)."""
    path = Path(tempfile.mkdtemp(prefix=prefix))
    atexit.register(shutil.rmtree, path, True)
    return path


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (``platform.processor()`` elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _version(module: str) -> str | None:
    try:
        return str(__import__(module).__version__)
    except ImportError:
        return None


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(REPO), "describe", "--always", "--dirty"], capture_output=True,
                             text=True, timeout=5, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def machine_info() -> dict[str, Any]:
    """What the numbers were measured on."""
    try:
        mem_kb = next(int(line.split()[1]) for line in Path("/proc/meminfo").read_text().splitlines()
                      if line.startswith("MemTotal"))
        mem_gb: float | None = round(mem_kb / 2**20, 1)
    except (OSError, StopIteration, ValueError):
        mem_gb = None
    return {
        "cpu": cpu_model(),
        "cores": usable_cores(),
        "logical_cpus": os.cpu_count(),
        "memory_gb": mem_gb,
        "os": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "load_average": [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None,
        "commit": _git_commit(),
    }


def machine_line(info: dict[str, Any]) -> str:
    load = info.get("load_average")
    return (f"{info['cpu']}, {info['cores']} cores, {info['memory_gb']} GB, Python {info['python']}, "
            f"numpy {info['numpy']}, scipy {info['scipy']}" + (f", load avg {load[0]:.2f}" if load else ""))


def command_line() -> str:
    """The command that reproduces this run, relative to the repository root."""
    script = Path(sys.argv[0]).resolve()
    try:
        shown = str(script.relative_to(REPO))
    except ValueError:
        shown = str(script)
    return shlex.join(["python", shown, *sys.argv[1:]])


@dataclass
class Timing:
    wall_s: float  # best wall time over the repeats
    cpu_s: float  # CPU time (user + sys of this process) of that best repeat
    repeats: int
    walls: list[float]


def best_of(fn: Callable[[], Any], repeats: int) -> tuple[Timing, Any]:
    """Run ``fn`` ``repeats`` times; the fastest wall time (least disturbed by other load) and the last result."""
    walls: list[float] = []
    best_wall, best_cpu, result = float("inf"), float("inf"), None
    for _ in range(max(1, repeats)):
        w, c = time.perf_counter(), time.process_time()
        result = fn()
        wall, cpu = time.perf_counter() - w, time.process_time() - c
        walls.append(wall)
        if wall < best_wall:
            best_wall, best_cpu = wall, cpu
    return Timing(best_wall, best_cpu, len(walls), walls), result


def format_table(rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str, str]]) -> str:
    """Plain-text table; ``columns`` are (key, header, format spec) — e.g. ("wall_s", "wall [s]", ".3f")."""
    def cell(row: dict[str, Any], key: str, spec: str) -> str:
        value = row.get(key)
        if value is None:
            return "-"
        if isinstance(value, bool):
            return "yes" if value else "NO"
        return format(value, spec) if spec else str(value)

    texts = [[cell(r, k, s) for k, _, s in columns] for r in rows]
    widths = [max(len(h), *(len(t[i]) for t in texts)) if texts else len(h) for i, (_, h, _) in enumerate(columns)]
    lines = ["  ".join(h.rjust(w) for (_, h, _), w in zip(columns, widths, strict=True)),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(t.rjust(w) for t, w in zip(text, widths, strict=True)) for text in texts]
    return "\n".join(lines)


def markdown_table(rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str, str]]) -> str:
    """The same table as GitHub markdown (for the README)."""
    def cell(row: dict[str, Any], key: str, spec: str) -> str:
        value = row.get(key)
        if value is None:
            return "-"
        if isinstance(value, bool):
            return "yes" if value else "**no**"
        return format(value, spec) if spec else str(value)

    lines = ["| " + " | ".join(h for _, h, _ in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(r, k, s) for k, _, s in columns) + " |" for r in rows]
    return "\n".join(lines)


def write_results(name: str, rows: Sequence[dict[str, Any]], info: dict[str, Any],
                  extra: dict[str, Any] | None = None, path: Path | None = None) -> Path:
    """Write ``results/<name>.json``: rows, machine, command, time; returns the path."""
    out = path or RESULTS / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {"benchmark": name, "command": command_line(),
               "finished": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
               "machine": info, **(extra or {}), "rows": list(rows)}
    out.write_text(json.dumps(payload, indent=2) + "\n")
    return out


def publish_table(name: str, rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str, str]],
                  extra: dict[str, Any] | None = None, path: Path | None = None) -> Path:
    """Print the machine, the table and the command that reproduces it; write ``results/<name>.json``."""
    info = machine_info()
    print(f"\n{machine_line(info)}\n{format_table(rows, columns)}\n\nreproduce: {command_line()}")
    return write_results(name, rows, info, extra, path)


def add_src_to_path() -> None:
    """Let the scripts run from a checkout without the package installed."""
    src = str(REPO / "src")
    if src not in sys.path:
        sys.path.insert(0, src)
