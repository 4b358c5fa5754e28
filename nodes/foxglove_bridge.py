"""Live view node (``freeflyer foxglove``, ``freeflyer launch --foxglove``): the graph to Foxglove.

A Foxglove WebSocket server (``foxglove-sdk``: the foxglove.websocket.v1
messages, negotiated as the SDK's subprotocol ``foxglove.sdk.v1``) that
advertises every topic of the catalog, resolved in the node's namespace
(``freeflyer foxglove --namespace /robot2``), with its ``ros2msg`` schema (the one the
recorder writes into bags, :mod:`msgs_py.bag.schema`) and the ``cdr`` message
encoding, and forwards the messages as they are on the wire: raw CDR, never
decoded, each with its simulation time as log time (the leading stamp, as the
recorder takes it; else the latest seen). The server also tells the clients the
simulation time (the ``time`` capability, at most every ``TIME_PERIOD``).

It never slows the lockstep:

* a topic has a DDS subscription only while a client subscribes to it (no
  client, no reader in the graph); a periodic topic best effort (no
  acknowledgement nor resend) and keep last ``foxglove.queue_depth``; an
  on-change topic (``/robot_description``, ``/control/mode``) reliable and
  transient local, so a late viewer still gets it;
* messages are taken serialized by the recorder's lean loop
  (:class:`nodes.recorder.RawStream`) in this process of its own; what DDS
  overwrote before it was taken is counted (``messages_lost``: gaps in the
  publication sequence numbers of a topic with one producer);
* each client is sent from a queue of its own (``foxglove.backlog``
  messages, in foxglove-sdk): a client that cannot keep up loses the oldest
  messages of its queue. The SDK does not count them; it logs a notice, at
  most one per 30 s, which is counted (``slow_client_notices``).

Counters on ``/diagnostics``: ``clients``, ``subscribed_topics``,
``messages_forwarded``, ``messages_lost``, ``slow_client_notices``.
Parameters (``foxglove.*``, config/foxglove.yaml): ``host`` (127.0.0.1:
another address only on purpose, ``--foxglove-host``), ``port``, ``backlog``,
``queue_depth``.
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import foxglove
from foxglove.websocket import Capability
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from msgs_py import topics as T
from msgs_py.bag.schema import message_definition
from nodes.health import Health
from nodes.parameters import config_section
from nodes.process import main as run_main
from nodes.recorder import RawStream
from sim_bridge.config import CONFIG_DIR, ConfigError, Fields, load_section

APPLY_PERIOD = 0.05   # [s wall] how soon a client's (un)subscription reaches DDS
#: [s wall] the simulation time goes to the clients at most this often: each is a control
#: message, and a client whose control queue (``foxglove.backlog``) fills is disconnected
TIME_PERIOD = 0.1
SERVER_NAME = "freeflyer"
#: foxglove-sdk's logger of a client whose queue is full (foxglove-sdk 0.30)
SLOW_CLIENT_LOGGER = "foxglove.websocket.connected_client.send_lossy"


@dataclass(frozen=True)
class BridgeOptions:
    host: str
    port: int
    backlog: int          # messages queued per client before the oldest is dropped
    queue_depth: int      # DDS keep-last depth of each subscription

    @staticmethod
    def from_fields(f: Fields) -> "BridgeOptions":
        opts = BridgeOptions(f.text("host"), f.integer("port", ge=0),
                             f.integer("backlog", ge=1), f.integer("queue_depth", ge=1))
        if opts.port > 65535:
            f.fail("port", f"must be <= 65535, got {opts.port}")
        f.done()
        return opts


def load_options(path: str | Path = CONFIG_DIR / "foxglove.yaml") -> BridgeOptions:
    return BridgeOptions.from_fields(load_section(path, "foxglove"))


class _Forward:
    """The lean loop's writer (``write`` as :class:`msgs_py.bag.BagWriter`'s): each message
    to its Foxglove channel, and the gaps in a single producer's sequence numbers counted."""

    def __init__(self, channels: dict[int, foxglove.Channel], single: set[int]):
        self.channels, self.single = channels, single
        self.last_seq: dict[int, int] = {}
        self.forwarded = 0
        self.lost = 0

    def write(self, channel: int, log_time: int, data, publish_time: int, sequence: int) -> None:
        self.channels[channel].log(data, log_time=log_time)
        self.forwarded += 1
        if channel in self.single and sequence:
            last = self.last_seq.get(channel)
            if last is not None and sequence > last + 1:
                self.lost += sequence - last - 1
            self.last_seq[channel] = sequence

    def flush_if_due(self, now: float) -> None:
        """(The lean loop's call for a bag writer: nothing to flush here.)"""


class _Notices(logging.Handler):
    """Counts foxglove-sdk's notices of a slow client (its queue full, the oldest dropped)."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1


def _qos(topic: T.Topic, depth: int) -> QoSProfile:
    """The live view's reader: best effort for a periodic topic, reliable and transient
    local for an on-change one (module docstring)."""
    on_change = topic.rate_hz is None
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if on_change
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=topic.qos.durability if on_change
                      else DurabilityPolicy.VOLATILE)


class FoxgloveBridge(Node):
    """The live view's server and its DDS side (module docstring)."""

    def __init__(self, **node_options):
        super().__init__("foxglove", automatically_declare_parameters_from_overrides=True,
                         **node_options)
        self.opts = BridgeOptions.from_fields(config_section(self, "foxglove"))
        self.context_fg = foxglove.Context()
        self.topics: dict[int, T.Topic] = {}
        channels: dict[int, foxglove.Channel] = {}
        for topic in T.CATALOG.values():
            d = message_definition(topic.type_name)
            channel = foxglove.Channel(
                topic.resolved(self.get_namespace()), message_encoding="cdr",
                context=self.context_fg,
                schema=foxglove.Schema(name=d.type_name, encoding=d.encoding,
                                       data=d.text.encode()))
            channels[channel.id()] = channel
            self.topics[channel.id()] = topic
        single = {cid for cid, t in self.topics.items() if t.producer not in ("every node", "user")}
        self.forward = _Forward(channels, single)
        self.stream = RawStream(self, self.forward, self._housekeeping)
        self.add_waitable(self.stream)
        self._viewers_lock = threading.Lock()
        self._viewers: dict[int, set[int]] = {}   # client -> its channels (server threads)
        self._subscribed: set[int] = set()        # channels with a DDS subscription
        self._sim_ns = -1
        self._next_time = 0.0        # [s wall] the next time broadcast, at the earliest
        self.notices = _Notices()
        slow = logging.getLogger(SLOW_CLIENT_LOGGER)
        slow.setLevel(logging.INFO)
        slow.addHandler(self.notices)
        self.server = None
        try:
            self.server = foxglove.start_server(
                name=SERVER_NAME, host=self.opts.host, port=self.opts.port,
                capabilities=[Capability.Time], server_listener=self,
                message_backlog_size=self.opts.backlog, context=self.context_fg)
        except RuntimeError as exc:
            raise ConfigError(f"foxglove.host, foxglove.port: cannot serve on "
                              f"{self.opts.host}:{self.opts.port} ({exc})") from None
        self.health = Health(self)
        self.health.add_source(lambda: {"clients": len(self._viewers),
                                        "subscribed_topics": len(self._subscribed),
                                        "messages_forwarded": self.forward.forwarded,
                                        "messages_lost": self.forward.lost,
                                        "slow_client_notices": self.notices.count})
        self.create_timer(APPLY_PERIOD, self._apply)
        self.get_logger().info(
            f"Foxglove WebSocket server on ws://{self.opts.host}:{self.server.port}: "
            f"{len(channels)} topics advertised")

    # ------------------------------------------- ServerListener (server threads)
    def on_subscribe(self, client, channel) -> None:
        with self._viewers_lock:
            self._viewers.setdefault(client.id, set()).add(channel.id)

    def on_unsubscribe(self, client, channel) -> None:
        """Also called for each subscription of a client that disconnects."""
        with self._viewers_lock:
            mine = self._viewers.get(client.id, set())
            mine.discard(channel.id)
            if not mine:
                self._viewers.pop(client.id, None)

    # --------------------------------------------------------- spin loop
    def _apply(self) -> None:
        """DDS subscriptions for the channels clients want now, none for the others."""
        with self._viewers_lock:
            wanted = set().union(*self._viewers.values())
        for cid in sorted(wanted - self._subscribed):
            topic = self.topics[cid]
            self.stream.add(topic.resolved(self.get_namespace()), topic.type,
                            _qos(topic, self.opts.queue_depth), cid)
        for cid in self._subscribed - wanted:
            self.stream.remove(self.topics[cid].resolved(self.get_namespace()))
            self.forward.last_seq.pop(cid, None)
        self._subscribed = wanted
        self._housekeeping(time.monotonic())

    def _housekeeping(self, now: float) -> None:
        """Between drains: the simulation time to the clients, the health report."""
        ns = self.stream.sim_ns
        if ns == self._sim_ns or not self._subscribed:
            return
        self._sim_ns = ns
        self.health.tick(ns)
        if now >= self._next_time:
            self._next_time = now + TIME_PERIOD
            self.server.broadcast_time(ns)

    def destroy_node(self):
        if getattr(self, "server", None) is not None:
            self.server.stop()
            self.stream.close()
        if hasattr(self, "notices"):
            logging.getLogger(SLOW_CLIENT_LOGGER).removeHandler(self.notices)
        return super().destroy_node()


def main(args=None) -> int:
    return run_main(FoxgloveBridge, args)


if __name__ == "__main__":
    raise SystemExit(main())
