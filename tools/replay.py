"""``freeflyer replay BAG``: publish a bag's messages again, as ``ros2 bag play`` does.

What it does
------------
* **Selection.** ``--topics`` takes topic names or glob patterns (``fnmatch``:
  ``*`` also matches ``/``, as the recorder's ``--include``); default: every
  topic of the bag except ``/clock``, ``/rosout`` and ``/parameter_events``.
  A name that is not in the bag, or a pattern matching nothing, is an error
  (with a "did you mean").
* **Raw.** Messages are published as recorded, serialized CDR bytes
  (``Publisher.publish(bytes)``, rclpy's ``publish_raw``): no decoding, the
  subscriber gets the bag's bytes.
* **QoS.** Reliability, durability, liveliness, deadline and lifespan come from
  the bag's ``offered_qos_profiles`` channel metadata (reliable only if every
  recorded publisher was, transient local only if every one was, as rosbag2's
  player adapts); history is keep-last with the catalog's depth (10 for a
  topic outside the catalog), because DDS discovery, hence the recorded
  metadata, carries no history. No metadata: the catalog's QoS, else
  reliable / volatile / keep last 10.
* **Pacing.** By log time (simulation time in our bags): the message logged at
  ``t`` goes out at ``wall0 + (t - t_first) / R``; a replay that falls behind
  does not sleep until it has caught up. ``--rate max`` (or 0): as fast as
  possible, in log-time order. Messages of one log time (one tick) go out
  together, in the bag's order.
* **Offset, loop, remap.** ``--start-offset S`` skips the bag's first ``S``
  seconds (from its first log time); ``--loop`` starts over at the end (the
  log times, and ``--clock``, jump back: input-driven nodes drop the repeated
  stamps); ``--remap FROM:=TO`` publishes topic ``FROM`` of the bag on ``TO``;
  ``--namespace NS`` publishes the topics of the bag's run (in its namespace,
  ``msgs_py.bag.bag_namespace``) in ``NS`` instead, ``--clock`` too.
* **Clock.** ``--clock`` publishes ``/clock`` (``rosgraph_msgs/Clock``, best
  effort, depth 1, as the plant does) with each tick's log time, just before
  that tick's messages: nodes on ``use_sim_time`` follow the bag's time.
* **Start.** ``--wait-subscribers N``: before the first message, wait until
  every replayed topic has N matched subscriptions (a node started for the
  replay would otherwise miss the first ticks); ``--delay S`` then waits S more
  wall seconds (time for a recorder of the outputs to subscribe too).
* **Sync** (``--sync TOPIC ...``, the deterministic regression mode): after
  publishing the messages of log time ``t``, wait until each sync topic has
  delivered a message stamped ``t`` or later (its ``header.stamp``), i.e. the
  node under test has answered that tick, or ``--sync-timeout`` wall seconds
  (counted and reported). At most one tick is then in flight: nothing is lost
  to keep-last queues, whatever the node's speed. Without it, ``--rate max``
  outruns a Python node and its depth-10 input queues drop messages. A tick
  the node cannot answer costs one time-out: the first tick after
  ``--start-offset`` (the observer also needs the previous tick's base
  wrench), or a tick the recorder missed. Exit code 1 if any tick timed out.

The pure parts (selection, remaps, QoS, grouping, the paced loop with an
injected clock) are plain functions and :class:`Player`, tested without DDS;
:func:`replay` wires them to rclpy.

``freeflyer run NODE`` (``tools.launch.run_command``) starts the node under test
alone with its parameter files, plus the user's, for the regression workflow
(a fresh observer with other thresholds fed by ``replay --sync``).
"""
from __future__ import annotations

import difflib
import fnmatch
import os
import signal
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

from msgs_py import bag, names
from msgs_py.cdr import leading_stamp, leading_stamp_ns
from msgs_py.convert import clock_msg
from msgs_py.introspect import message_class
from msgs_py.topics import CLOCK, qos_for_publishers

CLOCK_TOPIC = CLOCK.name
#: Not replayed unless asked for by name (rosbag2's player skips the same ones by default).
DEFAULT_EXCLUDE = (CLOCK_TOPIC, "/rosout", "/parameter_events")
DEFAULT_DEPTH = 10
GLOB_CHARS = set("*?[")


class ReplayError(Exception):
    """The replay cannot start or go on (one-line message, no traceback needed)."""


# ================================================================ options
@dataclass(frozen=True)
class ReplayOptions:
    bag: Path
    topics: tuple[str, ...] = ()          # names or globs; () = all but DEFAULT_EXCLUDE
    rate: float = 1.0                     # 0: as fast as possible
    start_offset: float = 0.0             # [s] from the bag's first log time
    clock: bool = False                   # publish /clock from the log times
    loop: bool = False
    remap: tuple[str, ...] = ()           # "FROM:=TO"
    wait_subscribers: int = 0             # matched subscriptions per topic before starting
    wait_timeout: float = 30.0            # [s wall]
    delay: float = 0.0                    # [s wall] after the wait, before the first message
    sync: tuple[str, ...] = ()            # topics whose stamps acknowledge each tick
    sync_timeout: float = 2.0             # [s wall] per tick
    progress: float = 1.0                 # [s simulated] between progress lines; 0: none
    namespace: str | None = None          # publish the run's topics there (None: as recorded)


def parse_rate(text: str | float) -> float:
    """``--rate``: a factor > 0, or ``max`` / ``0`` for as fast as possible (returns 0)."""
    if isinstance(text, str) and text.strip().lower() in ("max", "inf", "0"):
        return 0.0
    try:
        rate = float(text)
    except ValueError:
        raise ReplayError(f"--rate: a factor > 0 or 'max', got {text!r}") from None
    if rate < 0 or rate != rate or rate == float("inf"):
        raise ReplayError(f"--rate: a factor > 0 or 'max', got {text!r}")
    return rate


def _check_name(name: str, what: str) -> None:
    from rclpy.validate_topic_name import InvalidTopicNameException, validate_topic_name
    if not name.startswith("/"):
        raise ReplayError(f"{what}: topic names must be absolute (start with '/'), got {name!r}")
    try:
        validate_topic_name(name)
    except InvalidTopicNameException as exc:
        raise ReplayError(f"{what}: invalid topic name {name!r}: "
                          f"{str(exc).splitlines()[0]}") from None


def parse_remaps(items: Iterable[str], replayed: Sequence[str]) -> dict[str, str]:
    """``FROM:=TO`` pairs -> ``{FROM: TO}``; FROM must be a replayed topic, targets distinct."""
    out: dict[str, str] = {}
    for item in items:
        src, sep, dst = item.partition(":=")
        if not sep or not src or not dst:
            raise ReplayError(f"--remap: expected FROM:=TO, got {item!r}")
        _check_name(dst, "--remap")
        if src not in replayed:
            hint = difflib.get_close_matches(src, replayed, n=1)
            raise ReplayError(f"--remap: {src} is not a replayed topic"
                              + (f" (did you mean {hint[0]}?)" if hint else ""))
        if src in out:
            raise ReplayError(f"--remap: {src} remapped twice")
        out[src] = dst
    targets = [out.get(t, t) for t in replayed]
    clash = sorted({t for t in targets if targets.count(t) > 1})
    if clash:
        raise ReplayError(f"--remap: several replayed topics would be published on "
                          f"{', '.join(clash)}")
    return out


def select_topics(available: Sequence[str], patterns: Sequence[str], clock: bool = False
                  ) -> list[str]:
    """The bag topics to replay, in the bag's order.

    ``patterns`` empty: every topic but :data:`DEFAULT_EXCLUDE`. A plain name
    must be in the bag and a glob must match something (ReplayError otherwise).
    With ``clock`` the recorded ``/clock`` is never replayed (it is generated).
    """
    if not patterns:
        chosen = [t for t in available if t not in DEFAULT_EXCLUDE]
    else:
        chosen_set: set[str] = set()
        for p in patterns:
            if GLOB_CHARS & set(p):
                hits = [t for t in available if fnmatch.fnmatchcase(t, p)]
                if not hits:
                    raise ReplayError(f"--topics: no topic of the bag matches {p!r} "
                                      f"(topics: {', '.join(sorted(available))})")
            else:
                if p not in available:
                    hint = difflib.get_close_matches(p, list(available), n=1)
                    raise ReplayError(f"--topics: {p} is not in the bag"
                                      + (f" (did you mean {hint[0]}?)" if hint else
                                         f" (topics: {', '.join(sorted(available))})"))
                hits = [p]
            chosen_set.update(hits)
        if clock and CLOCK_TOPIC in chosen_set and CLOCK_TOPIC in patterns:
            raise ReplayError("--clock publishes /clock from the log times: do not also "
                              "replay the recorded /clock")
        chosen = [t for t in available if t in chosen_set]
    if clock:
        chosen = [t for t in chosen if t != CLOCK_TOPIC]
    if not chosen:
        raise ReplayError("no topic to replay")
    return chosen


# ==================================================================== QoS
def qos_from_offers(offers: Sequence[dict], fallback=None, depth: int | None = None):
    """The publisher QoS of a replayed topic from its recorded ``offered_qos_profiles``.

    Reliable only if every offer was reliable, transient local only if every
    one was; liveliness, deadline and lifespan from the offers when they agree
    and are finite. History: keep last ``depth`` (default: ``fallback``'s depth,
    else 10). No offers: ``fallback`` (the catalog's QoS), else reliable /
    volatile / keep last 10.
    """
    from rclpy.duration import Duration
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                           ReliabilityPolicy)
    depth = depth or (fallback.depth if fallback is not None and fallback.depth else
                      DEFAULT_DEPTH)
    if not offers:
        if fallback is not None:
            return fallback
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    reliable = all(str(o.get("reliability", "")).lower() == "reliable" for o in offers)
    latched = all(str(o.get("durability", "")).lower() == "transient_local" for o in offers)
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                         reliability=ReliabilityPolicy.RELIABLE if reliable
                         else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                         else DurabilityPolicy.VOLATILE)

    def agreed(key):
        values = [repr(o.get(key)) for o in offers]
        return offers[0].get(key) if len(set(values)) == 1 else None

    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        d = agreed(key)
        if isinstance(d, dict):
            ns = int(d.get("sec", 0)) * 1_000_000_000 + int(d.get("nsec", 0))
            if 0 < ns < bag.INFINITE_NS:
                setattr(profile, key, Duration(nanoseconds=ns))
    live = agreed("liveliness")
    if isinstance(live, str) and live.upper() in ("AUTOMATIC", "MANUAL_BY_TOPIC"):
        profile.liveliness = LivelinessPolicy[live.upper()]
    return profile


# ================================================================ messages
def tick_groups(messages: Iterable[bag.RawMessage], start_ns: int = 0
                ) -> Iterator[tuple[int, list[bag.RawMessage]]]:
    """(log time, messages of that log time) in log-time order, from ``start_ns`` on.

    ``messages`` must be in log-time order (:func:`msgs_py.bag.iter_raw`'s
    default); within a group the bag's order is kept.
    """
    group: list[bag.RawMessage] = []
    t_group = None
    for m in messages:
        if m.log_time < start_ns:
            continue
        if t_group is not None and m.log_time < t_group:
            raise ReplayError(f"messages out of log-time order at {m.log_time} ns ({m.topic})")
        if m.log_time != t_group:
            if group:
                yield t_group, group
            group, t_group = [], m.log_time
        group.append(m)
    if group:
        yield t_group, group


@dataclass
class PlayStats:
    messages: int = 0
    ticks: int = 0
    loops: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    per_topic: dict[str, int] = field(default_factory=dict)
    sync_waits: int = 0
    sync_timeouts: int = 0
    sync_timeout_ns: list[int] = field(default_factory=list)   # first few
    sync_wait_max: float = 0.0      # [s wall]
    behind_max: float = 0.0         # [s wall] worst lag behind the paced schedule
    wall: float = 0.0               # [s wall] from the first message to the last
    interrupted: bool = False


class Player:
    """The replay loop without DDS: when to publish what.

    ``emit(msg)`` publishes one RawMessage, ``clock(ns)`` (optional) publishes
    the simulation time before a tick's messages, ``sync(ns)`` (optional)
    waits for the node under test to answer tick ``ns`` and returns False on a
    timeout; ``sleep``/``now`` are the wall clock (injected by tests);
    ``progress(stats, ns)`` is called once per ``progress_ns`` of log time.
    """

    def __init__(self, rate: float, emit: Callable[[bag.RawMessage], None],
                 clock: Callable[[int], None] | None = None,
                 sync: Callable[[int], bool] | None = None,
                 sleep: Callable[[float], None] = time.sleep,
                 now: Callable[[], float] = time.monotonic,
                 progress: Callable[[PlayStats, int], None] | None = None,
                 progress_ns: int = 1_000_000_000):
        self.rate, self.emit, self.clock, self.sync = rate, emit, clock, sync
        self.sleep, self.now, self.progress, self.progress_ns = sleep, now, progress, progress_ns
        self.stats = PlayStats()

    def due(self, wall0: float, t0_ns: int, t_ns: int) -> float:
        """Wall time at which the messages logged at ``t_ns`` go out (``rate`` 0: now)."""
        if self.rate <= 0:
            return wall0
        return wall0 + (t_ns - t0_ns) * 1e-9 / self.rate

    def play(self, groups: Iterable[tuple[int, list[bag.RawMessage]]]) -> PlayStats:
        """One pass over ``groups`` (from :func:`tick_groups`)."""
        st = self.stats
        st.loops += 1
        wall0 = t0 = None
        next_progress = None
        started = None
        for t_ns, msgs in groups:
            now = self.now()
            if wall0 is None:
                wall0, t0 = now, t_ns
                started = started or now
                next_progress = t_ns - t_ns % self.progress_ns + self.progress_ns \
                    if self.progress_ns > 0 else None
            due = self.due(wall0, t0, t_ns)
            if due > now:
                self.sleep(due - now)
            elif self.rate > 0:
                st.behind_max = max(st.behind_max, now - due)
            if self.clock is not None:
                self.clock(t_ns)
            for m in msgs:
                self.emit(m)
                st.per_topic[m.topic] = st.per_topic.get(m.topic, 0) + 1
            st.messages += len(msgs)
            st.ticks += 1
            st.first_ns = t_ns if st.first_ns is None else st.first_ns
            st.last_ns = t_ns
            if self.sync is not None:
                t_wait = self.now()
                st.sync_waits += 1
                if not self.sync(t_ns):
                    st.sync_timeouts += 1
                    if len(st.sync_timeout_ns) < 5:
                        st.sync_timeout_ns.append(t_ns)
                st.sync_wait_max = max(st.sync_wait_max, self.now() - t_wait)
            st.wall = self.now() - (started if started is not None else 0.0)
            if next_progress is not None and t_ns >= next_progress and self.progress:
                self.progress(st, t_ns)
                next_progress = t_ns - t_ns % self.progress_ns + self.progress_ns
        return st


# ==================================================================== plan
@dataclass(frozen=True)
class ReplayTopic:
    name: str            # in the bag
    out: str             # published on (after remapping)
    type_name: str
    msg_class: type
    qos: object          # rclpy QoSProfile


@dataclass(frozen=True)
class ReplayPlan:
    bag: Path
    topics: tuple[ReplayTopic, ...]
    start_ns: int        # first log time replayed (bag start + offset)
    bag_start_ns: int
    bag_end_ns: int
    problem: str | None  # the bag's own problem (truncated ...), or None


def make_plan(opts: ReplayOptions) -> ReplayPlan:
    """Everything checked before rclpy starts: the bag, the topics, types, QoS, remaps."""
    from msgs_py.topics import CATALOG
    info = bag.read_info(opts.bag)             # BagError: not a bag
    if not info.message_count:
        raise ReplayError(f"{opts.bag}: the bag holds no message")
    by_name = {t.name: t for t in info.topics}
    chosen = select_topics(list(by_name), opts.topics, opts.clock)
    remap = parse_remaps(opts.remap, chosen)
    moved = _moved(list(by_name), opts.namespace)
    if opts.start_offset < 0:
        raise ReplayError(f"--start-offset: must be >= 0, got {opts.start_offset:g}")
    start_ns = info.start_ns + int(round(opts.start_offset * 1e9))
    if start_ns > info.end_ns:
        raise ReplayError(f"--start-offset {opts.start_offset:g} s: the bag lasts only "
                          f"{info.duration_ns * 1e-9:.3f} s")
    topics = []
    for name in chosen:
        t = by_name[name]
        if t.serialization != "cdr":
            raise ReplayError(f"{name}: serialization {t.serialization!r}, only cdr is "
                              f"replayed")
        try:
            cls = message_class(t.type_name)
        except ValueError as exc:
            raise ReplayError(f"{name}: {exc}") from None
        cat = CATALOG.get(moved(name, names.DEFAULT))
        qos = qos_from_offers(t.offered_qos, cat.qos if cat else None)
        topics.append(ReplayTopic(name, remap.get(name, moved(name, opts.namespace)),
                                  t.type_name, cls, qos))
    outs = {t.out for t in topics} | ({clock_name(opts)} if opts.clock else set())
    for s in opts.sync:
        _check_name(s, "--sync")
        if s in outs:
            raise ReplayError(f"--sync {s}: that topic is replayed itself; sync on the "
                              f"output of the node under test")
    if opts.rate < 0:
        raise ReplayError(f"--rate: must be >= 0, got {opts.rate:g}")
    if opts.wait_subscribers < 0:
        raise ReplayError(f"--wait-subscribers: must be >= 0, got {opts.wait_subscribers}")
    if opts.sync and not opts.sync_timeout > 0:
        raise ReplayError(f"--sync-timeout: must be > 0, got {opts.sync_timeout:g}")
    return ReplayPlan(Path(opts.bag), tuple(topics), start_ns, info.start_ns, info.end_ns,
                      info.problem)


def _moved(recorded: list[str], namespace: str | None) -> Callable[[str, str | None], str]:
    """``moved(name, ns)``: a bag topic's name with the run's namespace (the bag's, found
    from the catalog's names) replaced by ``ns`` (None: the name as recorded)."""
    from msgs_py.topics import CATALOG
    run_ns = names.namespace_of(recorded, CATALOG) or names.DEFAULT

    def moved(name: str, ns: str | None) -> str:
        inside = names.strip(name, run_ns)
        return name if ns is None or inside is None else names.resolve(inside, ns)
    return moved


def clock_name(opts: ReplayOptions) -> str:
    """Where ``--clock`` publishes: the catalog's clock in ``--namespace``."""
    return CLOCK.resolved(opts.namespace or names.DEFAULT)


def _sync_type(topic: str, bag_path: Path):
    """The message class of a sync topic: the bag's channel type, else the catalog's."""
    from msgs_py.topics import CATALOG
    info = bag.read_info(bag_path)
    recorded = next((t.type_name for t in info.topics if t.name == topic), None)
    if recorded:
        try:
            cls = message_class(recorded)
        except ValueError as exc:
            raise ReplayError(f"--sync {topic}: {exc}") from None
    elif topic in CATALOG:
        cls = CATALOG[topic].type
    else:
        return None
    if leading_stamp(cls) is None:
        raise ReplayError(f"--sync {topic}: its type {cls.__name__} has no header stamp")
    return cls


# ==================================================================== run
def _fmt_s(ns: int | None) -> str:
    return "-" if ns is None else f"{ns * 1e-9:.3f}"


class _Session:
    """The replay's publishers and sync subscriptions on ``node``, and the callbacks that
    :class:`Player` calls."""

    def __init__(self, node, executor, plan: ReplayPlan, opts: ReplayOptions,
                 say: Callable[[str], None]):
        self.node, self.executor, self.plan, self.opts, self.say = node, executor, plan, opts, say
        self.pubs = {t.name: node.create_publisher(t.msg_class, t.out, t.qos)
                     for t in plan.topics}
        self.clock_pub = (node.create_publisher(CLOCK.type, clock_name(opts), CLOCK.qos)
                          if opts.clock else None)
        self.latest = {s: -1 for s in opts.sync}     # newest stamp seen per sync topic [ns]
        self.sync_subs: dict = {}

    def announce(self) -> None:
        """The bag, the options and every replayed topic with its QoS."""
        plan, opts = self.plan, self.opts
        self.say(f"{plan.bag}: {len(plan.topics)} topics, log time {_fmt_s(plan.start_ns)}-"
                 f"{_fmt_s(plan.bag_end_ns)} s, rate "
                 f"{'max' if opts.rate <= 0 else f'{opts.rate:g}'}"
                 f"{', /clock' if opts.clock else ''}{', loop' if opts.loop else ''}"
                 f"{', sync on ' + ', '.join(opts.sync) if opts.sync else ''} | ROS_DOMAIN_ID="
                 f"{os.environ.get('ROS_DOMAIN_ID', '0')}")
        for t in plan.topics:
            q = t.qos
            self.say(f"  {t.name}{' -> ' + t.out if t.out != t.name else ''} [{t.type_name}] "
                     f"{q.reliability.name.lower()}/{q.durability.name.lower()}/{q.depth}")

    def wait_to_start(self, sync_types: dict) -> None:
        """``--wait-subscribers`` and the sync publishers, then ``--delay``."""
        _wait_for_graph(self.node, self.executor, self.opts, self.pubs, sync_types,
                        self.sync_subs, self.latest, self.say)
        deadline = time.monotonic() + self.opts.delay
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def emit(self, m: bag.RawMessage) -> None:
        self.pubs[m.topic].publish(m.data)

    def clock(self, ns: int) -> None:
        self.clock_pub.publish(clock_msg(ns))

    def sync(self, ns: int) -> bool:
        """Wait until every sync topic has answered tick ``ns``; False on a time-out."""
        deadline = time.monotonic() + self.opts.sync_timeout
        while any(v < ns for v in self.latest.values()):
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.executor.spin_once(timeout_sec=min(left, 0.05))
        return True

    def progress(self, st: PlayStats, ns: int) -> None:
        sim = (st.last_ns - st.first_ns) * 1e-9 if st.first_ns is not None else 0.0
        self.say(f"t = {ns * 1e-9:7.3f} s  {st.messages:7d} messages  {st.wall:6.2f} s wall"
                 + (f"  ({sim / st.wall:.2f}x)" if st.wall > 0 and st.loops == 1 else "")
                 + (f"  sync time-outs {st.sync_timeouts}" if st.sync_timeouts else "")
                 + (f"  loop {st.loops}" if self.opts.loop else ""))

    def play(self) -> tuple[PlayStats, float, list[str]]:
        """The bag once (or in a loop until Ctrl-C): stats, wall seconds, the bag's problems."""
        opts, plan = self.opts, self.plan
        player = Player(opts.rate, self.emit, self.clock if opts.clock else None,
                        self.sync if opts.sync else None, progress=self.progress,
                        progress_ns=int(opts.progress * 1e9))
        problems: list[str] = []
        t_start = time.monotonic()
        try:
            while True:
                raw = bag.iter_raw(plan.bag, [t.name for t in plan.topics], problems=problems)
                before = player.stats.ticks
                player.play(tick_groups(raw, plan.start_ns))
                if not opts.loop or player.stats.ticks == before:
                    break
        except KeyboardInterrupt:
            player.stats.interrupted = True
        return player.stats, time.monotonic() - t_start, problems

    def flush(self) -> None:
        """Let the last ticks reach their reliable subscribers (Ctrl-C skips it)."""
        from rclpy.duration import Duration
        from rclpy.qos import ReliabilityPolicy
        try:
            for p in self.pubs.values():
                if p.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                    p.wait_for_all_acked(Duration(seconds=2.0))
        except KeyboardInterrupt:
            pass


@contextmanager
def _replay_node() -> Iterator[tuple[object, object]]:
    """rclpy with a node and its executor, SIGINT/SIGTERM as KeyboardInterrupt
    (:func:`nodes.process.ros_session`), shut down on exit."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from nodes.process import ros_session
    # No command-line arguments for rcl (``--remap A:=B`` would read as a remap rule).
    with ros_session(args=[]):
        node = Node(f"freeflyer_replay_{os.getpid()}")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            yield node, executor
        finally:
            executor.remove_node(node)
            node.destroy_node()


def replay(opts: ReplayOptions, out=sys.stdout) -> int:
    """Run a replay; returns the exit code (0 done, 1 sync time-outs, 130 / 143 interrupted
    by SIGINT / SIGTERM).

    Raises ReplayError / BagError before anything is published when the bag,
    a topic or an option is bad, or when the wait for subscribers times out.
    """
    plan = make_plan(opts)
    from nodes.process import ensure_localhost_discovery
    from nodes.signals import stop_signal

    def say(text: str) -> None:
        out.write(f"[replay] {text}\n")
        out.flush()

    sync_types = {s: _sync_type(s, plan.bag) for s in opts.sync}
    ensure_localhost_discovery()
    with _replay_node() as (node, executor):
        session = _Session(node, executor, plan, opts, say)
        session.announce()
        try:
            session.wait_to_start(sync_types)
        except KeyboardInterrupt:
            say("interrupted before the first message")
            return 128 + (stop_signal() or signal.SIGINT)
        st, wall, problems = session.play()
        session.flush()
        _summary(st, wall, plan, opts, problems, say)
        if st.interrupted:
            return 128 + (stop_signal() or signal.SIGINT)
        return 1 if st.sync_timeouts else 0


def _wait_for_graph(node, executor, opts: ReplayOptions, pubs: dict, sync_types: dict,
                    sync_subs: dict, latest: dict, say) -> None:
    """Wait for N matched subscribers per replayed topic and a matched publisher per sync
    topic (subscribed once found, with a QoS matching it); ReplayError on time-out."""
    from rclpy.qos import QoSProfile
    need = opts.wait_subscribers
    if need <= 0 and not opts.sync:
        return

    def on_sync(data, topic):
        ns = leading_stamp_ns(data)
        if ns > latest[topic]:
            latest[topic] = ns

    def missing() -> list[str]:
        lack = [f"{p.topic_name} ({p.get_subscription_count()}/{need} subscribers)"
                for p in pubs.values() if p.get_subscription_count() < need]
        for s in opts.sync:
            if s not in sync_subs:
                infos = node.get_publishers_info_by_topic(s)
                if infos:
                    cls = sync_types[s]
                    if cls is None:
                        try:
                            cls = message_class(infos[0].topic_type)
                        except ValueError as exc:
                            raise ReplayError(f"--sync {s}: {exc}") from None
                        if leading_stamp(cls) is None:
                            raise ReplayError(f"--sync {s}: its type {infos[0].topic_type} "
                                              f"has no header stamp")
                    qos: QoSProfile = qos_for_publishers([i.qos_profile for i in infos])
                    sync_subs[s] = node.create_subscription(
                        cls, s, lambda d, s=s: on_sync(d, s), qos, raw=True)
            sub = sync_subs.get(s)
            if sub is None or sub.get_publisher_count() < 1:
                lack.append(f"{s} (no publisher, --sync)")
        return lack

    say("waiting for " + ", ".join(
        ([f"{need} subscriber{'s' if need > 1 else ''} per topic"] if need > 0 else [])
        + ([f"a publisher of {', '.join(opts.sync)}"] if opts.sync else [])))
    deadline = time.monotonic() + opts.wait_timeout
    while True:
        lack = missing()
        if not lack:
            return
        if time.monotonic() > deadline:
            raise ReplayError(f"timed out after {opts.wait_timeout:g} s waiting for: "
                              + ", ".join(lack))
        executor.spin_once(timeout_sec=0.05)


def _summary(st: PlayStats, wall: float, plan: ReplayPlan, opts: ReplayOptions,
             problems: list[str], say) -> None:
    sim = (st.last_ns - st.first_ns) * 1e-9 if st.first_ns is not None else 0.0
    n = len(st.per_topic)
    say(f"{'interrupted' if st.interrupted else 'done'}: {st.messages} messages on "
        f"{n} topic{'' if n == 1 else 's'}, {st.ticks} ticks, log time {_fmt_s(st.first_ns)}-"
        f"{_fmt_s(st.last_ns)} s, in {wall:.2f} s wall"
        + (f" ({sim / wall:.2f}x)" if wall > 0 and st.loops == 1 else "")
        + (f", {st.loops} loops" if st.loops > 1 else ""))
    if opts.rate > 0 and st.behind_max > 0.05:
        say(f"fell behind the {opts.rate:g}x schedule by up to {st.behind_max:.2f} s")
    if opts.sync:
        say(f"sync: {st.sync_waits - st.sync_timeouts}/{st.sync_waits} ticks answered, "
            f"longest wait {st.sync_wait_max * 1e3:.1f} ms"
            + (f"; {st.sync_timeouts} time-outs of {opts.sync_timeout:g} s (first at "
               + ", ".join(f"{t * 1e-9:.3f}" for t in st.sync_timeout_ns) + " s)"
               if st.sync_timeouts else ""))
    for p in problems + ([plan.problem] if plan.problem and not problems else []):
        say(f"warning: {p}")
