"""Publisher admission (docs/design.md §13, "expected publisher"; docs/reliability.md, "Publisher identity"): a
subscription accepts a message only from a DDS participant pinned to a node the topic expects.

Identity is the writer's participant (amphi_ros.identity), pinned to node names by the roster (amphi_ros.roster:
the orchestrator's roster file, else first come). Two ways to apply it:

* **Per message** (default: the node spins with amphi_ros.executor.LeanExecutor and rcl gives the writer's GID):
  the executor takes the message's bytes and GID (:meth:`PublisherGuard.taken`); a message of a pinned participant
  is decoded and handed on, any other is rejected (``foreign_publisher``) *before it is decoded*, so an intruder on a
  topic costs one take and one set lookup per message and changes nothing else: the fleet's own messages on the same
  topic keep flowing. A forged node name does not help: the participant is not pinned.
* **Per topic** (fallback: another executor, or no GIDs): the ROS graph is read per topic; while a publisher on it
  is not admitted, the topic is *contested* and every message there is rejected (``admit``), since none can be
  attributed; the node holds its last value (and stops driving after its bounded hold, amphi_ros.robot_loop /
  amphi_ros.sim_loop). The graph lists each publisher's endpoint GID, so a forged name is caught here too.

A participant the graph does not name yet (its ROS discovery info arrives ms after the match), or, with a roster
file, a newcomer under an expected name that the file does not list yet (a restart), is *pending*: its newest
``hold`` messages are kept and handed over once it is admitted, rejected if it turns out foreign. The intruder is
logged once and listed in diagnostics (``intruders``) and the run's summary.

Cost: admission per message is a version check and a set lookup; the graph (~0.1 ms a topic:
:func:`amphi_ros.identity.graph_publishers`) is read when a participant is unknown (at most every ``GRAPH_EVERY_S``
per participant), when the matched publisher count changes (per-topic mode) and round-robin from the nodes' 0.2 s
status timer (:class:`GuardRotation`, ``PER_TICK`` topics a tick).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from rclpy.node import Node
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from amphi_msgs_py.validate import FOREIGN_PUBLISHER, RejectCounter
from amphi_ros import identity
from amphi_ros.roster import PIN_GRACE_S, Roster
from amphi_ros.runtime import wall_timer

UNKNOWN_NAME = "_NODE_NAME_UNKNOWN_"  # what the graph shows until a participant's ROS discovery info arrives
UNIDENTIFIED = "unidentified"
# Event messages kept while their publisher is pending: the 10 latched ones (event QoS depth) of a restart plus
# the live ones until the graph names the publisher, which can take a second on a loaded machine.
EVENT_HOLD = 64
GRAPH_EVERY_S = 0.05  # an unknown participant's messages read the graph at most this often
ALIVE_S = 1.0  # a pinned participant heard this recently is alive: another one under its name is a forger
MAX_TRACKED = 256  # participants remembered per topic (intruders, newcomers): a bound on memory
OK, PENDING, FOREIGN = 0, 1, 2


def endpoint_node(namespace: str, name: str) -> str:
    """The fully qualified node name of a graph endpoint (``/robot1`` + ``robot`` -> ``/robot1/robot``)."""
    return f"{namespace.rstrip('/')}/{name}"


def parse_names(text: str) -> list[str]:
    """Comma-separated node names of a ``*_publishers`` parameter (a trailing ``*`` matches any suffix)."""
    return [n.strip() for n in text.split(",") if n.strip()]


class Expected:
    """The node names a topic accepts: exact names, and ``prefix*`` patterns (``/amphi_*``: any ``amphi start``)."""

    def __init__(self, names: Iterable[str]) -> None:
        names = list(names)
        self.exact = frozenset(n for n in names if not n.endswith("*"))
        self.patterns = tuple(n[:-1] for n in names if n.endswith("*"))

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and (name in self.exact or any(name.startswith(p) for p in self.patterns))

    def matching(self, names: Iterable[str]) -> frozenset[str]:
        return frozenset(n for n in names if n in self)


class PublisherGuard:
    """Admission of one subscription's messages by their publisher (see the module docstring).

    ``on_release(msg)`` is the node's handler of an admitted, decoded message; ``decode`` turns taken bytes into
    that message (per-message mode). ``roster`` is shared by the node's guards (a new first-come one if None).
    ``report_unexpected`` False: a shared topic (``/diagnostics``) whose other publishers are simply not read;
    only a forged expected name is an intruder there.
    """

    def __init__(self, node: Node, sub: Subscription, expected: Iterable[str], rejects: RejectCounter,
                 on_release: Callable[[Any], None], hold: int = 1, roster: Roster | None = None,
                 decode: Callable[[bytes], Any] | None = None, report_unexpected: bool = True) -> None:
        self._node = node
        self._sub = sub
        self.topic = sub.topic_name
        self.expected = Expected(expected)
        self.roster = roster if roster is not None else Roster()
        self._rejects = rejects
        self._on_release = on_release
        self._decode = decode
        self._report_unexpected = report_unexpected  # False (/diagnostics): other nodes are no intruders, only forgers
        self._quiet: set[bytes] = set()  # participants of unexpected nodes, not reported (report_unexpected False)
        self._held: deque[tuple[bytes | None, Any]] = deque(maxlen=hold)  # (participant | None: per topic, msg)
        self._ok: set[bytes] = set()  # participants admitted (cache of the roster at _ok_version)
        self._ok_version = -1
        self._foreign: dict[bytes, str] = {}  # participant -> the intruder's name as reported
        # file mode: an unlisted participant under an expected name -> (when it appeared, the name it claims)
        self._first_seen: dict[bytes, tuple[float, str]] = {}
        self._next_graph: dict[bytes, float] = {}
        self._on_topic: dict[bytes, frozenset[str]] = {}  # participant -> its node names on the topic (last read)
        self._forged: dict[bytes, str] = {}  # first come: participant -> the pinned name it claimed
        self._count = -1  # matched publisher count at the last graph read (-1: read again)
        self._topic_ok = False
        self.foreign: tuple[str, ...] = ()  # intruders (or "unidentified") on the topic at the last graph read
        self.ever: list[str] = []  # every intruder seen on this topic, in order
        self.per_message = False  # set by attach(): the executor hands over (bytes, gid)
        self._retry: Timer | None = None  # re-reads the graph every GRAPH_EVERY_S while messages are held

    # ---- wiring -----------------------------------------------------------------------------------------------
    def attach(self) -> None:
        """Ask the executor for per-message GIDs on this subscription (amphi_ros.executor.LeanExecutor serves
        ``amphi_taken``); without them it stays per topic."""
        if self._decode is not None and identity.available():
            self._sub.amphi_taken = self.taken  # type: ignore[attr-defined]
            self.per_message = True

    @property
    def held_count(self) -> int:
        """How many messages of pending publishers are kept (a refresh releases them once they are named)."""
        return len(self._held)

    def speaks_for(self, gid: bytes) -> frozenset[str]:
        """The expected node names the writer of ``gid`` is pinned to (empty: none)."""
        return self.expected.matching(self.roster.names_of(identity.participant(gid)))

    # ---- per message --------------------------------------------------------------------------------------------
    def taken(self, data: bytes, gid: bytes) -> None:
        """A message taken with its writer's GID: decoded and handed on if admitted."""
        assert self._decode is not None
        if self.admit_from(gid, data):
            self._on_release(self._decode(data))

    def admit_from(self, gid: bytes, data: Any) -> bool:
        """Whether the message ``data`` of writer ``gid`` may be used; False: rejected (counted) or kept while its
        participant is pending."""
        prefix = identity.participant(gid)
        if self._ok_version != self.roster.version:
            self._cache()
        if prefix in self._ok:
            self.roster.heard[prefix] = time.monotonic()  # alive: a claim of its name elsewhere is a forgery
            return True
        if prefix in self._foreign:
            self._rejects.add(FOREIGN_PUBLISHER)
            return False
        if prefix in self._quiet:
            return False
        verdict = self._verdict(prefix, self._graph_names(prefix))
        if verdict == OK:
            self._ok.add(prefix)  # (a pin another guard of the node made: cached here until the roster changes)
            self.roster.heard[prefix] = time.monotonic()
            return True
        if verdict == PENDING:
            self._hold(prefix, data)
        elif prefix not in self._quiet:
            self._rejects.add(FOREIGN_PUBLISHER)
        return False

    def _graph_names(self, prefix: bytes) -> frozenset[str]:
        """The node names the graph gives this topic's publishers of participant ``prefix`` (empty: not named yet);
        reads the graph at most every GRAPH_EVERY_S per participant."""
        now = time.monotonic()
        if now >= self._next_graph.get(prefix, 0.0):
            if len(self._next_graph) > 4 * MAX_TRACKED:
                self._next_graph.clear()  # a stream of made-up participants must not grow this for ever
            self._next_graph[prefix] = now + GRAPH_EVERY_S
            self._read_graph()
        return self._on_topic.get(prefix, frozenset())

    # ---- per topic ----------------------------------------------------------------------------------------------
    def admit(self, msg: Any) -> bool:
        """Per topic: whether ``msg``, taken now, may be used (one C call unless the matched count changed). False:
        rejected (counted) or, while a publisher is pending, kept for later."""
        if self._sub.get_publisher_count() != self._count:
            self.refresh()
        if self._topic_ok:
            return True
        if self.foreign == (UNIDENTIFIED,):
            self._hold(None, msg)
        else:
            self._rejects.add(FOREIGN_PUBLISHER)
        return False

    def _hold(self, prefix: bytes | None, msg: Any) -> None:
        """Keep ``msg`` and arm the retry: a latched message (start, stop) arrives once, so nothing else would bring
        it out, and the graph names a new writer ms after it matched (a steady-clock timer, cancelled once nothing
        is held; created at the first hold)."""
        self._held.append((prefix, msg))
        if self._retry is None:
            self._retry = wall_timer(self._node, GRAPH_EVERY_S, self._release_held)
        elif self._retry.is_canceled():
            self._retry.reset()

    def _release_held(self) -> None:
        self.refresh()
        if not self._held and self._retry is not None:
            self._retry.cancel()

    def refresh(self) -> bool:
        """Read the graph and settle what is kept. True when the topic is usable: every publisher on it admitted —
        per message, intruders do not count (their messages are rejected one by one), pending ones do."""
        self._read_graph()
        if self._first_seen:
            self._expire_pending()
        if self._held:
            self._settle_held()
        if self.per_message:
            return UNIDENTIFIED not in self.foreign and not any(
                self._verdict(p, n) == PENDING for p, n in self._on_topic.items())
        return self._topic_ok

    def _settle_held(self) -> None:
        keep: list[tuple[bytes | None, Any]] = []
        for prefix, msg in list(self._held):
            if prefix is None:  # per topic
                state = OK if self._topic_ok else PENDING if self.foreign == (UNIDENTIFIED,) else FOREIGN
            else:
                state = self._verdict(prefix, self._on_topic.get(prefix, frozenset()))
            if state == PENDING:
                keep.append((prefix, msg))
            elif state == FOREIGN:
                if prefix not in self._quiet:
                    self._rejects.add(FOREIGN_PUBLISHER)
            else:
                self._on_release(self._decode(msg) if prefix is not None and self._decode is not None else msg)
        self._held.clear()
        self._held.extend(keep)

    # ---- the rule -----------------------------------------------------------------------------------------------
    def _cache(self) -> None:
        """The participants admitted now, from the roster (called when its version changed)."""
        roster = self.roster
        self._ok_version = roster.version
        names = set(self.expected.exact)
        for p in (*self._on_topic, *self._foreign):
            names |= roster.names_of(p)
        self._ok = {p for name in names for p in roster.pinned(name)
                    if self.expected.matching(roster.names_of(p))}
        for p in self._ok:
            self._foreign.pop(p, None)
            self._forged.pop(p, None)

    def _verdict(self, prefix: bytes, names: frozenset[str]) -> int:
        """OK, PENDING or FOREIGN for participant ``prefix``, whose publishers on the topic the graph names ``names``
        (empty: not named yet)."""
        roster = self.roster
        if self.expected.matching(roster.names_of(prefix)):
            return OK
        if roster.from_file and roster.reload() and self.expected.matching(roster.names_of(prefix)):
            return OK
        if prefix in self._foreign or prefix in self._quiet:
            return FOREIGN
        if not names:
            return PENDING
        claimed = sorted(self.expected.matching(names))
        if not claimed:
            if not self._report_unexpected:
                if len(self._quiet) >= MAX_TRACKED:
                    self._quiet.clear()
                self._quiet.add(prefix)
                return FOREIGN
            return self._intruder(prefix, min(names))
        if roster.from_file and prefix in roster.retired:
            self._quiet.add(prefix)  # a process the run replaced (its endpoints linger until their lease): not read
            return FOREIGN
        pending = False
        now = time.monotonic()
        for name in claimed:
            if roster.from_file and name in self.expected.exact:  # the file decides exact names
                first = self._first_seen.setdefault(prefix, (now, name))[0]
                # a restart the orchestrator has not written yet? Not while the listed participant still speaks
                alive = any(now - roster.heard.get(p, -1e9) < ALIVE_S for p in roster.pinned(name))
                pending = pending or (not alive and now - first < PIN_GRACE_S)
            elif not any(h in self._on_topic for h in roster.pinned(name)):
                roster.pin(name, prefix)  # first come, or a takeover once the pinned one has left the topic
        if self.expected.matching(roster.names_of(prefix)):
            self._cache()
            return OK
        if pending:
            return PENDING
        self._forged[prefix] = claimed[0]
        return self._intruder(prefix, f"{claimed[0]}(forged)")  # the pinned one still publishes here

    def _expire_pending(self) -> None:
        """File mode: a participant that claimed an expected name and was never listed is a forger once its grace
        has run out — reported even if it has left the topic meanwhile."""
        now = time.monotonic()
        for prefix, (first, name) in list(self._first_seen.items()):
            if now - first < PIN_GRACE_S:
                continue
            del self._first_seen[prefix]
            if not self.expected.matching(self.roster.names_of(prefix)) and prefix not in self._foreign \
                    and prefix not in self.roster.retired:
                self._forged[prefix] = name
                self._intruder(prefix, f"{name}(forged)")

    def _intruder(self, prefix: bytes, name: str) -> int:
        if len(self._foreign) >= MAX_TRACKED:  # bounded memory: forget the oldest (it is re-classified if it returns)
            self._foreign.pop(next(iter(self._foreign)))
        self._foreign[prefix] = name
        if name not in self.ever and len(self.ever) < MAX_TRACKED:
            self.ever.append(name)
            self._node.get_logger().warning(
                f"foreign publisher {name} on {self.topic}: " + ("its messages are rejected" if self.per_message
                                                                 else "every message on the topic is rejected "
                                                                      "while it is there"))
        return FOREIGN

    def _read_graph(self) -> None:
        """Who publishes on the topic now: participants, their names, intruders, and the per-topic verdict."""
        count = self._sub.get_publisher_count()
        infos = identity.graph_publishers(self._node, self.topic)
        on_topic: dict[bytes, set[str]] = {}
        for prefix, namespace, name in infos:
            named = on_topic.setdefault(prefix, set())
            if name not in (UNKNOWN_NAME, ""):
                named.add(endpoint_node(namespace, name))
        self._on_topic = {p: frozenset(n) for p, n in on_topic.items()}
        if not self.roster.from_file:  # first come: a forger's claim is open again once the pinned one has left
            for p, name in list(self._forged.items()):
                if not any(h in self._on_topic for h in self.roster.pinned(name)):
                    del self._forged[p]
                    self._foreign.pop(p, None)
        names: set[str] = set()
        for prefix, claims in self._on_topic.items():
            verdict = self._verdict(prefix, claims)
            if verdict == PENDING:
                names.add(UNIDENTIFIED)
            elif verdict == FOREIGN and prefix in self._foreign:
                names.add(self._foreign[prefix])
        if len(infos) < count:
            names.add(UNIDENTIFIED)  # matched, but the graph does not show it yet
        self._count = -1 if UNIDENTIFIED in names else count  # pending: read again at the next message
        self._topic_ok = not names
        self.foreign = tuple(sorted(names))


def intruder_report(guards: Iterable[PublisherGuard]) -> str:
    """``topic<-/ns/name`` for every intruder ever seen, space-separated (a diagnostics value)."""
    return " ".join(f"{g.topic}<-{name}" for g in guards for name in g.ever)


PER_TICK = 4  # graph reads per status tick (0.2 s): bounded cost for the sim of a large fleet


class GuardRotation:
    """Refreshes a node's guards round-robin, ``per_tick`` of them per call (from the node's 0.2 s status tick), and
    every guard that holds messages of a pending publisher: catches a publisher that replaced an expected one (same
    matched count), which no message would report. Held messages also have each guard's own fast retry."""

    def __init__(self, guards: list[PublisherGuard], per_tick: int = PER_TICK) -> None:
        self.guards = guards
        self.per_tick = per_tick
        self._next = 0

    def tick(self) -> None:
        n = len(self.guards)
        done: set[int] = set()
        for _ in range(min(self.per_tick, n)):
            self.guards[self._next % n].refresh()
            done.add(self._next % n)
            self._next = (self._next + 1) % n
        for i, guard in enumerate(self.guards):
            if guard.held_count and i not in done:
                guard.refresh()
