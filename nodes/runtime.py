"""What every node shares: the loopback default, the spin loop, config from parameters.

* :func:`ensure_localhost_discovery` sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
  when it is unset. Every entry point calls it (through :func:`main`) before
  ``rclpy.init``: DDS discovery must never leave the machine.
* :func:`main` is the one ``main()`` of every node (ros2/demos pattern):
  init, build, spin until the node says it is finished, clean shutdown.
* :func:`spin` / :func:`spin_all` are the shared spin loop, on a
  :class:`LeanExecutor` (one cached wait set, every ready message taken).
* :func:`subscribe` and :class:`TickOutputs` carry messages as bytes through
  :mod:`msgs_py.cdr` (raw subscriptions, ``publish(bytes)``): the nodes see
  ordinary message objects, at a fraction of rclpy's conversion cost. In a
  composed process (:func:`use_local_bus`) they pass between its nodes on a
  :class:`LocalBus` instead of DDS.
* :func:`config_section` reads a config section (``robot``, ``plant`` ...) from the
  node's parameters (``--ros-args --params-file config/robot.yaml``) and
  validates it with the same code as the file loader; without such parameters
  it falls back to the repository's default file and says so.
"""
from __future__ import annotations

import faulthandler
import gc
import inspect
import os
import signal
import threading
import time
import weakref
from collections import deque
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, TypeVar

import rclpy
from rclpy.event_handler import EventHandler
from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException, TimeoutObject
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.task import Task

from msgs_py.cdr import DecodeError, decode, encode
from msgs_py.convert import stamp, stamp_ns
from sim_bridge.config import CONFIG_DIR, ConfigError, Fields, load_section, section_from_parameters

DISCOVERY_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"
#: Makes a node print the stacks of all its threads (:func:`main`; the launcher's last resort).
STACK_DUMP_SIGNAL = signal.SIGUSR1
#: [s wall] QoS events and the sim-time clock are polled at least this often (LeanExecutor).
POLL_PERIOD = 0.1
#: Messages a LeanExecutor hands over from the LocalBus between two waits (some seven ticks of
#: the composed graph, whose tick makes 27 deliveries).
BUS_BATCH = 200

#: Subscriptions that wake the spin loop only while a predicate holds (:func:`wake_only_when`).
_WAKE_POLICY: "weakref.WeakKeyDictionary[Subscription, Callable[[], bool]]" = (
    weakref.WeakKeyDictionary())

T = TypeVar("T")
_STOP = threading.Event()      # SIGINT / SIGTERM received (init_process)
_BUS: "LocalBus | None" = None  # this process's in-process delivery (use_local_bus), if any


def ensure_localhost_discovery(env: dict | None = None) -> None:
    """Keep DDS discovery on loopback unless the user explicitly chose otherwise."""
    env = os.environ if env is None else env
    if not env.get(DISCOVERY_VAR):
        env[DISCOVERY_VAR] = "LOCALHOST"


@contextmanager
def ros_session(args: list[str] | None = None) -> Iterator[None]:
    """rclpy initialised on loopback-only discovery for a tool; shut down on exit."""
    ensure_localhost_discovery()
    rclpy.init(args=args)
    try:
        yield
    finally:
        rclpy.try_shutdown()


def init_process(args: list[str] | None = None) -> None:
    """rclpy for a node process: loopback discovery, and SIGINT / SIGTERM handled here.

    rclpy's own handlers shut the context down from their thread while the spin loop may be
    inside an rcl call on that context's handles (seen: a recorder segfault on Ctrl-C). Ours
    only set :func:`stop_requested`; the spin loops (:func:`spin_all`, the recorder's lean
    loop) see it within ``POLL_PERIOD`` and return, and the node shuts down from the main
    thread. SIGUSR1 prints every thread's stack (from C, without the GIL): the launcher
    sends it to a node that ignored SIGINT and SIGTERM before killing it.
    """
    ensure_localhost_discovery()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: _STOP.set())
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)


def stop_requested() -> bool:
    """SIGINT or SIGTERM received (:func:`init_process`)."""
    return _STOP.is_set()


def main(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Run one node until it finishes, Ctrl-C, SIGTERM or an external shutdown; returns the
    exit code."""
    init_process(args)
    node = None
    try:
        node = node_factory()
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (_rclpy.RCLError, InvalidHandle):
        # The context shut down by another party (a composed host, a test): not an error.
        if rclpy.ok():
            raise
    except ConfigError as exc:
        print(f"[{getattr(node, 'get_name', lambda: 'node')()}] configuration error: {exc}",
              flush=True)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def spin(node: Node, executor=None) -> None:
    """The shared spin loop: runs callbacks until ``node.finished`` becomes true."""
    spin_all([node], executor)


def spin_all(nodes: list[Node], executor=None) -> None:
    """Spin several nodes on one executor until any of them is ``finished`` (composed mode).

    Default executor: a :class:`LeanExecutor` of the nodes' context (shut down on return).

    Everything built so far (modules, models, the nodes) is frozen out of the cyclic
    garbage collector first: a full collection would otherwise scan those ~80 000
    objects, 30 ms and more each time, a latency spike every few seconds of a run.
    """
    gc.collect()
    gc.freeze()
    own = executor is None
    executor = executor or LeanExecutor(context=nodes[0].context if nodes else None)
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok(context=executor.context) and not stop_requested() and not any(
                getattr(n, "finished", False) for n in nodes):
            executor.spin_once(timeout_sec=0.1)
    finally:
        for node in nodes:
            executor.remove_node(node)
        if own:
            executor.shutdown()


class LeanExecutor(Executor):
    """The shared spin loop's executor: one wait set kept across waits, every ready message taken.

    rclpy's ``SingleThreadedExecutor`` rebuilds its wait set (and a timeout
    timer) at every ``spin_once`` from every entity of every node, QoS event
    handlers included, and runs one callback per wait through a ``Task``:
    about 97 us of CPU per received message here. This executor gathers the
    entities once (again only when rclpy reports a change: ``wake()`` on every
    entity created or destroyed, ``add_node``, ``remove_node``) and per wake-up
    takes every queued message of every ready subscription and calls its
    callback directly, in the spinning thread.

    * In the wait set: subscriptions, timers, clients, guard conditions, the
      SIGINT guard, and the nodes' waitables except QoS event handlers (the
      recorder's ``RawStream`` is one).
    * Polled every :data:`POLL_PERIOD`, never waking the loop: services (the
      seven parameter services of every node, whose wait-set entries would
      cost more than the messages in the composed graph; a request waits up to
      that long) and QoS event handlers (incompatible-QoS warnings ...).
    * Taken at every wake-up, before the messages that woke the loop, and at
      every poll (only when the executor spins a single node, see below):
      the node's sim-time ``/clock`` subscription (rclpy's ``TimeSource``;
      ``/clock`` goes out first in each tick, so the node's clock is current
      when its inputs are handled), and the conditional subscriptions
      (:func:`wake_only_when`, the tick inputs of :func:`subscribe_inputs`)
      while their predicate is false. A node then wakes once per tick, for the
      input that completes it, instead of once per upstream node and once
      more for the clock: every wake-up of a process costs about 100 us of CPU
      here (scheduler, cold caches), twenty times an empty take. A sim-time
      timer fires up to :data:`POLL_PERIOD` late when nothing else arrives.
      Composed nodes (several in one executor) never block on one another:
      there, every subscription is simply in the wait set.
    * After each wait, the messages on the process's :class:`LocalBus`
      (composed mode), :data:`BUS_BATCH` at most. The wait does not block
      while the bus holds messages.

    Single-threaded: callback groups are not consulted. Coroutine callbacks
    and ``create_task`` work as in rclpy (run as tasks until done).
    """

    def __init__(self, *, context=None) -> None:
        super().__init__(context=context)
        self._stale = True          # the entity lists must be gathered again
        self._wait_set = None
        self._n_waitable = None     # entity counts of the waitables the wait set was sized for
        self._next_poll = 0.0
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
        alone = len(nodes) == 1      # polled and conditional subscriptions only then
        for node in nodes:
            clock_sub = getattr(getattr(node, "_time_source", None), "_clock_sub", None)
            for sub in node.subscriptions:
                entry = (sub.handle.take_message, sub.msg_type, sub.raw, sub.callback,
                         sub._callback_type is Subscription.CallbackType.WithMessageInfo)
                needed = _WAKE_POLICY.get(sub) if alone else None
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
        bus = _BUS
        if bus is not None and bus.queue:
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
        self._next_poll = time.monotonic() + POLL_PERIOD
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
        for e in self._events:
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
        for e in self._events:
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


def config_section(node: Node, section: str, default_file: str | Path | None = None) -> Fields:
    """The ``section.*`` parameters of ``node`` as validated :class:`Fields`.

    Without any such parameter, reads ``default_file`` (default:
    ``config/<section>.yaml``) and logs that it did; ``default_file=""`` makes
    the section mandatory.
    """
    params = {name: p.value for name, p in node.get_parameters_by_prefix(section).items()}
    if params:
        return section_from_parameters({f"{section}.{k}": v for k, v in params.items()},
                                       section, f"node '{node.get_name()}' parameters")
    if default_file == "":
        raise ConfigError(f"node '{node.get_name()}': no '{section}.*' parameters; pass its "
                          f"file with --ros-args --params-file")
    path = Path(default_file) if default_file else CONFIG_DIR / f"{section}.yaml"
    node.get_logger().info(f"no '{section}.*' parameters: using {path}")
    return load_section(path, section)


class StampGuard:
    """Accepts a message only if its stamp is newer than the last accepted one (per input).

    Duplicates (the plant re-sends a tick at start-up) and out-of-order
    messages are dropped and counted.
    """

    def __init__(self):
        self.last_ns: dict[str, int] = {}
        self.rejected: dict[str, int] = {}

    def accept(self, key: str, header_stamp) -> bool:
        ns = stamp_ns(header_stamp)
        if ns <= self.last_ns.get(key, -1):
            self.rejected[key] = self.rejected.get(key, 0) + 1
            return False
        self.last_ns[key] = ns
        return True


class TickSync:
    """Gathers one tick's messages from several inputs and fires once the set is complete.

    ``required(stamp_ns)`` names the inputs expected at that stamp (a 3 Hz
    sensor is expected only on its ticks, :func:`sim_bridge.clock.due`), which
    keeps a lockstep run deterministic whatever order DDS delivers topics in.
    Incomplete older ticks are dropped (and counted) once a newer tick completes.

    A repeat of the tick already handled (the plant re-sends tick 0 until the
    graph answers it) calls ``on_repeat`` once per repeat of the first required
    input, so the node can send its outputs again and the repeat travels down
    the chain to whichever node missed it while starting.

    ``trigger`` is the input that completed the last tick, if it is one that
    every tick so far had (two ticks at least): the last to arrive, from the
    upstream node nearest in the chain. :meth:`wakes` tells the spin loop which inputs must wake it
    (:func:`subscribe_inputs`): the trigger alone, or every input while a
    pending tick holds the trigger but misses another one (which then arrived
    late: the trigger follows whichever input completes the ticks).
    """

    def __init__(self, required: Callable[[int], tuple[str, ...]],
                 callback: Callable[[int, dict], None],
                 on_repeat: Callable[[int], None] | None = None):
        self.required, self.callback, self.on_repeat = required, callback, on_repeat
        self.pending: dict[int, dict] = {}
        self._expected: dict[int, tuple[str, ...]] = {}   # required(ns) of each pending tick
        self.last_fired = -1
        self.dropped_ticks = 0
        self.stale = 0
        self.trigger: str | None = None
        self._every_tick: set[str] | None = None   # inputs every fired tick had
        self._fired = 0

    def add(self, key: str, header_stamp, msg) -> None:
        ns = stamp_ns(header_stamp)
        if ns <= self.last_fired:
            self.stale += 1
            if ns == self.last_fired and self.on_repeat and key == self.required(ns)[0]:
                self.on_repeat(ns)
            return
        group = self.pending.get(ns)
        if group is None:
            group = self.pending[ns] = {}
            self._expected[ns] = self.required(ns)
        group[key] = msg
        for k in self._expected[ns]:
            if k not in group:
                return
        if len(self.pending) > 1:
            self.dropped_ticks += sum(1 for s in self.pending if s < ns)
            self.pending = {s: g for s, g in self.pending.items() if s > ns}
            self._expected = {s: e for s, e in self._expected.items() if s > ns}
        else:
            self.pending, self._expected = {}, {}
        self.last_fired = ns
        keys = set(group)
        self._every_tick = keys if self._every_tick is None else self._every_tick & keys
        self._fired += 1
        self.trigger = key if self._fired >= 2 and key in self._every_tick else None
        self.callback(ns, group)

    def wakes(self, key: str) -> bool:
        """Must a message of input ``key`` wake the spin loop now? (see the class docstring)"""
        trigger = self.trigger
        if trigger is None or key == trigger:
            return True
        for group in self.pending.values():
            if trigger in group:
                return True
        return False


class LocalBus:
    """In-process delivery of catalog topics between composed nodes (rclcpp's intra-process
    communication, which rclpy lacks; :func:`use_local_bus`).

    :class:`TickOutputs` puts each message's CDR bytes on the bus for every
    :func:`subscribe` callback of its topic in the process, in publication
    order; DDS still carries it when a subscriber outside the bus is matched
    (the recorder, ``freeflyer echo``, rclpy's own ``/clock`` subscriptions)
    and, for late joiners, always on a transient-local topic. Each subscriber
    decodes its own copy, as from DDS.

    The executor calls :meth:`deliver` after each wait (:class:`LeanExecutor`):
    it hands over the queued messages, and those their callbacks publish, in
    order, until the queue is empty or :data:`BUS_BATCH` messages went (a
    lockstep graph would otherwise run to its end in one call); the executor
    then waits again (without blocking while messages are queued) and serves
    DDS and timers. A ``wait`` costs here some 70 us of CPU, more than a hop's
    deliveries: one wait per hop made the composed graph slower than with DDS
    delivery (0.93x against 1.05x real time).
    A node's sim-time clock (``/clock`` over DDS) thus lags the stamps of the
    messages it handles by up to a batch; the tick path uses the stamps only.
    """

    def __init__(self) -> None:
        self.subscribers: dict[str, list[Callable[[bytes], None]]] = {}
        self.queue: deque[tuple[Callable[[bytes], None], bytes]] = deque()

    def subscribe(self, name: str, receive: Callable[[bytes], None]) -> None:
        self.subscribers.setdefault(name, []).append(receive)

    def publish(self, name: str, data: bytes) -> None:
        for receive in self.subscribers.get(name, ()):
            self.queue.append((receive, data))

    def deliver(self, limit: int) -> int:
        """Hand over queued messages (those published meanwhile included) until the queue is
        empty or ``limit`` went; returns how many."""
        queue, n = self.queue, 0
        while queue and n < limit:
            receive, data = queue.popleft()
            n += 1
            receive(data)
        return n


def use_local_bus() -> LocalBus:
    """Carry catalog topics between this process's nodes on a :class:`LocalBus` (composed
    mode); call it before the nodes are built."""
    global _BUS
    _BUS = LocalBus()
    return _BUS


class TickOutputs:
    """Publishes a node's outputs for a tick (serialized by :mod:`msgs_py.cdr`) and can send
    the same messages again; on the process's :class:`LocalBus` too, if it has one."""

    def __init__(self, node: Node, topics) -> None:
        self.pub = {t.name: node.create_publisher(t.type, t.name, t.qos) for t in topics}
        self._latched = {t.name for t in topics
                         if t.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL}
        self.sent: list[tuple[str, bytes]] = []
        self.sent_ns = -1

    def publish(self, ns: int, topic, msg, send: bool = True) -> None:
        """Publish ``msg`` as one of tick ``ns``'s outputs (``send=False``: only serialize and
        keep it, for :meth:`repeat` to send)."""
        if ns != self.sent_ns:
            self.sent, self.sent_ns = [], ns
        data = encode(msg)
        self.sent.append((topic.name, data))
        if send:
            self._send(topic.name, data)

    def repeat(self, ns: int) -> None:
        """Send the tick's outputs (again, if they went already), only if they are those of
        tick ``ns``."""
        if ns == self.sent_ns:
            for name, data in self.sent:
                self._send(name, data)

    def _send(self, name: str, data: bytes) -> None:
        pub, bus = self.pub[name], _BUS
        if bus is None:
            pub.publish(data)
            return
        bus.publish(name, data)
        if name in self._latched or pub.get_subscription_count():
            pub.publish(data)


def subscribe(node: Node, topic, callback: Callable) -> Subscription | None:
    """Subscribe ``callback(msg)`` to a catalog topic, the message decoded by :mod:`msgs_py.cdr`
    from the raw bytes (rclpy's own conversion costs several times more per message).

    A message that does not decode is logged (naming the topic) and dropped. On the process's
    :class:`LocalBus`, if it has one (then no DDS subscription is made: None is returned)."""
    cls, logger = topic.type, node.get_logger()

    def receive(data: bytes) -> None:
        try:
            msg = decode(data, cls)
        except DecodeError as exc:
            logger.error(f"{topic.name}: message dropped: {exc}", throttle_duration_sec=1.0)
            return
        callback(msg)

    if _BUS is not None:
        _BUS.subscribe(topic.name, receive)
        return None
    return node.create_subscription(cls, topic.name, receive, topic.qos, raw=True)


def subscribe_inputs(node: Node, topics, sync: TickSync, delay_ns: int = 0) -> None:
    """Feed each catalog topic's messages into ``sync`` under the topic's name; only the
    input that completes the ticks wakes the spin loop (:meth:`TickSync.wakes`).

    ``delay_ns``: each message is filed under its stamp plus this (an input a node takes one
    tick later, e.g. the command held over the step)."""
    def add(msg, name: str) -> None:
        key = msg.header.stamp if not delay_ns else stamp(stamp_ns(msg.header.stamp) + delay_ns)
        sync.add(name, key, msg)

    for topic in topics:
        sub = subscribe(node, topic, lambda msg, name=topic.name: add(msg, name))
        if sub is not None:
            wake_only_when(sub, lambda name=topic.name: sync.wakes(name))


def wake_only_when(subscription: Subscription, needed: Callable[[], bool]) -> Subscription:
    """Let ``subscription`` wake a :class:`LeanExecutor` only while ``needed()`` is true.

    Otherwise its messages wait in DDS's queue (the subscription's depth)
    and are taken, in order, the next time the loop wakes for anything else,
    before the messages that woke it, and every :data:`POLL_PERIOD` at the
    latest. Other executors ignore this.
    """
    _WAKE_POLICY[subscription] = needed
    return subscription
