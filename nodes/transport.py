"""How nodes send and take catalog topics: CDR bytes over DDS, or a container's in-process bus.

* :func:`subscribe` and :class:`TickOutputs` carry messages as bytes through
  :mod:`msgs_py.cdr` (raw subscriptions, ``publish(bytes)``): the nodes see
  ordinary message objects, at a fraction of rclpy's conversion cost.
* A node built for a container (several nodes in one process,
  ``tools/container.py``) is handed the container's :class:`LocalBus`: the
  topics produced inside the container pass between its nodes on the bus;
  the others (produced in another process, or by a user) come over DDS. A
  node run alone from its entry script has no bus (``bus=None``): all DDS.
"""
from __future__ import annotations

from collections import deque
from typing import Callable, Iterable

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy
from rclpy.subscription import Subscription

from msgs_py.cdr import DecodeError, decode, encode
from msgs_py.convert import stamp, stamp_ns
from nodes.executor import wake_only_when
from nodes.tick_sync import TickSync


class LocalBus:
    """In-process delivery of the topics produced inside one container (rclcpp's intra-process
    communication, which rclpy lacks).

    ``local``: the names of the topics whose producer is one of the container's
    nodes (from the catalog's ``Topic.producer``, ``tools/graph.py``). Only
    those go on the bus; a subscription to any other topic is a DDS one.

    :class:`TickOutputs` puts each message's CDR bytes on the bus for every
    :func:`subscribe` callback of its topic in the container, in publication
    order; DDS still carries it when a subscriber outside the bus is matched
    (the other container, the recorder, ``freeflyer echo``, rclpy's own
    ``/clock`` subscriptions) and, for late joiners, always on a
    transient-local topic. Each subscriber decodes its own copy, as from DDS.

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

    def __init__(self, local: Iterable[str]) -> None:
        self.local = frozenset(local)
        self.subscribers: dict[str, list[Callable[[bytes], None]]] = {}
        self.offered: set[str] = set()    # local topics a TickOutputs publishes
        self.queue: deque[tuple[Callable[[bytes], None], bytes]] = deque()

    def carries(self, name: str) -> bool:
        """Is topic ``name`` produced inside the container (so delivered on the bus)?"""
        return name in self.local

    def subscribe(self, name: str, receive: Callable[[bytes], None]) -> None:
        self.subscribers.setdefault(name, []).append(receive)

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


class TickOutputs:
    """Publishes a node's outputs for a tick (serialized by :mod:`msgs_py.cdr`) and can send
    the same messages again; those the container's ``bus`` carries go on it too."""

    def __init__(self, node: Node, topics, bus: LocalBus | None = None) -> None:
        self.pub = {t.name: node.create_publisher(t.type, t.name, t.qos) for t in topics}
        self._latched = {t.name for t in topics
                         if t.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL}
        self._bus = bus
        self._on_bus = {t.name for t in topics if bus is not None and bus.carries(t.name)}
        for name in self._on_bus:
            bus.offer(name)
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
        pub = self.pub[name]
        if name not in self._on_bus:
            pub.publish(data)
            return
        self._bus.publish(name, data)
        if name in self._latched or pub.get_subscription_count():
            pub.publish(data)


def subscribe(node: Node, topic, callback: Callable,
              bus: LocalBus | None = None) -> Subscription | None:
    """Subscribe ``callback(msg)`` to a catalog topic, the message decoded by :mod:`msgs_py.cdr`
    from the raw bytes (rclpy's own conversion costs several times more per message).

    A message that does not decode is logged (naming the topic) and dropped. On ``bus`` if it
    carries the topic (then no DDS subscription is made: None is returned), else over DDS."""
    cls, logger = topic.type, node.get_logger()

    def receive(data: bytes) -> None:
        try:
            msg = decode(data, cls)
        except DecodeError as exc:
            logger.error(f"{topic.name}: message dropped: {exc}", throttle_duration_sec=1.0)
            return
        callback(msg)

    if bus is not None and bus.carries(topic.name):
        bus.subscribe(topic.name, receive)
        return None
    return node.create_subscription(cls, topic.name, receive, topic.qos, raw=True)


def subscribe_inputs(node: Node, topics, sync: TickSync, bus: LocalBus | None = None,
                     delay_ns: int = 0) -> None:
    """Feed each catalog topic's messages into ``sync`` under the topic's name; only the
    input that completes the ticks wakes the spin loop (:meth:`TickSync.wakes`).

    ``delay_ns``: each message is filed under its stamp plus this (an input a node takes one
    tick later, e.g. the command held over the step)."""
    def add(msg, name: str) -> None:
        key = msg.header.stamp if not delay_ns else stamp(stamp_ns(msg.header.stamp) + delay_ns)
        sync.add(name, key, msg)

    for topic in topics:
        sub = subscribe(node, topic, lambda msg, name=topic.name: add(msg, name), bus)
        if sub is not None:
            wake_only_when(sub, lambda name=topic.name: sync.wakes(name))
