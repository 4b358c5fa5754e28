"""``freeflyer replay BAG``: publish a bag's messages again, as ``ros2 bag play`` does.

What it does
------------
* **Selection.** ``--topics`` takes topic names or glob patterns (``fnmatch``:
  ``*`` also matches ``/``, as the recorder's ``--include``); default: every
  topic of the bag except ``/clock``, ``/rosout`` and ``/parameter_events``;
  ``--exclude`` takes names or globs out of that choice.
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
* **Offset, end, pause, loop, remap.** ``--start-offset S`` skips the bag's
  first ``S`` seconds (from its first log time); ``--playback-until T`` stops
  after the messages logged ``T`` s after it; ``--start-paused`` waits before
  the first message until resumed, by Enter on a terminal or the node's
  ``~/resume`` service (``~/pause``, ``~/toggle_paused`` too; std_srvs
  Trigger; the pacing resumes where it stopped); ``--loop`` starts over at the end (the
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
  outruns a Python node and its keep-last input queues drop messages. A tick
  the node cannot answer costs one time-out: the first tick after
  ``--start-offset`` (the observer also needs the previous tick's base
  wrench), or a tick the recorder missed. Exit code 1 if any tick timed out.

The pure parts (selection, remaps, QoS, grouping, the paced loop with an
injected clock) are plain functions and :class:`~tools.playback.Player` in
tools/playback.py, tested without DDS; :func:`replay` wires them to rclpy.

``freeflyer run NODE`` (``tools.launch.run_command``) starts the node under test
alone with its parameter files, plus the user's, for the regression workflow
(a fresh observer with other thresholds fed by ``replay --sync``).
"""
from __future__ import annotations

import os
import signal
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from msgs_py import bag, names
from msgs_py.cdr import leading_stamp, leading_stamp_ns
from msgs_py.convert import clock_msg
from msgs_py.introspect import message_class
from msgs_py.topics import CLOCK, qos_for_publishers
from tools.playback import (PAUSE_POLL, Player, PlayStats, ReplayError, check_name,
                            parse_remaps, qos_from_offers, select_topics, tick_groups)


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
    exclude: tuple[str, ...] = ()         # names or globs not replayed
    until: float | None = None            # [s] from the bag's first log time; None: to the end
    start_paused: bool = False            # wait for a resume (Enter, or the resume service)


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
    until_ns: int | None  # last log time replayed (bag start + --playback-until), None: the end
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
    chosen = select_topics(list(by_name), opts.topics, opts.clock, opts.exclude)
    remap = parse_remaps(opts.remap, chosen)
    moved = _moved(list(by_name), opts.namespace)
    if opts.start_offset < 0:
        raise ReplayError(f"--start-offset: must be >= 0, got {opts.start_offset:g}")
    start_ns = info.start_ns + int(round(opts.start_offset * 1e9))
    if start_ns > info.end_ns:
        raise ReplayError(f"--start-offset {opts.start_offset:g} s: the bag lasts only "
                          f"{info.duration_ns * 1e-9:.3f} s")
    until_ns = None
    if opts.until is not None:
        until_ns = info.start_ns + int(round(opts.until * 1e9))
        if not until_ns >= start_ns:
            raise ReplayError(f"--playback-until {opts.until:g} s: before the start "
                              f"({(start_ns - info.start_ns) * 1e-9:g} s)")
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
        check_name(s, "--sync")
        if s in outs:
            raise ReplayError(f"--sync {s}: that topic is replayed itself; sync on the "
                              f"output of the node under test")
    if opts.rate < 0:
        raise ReplayError(f"--rate: must be >= 0, got {opts.rate:g}")
    if opts.wait_subscribers < 0:
        raise ReplayError(f"--wait-subscribers: must be >= 0, got {opts.wait_subscribers}")
    if opts.sync and not opts.sync_timeout > 0:
        raise ReplayError(f"--sync-timeout: must be > 0, got {opts.sync_timeout:g}")
    return ReplayPlan(Path(opts.bag), tuple(topics), start_ns, until_ns, info.start_ns,
                      info.end_ns, info.problem)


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
        from std_srvs.srv import Trigger
        self.held = opts.start_paused                 # paused (--start-paused, requests)
        self._next_check = 0.0                        # [s monotonic] of the next pause check
        self.services = {name: node.create_service(Trigger, f"~/{name}", self._request(want))
                         for name, want in (("pause", True), ("resume", False),
                                            ("toggle_paused", None))}

    def _request(self, want: bool | None):
        """A pause service's callback: pause (True), resume (False) or toggle (None)."""
        def answer(_request, response):
            self._set_held(not self.held if want is None else want, "service")
            response.success, response.message = True, "paused" if self.held else "playing"
            return response
        return answer

    def _set_held(self, held: bool, by: str) -> None:
        if held != self.held:
            self.say(f"{'paused' if held else 'resumed'} ({by})")
        self.held = held

    def paused(self) -> bool:
        """Player's pause check: serve the pause services and, on a terminal, Enter (toggles);
        while playing, at most every PAUSE_POLL (Player asks before every tick)."""
        now = time.monotonic()
        if not self.held and now < self._next_check:
            return False
        self._next_check = now + PAUSE_POLL
        self.executor.spin_once(timeout_sec=0.0)
        if sys.stdin is not None and sys.stdin.isatty():
            import select
            if select.select([sys.stdin], [], [], 0.0)[0]:
                sys.stdin.readline()
                self._set_held(not self.held, "Enter")
        return self.held

    def announce(self) -> None:
        """The bag, the options and every replayed topic with its QoS."""
        plan, opts = self.plan, self.opts
        self.say(f"{plan.bag}: {len(plan.topics)} topics, log time {_fmt_s(plan.start_ns)}-"
                 f"{_fmt_s(plan.bag_end_ns)} s, rate "
                 f"{'max' if opts.rate <= 0 else f'{opts.rate:g}'}"
                 f"{', /clock' if opts.clock else ''}{', loop' if opts.loop else ''}"
                 f"{', sync on ' + ', '.join(opts.sync) if opts.sync else ''}"
                 f"{f', until {opts.until:g} s' if opts.until is not None else ''} | "
                 f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}")
        services = ", ".join(s.srv_name for s in self.services.values())
        self.say(f"{'paused: ' if opts.start_paused else ''}Enter on a terminal or the "
                 f"services {services} (std_srvs/srv/Trigger) pause and resume")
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
                        progress_ns=int(opts.progress * 1e9), paused=self.paused)
        problems: list[str] = []
        t_start = time.monotonic()
        try:
            while True:
                raw = bag.iter_raw(plan.bag, [t.name for t in plan.topics], problems=problems)
                before = player.stats.ticks
                player.play(tick_groups(raw, plan.start_ns, plan.until_ns))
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
    from nodes.process import ensure_dds_environment
    from nodes.signals import stop_signal

    def say(text: str) -> None:
        out.write(f"[replay] {text}\n")
        out.flush()

    sync_types = {s: _sync_type(s, plan.bag) for s in opts.sync}
    ensure_dds_environment()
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
