"""Helpers of the reliability tests (and of scripts/loss_study.py, scripts/soak.py).

Network rule: every process that uses rclpy gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a ROS domain id
of its own (a free one, probed as the orchestrator does). Every process is stopped by its PID, in ``finally``.
No fixed sleeps: every wait is on a condition with a timeout.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from amphi_cli.common import process_running, stop_processes
from amphi_cli.orchestrator.shm import dds_receive_threads as dds_receive_threads  # re-exported for the tests

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
READY_WAIT_S = 60.0


class HarnessError(AssertionError):
    """A condition of a reliability test did not hold (raised as an assertion, with the logs)."""


# ------------------------------------------------------------------------------------------- environment


def free_domain() -> int:
    from amphi_cli import orchestrator

    return orchestrator.pick_domain_id()


def ros_env(domain_id: int | None = None, **extra: str) -> dict[str, str]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env.update(extra)
    return env


def amphi(*args: str) -> list[str]:
    return [sys.executable, "-m", "amphi_cli.main", *args]


alive = process_running  # a running (not zombie) process with this PID


def kill_pid(pid: int) -> None:
    if alive(pid):
        with suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def stop_procs(procs: Sequence[subprocess.Popen[bytes]], grace_s: float = 3.0) -> list[str]:
    """SIGINT (one process at a time), then SIGTERM, then SIGKILL, by PID; returns what had to be forced."""
    ended = stop_processes(procs, grace_s)
    return [f"{pid}:{how.split()[0]}" for pid, how in ended.items() if not how.startswith("SIGINT")]


def wait_for(cond: Callable[[], bool], timeout: float, what: str, fail: Callable[[str], str] = lambda s: s,
             poll: Callable[[], None] | None = None) -> float:
    """Wait until ``cond()``; returns the seconds waited. ``poll`` runs between checks (e.g. spin a node)."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            raise HarnessError(fail(f"timed out after {timeout:g} s waiting for {what}"))
        if poll is not None:
            poll()
        else:
            time.sleep(0.02)
    return time.monotonic() - t0


def scenario_file(tmp: Path, base: str, overrides: dict[str, Any] | None = None, name: str = "scenario.yaml") -> Path:
    """``config/<base>`` with overrides, validated, written where every node can read it."""
    from amphi_formation.scenario import load_scenario

    sc = load_scenario(CONFIG / base, overrides or {})
    path = tmp / name
    path.write_text(yaml.safe_dump(sc.raw, sort_keys=False))
    return path


# ------------------------------------------------------------------------------------- formation metrics


def edge_errors(scenario: Path, positions: np.ndarray) -> np.ndarray:
    """max_l ||(p_head - p_tail) - e^e_l|| per sample (N+1,), metres, from ground truth (no reshapes)."""
    from amphi_formation.scenario import load_scenario

    sc = load_scenario(scenario)
    es = sc.edge_set
    e = positions[:, es.heads] - positions[:, es.tails] - sc.target_edges()[None]
    return np.linalg.norm(e, axis=2).max(axis=1)


def first_time_below(err: np.ndarray, dt: float, tol: float, after_k: int = 0) -> float | None:
    """Sim time (s) from which the error stays below ``tol`` for good, searched after sample ``after_k``."""
    above = np.flatnonzero(err[after_k:] >= tol)
    if len(above) == 0:
        return after_k * dt
    last = after_k + int(above[-1])
    return None if last + 1 >= len(err) else (last + 1) * dt


# --------------------------------------------------------------------------------- amphi run in background


class AmphiRun:
    """``amphi run`` in the background (the orchestrator as users run it)."""

    def __init__(self, tmp: Path, scenario: Path, *args: str, domain_id: int | None = None) -> None:
        self.tmp = tmp
        self.run_dir = tmp / "run"
        self.err_path = tmp / "stderr.txt"
        self.out_path = tmp / "stdout.txt"
        self.domain_id = domain_id if domain_id is not None else free_domain()
        self.json_path = tmp / "summary.json"  # the orchestrator's summary (the sim's, plus restarts, run_dir, ...)
        self.argv = amphi("run", str(scenario), "--domain-id", str(self.domain_id), "--run-dir", str(self.run_dir),
                          "--json", str(self.json_path), *args)
        self.proc: subprocess.Popen[bytes] | None = None
        self.seen_pids: set[int] = set()

    def __enter__(self) -> AmphiRun:
        with self.err_path.open("wb") as err, self.out_path.open("wb") as out:
            self.proc = subprocess.Popen(self.argv, stdout=out, stderr=err, env=ros_env(), cwd=self.tmp)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.kill_all()

    @property
    def err(self) -> str:
        return self.err_path.read_text(errors="replace") if self.err_path.exists() else ""

    @property
    def out(self) -> str:
        return self.out_path.read_text(errors="replace") if self.out_path.exists() else ""

    def pids(self) -> dict[str, int]:
        try:
            pids = json.loads((self.run_dir / "pids.json").read_text())["children"]
        except (OSError, ValueError, KeyError):
            return {}
        self.seen_pids |= set(pids.values())
        return pids

    def failure(self, what: str) -> str:
        logs = []
        for log in sorted((self.run_dir / "logs").glob("*.log")) if (self.run_dir / "logs").exists() else []:
            logs.append(f"--- {log.name}:\n{log.read_text(errors='replace')[-2500:]}")
        return "\n".join([what, "--- amphi run stderr:", self.err[-4000:], *logs])

    def wait_err(self, text: str, timeout: float = READY_WAIT_S) -> float:
        assert self.proc is not None
        proc = self.proc

        def cond() -> bool:
            if text in self.err:
                return True
            if proc.poll() is not None:
                raise HarnessError(self.failure(f"amphi run exited ({proc.returncode}) before {text!r}"))
            return False

        return wait_for(cond, timeout, repr(text), self.failure)

    def wait_ready(self, timeout: float = READY_WAIT_S) -> None:
        self.wait_err("/formation/start sent", timeout)
        self.pids()

    def wait_exit(self, timeout: float) -> int:
        assert self.proc is not None
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise HarnessError(self.failure(f"amphi run still running after {timeout:g} s")) from None

    def kill_all(self) -> None:
        """Last-resort cleanup: SIGKILL ``amphi run`` and every child PID it ever listed, each by PID."""
        self.pids()
        if self.proc is not None and self.proc.poll() is None:
            with suppress(ProcessLookupError):
                self.proc.kill()
            with suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=10)
        for pid in self.seen_pids:
            kill_pid(pid)

    def summary(self) -> dict[str, Any]:
        return json.loads(self.json_path.read_text())


# ------------------------------------------------------------------------- node processes without `amphi run`


class NodeRun:
    """The sim (``autostart``: it sends /formation/start once every robot is ready) and one process per robot,
    each with extra ROS parameters; no orchestrator and no rclpy in this process. For runs that need node
    parameters ``amphi run`` does not expose (injected loss, re-send, publisher checks)."""

    def __init__(self, scenario: Path, run_dir: Path, *, mode: str = "lockstep",
                 sim_params: dict[str, Any] | None = None, robot_params: dict[str, Any] | None = None,
                 per_robot: dict[int, dict[str, Any]] | None = None, domain_id: int | None = None,
                 env: dict[str, str] | None = None, prefix: Callable[[str], list[str]] | None = None) -> None:
        from amphi_formation.scenario import load_scenario
        from amphi_msgs_py import topics
        from amphi_ros.params import node_params, write_params

        self.sc = load_scenario(scenario)
        self.scenario = scenario
        self.run_dir = run_dir
        run_dir.mkdir(parents=True, exist_ok=True)
        self.domain_id = domain_id if domain_id is not None else free_domain()
        self.env = env if env is not None else ros_env(self.domain_id)
        self.prefix = prefix or (lambda name: [])
        params = run_dir / "params"
        self.cmds: dict[str, list[str]] = {}
        sim = {**node_params(scenario, None, mode, run_dir), "autostart": True, "lockstep_timeout_s": 20.0,
               **(sim_params or {})}
        self.cmds["sim"] = ["-m", "amphi_ros.sim_node", "--ros-args", "--params-file",
                            str(write_params(params / "sim.yaml", topics.sim_node(), sim))]
        for i in self.sc.controlled:
            rid = self.sc.ids[i]
            rp = {**node_params(scenario, rid, mode, run_dir), **(robot_params or {}), **(per_robot or {}).get(rid, {})}
            file = write_params(params / f"robot{rid}.yaml", topics.robot_node(rid), rp)
            self.cmds[f"robot{rid}"] = ["-m", "amphi_ros.robot_node", "--ros-args", "--params-file", str(file),
                                        "-r", f"__ns:={topics.robot_namespace(rid)}"]
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.forced: list[str] = []

    def __enter__(self) -> NodeRun:
        try:
            for name, args in self.cmds.items():
                with (self.run_dir / f"{name}.log").open("wb") as log:
                    self.procs[name] = subprocess.Popen([*self.prefix(name), sys.executable, *args], env=self.env,
                                                        stdout=log, stderr=subprocess.STDOUT)
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        from amphi_cli import orchestrator

        owned = orchestrator.shm_owned_by([p.pid for p in self.procs.values() if p.poll() is None])
        self.forced = stop_procs(list(self.procs.values()))
        if self.forced:  # a SIGKILLed participant leaves its /dev/shm files: remove those nobody uses
            orchestrator.remove_stale_shm(set().union(*owned.values()), [p.pid for p in self.procs.values()])

    def failure(self, what: str) -> str:
        text = [what]
        for name, proc in self.procs.items():
            log = self.run_dir / f"{name}.log"
            text.append(f"--- {name} (rc {proc.poll()}):\n{log.read_text(errors='replace')[-2500:]}")
        return "\n".join(text)

    def wait_sim(self, timeout: float) -> None:
        sim = self.procs["sim"]

        def cond() -> bool:
            if sim.poll() is not None:
                return True
            dead = [n for n, p in self.procs.items() if n != "sim" and p.poll() is not None]
            if dead:
                raise HarnessError(self.failure(f"{dead} exited during the run"))
            return False

        wait_for(cond, timeout, "the sim to finish", self.failure)
        if sim.returncode != 0:
            raise HarnessError(self.failure(f"the sim exited with {sim.returncode}"))

    def summary(self) -> dict[str, Any]:
        return json.loads((self.run_dir / "summary.json").read_text())

    def robot_status(self, rid: int, timeout: float = 10.0) -> dict[str, Any]:
        path = self.run_dir / f"robot{rid}.status.json"
        wait_for(path.exists, timeout, f"{path.name}", self.failure)
        return json.loads(path.read_text())


@contextmanager
def observer(domain_id: int, topics_types: dict[str, type] | None = None) -> Iterator[Any]:
    """A node in this process on ``domain_id`` reading /diagnostics (and more topics); yields an object with
    ``values`` (status name -> newest values), ``msgs`` (topic -> list) and ``spin(timeout)``."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from amphi_msgs_py import qos, topics

    class Obs:
        def __init__(self) -> None:
            self.values: dict[str, dict[str, str]] = {}
            self.msgs: dict[str, list[Any]] = {}

    obs = Obs()
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("reliability_observer", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            obs.values[st.name] = {kv.key: kv.value for kv in st.values}

    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, qos.diagnostics_qos())
    for topic, msg_type in (topics_types or {}).items():
        obs.msgs[topic] = []
        profile = qos.clock_qos() if topic == topics.CLOCK else 100
        node.create_subscription(msg_type, topic, obs.msgs[topic].append, profile)
    obs.node = node  # type: ignore[attr-defined]
    obs.spin = lambda timeout=0.05: executor.spin_once(timeout_sec=timeout)  # type: ignore[attr-defined]
    try:
        yield obs
    finally:
        executor.shutdown(timeout_sec=0.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def fastdds_files_of(pids: Sequence[int]) -> list[str]:
    """Fast DDS /dev/shm objects owned by these (live) PIDs."""
    from amphi_cli import orchestrator

    owned = orchestrator.shm_owned_by(pids)
    return sorted(set().union(*owned.values())) if owned else []
