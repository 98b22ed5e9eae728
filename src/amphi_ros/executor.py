"""The executors the amphi nodes spin with, and the per-process profiling hook.

``LeanExecutor`` is a minimal wait-set loop: per wake-up it takes, node by node (in the order they were added),
one message from every ready subscription in creation order after running every ready timer — the order rclpy's
``SingleThreadedExecutor`` uses — but without what that executor does in Python at every wake-up (re-collecting
every entity through callback-group checks and an ``ExitStack``, building a new wait set, wrapping each callback
in a task and a coroutine). Measured here (scripts/bench/bench_lockstep.py): about a quarter of the CPU time of a
lockstep robot node at 100 Hz. It serves subscriptions, timers, guard conditions, services (rclpy's
``~/get_type_description``) and waitables (the QoS event handlers of rclpy's ``/parameter_events`` publisher); a
node with clients is spun by ``SingleThreadedExecutor`` instead. Callbacks must not be coroutines.

Two services for admission (amphi_ros.guard): a subscription with an ``amphi_taken(data, gid)`` handler is taken
with its writer's GID (amphi_ros.identity) and handed to that handler instead of its callback; one with an
``amphi_park_s`` rest period is drained (every queued message, at most ``DRAIN_MAX``) when it is ready and then
left out of the wait set for that long, so a flood on it costs one wake-up per rest period instead of one per
message (the sim's ``/diagnostics``), while its queue keeps the newest messages; one with ``amphi_resting()`` is
left out while that returns True (the sim does not read ``/diagnostics`` while it runs).

The executor is chosen with ``AMPHI_EXECUTOR`` (``lean``, the default; ``single``: rclpy's SingleThreadedExecutor;
``events``: rclpy.experimental.EventsExecutor). ``AMPHI_PROFILE_DIR`` makes every node process run under cProfile
and write ``<dir>/<node>.prof`` at exit (``/robot1/robot`` -> ``robot1_robot.prof``); ``AMPHI_PROFILE_CLOCK=cpu``
measures the node thread's CPU time instead of wall time.
"""

from __future__ import annotations

import cProfile
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerGuardCondition
from rclpy.subscription import Subscription
from rclpy.utilities import get_default_context
from rclpy.waitable import NumberOfEntities

from amphi_ros import identity

EXECUTOR_ENV = "AMPHI_EXECUTOR"
PROFILE_ENV = "AMPHI_PROFILE_DIR"
PROFILE_CLOCK_ENV = "AMPHI_PROFILE_CLOCK"
EXECUTORS = ("lean", "single", "events")
DEFAULT_EXECUTOR = "lean"
DRAIN_MAX = 4096  # messages taken at most in one go from a subscription with a rest period (amphi_park_s)


class LeanExecutor:
    """A single-threaded wait-set loop over subscriptions, timers, guard conditions, services and waitables (see the
    module docstring).

    ``spin_once(timeout_sec)`` waits once (``None``: until something is ready) and runs what was ready; it raises
    ``ExternalShutdownException`` once the context is shut down (SIGINT/SIGTERM), as rclpy's executors do. The
    entities' handles are collected again only after a node created or destroyed one (rclpy then calls ``wake``).
    """

    def __init__(self, *, context: Context | None = None) -> None:
        self._context = context or get_default_context()
        self._nodes: list[Node] = []
        self._guard = GuardCondition(None, None, context=self._context)  # wake(): entities added or removed
        self._sigint_gc = SignalHandlerGuardCondition(self._context)
        self._wait_set: Any = None
        self._dirty = True
        self._subs: list[tuple[Any, Any, int]] = []  # (entity, handle, pointer), node by node in creation order
        self._timers: list[tuple[Any, Any, int]] = []
        self._guards: list[tuple[Any, Any, int]] = []
        self._services: list[tuple[Any, Any, int]] = []
        self._waitables: list[Any] = []
        self._taken: dict[int, Any] = {}  # subscription pointer -> its per-message GID handler (amphi_ros.guard)
        self._park_s: dict[int, float] = {}  # subscription pointer -> how long it rests after being drained
        self._parked: dict[int, float] = {}  # subscription pointer -> monotonic time it is waited on again
        self._resting: list[tuple[int, Any]] = []  # (subscription pointer, amphi_resting()): left out while true

    @staticmethod
    def supports(node: Node) -> bool:
        """Whether this executor can serve ``node`` (it has no clients)."""
        return not list(node.clients)

    def add_node(self, node: Node) -> bool:
        if node in self._nodes:
            return False
        if not self.supports(node):
            raise ValueError(f"LeanExecutor: {node.get_fully_qualified_name()} has clients")
        self._nodes.append(node)
        node.executor = self  # type: ignore[assignment]  # the node wakes us when it creates or destroys entities
        self.wake()
        return True

    def remove_node(self, node: Node) -> None:
        if node in self._nodes:
            self._nodes.remove(node)
            node.executor = None  # type: ignore[assignment]
            self.wake()

    def get_nodes(self) -> list[Node]:
        return list(self._nodes)

    def wake(self) -> None:
        self._dirty = True
        if self._guard is not None:
            self._guard.trigger()

    @property
    def context(self) -> Context:
        return self._context

    def _collect(self) -> None:
        """Handles and pointers of every entity, and a wait set that fits them."""
        def handles(entities: Any) -> list[tuple[Any, Any, int]]:
            out = []
            for e in entities:
                try:
                    out.append((e, e.handle, e.handle.pointer))
                except InvalidHandle:
                    continue
            return out

        self._dirty = False
        nodes = self._nodes
        self._subs = handles(e for n in nodes for e in n._subscriptions)
        self._taken = {ptr: e.amphi_taken for e, _, ptr in self._subs
                       if getattr(e, "amphi_taken", None) is not None and identity.available()}
        self._park_s = {ptr: e.amphi_park_s for e, _, ptr in self._subs if getattr(e, "amphi_park_s", 0.0) > 0.0}
        self._parked = {ptr: t for ptr, t in self._parked.items() if ptr in self._park_s}
        self._resting = [(ptr, e.amphi_resting) for e, _, ptr in self._subs
                         if getattr(e, "amphi_resting", None) is not None]
        self._timers = handles(e for n in nodes for e in n._timers)
        self._guards = handles(e for n in nodes for e in n._guards)
        self._services = handles(e for n in nodes for e in n._services)
        # Not waited on: the default QoS-event handlers rclpy gives every node's own /parameter_events publisher.
        # Nothing of ours reads parameter events, and each handler costs two Python calls per wake-up (an idle
        # spin_once of a 6-subscription node, alternating in one process: 25 µs minimum with them, 14 µs without).
        unused = {id(h) for n in nodes for h in _parameter_event_handlers(n)}
        self._waitables = [w for n in nodes for w in n.waitables if id(w) not in unused]
        extra = NumberOfEntities()
        for w in self._waitables:
            extra += w.get_num_entities()
        self._wait_set = _rclpy.WaitSet(
            len(self._subs) + extra.num_subscriptions, len(self._guards) + 2 + extra.num_guard_conditions,
            len(self._timers) + extra.num_timers, extra.num_clients, len(self._services) + extra.num_services,
            extra.num_events, self._context.handle)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        # One long function on purpose (75 lines, complexity 35): it is the per-wake-up hot path of every node, and
        # the point of this executor is to do that work without Python calls per entity (module docstring).
        if self._dirty:
            self._collect()
        ctx = self._context
        ws = self._wait_set
        subs, timers, guards, services, waitables = (self._subs, self._timers, self._guards, self._services,
                                                     self._waitables)
        ws.clear_entities()
        # An entity destroyed since the last collection (or by an earlier callback of this wake-up) raises
        # InvalidHandle: it is skipped (its destruction woke us, the next spin collects again).
        parked = self._parked
        now = 0.0
        if parked:
            now = time.monotonic()
            for ptr, until in list(parked.items()):
                if until <= now:
                    del parked[ptr]
        resting = {ptr for ptr, fn in self._resting if fn()} if self._resting else ()
        try:
            for _, h, ptr in subs:
                if (parked and ptr in parked) or (resting and ptr in resting):
                    continue  # resting (a flooded topic, one not needed now): not waited on, its queue keeps the newest
                ws.add_subscription(h)
            for _, h, _ in timers:
                ws.add_timer(h)
            for _, h, _ in guards:
                ws.add_guard_condition(h)
            for _, h, _ in services:
                ws.add_service(h)
            for w in waitables:
                w.add_to_wait_set(ws)
        except InvalidHandle:
            self._dirty = True
            return
        ws.add_guard_condition(self._guard.handle)
        ws.add_guard_condition(self._sigint_gc.handle)
        timeout_ns = -1 if timeout_sec is None or timeout_sec < 0 else int(timeout_sec * 1e9)
        if parked:  # wake up when the first parked subscription is due again
            due_ns = max(0, int((min(parked.values()) - now) * 1e9))
            timeout_ns = due_ns if timeout_ns < 0 else min(timeout_ns, due_ns)
        ws.wait(timeout_ns)
        if not ctx.ok():
            raise ExternalShutdownException()
        if timers:
            ready = ws.get_ready_entities("timer")
            if ready:
                for t, h, ptr in timers:
                    if ptr in ready:
                        try:
                            if not h.is_timer_ready():
                                continue
                            h.call_timer()
                        except InvalidHandle:
                            continue
                        t.callback()
        ready = ws.get_ready_entities("subscription")
        if ready:
            if len(ready) > 8:
                ready = set(ready)
            message_only = Subscription.CallbackType.MessageOnly
            taken_by_gid = self._taken
            for s, h, ptr in subs:
                if ptr in ready:
                    if taken_by_gid and ptr in taken_by_gid:
                        self._take_with_gid(h, ptr, taken_by_gid[ptr])
                        continue
                    try:
                        taken = h.take_message(s.msg_type, s.raw)
                    except InvalidHandle:
                        continue
                    if taken is not None:
                        if s._callback_type is message_only:
                            s.callback(taken[0])
                        else:
                            s.callback(*taken)
        if guards:
            ready = ws.get_ready_entities("guard_condition")
            for g, _, ptr in guards:
                if ptr in ready and g.callback is not None:
                    g.callback()
        if services:
            ready = ws.get_ready_entities("service")
            for srv, h, ptr in services:
                if ptr in ready:
                    try:
                        request, header = h.service_take_request(srv.srv_type.Request)
                    except (InvalidHandle, TypeError):
                        continue
                    if header is not None:
                        srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
        for w in waitables:
            if w.is_ready(ws):
                _run_coroutine(w.execute(w.take_data()))

    def _take_with_gid(self, h: Any, ptr: int, handler: Any) -> None:
        """Take one message with its writer's GID (amphi_ros.identity) and hand both to the subscription's handler;
        a subscription with a rest period (``amphi_park_s``) is drained and then rests."""
        park_s = self._park_s.get(ptr, 0.0)
        for _ in range(DRAIN_MAX if park_s else 1):
            try:
                with h:
                    item = identity.take(h)
            except InvalidHandle:
                return
            if item is None:
                break
            handler(*item)
        if park_s:
            self._parked[ptr] = time.monotonic() + park_s

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        for node in list(self._nodes):
            self.remove_node(node)
        if self._sigint_gc is not None:
            # Not destroyed here: rclpy's signal thread triggers the registered guard conditions from a lock-free
            # list, and after a SIGINT it may still be on its way there (late on a loaded machine) while this
            # teardown runs — a guard condition finalized under it crashed the process (core dump: SIGSEGV in
            # rcl_trigger_guard_condition on that thread). It is kept until rclpy.shutdown has joined that thread.
            _RETIRED_SIGNAL_GUARDS.append(self._sigint_gc)
            self._sigint_gc = None  # type: ignore[assignment]
        if self._guard is not None:
            self._guard.destroy()
            self._guard = None  # type: ignore[assignment]
        self._wait_set = None
        return True


_RETIRED_SIGNAL_GUARDS: list[SignalHandlerGuardCondition] = []  # see LeanExecutor.shutdown


def _parameter_event_handlers(node: Node) -> list[Any]:
    """The QoS-event handlers of ``node``'s /parameter_events publisher (rclpy's defaults; none once destroyed)."""
    pub = getattr(node, "_parameter_event_publisher", None)
    return list(getattr(pub, "event_handlers", None) or ())


def release_signal_guards() -> None:
    """Destroy the SIGINT guard conditions of shut-down executors; call after ``rclpy.try_shutdown()`` (which
    uninstalls rclpy's signal handlers and joins their thread)."""
    while _RETIRED_SIGNAL_GUARDS:
        _RETIRED_SIGNAL_GUARDS.pop().destroy()


def _run_coroutine(coro: Any) -> None:
    """Run a coroutine that does not wait on anything (a waitable's ``execute``) to its end."""
    try:
        coro.send(None)
    except StopIteration:
        return
    coro.close()
    raise RuntimeError("LeanExecutor: a waitable's execute() awaited something")


def executor_name(env: dict[str, str] | None = None) -> str:
    """``AMPHI_EXECUTOR`` (validated), default ``lean``."""
    name = (env if env is not None else os.environ).get(EXECUTOR_ENV, "") or DEFAULT_EXECUTOR
    if name not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}: expected one of {', '.join(EXECUTORS)}, got {name!r}")
    return name


def make_executor(nodes: Sequence[Node], name: str | None = None, context: Context | None = None) -> Any:
    """An executor of the kind ``name`` (default: ``AMPHI_EXECUTOR``) with ``nodes`` added.

    ``lean`` falls back to ``SingleThreadedExecutor`` when some node has entities it does not serve.
    """
    name = name or executor_name()
    if name == "lean" and not all(LeanExecutor.supports(n) for n in nodes):
        name = "single"
    executor: Any
    if name == "lean":
        executor = LeanExecutor(context=context)
    elif name == "events":
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor(context=context)
    else:
        executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    return executor


def profile_path(node_fqn: str, env: dict[str, str] | None = None) -> Path | None:
    """Where ``AMPHI_PROFILE_DIR`` wants the cProfile of this node process, or None."""
    directory = (env if env is not None else os.environ).get(PROFILE_ENV)
    if not directory:
        return None
    return Path(directory) / (node_fqn.strip("/").replace("/", "_") + ".prof")


def profiled(fn: Callable[[], int], path: Path | None) -> int:
    """``fn()``, under cProfile if ``path`` is given (the profile is written there even if ``fn`` raises)."""
    if path is None:
        return fn()
    # AMPHI_PROFILE_CLOCK=cpu: the calling thread's CPU time instead of wall time (on a machine with fewer cores than
    # processes, wall time charges a call for the time another process held the CPU)
    cpu = os.environ.get(PROFILE_CLOCK_ENV, "wall") == "cpu"
    prof = cProfile.Profile(time.thread_time) if cpu else cProfile.Profile()
    try:
        return prof.runcall(fn)
    finally:
        path.parent.mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(path))
