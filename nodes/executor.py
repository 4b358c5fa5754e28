"""The shared spin loop's executor, and every use of rclpy's private API in the project.

rclpy's public executors cost too much per message for a 200 Hz graph of
Python nodes (:class:`LeanExecutor`), and the recorder takes serialized
messages from subscriptions that are not a node's (:func:`raw_subscription`).
Both need rclpy's internals (``rclpy.impl`` wait sets and handles, the
``Executor``'s task list and guard conditions, ``Subscription._callback_type``,
``Node._time_source`` and its ``_clock_sub``): they are all here, written against
:data:`RCLPY_SERIES`, and this module refuses to load with another rclpy
(:func:`check_rclpy_version`), whose internals may differ.
"""
from __future__ import annotations

import inspect
import time
from importlib.metadata import version
from typing import Callable

from rclpy.event_handler import EventHandler
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException, TimeoutObject
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rclpy.task import Task
from rclpy.type_support import check_is_valid_msg_type

#: The rclpy release series (major.minor) whose internals this module was written against.
RCLPY_SERIES = "7.1"


def check_rclpy_version(installed: str) -> None:
    """Raise ImportError (one line) unless ``installed`` is of :data:`RCLPY_SERIES`."""
    if installed.split(".")[:2] != RCLPY_SERIES.split("."):
        raise ImportError(f"nodes/executor.py uses rclpy {RCLPY_SERIES}.x internals, but rclpy "
                          f"{installed} is installed: install rclpy {RCLPY_SERIES}.x (see "
                          f"constraints.txt) or port nodes/executor.py")


try:
    check_rclpy_version(version("rclpy"))
except ImportError as exc:     # one line for the user, not a traceback through the imports
    raise SystemExit(f"freeflyer: {exc}") from None

#: [s wall] Services and the sim-time clock are polled at least this often (LeanExecutor).
POLL_PERIOD = 0.1
#: [s wall] QoS events (incompatible-QoS warnings ...) are polled this often: a container has
#: dozens of them, each added to the poll's wait set.
EVENT_POLL_PERIOD = 1.0
#: Messages a LeanExecutor hands over from its LocalBus between two waits (some seven ticks of
#: the one-process graph, whose tick makes 27 deliveries).
BUS_BATCH = 200
#: What an rcl call raises once another party (a container host, a test) shut the context down.
SHUTDOWN_ERRORS = (_rclpy.RCLError, InvalidHandle)


def wake_only_when(subscription: Subscription, needed: Callable[[], bool]) -> Subscription:
    """Let ``subscription`` wake a :class:`LeanExecutor` only while ``needed()`` is true.

    Otherwise its messages wait in DDS's queue (the subscription's depth)
    and are taken, in order, the next time the loop wakes for anything else,
    before the messages that woke it, and every :data:`POLL_PERIOD` at the
    latest. Other executors ignore this.
    """
    subscription.wake_when = needed
    return subscription


def detach_time_source(node: Node) -> None:
    """Destroy the /clock subscription of ``node``'s rclpy TimeSource (a container's nodes
    share one: :func:`nodes.transport.share_sim_clock`); the node's clock stays on
    simulation time, its time set by whoever took the subscription's place."""
    node._time_source.detach_node()


def raw_subscription(node: Node, msg_class, topic: str, qos: QoSProfile):
    """An rcl subscription of ``node`` that is not in the node's entity lists (nothing spins
    it): its owner takes serialized messages with ``handle.take_message(msg_class, True)``,
    waits on it with ``wait_set.add_subscription(handle)`` and destroys it with
    ``handle.destroy_when_not_in_use()`` (the recorder's lean loop, nodes/recorder.py)."""
    check_is_valid_msg_type(msg_class)
    with node.handle:
        return _rclpy.Subscription(node.handle, msg_class, topic, qos.get_c_qos_profile())


class LeanExecutor(Executor):
    """The shared spin loop's executor: one wait set kept across waits, every ready message taken.

    rclpy's ``SingleThreadedExecutor`` rebuilds its wait set (and a timeout
    timer) at every ``spin_once`` from every entity of every node, QoS event
    handlers included, and runs one callback per wait through a ``Task``,
    which costs more than a tick's work of a small node. This executor gathers
    the entities once (again only when rclpy reports a change: ``wake()`` on
    every entity created or destroyed, ``add_node``, ``remove_node``) and per
    wake-up takes every queued message of every ready subscription and calls
    its callback directly, in the spinning thread.

    * In the wait set: subscriptions, timers, clients, guard conditions, the
      SIGINT guard, and the nodes' waitables except QoS event handlers (the
      recorder's ``RawStream`` is one).
    * Polled every :data:`POLL_PERIOD`, never waking the loop: services (the
      seven parameter services of every node, whose wait-set entries would
      cost more than a container's messages; a request waits up to that long)
      and, every :data:`EVENT_POLL_PERIOD`, QoS event handlers (incompatible-QoS
      warnings ...).
    * Taken at every wake-up, before the messages that woke the loop, and at
      every poll: the node's sim-time ``/clock`` subscription (rclpy's
      ``TimeSource``, when the executor spins a single node: a container's
      nodes share one subscription, :func:`nodes.transport.share_sim_clock`;
      ``/clock`` goes out first in each tick, so the node's clock is current
      when its inputs are handled), and the conditional subscriptions
      (:func:`wake_only_when`: the tick inputs of
      :func:`nodes.transport.subscribe_payloads`, the plant's commands) while
      their predicate is false. A process then wakes once per tick, for the
      input that completes it, instead of once per message and once more for
      the clock: a wait on Fast DDS costs far more than an empty take. A
      sim-time timer fires up to :data:`POLL_PERIOD` late when nothing else
      arrives.
    * After each wait, the messages on the container's
      :class:`~nodes.transport.LocalBus` (``bus``), :data:`BUS_BATCH` at
      most. The wait does not block while the bus holds messages; before
      each wait, the bus's deferred DDS messages go out
      (:meth:`~nodes.transport.LocalBus.flush`).

    Single-threaded: callback groups are not consulted. Coroutine callbacks
    and ``create_task`` work as in rclpy (run as tasks until done).
    """

    def __init__(self, *, context=None, bus=None) -> None:
        super().__init__(context=context)
        self.bus = bus              # the process's LocalBus (nodes/transport.py), if any
        self._stale = True          # the entity lists must be gathered again
        self._wait_set = None
        self._n_waitable = None     # entity counts of the waitables the wait set was sized for
        self._next_poll = 0.0
        self._next_event_poll = 0.0
        self.wakeups = 0            # waits that returned (for benchmarks)
        self.taken = 0              # messages taken

    # -------------------------------------------------------- entity changes
    def wake(self) -> None:
        self._stale = True
        super().wake()

    def add_node(self, node: Node) -> bool:
        self._stale = True
        return super().add_node(node)

    def remove_node(self, node: Node) -> None:
        self._stale = True
        super().remove_node(node)

    def _gather(self) -> None:
        """Entity lists, handle tuples and the wait set (sized for them)."""
        self._stale = False
        subs, lazy, conditional, events, waitables = [], [], [], [], []
        timers, services, clients, guards = [], [], [], []
        nodes = self.get_nodes()
        alone = len(nodes) == 1      # a TimeSource's /clock taken lazily only then
        for node in nodes:
            clock_sub = getattr(getattr(node, "_time_source", None), "_clock_sub", None)
            for sub in node.subscriptions:
                entry = (sub.handle.take_message, sub.msg_type, sub.raw, sub.callback,
                         sub._callback_type is Subscription.CallbackType.WithMessageInfo)
                needed = getattr(sub, "wake_when", None)
                if sub is clock_sub and alone:
                    lazy.append((sub.handle, entry))
                elif needed is not None:
                    conditional.append((sub.handle, entry, needed))
                else:
                    subs.append((sub.handle, entry))
            timers += node.timers
            services += node.services
            clients += node.clients
            guards += node.guards
            for w in node.waitables:
                (events if isinstance(w, EventHandler) else waitables).append(w)
        self._subs = {h.pointer: entry for h, entry, *_ in subs + conditional}
        self._sub_handles = [h for h, _ in subs]
        self._lazy = [entry for _, entry in lazy]
        self._conditional = conditional
        self._timers = {t.handle.pointer: t for t in timers}
        self._services = {s.handle.pointer: s for s in services}
        self._clients = {c.handle.pointer: c for c in clients}
        self._guards = {g.handle.pointer: g for g in guards}
        self._guard_handles = [g.handle for g in guards] + [self._guard.handle,
                                                            self._sigint_gc.handle]
        self._waitables = waitables
        self._events = events
        self._n_waitable = self._count(waitables)
        n_sub, n_gc, n_tmr, n_cli, n_srv, n_ev = self._n_waitable
        with self._context.handle:
            self._wait_set = _rclpy.WaitSet(
                len(subs) + len(conditional) + n_sub, len(self._guard_handles) + n_gc,
                len(timers) + n_tmr,
                len(clients) + n_cli, n_srv, n_ev, self._context.handle)
            self._poll_set = (_rclpy.WaitSet(0, 0, 0, 0, len(services), len(events),
                                             self._context.handle)
                              if events or services else None)

    @staticmethod
    def _count(waitables) -> tuple[int, ...]:
        """(subscriptions, guard conditions, timers, clients, services, events) of waitables."""
        n = [0] * 6
        for w in waitables:
            e = w.get_num_entities()
            for i, k in enumerate((e.num_subscriptions, e.num_guard_conditions, e.num_timers,
                                   e.num_clients, e.num_services, e.num_events)):
                n[i] += k
        return tuple(n)

    # ------------------------------------------------------------------ spin
    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait (at most ``timeout_sec``, None: until something happens) and run
        everything that is ready: every queued message of every ready subscription."""
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        if self._tasks:
            self._run_tasks()
        if self._stale or (self._waitables and self._count(self._waitables) != self._n_waitable):
            self._gather()
        if isinstance(timeout_sec, TimeoutObject):        # from spin_until_future_complete
            timeout_sec = timeout_sec.timeout
        now = time.monotonic()
        wait = POLL_PERIOD if timeout_sec is None or timeout_sec < 0 else timeout_sec
        wait = max(0.0, min(wait, self._next_poll - now))
        bus = self.bus
        if bus is not None:
            bus.flush()         # what only outside readers take, once the last batch is done
            if bus.queue:
                wait = 0.0
        ws = self._wait_set
        ws.clear_entities()
        for h in self._sub_handles:
            ws.add_subscription(h)
        deferred = []
        for h, entry, needed in self._conditional:
            if needed():
                ws.add_subscription(h)
            else:
                deferred.append(entry)
        for h in self._guard_handles:
            ws.add_guard_condition(h)
        for t in self._timers.values():
            ws.add_timer(t.handle)
        for c in self._clients.values():
            ws.add_client(c.handle)
        for w in self._waitables:
            w.add_to_wait_set(ws)
        ws.wait(int(wait * 1e9))
        self.wakeups += 1
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        for entry in self._lazy:
            self._take_all(entry)
        for entry in deferred:
            self._take_all(entry)
            if self._stale:
                return
        self._dispatch(ws)
        if bus is not None and not self._stale:
            bus.deliver(BUS_BATCH)
        if time.monotonic() >= self._next_poll:
            self._poll()

    def spin_once_until_future_complete(self, future, timeout_sec: float | None = None) -> None:
        future.add_done_callback(lambda _: self.wake())
        self.spin_once(timeout_sec)

    def _dispatch(self, ws) -> None:
        if self._timers:
            for p in ws.get_ready_entities("timer"):
                tmr = self._timers.get(p)
                if tmr is not None and tmr.handle.is_timer_ready():
                    tmr.handle.call_timer()
                    self._call(tmr.callback)
                    if self._stale:
                        return
        subs = self._subs
        for p in ws.get_ready_entities("subscription"):
            entry = subs.get(p)
            if entry is not None:
                self._take_all(entry)
                if self._stale:         # a callback created or destroyed an entity
                    return
        if self._clients:
            for p in ws.get_ready_entities("client"):
                client = self._clients.get(p)
                if client is not None:
                    header, response = client.handle.take_response(client.srv_type.Response)
                    if header is not None:
                        try:
                            future = client.get_pending_request(header.request_id.sequence_number)
                        except KeyError:
                            continue        # the request was cancelled
                        future._set_executor(self)
                        future.set_result(response)
        if self._guards:
            for p in ws.get_ready_entities("guard_condition"):
                gc = self._guards.get(p)
                if gc is not None and gc.callback is not None:
                    self._call(gc.callback)
        for w in self._waitables:
            if w.is_ready(ws):
                self._run_waitable(w)

    def _take_all(self, entry) -> None:
        """Take and handle every queued message of one subscription."""
        take, msg_type, raw, callback, with_info = entry
        while True:
            got = take(msg_type, raw)
            if got is None:
                return
            self.taken += 1
            result = callback(*got) if with_info else callback(got[0])
            if result is not None and inspect.iscoroutine(result):   # the usual None: no test
                self._start(Task(result, executor=self))

    def _poll(self) -> None:
        """The polled entities (lazy subscriptions, services, QoS events), without blocking."""
        now = time.monotonic()
        self._next_poll = now + POLL_PERIOD
        events = self._events if now >= self._next_event_poll else ()
        if events:
            self._next_event_poll = now + EVENT_POLL_PERIOD
        for entry in self._lazy:
            self._take_all(entry)
        for _, entry, _ in self._conditional:
            self._take_all(entry)
            if self._stale:
                return
        ps = self._poll_set
        if ps is None:
            return
        ps.clear_entities()
        for srv in self._services.values():
            ps.add_service(srv.handle)
        for e in events:
            e.add_to_wait_set(ps)
        ps.wait(0)
        for p in ps.get_ready_entities("service"):
            srv = self._services.get(p)
            while srv is not None:
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
                if header is None:
                    break
                srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
                if self._stale:
                    return
        for e in events:
            if e.is_ready(ps):
                self._run_waitable(e)

    # ---------------------------------------------------------- coroutines
    def _call(self, callback) -> None:
        result = callback()
        if inspect.iscoroutine(result):
            self._start(Task(result, executor=self))

    def _run_waitable(self, w) -> None:
        data = w.take_data()
        for future in w._futures:
            future._set_executor(self)
        self._start(Task(w.execute, (data,), executor=self))

    def _start(self, task: Task) -> None:
        task()
        if task.exception() is not None:
            raise task.exception()
        if not task.done():
            with self._tasks_lock:
                self._tasks.append((task, None, None))

    def _run_tasks(self) -> None:
        with self._tasks_lock:
            tasks, self._tasks = self._tasks, []
        for task, entity, node in tasks:
            if not task.done() and not task.executing():
                task()
            if task.exception() is not None:
                raise task.exception()
        with self._tasks_lock:
            self._tasks = [t for t in tasks if not t[0].done()] + self._tasks

