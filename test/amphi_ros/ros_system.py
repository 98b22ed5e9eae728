"""Test harness: a run of the real node processes (sim, robots, optional recorder) on localhost.

The harness plays the orchestrator (docs/ros_protocol.md): it spawns each node with its params file, waits for every
``ready`` status on /diagnostics, publishes the latched /formation/start and waits for the sim to exit. Every
process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the run's own random ``ROS_DOMAIN_ID``; processes are
stopped by PID only (SIGINT, then SIGTERM, then SIGKILL).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Header

from amphi_cli.common import stop_processes
from amphi_cli.orchestrator.dds import fastdds_profile, pick_domain_id, udp_user_data, udp_user_data_address
from amphi_formation.scenario import load_scenario
from amphi_msgs_py import qos, topics
from amphi_msgs_py.convert import start_msg
from amphi_ros.params import node_params, start_time_ns, write_params
from amphi_ros.recorder_node import recorder_command, recorder_params

RECORDER = topics.recorder_node()
SIM = topics.sim_node()


def ros_env(domain_id: int) -> dict[str, str]:
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain_id))


class RosSystem:
    """Spawns the processes of one run; use as a context manager (everything is stopped on exit)."""

    def __init__(self, scenario_file: Path, run_dir: Path, *, mode: str = "lockstep", bag_dir: Path | None = None,
                 extra_subscriptions: dict[str, tuple[type, Callable[[Any], None]]] | None = None,
                 profile_dir: Path | None = None, run_profile: bool = False) -> None:
        """``profile_dir``: run each node under cProfile, writing there; ``run_profile``: give every node the Fast DDS
        profile ``amphi run`` writes for this mode (else Fast DDS's defaults)."""
        self.scenario_file = scenario_file
        self.sc = load_scenario(scenario_file)
        self.run_dir = run_dir
        self.mode = mode
        self.bag_dir = bag_dir
        self.domain_id = pick_domain_id()
        self.env = ros_env(self.domain_id)
        self.states: dict[str, str] = {}
        self.values: dict[str, dict[str, str]] = {}
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: dict[str, Path] = {}
        self._extra = extra_subscriptions or {}
        self._profile_dir = profile_dir
        if run_profile:
            profile = run_dir / "fastdds_profile.xml"
            address = udp_user_data_address("LOCALHOST", self.env) if udp_user_data(mode) else None
            profile.write_text(fastdds_profile(udp_user_data=address))
            self.env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
        self.cmds: dict[str, list[str]] = {}
        params = run_dir / "params"
        self.cmds[SIM] = ["-m", "amphi_ros.sim_node", "--ros-args", "--params-file",
                          str(write_params(params / "sim.yaml", SIM, node_params(scenario_file, None, mode, run_dir)))]
        for i in self.sc.controlled:
            rid = self.sc.ids[i]
            name = topics.robot_node(rid)
            file = write_params(params / f"robot{rid}.yaml", name, node_params(scenario_file, rid, mode, run_dir))
            self.cmds[name] = ["-m", "amphi_ros.robot_node", "--ros-args", "--params-file", str(file),
                               "-r", f"__ns:=/{topics.robot_name(rid)}"]
        if bag_dir is not None:
            file = write_params(params / "recorder.yaml", RECORDER, recorder_params(bag_dir, scenario_file, mode))
            self.cmds[RECORDER] = recorder_command(file)[1:]

    # ---- lifecycle -------------------------------------------------------------------------------------------
    def __enter__(self) -> RosSystem:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = Node("amphi_test_orchestrator", context=self.context)  # amphi_*: may send the start
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, qos.diagnostics_qos())
        for topic, (msg_type, callback) in self._extra.items():
            self.node.create_subscription(msg_type, topic, callback, 1000)
        try:
            for name, args in self.cmds.items():
                self.logs[name] = self.run_dir / f"{name.strip('/').replace('/', '_')}.log"
                stem = name.strip("/").replace("/", "_")
                prefix = ["-m", "cProfile", "-o", str(self._profile_dir / f"{stem}.prof")] if self._profile_dir else []
                with self.logs[name].open("wb") as log:
                    self.procs[name] = subprocess.Popen([sys.executable, *prefix, *args], env=self.env, stdout=log,
                                                        stderr=subprocess.STDOUT)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        try:
            stop_processes(list(self.procs.values()))
        finally:
            self.executor.shutdown(timeout_sec=0.0)
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            self.values[status.name] = values
            if "state" in values:
                self.states[status.name] = values["state"]

    # ---- steps ------------------------------------------------------------------------------------------------
    def failure(self, what: str) -> str:
        text = [what, f"states: {self.states}"]
        for name, proc in self.procs.items():
            log = self.logs[name].read_text(errors="replace")[-3000:] if self.logs[name].exists() else ""
            text.append(f"--- {name} (rc {proc.poll()}):\n{log}")
        return "\n".join(text)

    def spin_until(self, condition: Callable[[], bool], timeout_s: float, what: str,
                   watch: tuple[str, ...] | None = None) -> None:
        """Spin the test node until ``condition()``; fail if the timeout passes or a watched process exits."""
        deadline = time.monotonic() + timeout_s
        watched = [self.procs[n] for n in (watch if watch is not None else tuple(self.procs))]
        while not condition():
            assert time.monotonic() < deadline, self.failure(f"{what}: not after {timeout_s} s")
            assert all(p.poll() is None for p in watched), self.failure(f"{what}: a process exited")
            self.executor.spin_once(timeout_sec=0.05)

    def wait_ready(self, timeout_s: float = 60.0) -> None:
        self.spin_until(lambda: all(self.states.get(n) == "ready" for n in self.cmds), timeout_s, "ready")

    def start(self) -> None:
        self.start_pub = self.node.create_publisher(Header, topics.START, qos.latched_qos())
        self.start_pub.publish(start_msg(start_time_ns(self.mode, 1.0, time.time_ns()), self.sc.name))

    def wait_sim(self, timeout_s: float = 120.0) -> None:
        others = tuple(n for n in self.procs if n != SIM)
        self.spin_until(lambda: self.procs[SIM].poll() is not None, timeout_s, "the sim finishing", others)
        assert self.procs[SIM].returncode == 0, self.failure(f"the sim exited with {self.procs[SIM].returncode}")

    def stop(self, *names: str) -> dict[str, int | None]:
        """Stop these processes (SIGINT first); returns their exit statuses."""
        stop_processes([self.procs[n] for n in names])
        return {n: self.procs[n].returncode for n in names}

    def kill(self, name: str) -> None:
        proc = self.procs[name]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


def read_summary(run_dir: Path) -> dict[str, Any]:
    return json.loads((run_dir / "summary.json").read_text())
