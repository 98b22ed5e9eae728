"""``amphi report BAG``: a recorded run's metrics table (the same as ``simulate``/``run``) and its PNG plots.

The run is rebuilt from the bag alone (the scenario comes from its custom data):

* t0 from the first ``/formation/start`` of the scenario;
* ground truth from ``/robot{i}/pose``: the sim publishes, at sample k, the state p_k stamped t_k = t0 + k dt
  (samples 0..N-1). The state after the last sample, p_N, is integrated from p_{N-1} and the commands of sample
  N-1 with ``amphi_sim.world.integrate``, exactly as the sim does (a pose stamped t_N is used if present);
* events and their values Δe_l(t_k) from the edge event topics (header stamp -> sample index);
* commands from ``/robot{i}/cmd_vel`` (body frame -> world frame with the robot's yaw);
* target changes from ``/formation/links`` (a message repeating the current shape, e.g. the copy the recorder
  writes at the start of every split, changes nothing). The links message carries no stamp: it applies from the
  first sample after its receive time, or from the scheduled reshape of the scenario it matches (within 1 s).

Metrics come from ``amphi_sim.engine.summarize_run``, the table from ``amphi_formation.metrics.format_table``.
A bag that ends early (a crashed recorder, a stopped run) is reported over the samples it covers, with a note.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from amphi_cli.common import CliError
from amphi_formation.control import body_to_world
from amphi_formation.metrics import RunSummary, TargetChange, format_table
from amphi_formation.scenario import Scenario, ScenarioError, parse_scenario
from amphi_msgs_py import topics
from amphi_msgs_py.convert import (
    links_from_msg,
    pose_to_np,
    sample_index,
    sample_time_ns,
    stamp_to_ns,
    start_from_msg,
    twist_linear_to_np,
    vector3_to_np,
)
from amphi_ros.bag import MetadataError, bag_info, read_messages
from amphi_sim.engine import schedule_sample, summarize_run
from amphi_sim.world import integrate

SCENARIO_KEY = "scenario"
"""Custom-data key of the scenario YAML (written by the recorder)."""
LINKS_MATCH_TOLERANCE = 1e-12
LINKS_SNAP_S = 1.0
"""A links message received within this much sim time of a scheduled reshape to the same shape is that reshape
(the receive time trails the sim's publication by the recorder's latency)."""


@dataclass
class BagRun:
    """A run rebuilt from a bag (arrays cover ``samples`` samples: the whole run unless the bag ends early)."""

    scenario: Scenario
    t0_ns: int
    samples: int
    positions: NDArray[np.float64]  # (samples+1, n, 3) ground truth, m
    events: NDArray[np.bool_]  # (samples, m)
    event_values: NDArray[np.float64]  # (samples, m, 3) Δe_l sent at the event (NaN where none), m
    commands: NDArray[np.float64]  # (samples, B, 3) world-frame commands, m/s (NaN where none was recorded)
    changes: list[TargetChange]
    notes: list[str] = field(default_factory=list)

    def summary(self) -> RunSummary:
        return summarize_run(self.scenario, self.events, self.positions, self.changes)


def bag_scenario(bag: Path) -> Scenario:
    """The scenario stored in the bag's custom data (CliError if there is none or it is invalid)."""
    try:
        info = bag_info(bag)
    except MetadataError as exc:
        raise CliError(f"{exc} (amphi bag repair {bag})") from None
    text = info.custom_data.get(SCENARIO_KEY)
    if not text:
        raise CliError(f"{bag}: no scenario in the bag's custom data (record it with --scenario or amphi run --record)")
    try:
        return parse_scenario(text, source=f"{bag}:custom_data.{SCENARIO_KEY}")
    except ScenarioError as exc:
        raise CliError(f"{bag}: the recorded scenario is invalid: {exc}") from None


def _scheduled(sc: Scenario) -> dict[int, NDArray[np.float64]]:
    return {schedule_sample(sc, step.time): np.array(step.states, dtype=float) for step in sc.schedule}


def load_run(bag: Path) -> BagRun:
    """Rebuild the run recorded in ``bag`` (see the module docstring). CliError if it cannot be."""
    bag = Path(bag)
    if not bag.is_dir():
        raise CliError(f"{bag}: not a bag directory")
    sc = bag_scenario(bag)
    info = bag_info(bag)
    if info.unfinished:
        print(f"amphi: warning: {bag} was not closed by its recorder; run amphi bag repair {bag} to recover its "
              "last split", file=sys.stderr)
    N, n, m, dt = sc.samples, sc.n, sc.m, sc.dt
    controlled = sc.controlled
    B = len(controlled)
    pose_of = {topics.pose_topic(sc.ids[j]): j for j in range(n)}
    cmd_of = {topics.cmd_vel_topic(sc.ids[i]): b for b, i in enumerate(controlled)}
    edge_of = {topics.event_topic(e.head, e.tail): l for l, e in enumerate(sc.edges)}
    present = {t.name for t in info.topics}
    wanted = [x for x in (topics.START, topics.LINKS, *pose_of, *cmd_of, *edge_of) if x in present]
    if topics.START not in present:
        raise CliError(f"{bag}: no {topics.START} topic: cannot place the samples in time")

    starts: list[int] = []
    links: list[tuple[int, NDArray[np.float64]]] = []
    poses: list[tuple[int, int, NDArray[np.float64]]] = []
    cmds: list[tuple[int, int, NDArray[np.float64]]] = []
    evs: list[tuple[int, int, NDArray[np.float64]]] = []
    bad_links = 0
    for item in read_messages(bag, wanted):
        msg = item.msg
        if item.topic == topics.START:
            t0, name = start_from_msg(msg)  # type: ignore[arg-type]
            if name == sc.name:
                starts.append(t0)
        elif item.topic == topics.LINKS:
            try:
                links.append((item.timestamp_ns, links_from_msg(msg)))  # type: ignore[arg-type]
            except ValueError:
                bad_links += 1
        elif (j := pose_of.get(item.topic)) is not None:
            p, _yaw = pose_to_np(msg)  # type: ignore[arg-type]
            poses.append((stamp_to_ns(msg.header.stamp), j, p))  # type: ignore[attr-defined]
        elif (b := cmd_of.get(item.topic)) is not None:
            cmds.append((stamp_to_ns(msg.header.stamp), b, twist_linear_to_np(msg)))  # type: ignore[attr-defined]
        elif (l := edge_of.get(item.topic)) is not None:
            evs.append((stamp_to_ns(msg.header.stamp), l, vector3_to_np(msg.vector)))  # type: ignore[attr-defined]
    if not starts:
        raise CliError(f"{bag}: no {topics.START} message for scenario {sc.name!r}: the run never started")
    t0_ns = starts[0]
    notes: list[str] = []
    if len(set(starts)) > 1:
        notes.append(f"{len(set(starts))} different start messages; using the first (t0 = {t0_ns / 1e9:g} s)")
    if bad_links:
        notes.append(f"{bad_links} malformed {topics.LINKS} messages ignored")

    off_grid = 0

    def sample_of(stamp_ns: int) -> int:
        nonlocal off_grid
        k = sample_index(stamp_ns, t0_ns, dt)
        if sample_time_ns(k, t0_ns, dt) != stamp_ns:
            off_grid += 1
        return k

    positions = np.full((N + 1, n, 3), np.nan)
    for stamp, j, p in poses:
        if 0 <= (k := sample_of(stamp)) <= N:
            positions[k, j] = p
    cmd_body = np.full((N, B, 3), np.nan)
    for stamp, b, u in cmds:
        if 0 <= (k := sample_of(stamp)) < N:
            cmd_body[k, b] = u
    events = np.zeros((N, m), dtype=bool)
    values = np.full((N, m, 3), np.nan)
    for stamp, l, v in evs:
        if 0 <= (k := sample_of(stamp)) < N:
            events[k, l] = True
            values[k, l] = v
    if off_grid:
        notes.append(f"{off_grid} stamps are not on the sample grid t0 + k dt (rounded to the nearest sample)")

    # ---- the samples the bag covers; the state after the last one integrated like the sim does ----
    yaw = sc.yaws()[controlled]
    scripted = [j for j in range(n) if j not in controlled]
    complete = np.isfinite(positions).all(axis=(1, 2))
    first_gap = int(np.argmin(complete)) if not complete.all() else N + 1
    if first_gap == 0:
        raise CliError(f"{bag}: no ground-truth pose of every robot at t0 (record the /robot<i>/pose topics)")
    K = first_gap - 1  # positions[0..K] known
    if K < N and np.isfinite(cmd_body[K]).all():
        positions[K + 1] = integrate(positions[K], controlled, cmd_body[K], yaw, scripted, sc, (K + 1) * dt)
        K += 1  # the normal case at the end: the sim publishes p_0..p_{N-1}; p_N follows from the last commands
    samples = K
    if samples < N:
        later = int(events[samples:].sum())
        notes.append(f"the bag covers samples 0..{samples - 1} of {N} (t = {samples * dt:g} of {N * dt:g} s): "
                     f"metrics are over that part" + (f"; {later} later events ignored" if later else ""))
        if complete[samples + 1:].any():
            notes.append("ground truth has gaps (messages lost): samples after the first gap are ignored")

    # ---- target changes ----
    changes = [TargetChange(0, sc.target_edges())]
    current = sc.link_states()
    scheduled = _scheduled(sc)
    for stamp, states in links:
        if states.shape != current.shape:
            notes.append(f"a {topics.LINKS} message with {states.shape[0]} links ignored (the scenario has "
                         f"{current.shape[0]})")
            continue
        if np.allclose(states, current, rtol=0.0, atol=LINKS_MATCH_TOLERANCE):
            continue  # the current shape again (a latched copy)
        k = max(1, sample_index(stamp, t0_ns, dt) + 1)
        window = max(1, round(LINKS_SNAP_S / dt))
        matches = [ks for ks, st in scheduled.items() if abs(ks - k) <= window and st.shape == states.shape
                   and np.allclose(st, states, rtol=0.0, atol=LINKS_MATCH_TOLERANCE)]
        if matches:
            k = min(matches, key=lambda ks: abs(ks - k))
        current = states
        if k > samples:
            continue
        if changes[-1].start == k:
            changes.pop()
        changes.append(TargetChange(k, sc.target_edges(states)))

    commands = body_to_world(cmd_body[:samples], yaw)
    return BagRun(sc, t0_ns, samples, positions[:samples + 1], events[:samples], values[:samples], commands,
                  changes, notes)


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser("report", help="metrics table and PNG plots of a recorded run (a bag)",
                              description="Rebuild a run from its bag (scenario from the custom data), print the "
                                          "metrics table of simulate/run and write the PNG plots.")
    p.add_argument("bag", help="bag directory (amphi run --record / amphi record)")
    p.add_argument("--out", metavar="DIR", help="directory for the PNG plots (default: BAG/report)")
    p.add_argument("--json", metavar="FILE", help="also write the summary as JSON")
    p.add_argument("--no-plots", action="store_true", help="only the table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    bag = Path(args.bag)
    result = load_run(bag)
    for note in result.notes:
        print(f"amphi: note: {note}", file=sys.stderr)
    summary = result.summary()
    print(format_table(summary))
    if args.json:
        Path(args.json).write_text(summary.to_json())
    if not args.no_plots:
        from amphi_cli.plots import RunRecord, write_all  # matplotlib only when plotting

        rec = RunRecord(result.scenario, result.positions, result.events, result.event_values, result.commands,
                        result.changes)
        for path in write_all(rec, Path(args.out) if args.out else bag / "report"):
            print(f"wrote {path}", file=sys.stderr)
    return 0
