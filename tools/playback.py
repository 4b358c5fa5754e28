"""The replay's parts without DDS (``freeflyer replay``, tools/replay.py): topic
selection, remaps, QoS from the recorded offers, ticks of messages and the paced loop.

:class:`Player` takes its clock, its sleep and its publishing as functions, so
the tests drive it without ROS.
"""
from __future__ import annotations

import difflib
import fnmatch
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator, Sequence

from msgs_py import bag
from msgs_py.topics import CLOCK

CLOCK_TOPIC = CLOCK.name
#: Not replayed unless asked for by name (rosbag2's player skips the same ones by default).
DEFAULT_EXCLUDE = (CLOCK_TOPIC, "/rosout", "/parameter_events")
DEFAULT_DEPTH = 10
GLOB_CHARS = set("*?[")
#: [s wall] how often a paused replay asks whether to go on
PAUSE_POLL = 0.05


class ReplayError(Exception):
    """The replay cannot start or go on (one-line message, no traceback needed)."""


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


def check_name(name: str, what: str) -> None:
    """ReplayError unless ``name`` is a valid absolute topic name (``what``: the option)."""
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
        check_name(dst, "--remap")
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


def select_topics(available: Sequence[str], patterns: Sequence[str], clock: bool = False,
                  exclude: Sequence[str] = ()) -> list[str]:
    """The bag topics to replay, in the bag's order.

    ``patterns`` empty: every topic but :data:`DEFAULT_EXCLUDE`. A plain name
    must be in the bag and a glob must match something (ReplayError otherwise).
    With ``clock`` the recorded ``/clock`` is never replayed (it is generated).
    ``exclude``: names or globs taken out of that choice (``--exclude``); each
    must match a topic of the bag.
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
    for p in exclude:
        if not any(fnmatch.fnmatchcase(t, p) for t in available):
            hint = difflib.get_close_matches(p, list(available), n=1)
            raise ReplayError(f"--exclude: no topic of the bag matches {p!r}"
                              + (f" (did you mean {hint[0]}?)" if hint else ""))
        chosen = [t for t in chosen if not fnmatch.fnmatchcase(t, p)]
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
def tick_groups(messages: Iterable[bag.RawMessage], start_ns: int = 0,
                until_ns: int | None = None) -> Iterator[tuple[int, list[bag.RawMessage]]]:
    """(log time, messages of that log time) in log-time order, from ``start_ns`` on, up to
    ``until_ns`` included (None: to the end).

    ``messages`` must be in log-time order (:func:`msgs_py.bag.iter_raw`'s
    default); within a group the bag's order is kept.
    """
    group: list[bag.RawMessage] = []
    t_group = None
    for m in messages:
        if m.log_time < start_ns:
            continue
        if until_ns is not None and m.log_time > until_ns:
            break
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
    paused_s: float = 0.0           # [s wall] of that paused (--start-paused, pause requests)
    interrupted: bool = False


class Player:
    """The replay loop without DDS: when to publish what.

    ``emit(msg)`` publishes one RawMessage, ``clock(ns)`` (optional) publishes
    the simulation time before a tick's messages, ``sync(ns)`` (optional)
    waits for the node under test to answer tick ``ns`` and returns False on a
    timeout; ``sleep``/``now`` are the wall clock (injected by tests);
    ``progress(stats, ns)`` is called once per ``progress_ns`` of log time;
    ``paused()`` (optional) is asked before each tick: while it is true the
    loop waits (``sleep`` of :data:`PAUSE_POLL`), and the pacing resumes where
    it stopped (the paused wall time does not count as falling behind).
    """

    def __init__(self, rate: float, emit: Callable[[bag.RawMessage], None],
                 clock: Callable[[int], None] | None = None,
                 sync: Callable[[int], bool] | None = None,
                 sleep: Callable[[float], None] = time.sleep,
                 now: Callable[[], float] = time.monotonic,
                 progress: Callable[[PlayStats, int], None] | None = None,
                 progress_ns: int = 1_000_000_000,
                 paused: Callable[[], bool] | None = None):
        self.rate, self.emit, self.clock, self.sync = rate, emit, clock, sync
        self.paused = paused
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
            held = self._hold()
            if wall0 is not None:
                wall0 += held                 # pacing resumes where it stopped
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

    def _hold(self) -> float:
        """Wait while ``paused()``; the wall seconds waited."""
        if self.paused is None or not self.paused():
            return 0.0
        start = self.now()
        while self.paused():
            self.sleep(PAUSE_POLL)
        held = self.now() - start
        self.stats.paused_s += held
        return held
