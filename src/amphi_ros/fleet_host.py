"""Fleet mode: several robot nodes in one process, spun by one executor (``amphi run --robots-per-process K``),
optionally with the sim node as well (``amphi run --single-process``).

    python -m amphi_ros.fleet_host --robots 1,2,3 [--scenario S] --ros-args --params-file robot1.yaml ...
    python -m amphi_ros.fleet_host --sim --robots 1-3 --scenario S --ros-args --params-file sim.yaml ...

Each robot is the same ``amphi_ros.robot_node.RobotNode`` as in a process of its own: node ``robot`` in namespace
``/robot{i}``, the same topics, QoS and diagnostics, its parameters from the params-file section of its fully
qualified name (``/robot{i}/robot``), so the wire contract and the results are those of process-per-robot (a
lockstep run equals ``amphi_sim.engine.run_batch`` either way). What changes is the cost: one Python interpreter,
one DDS participant and one wait set for K robots instead of K of each. On this project's 2-core machines that is
what lets a large fleet hold its control rate (scripts/bench/bench_fleet.py), and a lockstep round where all of
a host's robots answer in one wake-up is cheaper than K processes waking one after the other.

With ``--sim`` the process also hosts the sim node (its parameters from the ``/sim`` section) and ends when the sim
does, with its exit status: a whole run in one process, the layout ROS 2 calls composition. Every message still
goes through DDS (recorders and Foxglove see the same topics), but Fast DDS delivers within the process without the
cross-process wake-ups of a lockstep round. How much that gains depends on the machine (scripts/bench/bench_lockstep.py,
paper_tuned): on an Intel Xeon VM, where the wake-ups bound the round, 15.8-17.3x against 7.1-7.4x with a process per
robot; on an AMD EPYC VM, where the CPU per sample does, no faster: 5.7-7.4x against 6.6-8.1x (README,
"Performance").

The scenario is loaded once (``--scenario``, else the first robot's ``scenario_file`` parameter) and shared by the
nodes; ``--mode`` overrides their ``mode`` parameter. Remote events between robots of the same host go through
DDS like any other (Fast DDS delivers them inside the process). Errors in the scenario or parameters: one line
``error: <field>: <reason>`` on stderr, exit 2. SIGINT/SIGTERM: every node is destroyed, exit 0.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from amphi_formation.scenario import Scenario, ScenarioError, load_scenario
from amphi_ros.executor import make_executor, profile_path, profiled
from amphi_ros.node_fini import destroy_node
from amphi_ros.params import MODES
from amphi_ros.robot_node import RobotNode
from amphi_ros.runtime import notify_interrupted, shutdown_rclpy, spin_until_finished

PROFILE_NAME = "fleet_host"  # AMPHI_PROFILE_DIR: <dir>/fleet_host_<first id>.prof


def parse_ids(text: str) -> list[int]:
    """``"1,2,5-7"`` -> [1, 2, 5, 6, 7] (positive, unique, in the given order). ValueError otherwise."""
    ids: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            first, last = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise ValueError(f"robots: expected ids like 1,2,5-7, got {text!r}") from None
        if first < 1 or last < first:
            raise ValueError(f"robots: bad id range {part!r} in {text!r}")
        ids += range(first, last + 1)
    if not ids:
        raise ValueError("robots: no robot id given")
    if len(set(ids)) != len(ids):
        raise ValueError(f"robots: an id appears twice in {text!r}")
    return ids


def format_ids(ids: Sequence[int]) -> str:
    """The inverse of :func:`parse_ids` for a sorted run of ids: [1, 2, 3, 7] -> ``"1-3,7"``."""
    out: list[str] = []
    i = 0
    ids = list(ids)
    while i < len(ids):
        j = i
        while j + 1 < len(ids) and ids[j + 1] == ids[j] + 1:
            j += 1
        out.append(str(ids[i]) if i == j else f"{ids[i]}-{ids[j]}")
        i = j + 1
    return ",".join(out)


def build_nodes(ids: Sequence[int], scenario: Scenario | None = None, mode: str | None = None,
                scenario_file: str | None = None) -> list[RobotNode]:
    """The robot nodes of ``ids`` in the current rclpy context (destroyed again if one of them fails)."""
    nodes: list[RobotNode] = []
    try:
        if scenario is None and scenario_file:
            scenario = load_scenario(scenario_file)
        for rid in ids:
            node = RobotNode(scenario, rid, mode)
            scenario = node.scenario  # the first node loaded it from its parameter: share it
            nodes.append(node)
    except BaseException:
        for node in nodes:
            node.destroy_node()
        raise
    return nodes


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m amphi_ros.fleet_host", description=__doc__.split("\n\n")[0])
    p.add_argument("--robots", required=True, metavar="IDS", help="robot ids to host, e.g. 1,2,3 or 1-12")
    p.add_argument("--scenario", metavar="FILE", help="scenario YAML (default: the first robot's scenario_file "
                   "parameter)")
    p.add_argument("--mode", choices=MODES, help="override the robots' (and the sim's) mode parameter")
    p.add_argument("--sim", action="store_true", help="also host the sim node; exit when it finishes")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m amphi_ros.fleet_host --robots IDS [--scenario S] [--mode M] --ros-args ...``."""
    args_all = list(sys.argv if argv is None else ["fleet_host", *argv])
    opts = _parser().parse_args(remove_ros_args(args_all)[1:])
    try:
        ids = parse_ids(opts.robots)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rclpy.init(args=args_all)
    nodes: list[Node] = []
    executor: Any = None
    try:
        try:
            try:
                scenario = load_scenario(opts.scenario) if opts.scenario else None
                if opts.sim:
                    from amphi_ros.sim_node import SimNode

                    sim = SimNode(scenario, opts.mode)
                    nodes.append(sim)
                    scenario = sim.scenario
                nodes += build_nodes(ids, scenario, opts.mode)
            except (ScenarioError, ValueError) as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
            executor = make_executor(nodes)
            path = profile_path(f"{PROFILE_NAME}_{'sim' if opts.sim else ids[0]}")
            # robots run until stopped; with the sim, the process ends with it
            finishing = nodes[:1] if opts.sim else nodes
            return profiled(lambda: spin_until_finished(executor, finishing), path)  # type: ignore[arg-type]
        except Exception:
            if rclpy.ok():
                raise
            raise ExternalShutdownException from None  # a call that raced the context's shutdown by SIGINT/SIGTERM
    except (KeyboardInterrupt, ExternalShutdownException):  # outside: SIGINT's KeyboardInterrupt may come in there
        for node in nodes:
            notify_interrupted(node)  # the sim writes what it has run
        return 0
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=0.0)
        for node in nodes:
            destroy_node(node)  # the last one deletes the DDS participant, without the GIL
        shutdown_rclpy()


if __name__ == "__main__":
    sys.exit(main())
