"""Recorder node (``freeflyer-recorder``): every topic it discovers, into a rosbag2 MCAP bag.

What it does, as ``ros2 bag record`` does (the bag format is :mod:`msgs_py.bag`'s):

* Discovery: polls the graph every ``recorder.discovery_period`` wall seconds
  and subscribes to each new topic that has a publisher, passes the topic
  patterns and is not hidden (``/_...``), a service-event topic or, unless
  ``include`` patterns name it, another robot's (a catalog topic in another
  namespace than the recorder's: two graphs in one domain, ``freeflyer launch
  --namespace``, fill a bag each).
  The topics subscribed to at once are logged in one line (:func:`summary`).
* Names: the catalog's topics resolved in the recorder's namespace, recorded
  under those names (``/robot2/clock``); the bag readers strip the namespace
  again for an analysis (``msgs_py.bag.bag_namespace``). The patterns match
  the names as recorded.
* QoS adapted to the publishers found (``msgs_py.topics.qos_for_publishers``):
  reliable only if every publisher is reliable, transient local only if every
  one is (so a late recorder still gets ``/control/mode``), keep last
  ``recorder.queue_depth`` (rosbag2 uses
  10; ours is deeper so that a burst of a lockstep run flat out is queued
  rather than dropped); the clock topic always best effort. The publishers'
  own profiles and the type hash they report go into the channel metadata.
* Messages are taken serialized (no Python decoding) by one lean loop over
  all subscriptions (``take_message`` until empty, polled every 10 ms while
  messages flow; see :class:`RawStream`), hosted as one waitable in the
  shared spin loop of ``nodes.process``. No executor work per message.
* Log time = simulation time. A message with a ``std_msgs/Header`` first
  (every data topic of the ICD) gets its ``header.stamp``, a clock message its
  time, a marker array its first marker's stamp (``/scene/markers``), each read
  from 8 bytes of the CDR payload (``msgs_py.cdr.stamp_offset``): deterministic for a
  lockstep run, independent of the recorder's lag and of dropped clock
  messages. Any other message (``std_msgs/String``, ``/rosout``'s Log ...)
  gets the latest simulation time seen so far on the clock or in a header (0
  before the first), within a tick of when it was published if the recorder
  keeps up. Publish time = the DDS source timestamp (wall clock, ns since the
  epoch), as rosbag2 writes it.
* Bundles: a container of a launch (``tools/container.py``) sends the
  messages of its tick topics in one DDS message per wait of its
  spin loop (:mod:`msgs_py.bundle`), on ``/_record/<container>``, instead of
  one per topic and tick. With ``recorder.bundles`` (the containers) and
  ``recorder.bundled`` (their nodes as producers), the recorder subscribes to
  those bundles instead of the topics they carry, and writes each message to
  its topic's channel, with the publish time and the sequence number the
  container gave it (the per-topic count, so drops are counted as for a
  topic of its own). ``freeflyer launch`` passes both.
* Chunks are closed at ``recorder.chunk_size`` bytes or when their first
  message is ``recorder.chunk_period`` wall seconds old, and written and
  flushed at once: SIGKILL loses at most the open chunk (about that long);
  Ctrl-C / SIGTERM finalize the bag (summary, indexes, ``metadata.yaml``) in
  :meth:`RecorderNode.destroy_node`. ``freeflyer bag recover`` repairs a
  killed bag.
* Health on ``/diagnostics`` (``nodes.health``, as every node): at the first
  message of each simulated second, messages taken, written (in closed
  chunks), dropped and lost, bytes, files, chunks, topics recorded; WARN while
  a discovered topic could not be recorded (the reason in the message).
* A recorder that falls behind (CPU-starved, or ``queue_depth`` too small for
  a burst) never slows the graph: the lockstep waits for the actuator
  commands only, so that a slow disk or a dead recorder cannot stall or stop
  the flight software. DDS then drops the oldest queued messages of a topic;
  the recorder counts them per topic from the gaps in each publisher's
  sequence numbers (topics with one publisher; a best-effort topic such as
  ``/clock`` also loses messages in transport, by design, counted alike),
  reports them on ``/diagnostics`` (``dropped.<topic>``, WARN) and in its closing line
  (:data:`DROPPED`), which ``freeflyer launch`` repeats at its end.
* A failed write (disk full, I/O error: ``msgs_py.bag.BagWriteError``) stops
  the recording: one ERROR line (:data:`FAILED`: the file, the error, the last
  simulated time written, the messages lost), ``/diagnostics`` ERROR at once;
  the bag is left cut at its last whole record (readable, recoverable) and
  closed with its summary if space allows. Alone in its process, the recorder
  then exits 1; hosted in a container it lets the other nodes run on.

Parameters (``recorder.*``): ``bag`` (``.mcap`` file or rosbag2 directory;
default ``bags/freeflyer_<date>-<time>``), ``include`` / ``exclude`` (lists of
glob patterns on topic names, ``fnmatch`` rules: ``*`` also matches ``/``;
default include everything, exclude nothing), ``compression`` (zstd, lz4,
none), ``chunk_size`` [bytes], ``chunk_period`` [s wall], ``discovery_period``
[s wall], ``queue_depth``, ``catalog`` (true: subscribe to every topic of the
catalog at start, before their publishers exist, so a graph started after
the recorder is recorded from its first message; ``freeflyer launch`` sets it),
``max_bag_size`` [bytes] and ``max_bag_duration`` [s simulated] (split a
rosbag2 directory into files of about that size or span, as ``ros2 bag
record``; 0: one file), ``expect`` (producers whose topics are matched before
the gate topic is subscribed: ``freeflyer launch`` passes the graph's),
``expect_with`` (the scenario's features, ``grasp``: a topic published only
with a feature the scenario lacks is not waited for), ``expect_timeout``
[s wall], ``bundles`` (containers whose bundles are taken) and ``bundled``
(producers whose tick topics come in them).
"""
from __future__ import annotations

import fnmatch
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rclpy.waitable import NumberOfEntities, Waitable

from msgs_py import bag, bundle, names
from msgs_py import topics as T
from msgs_py.cdr import leading_stamp_ns, stamp_offset
from msgs_py.introspect import message_class
from nodes.health import ERROR, WARN, Health
from nodes.executor import raw_subscription
from nodes.process import WAIT_NOTICE, main as run_main
from nodes.signals import script as console_script, stop_requested
from sim_bridge.config import ConfigError

BURST = 1.0           # [s wall] longest lean-loop run before the executor gets the hand back
IDLE = 0.1            # [s wall] no message this long: back to the executor's blocking wait
POLL = 0.01           # [s wall] sleep between drains while messages come
BATCH = 64            # a drain that found this many polls again at once
SERVICE_EVENT_SUFFIX = "/_service_event"
#: The recorder's own lines that ``freeflyer launch`` reports at its end (tools/launch.py).
FAILED = "recording failed: "
DROPPED = "DROPPED: "
NODE_NAME = "recorder"
GATE = bundle.GATE       # the plant's plant.wait_for_recorder waits for our subscription of it
GATE_POLL = 0.01      # [s wall] the expected publishers' match is checked this often


@dataclass(frozen=True)
class RecorderOptions:
    bag: str
    include: tuple[str, ...]
    exclude: tuple[str, ...]
    compression: str
    chunk_size: int            # [bytes] uncompressed
    chunk_period: float        # [s wall]
    discovery_period: float    # [s wall]
    queue_depth: int
    catalog: bool              # subscribe to the catalog's topics at once (see RecorderNode)
    expect: tuple[str, ...]    # producers whose topics are matched before the gate opens
    expect_with: tuple[str, ...]   # the scenario's features (Topic.only_with) whose topics are too
    expect_timeout: float      # [s wall]
    bundles: tuple[str, ...]   # containers whose bundles are taken (msgs_py.bundle)
    bundled: tuple[str, ...]   # producers whose bundled topics come in them, not on their own
    max_bag_size: int          # [bytes] per file, then the next (0: one file)
    max_bag_duration: float    # [s simulated] per file, then the next (0: one file)

    def selects(self, topic: str) -> bool:
        if topic_or_service_is_hidden(topic) or topic.endswith(SERVICE_EVENT_SUFFIX):
            return False
        if self.include and not any(fnmatch.fnmatchcase(topic, p) for p in self.include):
            return False
        return not any(fnmatch.fnmatchcase(topic, p) for p in self.exclude)


def drops_text(drops: dict[str, int]) -> str:
    """What the recorder dropped, per topic, in one line."""
    return (f"{sum(drops.values())} messages dropped (the recorder fell behind; the bag "
            f"misses them): " + ", ".join(f"{t} {n}" for t, n in sorted(drops.items())))


def parse_drops(log: str) -> dict[str, int]:
    """Messages dropped per topic, from a run's log (its :data:`DROPPED` line of
    :func:`drops_text`; none: {})."""
    drops: dict[str, int] = {}
    for line in log.splitlines():
        if DROPPED in line and "): " in line:
            for item in line.split("): ", 1)[1].split(", "):
                topic, n = item.rsplit(" ", 1)
                drops[topic] = drops.get(topic, 0) + int(n)
    return drops


def default_bag_name() -> str:
    return str(Path("bags") / time.strftime("freeflyer_%Y_%m_%d-%H_%M_%S"))


def read_options(node: Node) -> RecorderOptions:
    """The ``recorder.*`` parameters, validated (ConfigError names the bad one)."""
    where = f"node '{node.get_name()}' parameters: recorder"
    any_type = ParameterDescriptor(dynamic_typing=True)
    specs = {"bag": ("", str), "compression": ("zstd", str),
             "chunk_size": (bag.DEFAULT_CHUNK_SIZE, int),
             "chunk_period": (bag.DEFAULT_CHUNK_PERIOD, float),
             "discovery_period": (0.1, float), "queue_depth": (1000, int),
             "catalog": (False, bool), "expect_timeout": (10.0, float),
             "max_bag_size": (0, int), "max_bag_duration": (0.0, float)}
    values = {}
    for name, (default, kind) in specs.items():
        value = node.declare_parameter(f"recorder.{name}", default, any_type).value
        if kind is bool:
            if not isinstance(value, bool):
                raise ConfigError(f"{where}.{name}: must be true or false, got {value!r}")
        elif kind is str and not isinstance(value, str) or kind is not str and (
                isinstance(value, bool) or not isinstance(value, (int, float))
                or kind is int and value != int(value)):
            raise ConfigError(f"{where}.{name}: must be {kind.__name__}, got {value!r}")
        values[name] = kind(value)
    for name in ("include", "exclude", "expect", "expect_with", "bundles", "bundled"):
        value = node.declare_parameter(f"recorder.{name}", None, any_type).value
        if isinstance(value, str):
            value = [value]
        if value is None:
            value = []
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            what = {"expect": "producers", "expect_with": "scenario features",
                    "bundles": "containers", "bundled": "producers"}.get(name, "glob patterns")
            raise ConfigError(f"{where}.{name}: must be a list of {what}, got {value!r}")
        values[name] = tuple(value)
    opts = RecorderOptions(**{**values, "bag": values["bag"] or default_bag_name()})
    if opts.compression not in ("zstd", "lz4", "none"):
        raise ConfigError(f"{where}.compression: must be zstd, lz4 or none, got "
                          f"{opts.compression!r}")
    if opts.chunk_size < 1024:
        raise ConfigError(f"{where}.chunk_size: must be >= 1024 bytes, got {opts.chunk_size}")
    for name in ("chunk_period", "discovery_period", "expect_timeout"):
        if not getattr(opts, name) > 0:
            raise ConfigError(f"{where}.{name}: must be > 0, got {getattr(opts, name)}")
    producers = {t.producer for t in T.CATALOG.values()}
    for name in ("expect", "bundled"):
        unknown = sorted(set(getattr(opts, name)) - producers)
        if unknown:
            raise ConfigError(f"{where}.{name}: unknown producers {unknown} "
                              f"(the catalog's: {', '.join(sorted(producers))})")
    bad = [c for c in opts.bundles if not names.is_token(c)]
    if bad:
        raise ConfigError(f"{where}.bundles: container names are letters, digits and '_', "
                          f"not starting with a digit; got {bad}")
    if bool(opts.bundles) != bool(opts.bundled):
        raise ConfigError(f"{where}.bundles and .bundled: give both or neither (got "
                          f"{list(opts.bundles)} and {list(opts.bundled)})")
    unknown = sorted(set(opts.expect_with) - T.FEATURES)
    if unknown:
        raise ConfigError(f"{where}.expect_with: unknown scenario features {unknown} "
                          f"(the catalog's: {', '.join(sorted(T.FEATURES))})")
    if opts.queue_depth < 1:
        raise ConfigError(f"{where}.queue_depth: must be >= 1, got {opts.queue_depth}")
    for name in ("max_bag_size", "max_bag_duration"):
        if getattr(opts, name) < 0:
            raise ConfigError(f"{where}.{name}: must be >= 0 (0: no split), got "
                              f"{getattr(opts, name)}")
    return opts


def subscription_qos(publishers, depth: int, clock: bool) -> tuple[QoSProfile, str]:
    """The subscription QoS for ``publishers`` (rosbag2's ``adapt_request_to_offers``;
    the clock always best effort), and a warning ("" if none) when they disagree."""
    offered = [p.qos_profile for p in publishers]
    qos = T.qos_for_publishers(offered, depth)
    if clock:
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    return qos, T.qos_disagreement(offered)


def summary(recorded: list[tuple[str, QoSProfile]], namespace: str = names.DEFAULT) -> str:
    """One line for topics subscribed to at once: their number, and by QoS their names
    relative to ``namespace``, a prefix shared by three or more as ``truth/* (9)``."""
    by_qos: dict[str, list[str]] = defaultdict(list)
    for name, qos in recorded:
        inside = names.strip(name, namespace)
        by_qos[f"{qos.reliability.name.lower()}/{qos.durability.name.lower()}"].append(
            inside[1:] if inside else name)
    groups = []
    for kind, members in sorted(by_qos.items()):
        prefixes = defaultdict(list)
        for m in sorted(members):
            prefixes[m.split("/")[0] if "/" in m.strip("/") else m].append(m)
        shown = [f"{p}/* ({len(ms)})" if len(ms) >= 3 else ", ".join(ms)
                 for p, ms in prefixes.items()]
        groups.append(f"{kind} {', '.join(shown)}")
    where = "" if namespace == names.DEFAULT else f" in {namespace}"
    count = f"{len(recorded)} topic{'s' if len(recorded) > 1 else ''}"
    return f"recording {count}{where}: {'; '.join(groups)}"


@dataclass
class _Sub:
    """A recorded topic: its own subscription, or a topic that comes in a bundle (``carriers``,
    the bundles' subscriptions; msgs_py.bundle); or a bundle's subscription (``members``)."""
    topic: str
    handle: object         # nodes.executor.raw_subscription (not a Node subscription), or None
    msg_class: type
    channel: int           # 0: taken for the simulation time only, not written
    stamp_at: int          # offset of the simulation time in the payload (0: none, msgs_py.cdr)
    first_seq: int = 0     # publication sequence number of the first message taken
    last_seq: int = 0      # and of the last
    several: bool = False  # several publishers: their numbers interleave, drops not counted
    carriers: "list[_Sub] | None" = None      # the bundles it may come in
    members: "dict[int, _Sub] | None" = None  # a bundle: the topics it may carry, by catalog index

    def publishers(self) -> int:
        """Publishers matched (for a topic in bundles: the bundles'; one container
        publishes it)."""
        if self.carriers is None:
            return self.handle.get_publisher_count()
        return min(1, sum(b.handle.get_publisher_count() for b in self.carriers))


class RawStream(Waitable):
    """Every recorded subscription as one waitable of the node: the lean loop.

    The executor of the shared spin loop sees one entity. When any of the
    subscriptions is ready it calls :meth:`take_data`, which runs
    :meth:`run`: take every queued message of every subscription serialized
    (``take_message`` until empty) and write it; while messages keep coming,
    sleep :data:`POLL` and drain again (at once if a drain still found
    :data:`BATCH` or more); after :data:`IDLE` without any message, or
    :data:`BURST` in all, hand back to the executor, whose wait set then blocks
    until the next message. ``housekeeping(now)`` (the graph poll, chunk
    flushes) runs between drains. When the executor also spins other nodes
    (a container: ``freeflyer launch --processes one``), each call is a single drain of
    everything queued, so the other nodes' callbacks are never held up.

    Why: a thread's wake-up (a ``sleep`` as much as an rcl wait; an executor
    ``spin_once`` more) costs tens of takes, and a take that finds nothing a
    fraction of one (``bench/recorder.py``). Woken per message, a 200 Hz tick
    of 9 messages would cost 9 wake-ups; polled at 100 Hz a 1800 messages/s
    stream costs 100 wake-ups per second. A message waits at most ``POLL`` in DDS's queue
    (``recorder.queue_depth`` deep), which a recorder can afford.
    """

    def __init__(self, node: Node, writer: bag.BagWriter, housekeeping=None, failed=None):
        super().__init__(node.default_callback_group)
        self.node = node
        self.writer = writer
        self.housekeeping = housekeeping or (lambda now: None)
        self.failed = failed or (lambda exc: None)
        self.subs: list[_Sub] = []
        self._indices: list[int] = []
        self.sim_ns = 0                       # latest simulation time seen [ns]
        self.taken = 0
        self.drops: dict[str, int] = {}       # topic -> messages dropped (_count_drops)
        self.dropped = 0                      # their sum
        self.bursts = 0

    # ------------------------------------------------------------ entities
    def add(self, topic: str, msg_class, qos: QoSProfile, channel: int) -> None:
        handle = raw_subscription(self.node, msg_class, topic, qos)
        self.subs.append(_Sub(topic, handle, msg_class, channel, stamp_offset(msg_class) or 0))

    def add_bundle(self, topic: str, qos: QoSProfile, members: dict[int, _Sub]) -> None:
        """Subscribe to a container's bundle ``topic``, which may carry ``members`` (catalog
        index -> the topic's entry, made by :meth:`member`)."""
        carrier = _Sub(topic, raw_subscription(self.node, bundle.TYPE, topic, qos), bundle.TYPE,
                       0, 0, members=members)
        for m in members.values():
            m.carriers.append(carrier)
        self.subs.append(carrier)

    @staticmethod
    def member(name: str, msg_class, channel: int) -> _Sub:
        """The entry of catalog topic ``name`` for the bundles that carry it (:meth:`add_bundle`)."""
        return _Sub(name, None, msg_class, channel, stamp_offset(msg_class) or 0, carriers=[])

    def remove(self, topic: str) -> None:
        """Unsubscribe from ``topic`` (a live viewer's client unsubscribed)."""
        for s in [s for s in self.subs if s.topic == topic]:
            s.handle.destroy_when_not_in_use()
            self.subs.remove(s)

    def close(self) -> None:
        for s in self.subs:
            s.handle.destroy_when_not_in_use()
        self.subs.clear()

    # ------------------------------------------------------------ Waitable
    def get_num_entities(self) -> NumberOfEntities:
        return NumberOfEntities(num_subs=len(self.subs))

    def add_to_wait_set(self, wait_set) -> None:
        self._indices = [wait_set.add_subscription(s.handle) for s in self.subs]

    def is_ready(self, wait_set) -> bool:
        return any(wait_set.is_ready("subscription", i) for i in self._indices)

    def take_data(self):
        # Sharing the executor with other nodes (a container): one drain, then hand back
        # at once, so that the recorder never delays the control path.
        executor = self.node.executor
        alone = executor is None or len(executor.get_nodes()) <= 1
        self.run() if alone else self.run(burst=0.0)

    async def execute(self, taken_data) -> None:
        pass

    # ---------------------------------------------------------- lean loop
    def run(self, burst: float = BURST, idle: float = IDLE) -> None:
        """Take and write messages until ``idle`` s without any, or ``burst`` s in all; a
        failed write (BagWriteError) is handed to ``failed`` and ends the loop."""
        writer, drain, housekeeping = self.writer, self._drain, self.housekeeping
        context = self.node.context
        self.bursts += 1
        now = time.monotonic()
        end, last_data = now + burst, now
        try:
            while True:
                got = 0
                for s in self.subs:               # (re-read: housekeeping may add one)
                    got += drain(s)
                now = time.monotonic()
                writer.flush_if_due(now)
                housekeeping(now)
                if got:
                    last_data = now
                if now >= end or now - last_data >= idle or not context.ok() or stop_requested():
                    break
                if got < BATCH:
                    time.sleep(POLL)
        except bag.BagWriteError as exc:
            self.failed(exc)

    def _drain(self, s: _Sub) -> int:
        """Take every queued message of one subscription (a bundle's: each message it
        carries) and write it (:meth:`_record`). Returns how many messages."""
        take, cls, record, n = s.handle.take_message, s.msg_class, self._record, 0
        if s.members is None:
            while (got := take(cls, True)) is not None:
                data, info = got
                record(s, data, info["publication_sequence_number"] or 0,
                       info["source_timestamp"])
                n += 1
        else:
            members = s.members
            while (got := take(cls, True)) is not None:
                try:
                    for index, seq, published, data in bundle.unpack(got[0]):
                        member = members.get(index)
                        if member is not None:   # (else subscribed to on its own: taken there)
                            record(member, data, seq, published)
                            n += 1
                except ValueError as exc:
                    self.node.get_logger().error(f"{s.topic}: bundle dropped: {exc}",
                                                 throttle_duration_sec=1.0)
        self.taken += n
        return n

    def _record(self, s: _Sub, data, seq: int, published: int) -> None:
        """One message of ``s``: a sequence-number check, an 8-byte stamp read, one record
        append.

        A publisher numbers its messages 1, 2, 3 ...: a jump means the messages between
        were lost to this subscription (its queue of ``recorder.queue_depth`` overflowed,
        or the publisher's history moved on before the recorder took them: it fell
        behind; best effort: lost in transport too), counted in :meth:`_count_drops`.
        Not a jump after the first message: DDS matches each side on its own, and a first
        message can come before the publisher has matched the subscription, which it then
        sends nothing until it does."""
        last = s.last_seq
        if seq > last + 1 and last > s.first_seq:
            self._count_drops(s, seq - last - 1)
        elif not s.first_seq:
            s.first_seq = seq
        s.last_seq = seq
        at = s.stamp_at
        if at and len(data) >= at + 8:
            t = leading_stamp_ns(data, at)
            if t > self.sim_ns:
                self.sim_ns = t
            elif t < 0:
                t = 0
        else:
            t = self.sim_ns
        if s.channel:
            self.writer.write(s.channel, t, data, published, seq)

    def _count_drops(self, s: _Sub, n: int) -> None:
        """``n`` messages skipped on ``s``: dropped if it has one publisher (several number
        their messages each: their interleaved numbers say nothing, no longer counted)."""
        if s.several or s.publishers() > 1:
            s.several = True
            return
        self.drops[s.topic] = self.drops.get(s.topic, 0) + n
        self.dropped += n


class RecorderNode(Node):
    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        self.opts = read_options(self)
        try:
            self.writer = bag.BagWriter(
                self.opts.bag, compression=self.opts.compression,
                chunk_size=self.opts.chunk_size, chunk_period=self.opts.chunk_period,
                max_bag_size=self.opts.max_bag_size,
                max_bag_duration=self.opts.max_bag_duration,
                custom_data={"freeflyer_log_time": "simulation time: the message's leading "
                             "stamp, else the latest simulation time seen"})
        except (bag.BagError, OSError, ValueError) as exc:
            raise ConfigError(f"recorder.bag: {exc}") from None
        self.stream = RawStream(self, self.writer, self._housekeeping, self._write_failed)
        self.add_waitable(self.stream)
        self.health = Health(self)
        self.health.add_source(self._counters)
        self._skipped: dict[str, str] = {}    # topic -> why it is not recorded
        self.known: set[str] = set()          # topics decided on (recorded or skipped)
        self.namespace = self.get_namespace()
        self._clock = T.CLOCK.resolved(self.namespace)
        self._gate = GATE.resolved(self.namespace)
        self._next_discovery = 0.0
        self._reported_drops = 0
        self._notice_at = time.monotonic() + WAIT_NOTICE
        self.failure: str | None = None       # the failed write's ERROR line
        self.finished = False
        self.exit_code = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.opts.discovery_period, self._discover, clock=self._steady)
        self.get_logger().info(
            f"recording to {self.writer.layout.root} ({self.opts.compression} chunks of "
            f"<= {self.opts.chunk_size} B or {self.opts.chunk_period:g} s); topics: "
            f"{', '.join(self.opts.include) or 'all'}"
            f"{' except ' + ', '.join(self.opts.exclude) if self.opts.exclude else ''}")
        #: catalog name -> its entry, for the topics that come in a bundle
        self._bundled: dict[str, _Sub] = {}
        recorded = self._subscribe_bundles()
        self._discover(recorded + (self._subscribe_catalog() if self.opts.catalog else []))

    def _subscribe_bundles(self) -> list[tuple[str, QoSProfile]]:
        """Subscribe to the bundles of ``recorder.bundles`` (:mod:`msgs_py.bundle`); the topics
        they carry (the bundled topics of the ``recorder.bundled`` producers) get their
        channels now (if selected) and no subscription of their own. Returns those recorded
        (name, the bundle's QoS)."""
        if not self.opts.bundles:
            return []
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.opts.queue_depth,
                         reliability=bundle.QOS.reliability, durability=bundle.QOS.durability)
        recorded = []
        for topic in T.CATALOG.values():
            if topic.producer not in self.opts.bundled or not bundle.bundled(topic):
                continue
            name = topic.resolved(self.namespace)
            self.known.add(name)
            record = self.opts.selects(name)       # if not, taken for the simulation time only
            channel = self.writer.add_topic(name, topic.type_name, [topic.qos]) if record else 0
            self._bundled[topic.name] = self.stream.member(name, topic.type, channel)
            recorded += [(name, qos)] * record
        members = {bundle.INDEX[n]: m for n, m in self._bundled.items()}
        for container in self.opts.bundles:
            self.stream.add_bundle(names.resolve(bundle.relative(container), self.namespace),
                                   qos, members)
        return recorded

    def _subscribe_catalog(self) -> list[tuple[str, QoSProfile]]:
        """Subscribe to every selected catalog topic before its publisher appears; returns
        those recorded (name, QoS).

        A subscription that exists before the publisher matches it during DDS
        discovery, with no graph-poll lag, so a launched graph is recorded from
        its first tick. The catalog's QoS is the publishers' own (they take it
        from the same catalog); it goes into the channel metadata. The gate
        topic waits for the expected publishers (:meth:`_open_gate_when_matched`).
        """
        expected = set(self.opts.expect)
        self._waiting: dict[str, _Sub] = {}     # expected topic -> its subscription
        if expected:
            self.known.add(self._gate)            # not the graph poll's either
        recorded = []
        for topic in T.CATALOG.values():
            name = topic.resolved(self.namespace)
            if topic is GATE and expected:
                continue
            if not self.opts.selects(name) and topic is not T.CLOCK:
                continue
            entry = self._bundled.get(topic.name)
            if entry is None:
                recorded += self._subscribe_known(topic)
                entry = self.stream.subs[-1]
            if topic.producer in expected and topic.only_with in ("",) + self.opts.expect_with:
                self._waiting[topic.name] = entry
        if expected:
            self.get_logger().info(f"waiting for the publishers of {len(self._waiting)} topics "
                                   f"before subscribing to {self._gate}")
            self._gate_deadline = time.monotonic() + self.opts.expect_timeout
            self._gate_timer = self.create_timer(GATE_POLL, self._open_gate_when_matched,
                                                 clock=self._steady)
        return recorded

    def _subscribe_known(self, topic: T.Topic) -> list[tuple[str, QoSProfile]]:
        """Subscribe to a catalog topic in our namespace; [(name, QoS)] if it is recorded."""
        name = topic.resolved(self.namespace)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.opts.queue_depth,
                         reliability=topic.qos.reliability, durability=topic.qos.durability)
        record = self.opts.selects(name)
        channel = self.writer.add_topic(name, topic.type_name, [topic.qos]) if record else 0
        self.stream.add(name, topic.type, qos, channel)
        self.known.add(name)
        return [(name, qos)] if record else []

    def _log_recording(self, recorded: list[tuple[str, QoSProfile]]) -> None:
        if recorded:
            self.get_logger().info(summary(recorded, self.namespace))

    def _open_gate_when_matched(self) -> None:
        """Subscribe to the gate topic once every expected topic has a matched publisher and,
        for a topic of every tick, has delivered a message (or at ``expect_timeout``, with a
        warning naming those that have not).

        A matched publisher is a match seen from this side only: DDS matches each side on
        its own, and until the publisher has matched this subscription it sends it nothing.
        A topic of every tick sends tick 0 again until the plant moves on (the nodes re-send
        their outputs for a repeated tick), and the plant waits for this gate: its first
        message here proves the match on both sides, so the bag holds it from tick 0."""
        unmatched = sorted(t for t, s in self._waiting.items()
                           if s.publishers() == 0
                           or T.CATALOG[t].rate_hz == T.TICK_RATE and not s.first_seq)
        late = time.monotonic() >= self._gate_deadline
        if unmatched and not late:
            return
        self.destroy_timer(self._gate_timer)
        if unmatched:
            self.get_logger().warning(
                f"no publisher matched, or no message of every tick, after "
                f"{self.opts.expect_timeout:g} s on {', '.join(unmatched)}; recording starts "
                f"without them")
        else:
            self.get_logger().info(f"all {len(self._waiting)} expected topics matched")
        try:
            self._log_recording(self._subscribe_known(GATE))
        except bag.BagWriteError as exc:
            self._write_failed(exc)

    def _counters(self) -> dict:
        stream, w = self.stream, self.writer
        counts = {"messages_taken": stream.taken, "messages_written": w.message_count,
                  "messages_dropped": stream.dropped, "messages_lost": w.messages_lost,
                  "topics": len(w.topics), "files": len(w.files), "chunks": w.chunk_count,
                  "bytes": w.bytes_written}
        return counts | {f"dropped.{t}": n for t, n in sorted(stream.drops.items())}

    def _housekeeping(self, now: float) -> None:
        """Between drains of the lean loop: the graph poll when it is due, the health report
        at the simulation time reached (WARN while messages were dropped)."""
        if now >= self._next_discovery:
            self._discover()
        if self.stream.dropped != self._reported_drops:
            self._reported_drops = self.stream.dropped
            self.health.set("dropped", WARN, drops_text(self.stream.drops))
        if self.stream.sim_ns:
            self.health.tick(self.stream.sim_ns)

    def _write_failed(self, exc: bag.BagWriteError) -> None:
        """The first failed write stops the recording: one ERROR line (the file, the error,
        what the bag holds), /diagnostics ERROR at once; a recorder alone in its process
        then ends it (exit code 1), one hosted with other nodes lets them run on."""
        w = self.writer
        held = (f"last simulated time written {w.end_ns * 1e-9:.3f} s ({w.message_count} "
                f"messages)" if w.message_count else "nothing written")
        self.failure = f"{FAILED}{exc}; {held}; {w.messages_lost} messages lost; recording stopped"
        self.get_logger().error(self.failure)
        self.stream.close()
        self.health.set("write", ERROR, self.failure)
        self.health.publish(self.stream.sim_ns)
        self.exit_code = 1
        executor = self.executor
        self.finished = executor is None or len(executor.get_nodes()) <= 1

    def _skip(self, topic: str, why: str) -> None:
        self.get_logger().warning(f"not recording {topic}: {why}")
        self._skipped[topic] = why
        self.health.set("skipped", WARN, "not recorded: " + "; ".join(
            f"{t} ({w})" for t, w in sorted(self._skipped.items())))

    def _discover(self, recorded: list[tuple[str, QoSProfile]] | None = None) -> None:
        """Subscribe to every new topic that has a publisher (graph poll); log those
        recorded, after ``recorded`` (subscribed to just before), in one line; close the open
        chunk when it is due, also when no message comes to run the lean loop."""
        if self.failure:
            return
        now = time.monotonic()
        self._next_discovery = now + self.opts.discovery_period
        recorded = [] if recorded is None else recorded
        try:
            self.writer.flush_if_due(now)
        except bag.BagWriteError as exc:
            self._write_failed(exc)
            return
        if self._notice_at is not None and now >= self._notice_at:
            self._notice_at = None
            self._say_waiting()
        for topic, types in self.get_topic_names_and_types():
            if topic in self.known:
                continue
            record = self.opts.selects(topic) and (
                bool(self.opts.include) or not names.foreign(topic, self.namespace, T.CATALOG))
            if not record and topic != self._clock:    # the clock is taken anyway: sim time
                self.known.add(topic)
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue                      # subscribers only, so far
            self.known.add(topic)
            if len(types) != 1:
                self._skip(topic, f"several types {types}")
                continue
            try:
                msg_class = message_class(types[0])
                qos, warning = subscription_qos(publishers, self.opts.queue_depth,
                                                topic == self._clock)
                channel = 0
                if record:
                    hashes = [str(p.topic_type_hash) for p in publishers]
                    channel = self.writer.add_topic(   # (no valid hash: the installed one)
                        topic, types[0], [p.qos_profile for p in publishers],
                        next((h for h in hashes if h.startswith("RIHS")), None))
                self.stream.add(topic, msg_class, qos, channel)
            except bag.BagWriteError as exc:
                self._write_failed(exc)
                return
            except (ValueError, bag.BagError) as exc:     # type or definition not installed
                self._skip(topic, str(exc))
                continue
            if warning:
                self.get_logger().warning(f"{topic}: {warning}")
            if record:
                recorded.append((topic, qos))
        self._log_recording(recorded)

    def _say_waiting(self) -> None:
        """``WAIT_NOTICE`` s after the start of ``freeflyer record`` (not a launch's, whose
        recorder subscribes before the graph exists): say which patterns no other node
        publishes yet."""
        if self.opts.catalog:
            return
        me = self.get_fully_qualified_name()
        others = [t for t, _ in self.get_topic_names_and_types() if self.opts.selects(t) and any(
            f"{p.node_namespace.rstrip('/')}/{p.node_name}" != me
            for p in self.get_publishers_info_by_topic(t))]
        if not self.opts.include and not others:
            self.get_logger().info("waiting for topics to be published (no other node "
                                   "publishes any yet)")
        for pattern in self.opts.include:
            if not any(fnmatch.fnmatchcase(t, pattern) for t in others):
                self.get_logger().info(f"waiting for {pattern} to be published")

    def drain(self) -> None:
        """Take and write what is queued now (a host process that stops spinning first)."""
        if self.stream is not None:
            self.stream.run(burst=0.0)

    def destroy_node(self):
        """Finalize the bag (:meth:`close_outputs`, if not done yet), then the node."""
        self.close_outputs()
        return super().destroy_node()

    def close_outputs(self) -> None:
        """Finalize the bag (Ctrl-C, SIGTERM or the end of the spin loop), before the node's
        DDS teardown (nodes.process.destroy_nodes); once. What the subscriptions still hold
        is written first: DDS acknowledged it to the publishers, which may be gone (a
        recorder that lags the graph is stopped after it)."""
        stream = getattr(self, "stream", None)
        if stream is not None:
            self.drain()
            self.stream = None
            stream.close()
            s = self.writer.close()
            files = f" in {len(s.files)} files" if len(s.files) > 1 else ""
            print(f"[recorder] bag closed: {s.path}: {s.message_count} messages on "
                  f"{len(s.topic_counts)} topics{files}, {s.chunk_count} chunks, "
                  f"{s.bytes / 1e6:.2f} MB, sim time {s.start_ns / 1e9:.3f}-"
                  f"{s.end_ns / 1e9:.3f} s"
                  + ("" if s.complete else f"; no summary (disk full?): 'freeflyer bag recover "
                                           f"{s.path}' repairs it"), flush=True)
            if stream.drops:
                print(f"[recorder] {DROPPED}{drops_text(stream.drops)}", flush=True)


def main(args=None) -> int:
    return run_main(RecorderNode, args)


script = console_script(main)      # freeflyer-recorder: the bag finished, the process ends


if __name__ == "__main__":
    script()
