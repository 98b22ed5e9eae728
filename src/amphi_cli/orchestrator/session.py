"""One ``amphi run`` from validation to the summary: start, the supervising main loop, the end and the cleanup.

The main loop (:class:`_MainLoop`, every SPIN_PERIOD_S at least) spins the orchestrator's node, notes which Fast
DDS objects the children own, reacts to a signal, to children that exited (the sim's normal end; a robot restarted
with backoff in realtime, ``--restart``; anything else ends the run) and, until the start, to readiness; then it
shows progress. Exit status: 0 when the sim finished and wrote its summary, ``EXIT_INTRUDER`` (5) when it did but a
node that is not of the run published on one of its guarded topics (every intruder is in ``extra.intruders``), 1
when a child died (named with its last log lines) or not every node became ready in time, 130/143 on
SIGINT/SIGTERM, always after every child was stopped (:mod:`amphi_cli.orchestrator.supervisor`). A recorder that
dies mid-run does not end the run: the run goes on, the bag is repaired at the end and the summary says what it
lacks (``extra.recording``).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from amphi_cli.orchestrator.dds import apply_own_environment
from amphi_cli.orchestrator.monitor import ROS_CLOSE_S, ROS_TEARDOWN_S, RosMonitor
from amphi_cli.orchestrator.plan import (
    LIVE_CHILD,
    PERCEPTION_CHILD,
    RECORDER_CHILD,
    SIM_CHILD,
    RunOptions,
    RunPlan,
    prepare,
)
from amphi_cli.orchestrator.progress import Progress, say
from amphi_cli.orchestrator.shm import SHM_DIR, remove_dead_shm, shm_owned_by
from amphi_cli.orchestrator.supervisor import Child, Supervisor, describe_status, log_tail
from amphi_formation import result
from amphi_formation.metrics import RunSummary, format_table
from amphi_formation.result import SUMMARY_FILE
from amphi_msgs_py import topics
from amphi_ros.params import start_time_ns

EXIT_OK, EXIT_FAILED = 0, 1
EXIT_INTRUDER = 5  # the run completed, but a node that is not of the run published on a guarded topic
EXIT_SIGNAL_BASE = 128  # exit status 128 + signal number: 130 for SIGINT, 143 for SIGTERM

RUNNING_DRAIN_S = 1.0  # once the run has started, the statuses are read once a second (progress, a restart's pin)
RESTART_BACKOFF_S = 0.5  # first restart of a dead robot after this long, then 1, 2, ... s (at most 4 s)
RESTART_BACKOFF_MAX_S = 4.0


class _Signals:
    """SIGINT/SIGTERM handlers that only record the signal (the main loop reacts within SPIN_PERIOD_S)."""

    def __init__(self) -> None:
        self.received: signal.Signals | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.received is None:
            self.received = signal.Signals(signum)

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


class RunError(Exception):
    """The run could not complete (a child died, readiness timed out); exit status 1."""


@dataclass
class RunOutcome:
    exit_code: int
    summary: RunSummary | None = None
    run_dir: Path | None = None
    hard_exit: bool = False  # the orchestrator's own DDS teardown hung: leave with os._exit


def read_summary(run_dir: Path) -> RunSummary:
    """The summary the sim wrote into the run directory (``amphi_formation.result``); RunError if it did not."""
    path = run_dir / SUMMARY_FILE
    try:
        return result.read_summary(run_dir)
    except FileNotFoundError as exc:
        raise RunError(f"the sim exited 0 but wrote no {path}") from exc
    except (ValueError, KeyError, TypeError) as exc:
        raise RunError(f"{path}: unreadable summary ({exc})") from exc


def _failure_report(child: Child, what: str) -> str:
    tail = log_tail(child.spec.log)
    lines = [f"amphi: error: {child.name} (pid {child.pid}) {what}; last {len(tail)} lines of {child.spec.log}:"]
    lines += [f"  | {line}" for line in tail]
    return "\n".join(lines)


def run(opts: RunOptions, out: IO[str] | None = None, err: IO[str] | None = None) -> RunOutcome:
    """``amphi run``: everything from validation to the summary. CliError for bad input (before any process)."""
    out = out or sys.stdout
    err = err or sys.stderr
    plan = prepare(opts)
    _announce(plan, opts, err)
    if dead := remove_dead_shm():
        say(err, f"amphi run: removed {len(dead)} stale Fast DDS file(s) of dead processes from {SHM_DIR}")
    sup = Supervisor(plan.children, plan.env)
    mon: RosMonitor | None = None
    progress = Progress(err, plan.scenario.samples * plan.scenario.dt)
    outcome = RunOutcome(EXIT_FAILED, run_dir=plan.run_dir)
    with _Signals() as sigs:
        try:
            sup.start()
            sup.write_pids(plan.run_dir / "pids.json")
            apply_own_environment(plan.env)
            mon = RosMonitor(plan.domain_id)
            if plan.roster_file is not None:
                mon.attach_pins(plan.roster_file, _node_pids(plan, sup))
            main = _MainLoop(plan, opts, sup, mon, sigs, progress)
            code = main.run()
            if code == EXIT_OK:
                # a normal end: the sim has exited; our node leaves while the graph is quiet, then the robots
                progress.finish_line()
                mon.close(ROS_CLOSE_S)
                sup.stop(sequential=True, interrupted=lambda: sigs.received is not None)
                outcome.summary = _report_summary(plan, opts, sup, out, err, main)
                if outcome.summary.extra.get("intruders"):
                    code = EXIT_INTRUDER
                    say(err, f"amphi run: intruders on the run's topics: {' '.join(outcome.summary.extra['intruders'])}"
                             f"; exit status {EXIT_INTRUDER}")
            outcome.exit_code = code
        except RunError as exc:
            progress.finish_line()
            say(err, str(exc) if str(exc).startswith("amphi:") else f"amphi: error: {exc}")
            outcome.exit_code = EXIT_FAILED
        finally:
            progress.finish_line()
            removed = _stop_everything(plan, sup, mon, outcome, err)
            _report_stop(opts, sup, sigs, outcome, removed, err)
            if sigs.received is not None and outcome.summary is None:
                outcome.summary = _interrupted_summary(plan, opts, out, err)
    return outcome


def describe_layout(plan: RunPlan, single_process: bool) -> str:
    """The processes of a run, as the banner says them: "sim + 3 robot processes + recorder + live view"."""
    sc = plan.scenario
    if single_process:
        layout = f"sim and {len(sc.controlled)} robots in one process"
    else:
        robots = sum(c.name not in (SIM_CHILD, RECORDER_CHILD, LIVE_CHILD) and not c.name.startswith(PERCEPTION_CHILD)
                     for c in plan.children)
        layout = f"sim + {robots} robot process{'es' if robots != 1 else ''}"
    perception = sum(c.name.startswith(PERCEPTION_CHILD) for c in plan.children)
    if perception:
        layout += f" + {perception} perception process{'es' if perception != 1 else ''}"
    names = {c.name for c in plan.children}
    return layout + "".join(f" + {what}" for child, what in ((RECORDER_CHILD, "recorder"), (LIVE_CHILD, "live view"))
                            if child in names)


def _announce(plan: RunPlan, opts: RunOptions, err: IO[str]) -> None:
    sc = plan.scenario
    say(err, f"amphi run: {sc.name}, {plan.mode}, {describe_layout(plan, opts.single_process)}, "
             f"ROS_DOMAIN_ID={plan.domain_id}, ROS_AUTOMATIC_DISCOVERY_RANGE={opts.discovery_range}, "
             f"run dir {plan.run_dir}")
    exported = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if opts.domain_id is None and exported and exported != str(plan.domain_id):
        # a run takes a free domain of its own so that two runs on one host never mix; a tool joining it from
        # another terminal (amphi record, amphi stop, ros2 topic) must be told
        say(err, f"amphi run: note: the run is on its own free domain {plan.domain_id}, not $ROS_DOMAIN_ID="
                 f"{exported} (--domain-id {exported} to run there); join it with --domain-id {plan.domain_id} or "
                 f"ROS_DOMAIN_ID={plan.domain_id}")
    if opts.live is not None:
        from amphi_live.address import parse_address

        host, port = parse_address(opts.live)
        say(err, f"amphi run: live view on {host}:{port} (Foxglove: Open connection -> Foxglove WebSocket; "
                 f"layout docs/foxglove/amphi.json); the run starts once it listens")


def _node_pids(plan: RunPlan, sup: Supervisor) -> dict[str, int]:
    """Every node of the run -> the pid of the child process that runs it."""
    return {node: sup.get(c.name).pid for c in plan.children for node in (c.node, *c.more_nodes)}


def _intruders(plan: RunPlan, main: _MainLoop) -> list[str]:
    """Every intruder the run saw (``topic<-node``): the sim's (in its summary), each robot's (its final status file,
    else its last status), and the statuses of our nodes that came from another process."""
    found: set[str] = set()
    for node, values in main.mon.status.items():
        if main.mon.pins is None or main.mon.pins.ours(node):
            found.update(values.get("intruders", "").split())
    for path in plan.run_dir.glob("*.status.json"):
        try:
            found.update(str(json.loads(path.read_text()).get("intruders", "")).split())
        except (OSError, ValueError, AttributeError):
            continue
    if main.mon.pins is not None:
        found.update(main.mon.pins.forged)
    return sorted(found)


def _report_summary(plan: RunPlan, opts: RunOptions, sup: Supervisor, out: IO[str], err: IO[str],
                    main: _MainLoop) -> RunSummary:
    """The sim's summary with the run's own facts added: printed as a table, written to ``--json``."""
    summary = read_summary(plan.run_dir)
    summary.extra["run_dir"] = str(plan.run_dir)
    summary.extra["domain_id"] = plan.domain_id
    restarts = {c.name: n for c in plan.children if (n := sup.restarts.get(c.name, 0))}
    if restarts:
        summary.extra["restarts"] = restarts
    intruders = sorted({*summary.extra.get("intruders", []), *_intruders(plan, main)})
    if intruders:
        summary.extra["intruders"] = intruders
    if main.recorder_lost is not None:
        summary.extra["recording"] = _recording_report(opts, main.recorder_lost, err)
    elif opts.record is not None and (rc := _recorder_returncode(sup)) not in (None, 0):
        note = recorder_exit_note(opts.record, rc, _bag_closed(opts.record))
        if note is not None:
            summary.extra["recording"], line = note
            say(err, line)
    main.progress.update(Progress.final_values(summary.samples, summary.dt, summary.total_events,
                                               summary.extra.get("sim_per_wall")), force=True)
    main.progress.finish_line()
    out.write(format_table(summary) + "\n")
    out.flush()
    if opts.json_file:
        Path(opts.json_file).write_text(summary.to_json())
    if summary.extra.get("events_complete") is False:
        say(err, "amphi run: warning: the sim did not count every event the robots sent (events_complete: false)")
    return summary


def _stop_everything(plan: RunPlan, sup: Supervisor, mon: RosMonitor | None, outcome: RunOutcome,
                     err: IO[str]) -> list[str]:
    """Our node leaves first, then every child is stopped and their stale /dev/shm files go (returned)."""
    if mon is not None:
        mon.close(ROS_CLOSE_S)
    sup.stop()
    if mon is not None and not mon.close(ROS_TEARDOWN_S):
        outcome.hard_exit = True
        say(err, "amphi run: warning: the orchestrator's own DDS participant did not shut down")
    return sup.cleanup_shm(plan.run_dir / "logs" / "shm_cleanup.json")


def _report_stop(opts: RunOptions, sup: Supervisor, sigs: _Signals, outcome: RunOutcome, removed: list[str],
                 err: IO[str]) -> None:
    """What the stop had to do; an interrupted run's exit status 128 + signal."""
    if opts.record is not None and outcome.exit_code == EXIT_FAILED and _bag_closed(opts.record):
        rc = _recorder_returncode(sup)
        after = f"; the recorder then exited ({describe_status(rc)})" if rc not in (None, 0) else ""
        say(err, f"amphi run: the run stopped early; the bag {opts.record} was closed and holds "
                 f"everything up to the failure (amphi bag info {opts.record}){after}")
    forced = sup.forced()
    if forced:
        say(err, "amphi run: had to force " + ", ".join(
            f"{c.name} ({'+'.join(s for s in c.signals if s != 'SIGINT')})" for c in forced))
    if removed:
        say(err, f"amphi run: removed {len(removed)} stale Fast DDS file(s) of its children from {SHM_DIR}")
    if sigs.received is not None and outcome.exit_code != EXIT_OK:
        outcome.exit_code = EXIT_SIGNAL_BASE + int(sigs.received)
        say(err, f"amphi run: interrupted by {sigs.received.name}: stopped "
                 f"{', '.join(c.name for c in sup.children)}; exit status {outcome.exit_code}")


def _interrupted_summary(plan: RunPlan, opts: RunOptions, out: IO[str], err: IO[str]) -> RunSummary | None:
    """An interrupted run's table and ``--json``: the samples the sim had integrated, which it writes on SIGINT
    (``SimNode.interrupted``); None if it wrote nothing (interrupted before the start, or killed)."""
    if not (plan.run_dir / SUMMARY_FILE).is_file():  # interrupted before the sim had run a sample
        return None
    try:
        summary = read_summary(plan.run_dir)
    except RunError as exc:
        say(err, f"amphi run: {exc}")
        return None
    samples = summary.extra.get("interrupted_at_sample")
    if not isinstance(samples, int):
        return None
    summary.extra["run_dir"] = str(plan.run_dir)
    summary.extra["domain_id"] = plan.domain_id
    out.write(format_table(summary) + "\n")
    out.flush()
    if opts.json_file:
        Path(opts.json_file).write_text(summary.to_json())
    sc = plan.scenario
    say(err, f"amphi run: the table covers the {samples} samples run before the interrupt ({samples * sc.dt:g} of "
             f"{sc.samples * sc.dt:g} s; events may be missing); {plan.run_dir} holds them (summary.json, "
             "positions.npy)")
    return summary


def _recording_report(opts: RunOptions, lost: tuple[float, str], err: IO[str]) -> dict[str, Any]:
    """The recorder died mid-run (the run went on): repair the bag and say what it lacks."""
    from amphi_ros.bag.repair import repair

    at_s, how = lost
    report: dict[str, Any] = {"complete": False, "recorder": how, "lost_after_sim_s": round(at_s, 3)}
    try:
        repair(Path(str(opts.record)))
        report["repaired"] = True
    except Exception as exc:  # a bag we cannot repair is reported, the run's result stands
        report["repaired"] = False
        report["repair_error"] = str(exc)
    say(err, f"amphi run: warning: the recorder {how} at sim time {at_s:.1f} s; the run went on without it: the bag "
             f"{opts.record} holds the run up to about then and lacks everything after"
             + (" (repaired: readable)" if report["repaired"] else f" (repair failed: {report.get('repair_error')})"))
    return report


def _recorder_returncode(sup: Supervisor) -> int | None:
    """The exit status of the run's (last) recorder process; None without a recorder or while it runs."""
    rec = [c for c in sup.children if c.name == RECORDER_CHILD]
    return rec[-1].proc.returncode if rec else None


def recorder_exit_note(bag: str, returncode: int | None, closed: bool) -> tuple[dict[str, Any], str] | None:
    """After a normal end: a recorder that did not exit 0 (a ``recording`` summary entry and the line to say), None
    when it did. ``closed``: whether the bag was closed (``_bag_closed``). Fast DDS can crash the recorder's
    participant teardown after it closed the bag; that bag is complete."""
    if returncode is None or returncode == 0:
        return None
    how = describe_status(returncode)
    if closed:
        return ({"complete": True, "recorder": how},
                f"amphi run: note: the recorder exited ({how}) after it had closed the bag {bag}: the bag is complete")
    return ({"complete": False, "recorder": how},
            f"amphi run: warning: the recorder exited ({how}) before it closed the bag {bag}: its last split is not "
            f"finished; `amphi bag repair {bag}` makes it readable")


def _bag_closed(bag: str) -> bool:
    """Whether the recorder closed ``bag``: its final metadata.yaml is written and no split is left open.

    Read from the bag, not from the recorder's exit status: Fast DDS can crash the recorder's participant
    teardown (SIGSEGV) after the bag is closed.
    """
    from amphi_ros.bag import MetadataError, bag_info

    try:
        return not bag_info(Path(bag)).unfinished
    except (MetadataError, OSError, ValueError):
        return False


class _MainLoop:
    """Readiness, start, restarts, progress, until the sim exits 0 (EXIT_OK) or a signal (128 + n).

    :meth:`run` raises RunError when a child exits before that or readiness times out.
    """

    def __init__(self, plan: RunPlan, opts: RunOptions, sup: Supervisor, mon: RosMonitor, sigs: _Signals,
                 progress: Progress) -> None:
        self.plan, self.opts, self.sup, self.mon, self.sigs, self.progress = plan, opts, sup, mon, sigs, progress
        self.nodes = {node: c.name for c in plan.children for node in (c.node, *c.more_nodes)}  # node -> child
        self.t_spawn = time.monotonic()
        self.started = False
        self.waiting_for_viewer = False
        self.last_sim_status: dict[str, str] = {}
        self.restart = opts.restart if opts.restart is not None else plan.mode == "realtime"
        self.pending: dict[str, tuple[float, Child]] = {}  # robot -> (when to restart it, its dead process)
        self.recorder_lost: tuple[float, str] | None = None  # (sim time, how) once the recorder died mid-run

    def run(self) -> int:
        while True:
            self.mon.spin_once(RUNNING_DRAIN_S if self.started else 0.0)
            self.sup.snapshot_shm()
            if self.sigs.received is not None:
                return EXIT_SIGNAL_BASE + int(self.sigs.received)
            if self._handle_exits():
                return EXIT_OK
            self._restart_due()
            if not self.started:
                self._await_readiness()
            else:
                self._show_progress()

    def _handle_exits(self) -> bool:
        """True at the sim's normal end; a dead robot is scheduled for a restart if allowed, else RunError."""
        for c in self.sup.newly_exited():
            rc = c.proc.returncode
            if c.name == SIM_CHILD and rc == 0 and self.started:
                return True  # its last progress line comes from its summary (_report_summary)
            what = f"exited unexpectedly ({describe_status(rc)})"
            if c.name == RECORDER_CHILD and self.started and self.recorder_lost is None:
                sim_s = float(self.last_sim_status.get("sim_time_s", "0") or 0.0)
                self.recorder_lost = (sim_s, what)
                self.progress.message(f"amphi run: the recorder (pid {c.pid}) {what} at sim time {sim_s:.1f} s; "
                                      f"the run goes on, the bag lacks what follows (repaired at the end)")
                continue
            if self.restart and self.started and c.name.startswith("robot"):
                if self._schedule_restart(c, what):
                    continue
                n = self.sup.restarts.get(c.name, 0)
                what += f", after {n} restart{'s' if n != 1 else ''} (--max-restarts {self.opts.max_restarts})"
            if c.name == SIM_CHILD and rc == 0:
                what = "exited before the start"
            raise RunError(_failure_report(c, what))
        return False

    def _schedule_restart(self, c: Child, what: str) -> bool:
        """Restart ``c`` after the backoff unless it used up ``--max-restarts``; whether it will be."""
        n = self.sup.restarts.get(c.name, 0)
        if n >= self.opts.max_restarts:
            return False
        delay = min(RESTART_BACKOFF_S * 2 ** n, RESTART_BACKOFF_MAX_S)
        self.sup.restarts[c.name] = n + 1
        self.pending[c.name] = (time.monotonic() + delay, c)
        self.progress.message(f"amphi run: {c.name} (pid {c.pid}) {what}; restarting it in {delay:g} s "
                              f"(restart {n + 1} of at most {self.opts.max_restarts})")
        return True

    def _restart_due(self) -> None:
        for name, (due, dead) in list(self.pending.items()):
            if time.monotonic() >= due:
                del self.pending[name]
                child = self.sup.restart(dead)
                self.sup.write_pids(self.plan.run_dir / "pids.json")
                if self.mon.pins is not None:  # the new process's participant is pinned when it first speaks
                    for node in (child.spec.node, *child.spec.more_nodes):
                        self.mon.pins.expect(node, child.pid)
                self.progress.message(f"amphi run: restarted {name} as pid {child.pid}; it takes t0 and the last "
                                      f"events of its remote edges from the latched topics")

    def _await_readiness(self) -> None:
        states = {node: self.mon.state(node) for node in self.nodes}
        if all(s == "ready" for s in states.values()):
            self._start()
            return
        if self.opts.live_wait and all(s == "ready" for n, s in states.items() if n != topics.live_node()):
            if not self.waiting_for_viewer:  # --live-wait: for a viewer, without a time-out
                self.waiting_for_viewer = True
                self.progress.message("amphi run: every node is ready; waiting for a viewer of the live view "
                                      "(--live-wait; Ctrl-C stops)")
            return
        if time.monotonic() - self.t_spawn > self.opts.ready_timeout_s:
            missing = ", ".join(f"{self.nodes[n]} ({s or 'not heard from'})" for n, s in states.items() if s != "ready")
            raise RunError(f"not every node became ready within {self.opts.ready_timeout_s:g} s: {missing}; "
                           f"logs in {self.plan.run_dir / 'logs'}")

    def _start(self) -> None:
        """Every node is ready: publish /formation/start; our own Fast DDS objects go to logs/orchestrator_shm.json."""
        opts = self.opts
        self.mon.publish_start(self.plan.scenario.name, start_time_ns(opts.mode, opts.realtime_factor, time.time_ns()))
        self.started = True
        self.sup.snapshot_shm(force=True)
        own_shm = shm_owned_by([os.getpid()]).get(os.getpid(), set())
        (self.plan.run_dir / "logs" / "orchestrator_shm.json").write_text(json.dumps(sorted(own_shm)))
        self.progress.message(f"amphi run: all {len(self.nodes)} nodes ready after "
                              f"{time.monotonic() - self.t_spawn:.2f} s; /formation/start sent")
        if url := self.mon.status.get(topics.live_node(), {}).get("url"):
            self.progress.message(f"amphi run: the live view is at {url}")

    def _show_progress(self) -> None:
        status = self.mon.status.get(topics.sim_node())
        if status is not None and status is not self.last_sim_status:
            self.last_sim_status = status
            if status.get("state") == "running":
                self.progress.update(status)
