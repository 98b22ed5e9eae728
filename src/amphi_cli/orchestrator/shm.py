"""Fast DDS shared-memory forensics: which /dev/shm files a process owns, which nobody alive uses any more.

A SIGKILLed Fast DDS participant cannot remove its own shared-memory files. The supervisor therefore records, while
its children live, the Fast DDS objects each one owns (the ``X_el`` file it holds locked, read from /proc/locks),
and after the run removes those that no live process maps, has open or holds locked (:func:`remove_stale_shm`).
What a run could not clean up itself (the orchestrator was SIGKILLed, the machine lost power) the next run removes
before it starts anything (:func:`remove_dead_shm`): every Fast DDS object of this user, older than
``DEAD_MIN_AGE_S``, that no live process uses — the rule of Fast DDS's own ``fastdds shm clean``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Mapping
from pathlib import Path

SHM_DIR = Path("/dev/shm")
FASTDDS_SHM_PREFIX = "fastrtps_"
FLOW_PORTS = range(7000, 7400)
"""The ports of unique network flows (rmw_fastrtps' ``ros_discovery_info`` reader: Fast DDS's port base - 400)."""
DEAD_MIN_AGE_S = 10.0  # a Fast DDS object younger than this may belong to a participant being created right now


def _shm_name(path: str) -> str | None:
    """``/dev/shm/fastrtps_x`` or ``/dev/shm/sem.fastrtps_x_mutex`` -> the file name, else None."""
    path = path.removesuffix(" (deleted)")
    if not path.startswith(f"{SHM_DIR}/"):
        return None
    name = path[len(str(SHM_DIR)) + 1:]
    return name if name.startswith((FASTDDS_SHM_PREFIX, f"sem.{FASTDDS_SHM_PREFIX}")) else None


def shm_base(name: str) -> str:
    """The Fast DDS object a /dev/shm file belongs to: ``fastrtps_port7411`` for ``sem.fastrtps_port7411_mutex``,
    ``fastrtps_port7411_el`` and ``fastrtps_port7411`` alike."""
    if name.startswith("sem."):
        name = name[4:].removesuffix("_mutex")
    return name.removesuffix("_el")


def shm_lock_holders() -> dict[int, set[int]]:
    """inode -> PIDs holding a lock on it (/proc/locks); Fast DDS locks ``<object>_el`` while the owner lives."""
    out: dict[int, set[int]] = {}
    try:
        text = Path("/proc/locks").read_text()
    except OSError:
        return out
    for line in text.splitlines():
        parts = line.split()
        if "->" in parts:  # a blocked waiter: "1: -> FLOCK ..."
            parts.remove("->")
        if len(parts) < 6:
            continue
        try:
            pid, inode = int(parts[4]), int(parts[5].rsplit(":", 1)[1])
        except (ValueError, IndexError):
            continue
        out.setdefault(inode, set()).add(pid)
    return out


def shm_owned_by(pids: Iterable[int], holders: Mapping[int, set[int]] | None = None) -> dict[int, set[str]]:
    """PID -> the Fast DDS objects it owns: every ``X`` whose ``/dev/shm/X_el`` it holds locked.

    Fast DDS locks ``X_el`` for as long as the creator of segment or port ``X`` lives; other processes only map
    ``X``. So the lock, read while the process is alive, attributes ``X`` (and ``sem.X_mutex``) to it.
    """
    wanted = set(pids)
    holders = shm_lock_holders() if holders is None else holders
    by_inode: dict[int, set[int]] = {}
    for inode, holder_pids in holders.items():
        mine = holder_pids & wanted
        if mine:
            by_inode[inode] = mine
    out: dict[int, set[str]] = {pid: set() for pid in wanted}
    if not by_inode:
        return out
    try:
        for entry in os.scandir(SHM_DIR):
            if entry.name.startswith(FASTDDS_SHM_PREFIX) and entry.name.endswith("_el"):
                try:
                    owners = by_inode.get(entry.inode())
                except OSError:
                    continue
                for pid in owners or ():
                    out[pid].add(shm_base(entry.name))
    except OSError:
        pass
    return out


def shm_files_of(pid: int) -> set[str]:
    """The Fast DDS objects live process ``pid`` owns (:func:`shm_owned_by`), to hand to :func:`remove_stale_shm`
    after killing it yourself."""
    return shm_owned_by([pid]).get(pid, set())


def _shm_in_use(excluding: set[int]) -> set[str]:
    """Fast DDS /dev/shm files that some live process (other than ``excluding``) maps or has open."""
    used: set[str] = set()
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit() and int(proc.name) not in excluding:
            used |= _mapped_or_open(proc)
    return used


def _mapped_or_open(proc: Path) -> set[str]:
    names: set[str] = set()
    try:
        for line in (proc / "maps").read_text().splitlines():
            if "/dev/shm/" in line:
                parts = line.split(maxsplit=5)
                if len(parts) == 6 and (name := _shm_name(parts[5])):
                    names.add(name)
        for entry in os.scandir(proc / "fd"):
            try:
                if name := _shm_name(os.readlink(entry.path)):
                    names.add(name)
            except OSError:
                continue
    except OSError:
        pass
    return names


def stale_shm(candidates: Iterable[str], dead_pids: Iterable[int] = ()) -> list[str]:
    """The existing files of the Fast DDS objects ``candidates`` that nobody alive uses.

    An object (``X``, ``X_el``, ``sem.X_mutex``) is in use if its ``X_el`` is locked by a live process (other
    than ``dead_pids``) or any of its files is mapped/open in a live process. Port objects are named by port
    number only (``fastrtps_port7001`` is shared by all domains), so a name we saw may meanwhile belong to a
    participant of someone else's run: that one holds the lock, so it is left alone.
    """
    bases = {shm_base(n) for n in candidates}
    if not bases:
        return []
    dead = set(dead_pids)
    holders = shm_lock_holders()
    live_locked: set[int] = {inode for inode, pids in holders.items() if any(_alive(p) for p in pids - dead)}
    in_use = _shm_in_use(dead)
    stale: list[str] = []
    for base in sorted(bases):
        files = [base, f"{base}_el", f"sem.{base}_mutex"]
        if any(f in in_use for f in files):
            continue
        try:
            if (SHM_DIR / f"{base}_el").stat().st_ino in live_locked:
                continue
        except OSError:
            pass
        stale += [f for f in files if (SHM_DIR / f).exists()]
    return stale


def remove_stale_shm(candidates: Iterable[str], dead_pids: Iterable[int]) -> list[str]:
    """Remove :func:`stale_shm` files of the objects ``candidates`` (owned by our children, now ``dead_pids``);
    returns the removed file names."""
    removed: list[str] = []
    # our own process is left out: Fast DDS keeps the segments it read from cached (mapped) after our participant
    # is gone, and unlinking does not disturb a mapping anyway
    for f in stale_shm(candidates, [*dead_pids, os.getpid()]):
        try:
            (SHM_DIR / f).unlink()
            removed.append(f)
        except OSError:
            continue
    return removed


def remove_dead_shm(min_age_s: float = DEAD_MIN_AGE_S) -> list[str]:
    """Remove the Fast DDS /dev/shm objects of dead processes: this user's, older than ``min_age_s``, that no live
    process holds locked, maps or has open (:func:`stale_shm`); returns the removed file names."""
    uid, now = os.getuid(), time.time()
    candidates: set[str] = set()
    try:
        for entry in os.scandir(SHM_DIR):
            if _shm_name(f"{SHM_DIR}/{entry.name}") is None:
                continue
            try:
                st = entry.stat(follow_symlinks=False)
            except OSError:
                continue
            if st.st_uid == uid and now - st.st_mtime >= min_age_s:
                candidates.add(entry.name)
    except OSError:
        return []
    removed: list[str] = []
    for f in stale_shm(candidates):
        try:
            st = (SHM_DIR / f).stat()
            if st.st_uid != uid or now - st.st_mtime < min_age_s:  # a new object of the same name meanwhile
                continue
            (SHM_DIR / f).unlink()
            removed.append(f)
        except OSError:
            continue
    return removed


def dds_receive_threads(pid: int) -> list[str]:
    """The names of process ``pid``'s Fast DDS receive threads, one per listening port: ``dds.udp.<port>`` and
    ``dds.shm.<port>`` (the shared-memory watchdog ``dds.shm.wdog`` listens on no port); sorted, [] if it is gone."""
    names = []
    for comm in Path(f"/proc/{pid}/task").glob("*/comm"):
        try:
            name = comm.read_text().strip()
        except OSError:  # the thread ended
            continue
        kind, _, port = name.rpartition(".")
        if kind in ("dds.udp", "dds.shm") and port.isdigit():
            names.append(name)
    return sorted(names)


def shm_listening_ports(pid: int) -> list[int]:
    """The Fast DDS shared-memory ports process ``pid`` listens on: its user-data port and, in ``FLOW_PORTS``, its
    ``ros_discovery_info`` reader's (docs/reliability.md "A frozen robot and shared memory")."""
    return sorted(int(name.rpartition(".")[2]) for name in dds_receive_threads(pid) if name.startswith("dds.shm."))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
