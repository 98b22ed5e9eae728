"""The thruster layer measured: allocation on a table of commands, a long run against the fake motor controller, the
watchdog and e-stop reaction times (docs/thrusters.md), and both with the robot node frozen beside it
(docs/reliability.md "The robot node and the thruster layer on one board").

    python scripts/bench/bench_thrusters.py allocation
    python scripts/bench/bench_thrusters.py soak --minutes 10
    python scripts/bench/bench_thrusters.py reaction --trials 20
    python scripts/bench/bench_thrusters.py frozen --trials 5     # needs gdb: the robot node frozen beside the layer

``soak`` and ``reaction`` run real ``amphi thrusters --arm`` processes (one per robot, LOCALHOST discovery, a free
domain id), each writing to its own fake motor controller on a pseudo-terminal (amphi_thrusters.fake) that decodes
and checks every frame; this script's own node publishes ``cmd_vel`` and ``/formation/stop`` (the message
``amphi stop`` sends). Times are taken on this machine's monotonic clock: the publish in this process, the arrival
of the frame at the fake controller (both here).
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from _common import REPO, add_src_to_path, format_table, machine_info, machine_line, scratch_dir, write_results

add_src_to_path()

import numpy as np  # noqa: E402

SCENARIO = REPO / "config" / "drag_triangle.yaml"
PERIOD_S = 0.02


# ---------------------------------------------------------------------------------------------------- allocation
COMMANDS = [  # (label, vx, vy, yaw rate) body frame, m/s and rad/s
    ("stop", 0.0, 0.0, 0.0), ("slow ahead", 0.2, 0.0, 0.0), ("ahead 0.6", 0.6, 0.0, 0.0),
    ("diagonal 0.5", 0.3536, 0.3536, 0.0), ("left 0.6", 0.0, 0.6, 0.0), ("back-right 0.4", -0.2828, -0.2828, 0.0),
    ("turn only", 0.0, 0.0, 1.0), ("ahead + turn", 0.5, 0.0, 2.0), ("ahead 1.0 (limit 1.06)", 1.0, 0.0, 0.0),
    ("ahead 1.5 (beyond)", 1.5, 0.0, 0.0), ("diagonal 1.0 (limit 0.75)", 0.7071, 0.7071, 0.0),
    ("30° 2.0 (beyond)", 1.7321, 1.0, 0.0), ("-100° 3.0 (beyond)", -0.5209, -2.9544, 0.0),
    ("beyond + turn", 2.0, 1.0, 5.0),
]


def allocation(args: argparse.Namespace) -> int:
    from amphi_formation.scenario import load_scenario
    from amphi_formation.thrusters import Allocator

    sc = load_scenario(SCENARIO)
    spec = sc.thrusters(1)
    assert spec is not None
    alloc = Allocator(spec)
    rows: list[dict[str, Any]] = []
    for label, vx, vy, wz in COMMANDS:
        w = spec.wrench(np.array([vx, vy, 0.0]), wz)
        t = time.perf_counter()
        for _ in range(args.repeats):
            a = alloc.allocate(w)
        us = (time.perf_counter() - t) / args.repeats * 1e6
        err = float(np.linalg.norm(a.wrench - w))
        dir_err = _direction_error_deg(a.wrench[:2], w[:2])
        rows.append({"command": label, "vx": vx, "vy": vy, "wz": wz, "speed": math.hypot(vx, vy),
                     "thrust": " ".join(f"{f:.2f}" for f in a.thrust), "scale": a.scale,
                     "held_speed": a.scale * math.hypot(vx, vy), "wrench_err": err,
                     "rel_err": err / float(np.linalg.norm(w)) if np.linalg.norm(w) > 0 else 0.0,
                     "dir_err_deg": dir_err, "yaw_ratio_err": _ratio_error(a.wrench, w), "us": us,
                     "bounds_ok": bool(np.all(a.thrust >= spec.lo - 1e-9) and np.all(a.thrust <= spec.hi + 1e-9))})
    cols = [("command", "command", ""), ("speed", "|v| [m/s]", ".2f"), ("wz", "ωz [rad/s]", ".1f"),
            ("thrust", "thrusts f1..f4 [N]", ""), ("scale", "scale s", ".3f"), ("held_speed", "held |v|", ".3f"),
            ("rel_err", "‖Bf−w‖/‖w‖", ".2e"), ("dir_err_deg", "direction err [°]", ".1e"),
            ("bounds_ok", "0≤f≤3 N", ""), ("us", "µs/alloc", ".0f")]
    info = machine_info()
    print(f"allocation, {spec.k} jets of drag_triangle (robot 1), w = (c vx, c vy, cψ ωz), c = {spec.drag} N/(m/s); "
          f"{machine_line(info)}")
    print(format_table(rows, cols))
    print("\nrelative wrench error ‖Bf − w‖/‖w‖ = 1 − s when saturated (the command is scaled along its direction); "
          "command: python scripts/bench/bench_thrusters.py allocation")
    print(f"results: {write_results('bench_thrusters_allocation', rows, info)}")
    return 0


def _direction_error_deg(got: np.ndarray, want: np.ndarray) -> float:
    if float(np.linalg.norm(want)) == 0.0 or float(np.linalg.norm(got)) == 0.0:
        return 0.0
    c = float(np.dot(got, want) / (np.linalg.norm(got) * np.linalg.norm(want)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def _ratio_error(got: np.ndarray, want: np.ndarray) -> float:
    """How far the achieved wrench is from a positive multiple of the wanted one (0: exactly s·w)."""
    n = float(np.dot(want, want))
    if n == 0.0:
        return 0.0
    s = float(np.dot(got, want)) / n
    return float(np.linalg.norm(got - s * want) / math.sqrt(n))


# ---------------------------------------------------------------------------------------------------- ROS rig
class Rig:
    """Thruster node processes (robots ``ids``), each with a fake controller, and this script's publisher node."""

    def __init__(self, ids: list[int], watchdog_s: float, log_dir: Path, robot_nodes: bool = True,
                 thruster_env: dict[str, str] | None = None) -> None:
        import rclpy
        from geometry_msgs.msg import TwistStamped
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Header

        from amphi_cli.orchestrator.dds import pick_domain_id
        from amphi_msgs_py import qos, topics
        from amphi_thrusters.fake import FakeMotorController

        self.ids, self.watchdog_s = ids, watchdog_s
        self.domain = pick_domain_id()
        self.env = env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(self.domain),
                              PYTHONPATH=str(REPO / "src"), PYTHONUNBUFFERED="1")
        self.fakes = {i: FakeMotorController(4, 3.0).__enter__() for i in ids}
        self.procs: list[subprocess.Popen[bytes]] = []
        amphi = [sys.executable, "-m", "amphi_cli.main"]
        for i in ids:
            log = (log_dir / f"thrusters{i}.log").open("wb")
            self.procs.append(subprocess.Popen(
                [*amphi, "thrusters", "--scenario", str(SCENARIO), "--id", str(i), "--port", self.fakes[i].port,
                 "--arm", "--period", str(PERIOD_S), "--watchdog", str(watchdog_s)],
                env={**env, **(thruster_env or {})}, stdout=log, stderr=subprocess.STDOUT))
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(args=[], context=self.context, domain_id=self.domain)
        self.node = rclpy.create_node("amphi_bench_thrusters", context=self.context)  # amphi_*: may send the stop
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.topics, self.TwistStamped, self.Header = topics, TwistStamped, Header
        # a thruster layer takes cmd_vel only from its robot's node: one node per robot, named as the robot's
        # (robot_nodes False: the caller runs them in processes of its own)
        self.robots = [rclpy.create_node(topics.ROBOT_NODE_NAME, namespace=topics.robot_namespace(i),
                                         context=self.context) for i in ids] if robot_nodes else []
        self.cmd_pubs = {i: r.create_publisher(TwistStamped, topics.cmd_vel_topic(i), qos.cmd_qos())
                         for i, r in zip(ids if robot_nodes else [], self.robots, strict=True)}
        self.stop_pub = self.node.create_publisher(Header, topics.STOP, qos.latched_qos())

    def wait_matched(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not all(p.get_subscription_count() >= 1 for p in (*self.cmd_pubs.values(), self.stop_pub)):
            if time.monotonic() > deadline or any(p.poll() is not None for p in self.procs):
                raise RuntimeError("thruster nodes did not come up (see the logs)")
            self.executor.spin_once(timeout_sec=0.05)

    def command(self, vx: float, vy: float, wz: float = 0.0) -> None:
        from amphi_msgs_py.convert import ns_to_stamp

        self.last_command_t = time.monotonic()
        for i, pub in self.cmd_pubs.items():
            msg = self.TwistStamped()
            msg.header.stamp = ns_to_stamp(time.time_ns())
            msg.header.frame_id = self.topics.base_frame(i)
            msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z = vx, vy, wz
            pub.publish(msg)

    def stop(self, stopped: bool) -> float:
        from amphi_msgs_py.convert import stop_msg

        t = time.monotonic()
        self.stop_pub.publish(stop_msg(time.time_ns(), stopped))
        return t

    def close(self) -> None:
        from amphi_cli.common import stop_processes

        try:
            stop_processes(self.procs)
        finally:
            for f in self.fakes.values():
                f.close()
            self.executor.shutdown(timeout_sec=0.0)
            self.node.destroy_node()
            for r in self.robots:
                r.destroy_node()
            self.rclpy.try_shutdown(context=self.context)


def _drive(rig: Rig, seconds: float, rate_hz: float, t0: float, steady: bool = False) -> None:
    """Commands at ``rate_hz`` for ``seconds``: a slowly turning direction, speeds 0..1.5 m/s (some beyond the jets);
    ``steady``: 0.5 m/s ahead (never zero thrust)."""
    period = 1.0 / rate_hz
    nxt = time.monotonic()
    end = nxt + seconds
    while (now := time.monotonic()) < end:
        if now >= nxt:
            t = now - t0
            speed = 0.5 if steady else 0.75 + 0.75 * math.sin(0.31 * t)
            heading = 0.0 if steady else 0.2 * t
            yaw_rate = 0.0 if steady else 0.5 * math.sin(0.7 * t)
            rig.command(speed * math.cos(heading), speed * math.sin(heading), yaw_rate)
            nxt += period
        rig.executor.spin_once(timeout_sec=max(0.0, min(0.005, nxt - time.monotonic())))


# ---------------------------------------------------------------------------------------------------- soak
def soak(args: argparse.Namespace) -> int:
    log_dir = scratch_dir("bench-thrusters-")
    rig = Rig([1], args.watchdog, log_dir)
    info = machine_info()
    t_start = time.monotonic()
    events: dict[str, int] = {"stops": 0, "watchdog_gaps": 0}
    try:
        rig.wait_matched()
        fake = rig.fakes[1]
        end = t_start + args.minutes * 60.0
        cycle = 0
        while time.monotonic() < end:
            _drive(rig, min(20.0, end - time.monotonic()), 20.0, t_start)
            cycle += 1
            if cycle % 3 == 1:  # an e-stop and a resume
                rig.stop(True)
                _drive(rig, 1.0, 20.0, t_start)
                rig.stop(False)
                events["stops"] += 1
            elif cycle % 3 == 2:  # commands stop for a while: the watchdog
                gap_end = time.monotonic() + 2 * args.watchdog + 0.2
                while time.monotonic() < gap_end:
                    rig.executor.spin_once(timeout_sec=0.01)
                events["watchdog_gaps"] += 1
        wall = time.monotonic() - t_start
        time.sleep(0.2)
        summary = fake.summary()
        frames = fake.snapshot()
    finally:
        rig.close()
    kinds = {k: sum(1 for r in frames if r.frame.kind == k) for k in (1, 2, 3)}
    row = {"minutes": round(wall / 60.0, 2), **summary, "thrust": kinds[1], "arm": kinds[2], "disarm": kinds[3],
           "frame_rate_hz": round(summary["thrust_frames"] / wall, 2), **events,
           "max_gap_ms": round(1e3 * max(b.t_mono - a.t_mono for a, b in itertools.pairwise(frames[1:])), 1),
           "startup_gap_ms": round(1e3 * (frames[1].t_mono - frames[0].t_mono), 1) if len(frames) > 1 else None,
           "gaps_over_100ms": sum(1 for a, b in itertools.pairwise(frames[1:]) if b.t_mono - a.t_mono > 0.1),
           "load_end": round(os.getloadavg()[0], 2), "violation_list": rig.fakes[1].counters.violations[:10]}
    cols = [("minutes", "minutes", ""), ("frames", "frames", ""), ("thrust", "THRUST", ""), ("arm", "ARM", ""),
            ("disarm", "DISARM", ""), ("crc_errors", "CRC errors", ""), ("format_errors", "format errors", ""),
            ("seq_errors", "seq errors", ""), ("violations", "check violations", ""),
            ("frame_rate_hz", "THRUST/s", ".2f"), ("max_gap_ms", "max gap [ms]", ".1f"),
            ("gaps_over_100ms", "gaps > 100 ms", ""), ("startup_gap_ms", "ARM->1st [ms]", ".0f"),
            ("load_end", "load at end", ".2f"), ("stops", "e-stops", ""),
            ("watchdog_gaps", "watchdog gaps", "")]
    print(f"soak: amphi thrusters --arm (period {PERIOD_S} s, watchdog {args.watchdog} s) -> fake motor controller "
          f"on a pty, cmd_vel at 20 Hz; {machine_line(info)}")
    print(format_table([row], cols))
    print(f"command: python scripts/bench/bench_thrusters.py soak --minutes {args.minutes:g}")
    print(f"results: {write_results('bench_thrusters_soak', [row], info)}")
    return 0 if summary["crc_errors"] == 0 and summary["seq_errors"] == 0 and summary["violations"] == 0 else 1


# ---------------------------------------------------------------------------------------------------- reaction
def _watchdog_zero(frame: Any) -> bool:
    """The watchdog's zero frame (its flag set)."""
    from amphi_thrusters import protocol

    return frame.kind == protocol.THRUST and not any(frame.thrust) and bool(frame.flags & protocol.FLAG_WATCHDOG)


def _stop_zero(frame: Any) -> bool:
    """The e-stop's zero frame (its flag set) or its DISARM."""
    from amphi_thrusters import protocol

    return frame.kind == protocol.DISARM or (frame.kind == protocol.THRUST and not any(frame.thrust)
                                             and bool(frame.flags & protocol.FLAG_ESTOP))


def _live(frame: Any) -> bool:
    return frame.kind == 1 and any(frame.thrust)


def reaction(args: argparse.Namespace) -> int:
    log_dir = scratch_dir("bench-thrusters-")
    ids = [1, 2, 3]
    rig = Rig(ids, args.watchdog, log_dir)
    info = machine_info()
    watchdog: list[float] = []
    estop: list[float] = []
    try:
        rig.wait_matched()
        t0 = time.monotonic()
        for _ in range(args.trials):
            # the watchdog: commands at 50 Hz, then none; the time from the last command's publish to zero thrust
            _drive(rig, 0.6, 50.0, t0, steady=True)
            assert all(_live(f.snapshot()[-1].frame) for f in rig.fakes.values())
            t_last = rig.last_command_t  # the last publish
            since = {i: len(f.snapshot()) for i, f in rig.fakes.items()}
            zeros = [f.wait_for(_watchdog_zero, 3.0, since[i]) for i, f in rig.fakes.items()]
            watchdog += [(z.t_mono - t_last) if z else math.inf for z in zeros]
            # the e-stop while commands keep coming: publish -> every controller has zero thrust
            _drive(rig, 0.6, 50.0, t0, steady=True)
            since = {i: len(f.snapshot()) for i, f in rig.fakes.items()}
            t_pub = rig.stop(True)
            zeros = [f.wait_for(_stop_zero, 3.0, since[i]) for i, f in rig.fakes.items()]
            estop.append(max((z.t_mono - t_pub) if z else math.inf for z in zeros))
            _drive(rig, 0.3, 50.0, t0, steady=True)
            rig.stop(False)
        violations = sum(len(f.counters.violations) for f in rig.fakes.values())
        crc = sum(f.decoder.crc_errors for f in rig.fakes.values())
    finally:
        rig.close()
    w, e = np.array(watchdog), np.array(estop)
    beyond = w - args.watchdog
    rows = [
        {"what": f"watchdog: last cmd_vel -> zero thrust (timeout {args.watchdog:g} s), per robot",
         "n": len(w), "p50_ms": 1e3 * np.median(w), "max_ms": 1e3 * w.max(), "limit_ms": None, "ok": None},
        {"what": "  ... beyond the timeout", "n": len(w), "p50_ms": 1e3 * np.median(beyond),
         "max_ms": 1e3 * beyond.max(), "limit_ms": 2e3 * PERIOD_S, "ok": bool(beyond.max() <= 2 * PERIOD_S)},
        {"what": "e-stop: /formation/stop published -> every jet of robots 1-3 zero", "n": len(e),
         "p50_ms": 1e3 * np.median(e), "max_ms": 1e3 * e.max(), "limit_ms": 2e3 * PERIOD_S,
         "ok": bool(e.max() <= 2 * PERIOD_S)},
    ]
    cols = [("what", "reaction", ""), ("n", "n", ""), ("p50_ms", "p50 [ms]", ".1f"), ("max_ms", "max [ms]", ".1f"),
            ("limit_ms", "≤ 2 periods [ms]", ".0f"), ("ok", "met", "")]
    print(f"reaction times, 3 thruster nodes (period {PERIOD_S} s) with fake controllers, {args.trials} trials; "
          f"frames with CRC errors {crc}, check violations {violations}; {machine_line(info)}")
    print(format_table(rows, cols))
    print(f"command: python scripts/bench/bench_thrusters.py reaction --trials {args.trials}")
    extra = {"crc_errors": crc, "violations": violations}
    print(f"results: {write_results('bench_thrusters_reaction', rows, info, extra)}")
    return 0

# ---------------------------------------------------------------------------------------------------- frozen
def publisher(args: argparse.Namespace) -> int:
    """(A child of ``frozen``.) Robot ``args.id``'s node stand-in in a process of its own: a node named as the robot's
    node publishing ``cmd_vel`` 0.5 m/s ahead at 50 Hz from a timer, with Fast DDS's default transports, as
    ``amphi robot`` started by hand on a robot board has them."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.executors import ExternalShutdownException

    from amphi_msgs_py import qos, topics
    from amphi_msgs_py.convert import ns_to_stamp

    rclpy.init(args=[])
    node = rclpy.create_node(topics.ROBOT_NODE_NAME, namespace=topics.robot_namespace(args.id))
    pub = node.create_publisher(TwistStamped, topics.cmd_vel_topic(args.id), qos.cmd_qos())

    def tick() -> None:
        msg = TwistStamped()
        msg.header.stamp = ns_to_stamp(time.time_ns())
        msg.header.frame_id = topics.base_frame(args.id)
        msg.twist.linear.x = 0.5
        pub.publish(msg)

    node.create_timer(1.0 / 50.0, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _user_shm_port(pid: int) -> int | None:
    """The user-data shared-memory port process ``pid`` listens on, or None."""
    from amphi_cli.orchestrator.shm import FLOW_PORTS, shm_listening_ports

    return next((port for port in shm_listening_ports(pid) if port not in FLOW_PORTS), None)


def _mapping(pid: int, port: int) -> tuple[str, str] | None:
    """Where process ``pid`` maps shared-memory port ``port``'s file: (start, end) as hex."""
    for line in Path(f"/proc/{pid}/maps").read_text().splitlines():
        if line.endswith(f"fastrtps_port{port}"):
            lo, hi = line.split()[0].split("-")
            return f"0x{lo}", f"0x{hi}"
    return None


def _freeze(pid: int, seconds: float, inside: tuple[str, str] | None, out: Path) -> subprocess.Popen[bytes]:
    """gdb stops process ``pid`` for ``seconds``: at once (``inside`` None), or when one of its threads releases a
    mutex in the address range ``inside``, i.e. while it still holds it (as in scripts/repro_frozen_listener.sh:
    libc's symbols only, so the freeze starts within a fraction of a second)."""
    cmd = ["gdb", "-p", str(pid), "-batch", "-nx", "-ex", "set pagination off"]
    if inside is not None:
        lo, hi = inside
        cmd[5:5] = ["-iex", "set auto-solib-add off"]
        cmd += ["-ex", "sharedlibrary libc.so",
                "-ex", f"break pthread_mutex_unlock if (unsigned long)$rdi >= {lo} && (unsigned long)$rdi < {hi}",
                "-ex", "continue"]
    # the wall time the freeze began at (the fake controller stamps frames with time.time() too)
    cmd += ["-ex", "shell date +FROZEN_AT=%s.%N", "-ex", f"shell sleep {seconds}", "-ex", "delete", "-ex", "detach"]
    return subprocess.Popen(cmd, stdout=out.open("wb"), stderr=subprocess.STDOUT)


def _frozen_at(gdb_output: Path) -> float:
    """The wall time (s) ``_freeze``'s gdb printed when the freeze began, NaN if it did not."""
    for line in gdb_output.read_text(errors="replace").splitlines():
        if line.startswith("FROZEN_AT="):
            return float(line.split("=", 1)[1])
    return math.nan


def frozen(args: argparse.Namespace) -> int:
    """The robot node frozen on a robot board: does the thruster layer still stop the jets, and does a stop from the
    same host still come through? Robot 1's node stand-in (``publisher``, a process of its own, Fast DDS's default
    transports) is frozen by gdb for ``--freeze`` s, alternately inside the interprocess mutex of the thruster layer's
    shared-memory port (where a SIGSTOP, or a crash under a debugger, can land) and at a random point. During each
    freeze this script publishes ``/formation/stop`` (default transports, this host) once the watchdog's zero frame is
    in. Twice: the thruster layer with Fast DDS's default transports (a shared-memory port, as before 12-18), and with
    the profile ``amphi thrusters`` writes (user data over UDP only)."""
    from amphi_cli.orchestrator.dds import fastdds_profile

    if subprocess.run(["which", "gdb"], capture_output=True).returncode != 0:
        print("frozen: needs gdb", file=sys.stderr)
        return 2
    log_dir = scratch_dir("bench-thrusters-")
    before = log_dir / "default_profile.xml"
    before.write_text(fastdds_profile())  # the run's profile without the UDP-only locator: Fast DDS's transports
    info = machine_info()
    configs = [("default transports (before)", {"FASTRTPS_DEFAULT_PROFILES_FILE": str(before)}),
               ("amphi thrusters' profile", {})]
    trials: list[dict[str, Any]] = []
    ports: dict[str, int | None] = {}
    alive = True
    for config, thruster_env in configs:
        ports[config], ok = _frozen_trials(args, log_dir / config.split()[0], thruster_env, config, trials)
        alive = alive and ok
    rows = []
    for config, _ in configs:
        for mode in ("in the port's mutex", "at a random point"):
            t = [x for x in trials if x["config"] == config and x["mode"] == mode]
            if not t:
                rows.append({"config": config, "mode": mode + ": no shared-memory port to hold", "n": 0})
                continue
            w, p_, s_ = (np.array([x[k] for x in t]) for k in ("watchdog_ms", "publish_ms", "stop_ms"))
            rows.append({"config": config, "mode": mode, "n": len(t), "watchdog_p50": np.median(w),
                         "watchdog_max": w.max(), "publish_p50": np.median(p_), "publish_max": p_.max(),
                         "stop_p50": np.median(s_), "stop_max": s_.max()})
    cols = [("config", "thruster layer", ""), ("mode", "robot node frozen", ""), ("n", "n", ""),
            ("watchdog_p50", "gdb started -> watchdog zero p50 [ms]", ".0f"), ("watchdog_max", "max", ".0f"),
            ("publish_p50", "stop: publish() returned p50 [ms]", ".1f"), ("publish_max", "max", ".1f"),
            ("stop_p50", "stop published -> DISARM p50 [ms]", ".1f"), ("stop_max", "max", ".1f")]
    print(f"robot node stand-in frozen {args.freeze:g} s beside robot 1's thruster layer (watchdog "
          f"{args.watchdog:g} s, period {PERIOD_S} s) on this host; the stop from this process during each freeze; "
          f"the thruster layer's shared-memory user port: {ports}; every process alive after: {alive}; "
          f"{machine_line(info)}")
    print(format_table(rows, cols))
    print("gdb stops the stand-in as it attaches (~0.1 s after it starts), so 'gdb started -> watchdog zero' is the "
          "watchdog's timeout plus the attach")
    print(f"command: python scripts/bench/bench_thrusters.py frozen --trials {args.trials} --freeze {args.freeze:g}")
    extra = {"trials": trials, "alive": alive, "shm_ports": ports}
    print(f"results: {write_results('bench_thrusters_frozen', rows, info, extra)}")
    return 0


def _frozen_trials(args: argparse.Namespace, log_dir: Path, thruster_env: dict[str, str], config: str,
                   trials: list[dict[str, Any]]) -> tuple[int | None, bool]:
    """``frozen``'s trials for one thruster layer configuration, appended to ``trials``: (the thruster layer's
    shared-memory user port or None, whether every process was alive at the end)."""
    import threading

    log_dir.mkdir(parents=True, exist_ok=True)
    rig = Rig([1], args.watchdog, log_dir, robot_nodes=False, thruster_env=thruster_env)
    pub = subprocess.Popen([sys.executable, __file__, "publisher", "--id", "1"], env=rig.env,
                           stdout=(log_dir / "publisher.log").open("wb"), stderr=subprocess.STDOUT)
    fake = rig.fakes[1]
    try:
        rig.wait_matched()
        if fake.wait_for(_live, 60.0, 0) is None:
            raise RuntimeError(f"no thrust from the publisher's commands (see {log_dir})")
        port = _user_shm_port(rig.procs[0].pid)
        inside = None if port is None else _mapping(pub.pid, port)
        for trial in range(2 * args.trials):
            in_mutex = trial % 2 == 0
            if in_mutex and inside is None:
                continue
            since = len(fake.snapshot())
            started = time.time()
            gdb = _freeze(pub.pid, args.freeze, inside if in_mutex else None, log_dir / f"gdb{trial}.txt")
            zero = fake.wait_for(_watchdog_zero, args.freeze + 5.0, since)
            returned: list[float] = []
            t_pub = time.monotonic()

            def send(out: list[float] = returned) -> None:
                rig.stop(True)
                out.append(time.monotonic())

            sender = threading.Thread(target=send, daemon=True)
            sender.start()  # in a thread: the publish itself may wait on the port's mutex
            stopped = fake.wait_for(_stop_zero, args.freeze + 5.0, len(fake.snapshot()))
            gdb.wait(timeout=args.freeze + 30.0)
            sender.join(timeout=10.0)
            trials.append({"config": config, "mode": "in the port's mutex" if in_mutex else "at a random point",
                           "watchdog_ms": 1e3 * (zero.t_wall - started) if zero else math.inf,
                           "publish_ms": 1e3 * (returned[0] - t_pub) if returned else math.inf,
                           "stop_ms": 1e3 * (stopped.t_mono - t_pub) if stopped else math.inf,
                           "frozen_at_s": _frozen_at(log_dir / f"gdb{trial}.txt") - started})
            rig.stop(False)
            if fake.wait_for(_live, 10.0) is None:
                raise RuntimeError(f"no thrust after the resume (see {log_dir})")
        alive = rig.procs[0].poll() is None and pub.poll() is None
    finally:
        if pub.poll() is None:
            pub.send_signal(2)
            try:
                pub.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pub.kill()
        rig.close()
    return port, alive


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="what", required=True)
    a = sub.add_parser("allocation")
    a.add_argument("--repeats", type=int, default=200)
    s = sub.add_parser("soak")
    s.add_argument("--minutes", type=float, default=10.0)
    s.add_argument("--watchdog", type=float, default=0.25)
    r = sub.add_parser("reaction")
    r.add_argument("--trials", type=int, default=20)
    r.add_argument("--watchdog", type=float, default=0.25)
    f = sub.add_parser("frozen")
    f.add_argument("--trials", type=int, default=5, help="freezes of each kind")
    f.add_argument("--freeze", type=float, default=2.0, help="seconds each freeze lasts")
    f.add_argument("--watchdog", type=float, default=0.25)
    c = sub.add_parser("publisher")
    c.add_argument("--id", type=int, default=1)
    args = p.parse_args()
    return {"allocation": allocation, "soak": soak, "reaction": reaction, "frozen": frozen,
            "publisher": publisher}[args.what](args)


if __name__ == "__main__":
    raise SystemExit(main())
