"""How nodes send and take catalog topics: CDR bytes over DDS, or a container's in-process bus.

* :func:`subscribe_payloads` and :class:`TickOutputs` carry a topic's
  payloads (:mod:`sim_bridge.signals`) as bytes through its codec
  (:mod:`msgs_py.codecs`: raw subscriptions, ``publish(bytes)``): no rosidl
  message object on the tick path.
* A node built for a container (several nodes in one process,
  ``tools/container.py``) is handed the container's :class:`LocalBus`: the
  topics produced inside the container pass between its nodes on the bus;
  the others (produced in another process, or by a user) come over DDS. A
  node run alone from its entry script has no bus (``bus=None``): all DDS.
"""
from __future__ import annotations

import time
from collections import deque
from functools import lru_cache
from struct import Struct
from typing import Callable, Iterable

from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time

from msgs_py import bundle
from msgs_py import topics as T
from msgs_py.cdr import DecodeError
from msgs_py.codecs import ClockCodec
from nodes.executor import detach_time_source, wake_only_when
from nodes.tick_sync import TickSync
from sim_bridge.health import InputError

_TIME = Struct("<iI")       # builtin_interfaces/Time after the 4-byte encapsulation
#: /clock as the nodes take it: best effort as the publisher, but a queue deep enough that a
#: busy node does not skip a tick (the catalog's depth 1 would; the watchdogs count ticks):
#: 100 ticks, as the data topics' writers keep. Seen with 10: a controller answering the
#: clock in SAFE mode while the allocator answered the lockstep (off its path), starved for
#: about 65 ms in a loaded suite, lost the oldest three ticks of its queue.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)


class LocalBus:
    """In-process delivery of the topics produced inside one container (rclcpp's intra-process
    communication, which rclpy lacks).

    ``local``: the names of the topics whose producer is one of the container's
    nodes (from the catalog's ``Topic.producer``, ``tools/graph.py``). Only
    those go on the bus; a subscription to any other topic is a DDS one. The
    bus keys topics by their catalog name (``Topic.name``) and DDS resolves
    ``Topic.relative`` in the nodes' namespace: a container's nodes share one
    (the process's ``__ns``), so a key names one topic in any namespace.

    :class:`TickOutputs` puts each message's CDR bytes on the bus for every
    :func:`subscribe` callback of its topic in the container, in publication
    order; DDS still carries it when a subscriber outside the bus is matched
    (the other container, the recorder, ``freeflyer echo``) and, for late
    joiners, always on a transient-local topic. ``urgent``: the local topics
    the lockstep waits for in another process (``tools/graph.py``): they go
    out on DDS at once. Beside them (:meth:`defers`), the others, read off
    the lockstep's path only (transient-local ones too), are held
    (:meth:`defer`) until the executor waits again (:meth:`flush`): the
    messages the lockstep waits for are not queued behind the others. A
    container of the whole graph has nothing to put first: it holds nothing.

    The launch's recorder takes the container's tick messages in one bundle per
    wait (:mod:`msgs_py.bundle`): once :meth:`record_on` has made the bundle's
    publisher, :meth:`record` adds each message of a :func:`bundle.bundled`
    local topic, numbered per topic, while a subscriber of the bundle is
    matched, and :meth:`flush` sends them (a container that holds nothing:
    also before each hand-over, :meth:`deliver`). A topic's own DDS messages
    then go only to its other readers.

    Between the two containers of a deployment the launch asks for tick
    bundles too (``exported``, ``imported``: ``tools/graph.py``): once
    :meth:`tick_on` has made them, the local topics the other container takes
    (:meth:`export`) go to it in one message per wait, the first thing
    :meth:`flush` sends, instead of one DDS message each, and the topics it
    sends this one (``imported``) come out of its bundle to their readers here,
    on no subscription of their own. Each is still published on its own for
    any other reader (``freeflyer echo``, a live view) and, transient local,
    for late joiners; a container started without tick bundles takes them as
    topics (a simulator of the user's, hardware in the loop).

    A topic the bus does not carry comes over DDS on one subscription for the
    whole container (:meth:`subscribe_dds`, the first reader's node's), each
    message handed to every reader in turn; it wakes the container's spin
    loop only while one of its readers needs it to (the reader's ``wake``,
    :func:`nodes.executor.wake_only_when`; a reader without one always does).
    A message, from the bus or DDS, is decoded and checked once for all the
    readers that take it with the same
    codec (:meth:`decoded`; :func:`msgs_py.codecs.topic_codecs` gives the nodes
    of a configuration the same codecs): they share its payload, which no
    stage changes, as the one-loop runner's stages do. On the bus, the
    payload a node published is handed over with its bytes when its codec is
    exact (``Codec.exact``: the check of the payload is what decoding its
    bytes gives), so only the check runs, as in rclcpp's intra-process
    delivery of the message itself.

    The container's executor calls :meth:`deliver` after each wait
    (:class:`nodes.executor.LeanExecutor`): it hands over the queued messages,
    and those their callbacks publish, in order, until the queue is empty or
    ``limit`` messages went (a lockstep graph would otherwise run to its end in
    one call); the executor then waits again (without blocking while messages
    are queued) and serves DDS and timers. One wait per hop would cost more
    than the hop's deliveries. A node's sim-time clock (``/clock`` over DDS)
    thus lags the stamps of the messages it handles by up to a batch; the tick
    path uses the stamps only.
    """

    def __init__(self, local: Iterable[str], urgent: Iterable[str] = (),
                 exported: Iterable[str] = (), imported: Iterable[str] = ()) -> None:
        self.local = frozenset(local)
        self.urgent = frozenset(urgent)
        self.exported = frozenset(exported)     # sent in the tick bundle (tick_on)
        self.imported = frozenset(imported)     # taken from the other's tick bundle
        self._tick_pub = None                   # the tick bundle's publisher (tick_on)
        self._tick_parts: list[bytes] = []      # the tick bundle being gathered
        self.held: deque[tuple[object, bytes]] = deque()   # (DDS publisher, bytes) deferred
        self.subscribers: dict[str, list[Callable[[bytes], None]]] = {}
        self.offered: set[str] = set()    # local topics a TickOutputs publishes
        self.queue: deque[tuple[Callable[[bytes], None], bytes]] = deque()
        self.outside: dict[str, list[Callable[[bytes], None]]] = {}   # DDS topic -> readers
        self._outside_qos: dict[str, QoSProfile] = {}
        #: DDS topic -> its readers' wake predicates (None once a reader has none: always)
        self._wakes: dict[str, list[Callable[[], bool]] | None] = {}
        self._decoded: dict[str, tuple] = {}   # topic -> (bytes, codec, result) of the last
        #: topic -> (bytes, codec, (stamp, payload)) of the last message a node of the container
        #: published with an exact codec (``Codec.exact``): its readers skip parsing the bytes
        self._handed: dict[str, tuple] = {}
        self.recorded = frozenset(n for n in self.local
                                  if n in T.CATALOG and bundle.bundled(T.CATALOG[n]))
        self._bundle_pub = None           # the bundle's publisher (record_on)
        self._recording = False           # its subscription count > 0 at the last flush
        self._sequence = dict.fromkeys(self.recorded, 0)    # topic -> messages so far
        self._parts: list[bytes] = []     # the bundle being gathered (bundle.pack)

    def carries(self, name: str) -> bool:
        """Is topic ``name`` produced inside the container (so delivered on the bus)?"""
        return name in self.local

    def subscribe(self, name: str, receive: Callable[[bytes], None]) -> None:
        self.subscribers.setdefault(name, []).append(receive)

    def subscribe_dds(self, node: Node, topic, receive: Callable[[bytes], None],
                      qos: QoSProfile, wake: Callable[[], bool] | None = None):
        """``receive(bytes)`` for each message of ``topic``, which comes from outside the
        container: the container's one DDS subscription of it, made on the first call (on
        ``node``, returned; None after), hands each message to every reader in turn, and
        wakes the spin loop while ``wake()`` of a reader is true (always if a reader gives
        none). Every reader must ask for the same ``qos`` (ValueError otherwise)."""
        name = topic.name
        readers = self.outside.get(name)
        if readers is None and name in self.imported:   # from the other's tick bundle
            self.outside[name], self._outside_qos[name], self._wakes[name] = [receive], qos, None
            return None
        if readers is not None:
            if qos != self._outside_qos[name]:
                raise ValueError(f"local bus: {name} taken with two QoS profiles "
                                 f"({self._outside_qos[name]} and {qos})")
            readers.append(receive)
            wakes = self._wakes[name]
            if wakes is not None:
                self._wakes[name] = None if wake is None else wakes + [wake]
            return None
        readers = self.outside[name] = [receive]
        self._outside_qos[name] = qos
        self._wakes[name] = None if wake is None else [wake]

        def fan_out(data: bytes) -> None:
            for reader in readers:
                reader(data)

        def needed() -> bool:
            wakes = self._wakes[name]
            return wakes is None or any(w() for w in wakes)
        sub = node.create_subscription(topic.type, topic.relative, fan_out, qos, raw=True)
        return wake_only_when(sub, needed)

    def decoded(self, name: str, codec, data: bytes, decode: Callable[..., object]):
        """``decode(data, parsed)``, done once per message for the readers of topic ``name``
        that use the same ``codec`` (the result kept until the topic's next message).
        ``parsed``: the (stamp, payload) the bytes encode when a node of the container
        published them with that exact codec (:meth:`publish`), else None."""
        last = self._decoded.get(name)
        if last is not None and last[0] is data and last[1] is codec:
            return last[2]
        handed = self._handed.get(name)
        result = decode(data, handed[2] if handed is not None and handed[0] is data
                        and handed[1] is codec else None)
        self._decoded[name] = (data, codec, result)
        return result

    def offer(self, name: str) -> None:
        """A node of the container publishes ``name`` on the bus (:class:`TickOutputs`)."""
        self.offered.add(name)

    def check(self) -> None:
        """Once the container's nodes are built: every topic taken from the bus is published
        on it (a producer that publishes it without :class:`TickOutputs` would starve its
        readers); ValueError naming the topics otherwise."""
        unfed = sorted(set(self.subscribers) - self.offered)
        if unfed:
            raise ValueError(f"local bus: {', '.join(unfed)} subscribed on the bus but not "
                             "published on it by a node of the container (use TickOutputs)")

    def publish(self, name: str, data: bytes, codec=None, parsed: tuple | None = None) -> None:
        """Queue ``data`` for the container's readers of ``name``; ``parsed``, the (stamp,
        payload) ``codec`` encoded in it, is handed to them too if the codec is exact."""
        if parsed is not None and codec.exact:
            self._handed[name] = (data, codec, parsed)
        for receive in self.subscribers.get(name, ()):
            self.queue.append((receive, data))

    def defers(self, name: str) -> bool:
        """Are local topic ``name``'s DDS messages held for :meth:`flush`?"""
        return bool(self.urgent) and name not in self.urgent

    def defer(self, pub, data: bytes) -> None:
        """Publish ``data`` on DDS with ``pub`` at the next :meth:`flush`."""
        self.held.append((pub, data))

    def record_on(self, node: Node, container: str) -> None:
        """Make the bundle's publisher (:mod:`msgs_py.bundle`), on ``node``: the recorder's
        topic of container ``container``."""
        self._bundle_pub = node.create_publisher(bundle.TYPE, bundle.relative(container),
                                                 bundle.QOS)

    def tick_on(self, node: Node, container: str, peers: Iterable[str]) -> None:
        """Make the tick bundles, on ``node``: this container's (``_tick/<container>``,
        :meth:`export`) and a subscription of each peer container's, whose entries go to
        the readers of the imported topics (an entry of another topic is skipped)."""
        self._tick_pub = node.create_publisher(bundle.TYPE, bundle.tick_relative(container),
                                               bundle.QOS)
        logger = node.get_logger()

        def take(data: bytes) -> None:
            try:
                entries = list(bundle.unpack(data))
            except ValueError as exc:
                logger.error(f"tick bundle dropped: {exc}")
                return
            for index, _, _, view in entries:
                for receive in self.outside.get(bundle.NAMES[index], ()):
                    receive(bytes(view))
        for peer in peers:
            node.create_subscription(bundle.TYPE, bundle.tick_relative(peer), take,
                                     bundle.QOS, raw=True)

    def exports(self, name: str) -> bool:
        """Does local topic ``name`` go to the other container in the tick bundle?"""
        return name in self.exported

    def export(self, name: str, data: bytes) -> None:
        """Add a message of an exported topic (:meth:`exports`) to the tick bundle."""
        self._tick_parts += bundle.entry(name, 0, 0, data)

    def records(self, name: str) -> bool:
        """Do local topic ``name``'s messages go to the recorder in the bundle?"""
        return name in self.recorded

    def record(self, name: str, data: bytes) -> None:
        """Number a message of a recorded topic (:meth:`records`) and, while the bundle has a
        subscriber, add it to the bundle :meth:`flush` sends, stamped with the time now."""
        sequence = self._sequence[name] = self._sequence[name] + 1
        if self._recording:
            self._parts += bundle.entry(name, sequence, time.time_ns(), data)

    def flush(self) -> None:
        """Publish the tick bundle, the deferred messages on DDS, in order, then the record
        bundle."""
        if self._tick_parts and self._tick_pub is not None:   # (made once the nodes are)
            self._tick_pub.publish(bundle.pack(self._tick_parts))
            self._tick_parts = []
        held = self.held
        while held:
            pub, data = held.popleft()
            pub.publish(data)
        if self._bundle_pub is not None:
            if self._parts:
                self._send_bundle()
            self._recording = self._bundle_pub.get_subscription_count() > 0

    def _send_bundle(self) -> None:
        self._bundle_pub.publish(bundle.pack(self._parts))
        self._parts = []

    def deliver(self, limit: int) -> int:
        """Hand over queued messages (those published meanwhile included) until the queue is
        empty or ``limit`` went; returns how many. A container that holds nothing (the whole
        graph) sends the bundle before each hand-over: what a node published is in the bag
        even if the next one kills the process."""
        queue, n, each = self.queue, 0, not self.urgent
        while queue and n < limit:
            if each and self._parts:
                self._send_bundle()
            receive, data = queue.popleft()
            n += 1
            receive(data)
        return n


class TickOutputs:
    """Publishes a node's outputs for a tick (payloads encoded by their topics' codecs) and
    can send the same messages again; those the container's ``bus`` carries go on it too."""

    def __init__(self, node: Node, topics, codecs: dict, bus: LocalBus | None = None) -> None:
        self.pub = {t.name: node.create_publisher(t.type, t.relative, t.qos) for t in topics}
        self.codecs = {t.name: codecs[t.name] for t in topics}
        self._bus = bus
        #: topic -> (its publisher, latched, on the bus, held for the bus's flush, recorded in
        #: the bus's bundle, sent in its tick bundle)
        self._route = {}
        for t in topics:
            on_bus = bus is not None and bus.carries(t.name)
            if on_bus:
                bus.offer(t.name)
            latched = t.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
            exported = on_bus and bus.exports(t.name)
            self._route[t.name] = (self.pub[t.name], latched, on_bus,
                                   on_bus and (exported or bus.defers(t.name)),
                                   on_bus and bus.records(t.name), exported)
        self.sent: list[tuple[str, bytes]] = []
        self.sent_ns = -1

    def publish(self, ns: int, name: str, payload, send: bool = True) -> None:
        """Publish ``payload`` on topic ``name`` as one of tick ``ns``'s outputs (``send=False``:
        only encode and keep it, for :meth:`repeat` to send)."""
        if ns != self.sent_ns:
            self.sent, self.sent_ns = [], ns
        data = self.codecs[name].encode(ns, payload)
        self.sent.append((name, data))
        if send:
            self._send(name, data, (ns, payload))

    def repeat(self, ns: int) -> None:
        """Send the tick's outputs (again, if they went already), only if they are those of
        tick ``ns``."""
        if ns == self.sent_ns:
            for name, data in self.sent:
                self._send(name, data)

    def _send(self, name: str, data: bytes, parsed: tuple | None = None) -> None:
        pub, latched, on_bus, held, recorded, exported = self._route[name]
        if not on_bus:
            pub.publish(data)
            return
        self._bus.publish(name, data, self.codecs[name], parsed)
        if recorded:
            self._bus.record(name, data)
        if exported:            # the other container's; on its own only for other readers
            self._bus.export(name, data)
        if latched or pub.get_subscription_count():   # (latched: kept for late joiners)
            if held:
                self._bus.defer(pub, data)
            else:
                pub.publish(data)


class Rejected:
    """An input that arrived for a tick but is unusable (its :class:`InputError`)."""

    __slots__ = ("error",)

    def __init__(self, error: InputError):
        self.error = error


def subscribe_payloads(node: Node, topic, codec, sync: TickSync, bus: LocalBus | None = None,
                       delay_ns: int = 0, accept: Callable[[int], bool] | None = None,
                       period_ns: int = 0) -> None:
    """Feed a catalog topic's payloads, decoded by ``codec``, into ``sync`` under the topic's
    name, by stamp (plus ``delay_ns``: an input a node takes one tick later, e.g. the command
    held over the step). An unusable payload goes in as :class:`Rejected` (the tick still
    completes; the node counts it); bytes that do not decode are logged and dropped. With
    ``accept``, a message is dropped undecoded unless ``accept(stamp + delay_ns)`` (a stage
    that runs on some ticks only). On ``bus`` if it carries the topic, else over DDS, where
    only the input that completes the ticks wakes the spin loop (:meth:`TickSync.wakes`),
    and with ``accept`` only if its next message (``period_ns`` after the last) is taken."""
    name, logger = topic.name, node.get_logger()
    last = [-1]       # stamp of the last message (with accept)

    def decode(data: bytes, parsed: tuple | None = None):
        """(stamp, payload or Rejected), or the DecodeError of bytes that do not decode;
        ``parsed``: the (stamp, payload) they encode, if known (:meth:`LocalBus.decoded`)."""
        try:
            ns, payload = codec.parse(data, name) if parsed is None else parsed
        except DecodeError as exc:
            return exc
        except InputError as exc:        # readable but unusable (e.g. wrong names)
            return _stamp_of(data), Rejected(exc)
        try:
            return ns, codec.check(payload, name)
        except InputError as exc:
            return ns, Rejected(exc)

    def receive(data: bytes) -> None:
        if accept is not None:
            last[0] = _stamp_of(data)
            if not accept(last[0] + delay_ns):
                return
        got = decode(data) if bus is None else bus.decoded(name, codec, data, decode)
        if isinstance(got, DecodeError):
            logger.error(f"{name}: message dropped: {got}", throttle_duration_sec=1.0)
            return
        sync.add(name, got[0] + delay_ns, got[1])

    def wakes() -> bool:
        if accept is not None and last[0] >= 0 and not accept(last[0] + period_ns + delay_ns):
            return False
        return sync.wakes(name)
    subscribe_raw(node, topic, receive, bus, wake=wakes)


def subscribe_raw(node: Node, topic, receive: Callable[[bytes], None],
                  bus: LocalBus | None = None, qos: QoSProfile | None = None,
                  wake: Callable[[], bool] | None = None):
    """``receive(bytes)`` for each message of a catalog topic (QoS ``qos``, default the
    topic's): on ``bus`` if it carries the topic, else over DDS, on the container's one
    subscription of it if there is a bus (:meth:`LocalBus.subscribe_dds`). A DDS message
    wakes the spin loop only while ``wake()`` is true, if given (:func:`wake_only_when`).
    Returns the DDS subscription made, if one was."""
    qos = topic.qos if qos is None else qos
    if bus is None:
        sub = node.create_subscription(topic.type, topic.relative, receive, qos, raw=True)
        return sub if wake is None else wake_only_when(sub, wake)
    if bus.carries(topic.name):
        bus.subscribe(topic.name, receive)
        return None
    return bus.subscribe_dds(node, topic, receive, qos, wake)


def subscribe_clock(node: Node, callback: Callable[[int], None],
                    bus: LocalBus | None = None, wake: Callable[[], bool] | None = None) -> None:
    """``callback(ns)`` with the time of every /clock message (:data:`CLOCK_QOS`), on the
    container's one subscription of it with a ``bus``; bytes that do not decode are logged
    and dropped. ``wake``: as for :func:`subscribe_raw`."""
    codec, logger = ClockCodec(), node.get_logger()

    def receive(data: bytes) -> None:
        try:
            ns, _ = codec.parse(data, T.CLOCK.name)
        except DecodeError as exc:
            logger.error(f"{T.CLOCK.name}: message dropped: {exc}", throttle_duration_sec=1.0)
            return
        callback(ns)
    subscribe_raw(node, T.CLOCK, receive, bus, CLOCK_QOS, wake)


def share_sim_clock(node: Node, bus: LocalBus) -> None:
    """A container's node on simulation time takes /clock from the container's one
    subscription (:func:`subscribe_clock`) instead of one of its own (rclpy's TimeSource
    makes one per node): the node's clock is set from it, as the TimeSource would, at the
    spin loop's next wake-up (as a lone node's TimeSource, :mod:`nodes.executor`)."""
    clock = node.get_clock()
    detach_time_source(node)
    subscribe_clock(node, lambda ns: clock.set_ros_time_override(_ros_time(ns)), bus,
                    wake=lambda: False)


@lru_cache(maxsize=1)
def _ros_time(ns: int) -> Time:
    """The ROS time ``ns``, made once for all the clocks a /clock message sets."""
    return Time(nanoseconds=ns, clock_type=ClockType.ROS_TIME)


def _stamp_of(data) -> int:
    """The header stamp [ns] of serialized bytes (the first field of every tick message)."""
    sec, nanosec = _TIME.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec
