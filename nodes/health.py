"""Node health (issue 8): /diagnostics, input guards, watchdogs and the injected node crash.

Every node of the graph holds one :class:`Health` and reports on
``/diagnostics`` (diagnostic_msgs/DiagnosticArray, one DiagnosticStatus per
message, ROS convention):

* ``name`` = the node's name, ``hardware_id`` = ``freeflyer``, ``header.stamp``
  = the simulation time of the tick the report was made at;
* ``level``: OK, WARN (inputs rejected since the last report, a sensor fault
  flagged, SAFE mode, an injected fault active ...) or ERROR (inputs stale:
  the node answers on its own or not at all), the highest of its conditions;
* ``message``: ``ok`` or the conditions' texts, worst first, ``; ``-separated;
* ``values``: cumulative counters, ``rejected.<topic>.<reason>`` (reasons:
  ``nonfinite``, ``size``, ``names``, ``not_unit``, ``out_of_range``,
  ``empty``, ``invalid_marker``, ``invalid``) and the node's own (TickSync
  ``stale_messages`` and ``dropped_ticks``, ``stale_answers``, estimator
  rejections, lockstep time-outs ...), then the node's current flags.

A report goes out at the first tick of every simulated second and at once
when the level changes or a condition appears or clears (rejections count as
a WARN condition until the next periodic report, so a burst of bad messages
gives one report when it starts and one a second later).

The bookkeeping is the stage's :class:`sim_bridge.health.HealthLog` (a
node's :class:`Health` is one, so the stage writes into it directly); this
module publishes it, keeps the report cadence and the injected crash.

:class:`Watchdog`: a flight-software node's inputs are *stale* when the
simulation clock has moved ``stale_ticks`` ticks (ROS parameter of the node,
default 3; the allocator waits one more) past the last tick its
:class:`~nodes.tick_sync.TickSync` completed; armed from the first completed
tick. Reported as ERROR with the inputs that are missing.

Injected crash: a scenario fault ``{type: node_crash, node: NAME, start: T}``
makes node NAME SIGKILL itself at the first tick it handles at or after T
(:meth:`Health.begin`), after one log line and once its process's publishers are
acknowledged (:func:`nodes.process.flush`, half a second at most).
"""
from __future__ import annotations

import os
import signal
import sys
from typing import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from msgs_py import topics as T
from msgs_py.convert import stamp
from nodes.process import flush
from sim_bridge.config import section_from_parameters
from sim_bridge.health import ERROR, OK, WARN, HealthLog
from sim_bridge.schema import Fault, ScenarioConfig

__all__ = ["ERROR", "OK", "WARN", "Health", "Watchdog", "level_of", "poll_clock",
           "tick_sync_counters"]
NS_PER_S = 1_000_000_000


def level_of(status: DiagnosticStatus) -> int:
    lv = status.level
    return lv[0] if isinstance(lv, (bytes, bytearray)) else int(lv)


def scenario_faults(node: Node) -> tuple[Fault, ...]:
    """The faults of the scenario in the node's ``scenario.*`` parameters (none without)."""
    params = {f"scenario.{k}": p.value for k, p in node.get_parameters_by_prefix("scenario").items()}
    if not params:
        return ()
    return ScenarioConfig.from_fields(section_from_parameters(
        params, "scenario", f"node '{node.get_name()}' parameters")).faults


# ------------------------------------------------------------------- health
class Health(HealthLog):
    """One node's health log, published as its DiagnosticStatus on /diagnostics (see the
    module docstring). ``names``: the stage's input fields -> their topics."""

    def __init__(self, node: Node, names: Mapping[str, str] | None = None,
                 period_ns: int = NS_PER_S):
        super().__init__(log=_logger_of(node), names=names)
        self.node = node
        self.name = node.get_name()
        self.pub = node.create_publisher(T.DIAGNOSTICS.type, T.DIAGNOSTICS.relative,
                                         T.DIAGNOSTICS.qos)
        self.period_ns = period_ns
        self._next_report = 0
        self._published: tuple | None = None   # signature() of the last report
        self.reports = 0
        crashes = [f for f in scenario_faults(node) if f.type == "node_crash"
                   and f.node == self.name]
        self.crash: Fault | None = min(crashes, key=lambda f: f.start) if crashes else None

    def begin(self, ns: int) -> None:
        """Call when a tick (stamp ns) starts being handled: the injected crash happens here."""
        if self.crash is not None and ns >= self.crash.start_ns:
            self._crash(ns)

    def tick(self, ns: int) -> None:
        """Call once a tick (stamp ns) is handled: report when due, or at once when the
        level changed or a condition appeared or cleared."""
        if ns >= self._next_report:
            self.publish(ns)
            self.end_period()
            self._next_report = (ns // self.period_ns + 1) * self.period_ns
        elif self.signature() != self._published:
            self.publish(ns)

    def status(self, ns: int) -> DiagnosticStatus:
        values = [KeyValue(key=k, value=_text(v)) for k, v in sorted(self.counters().items())]
        values += [KeyValue(key=k, value=v) for k, v in sorted(self.flags.items())]
        return DiagnosticStatus(level=bytes([self.level]), name=self.name,
                                hardware_id="freeflyer", message=self.message(), values=values)

    def publish(self, ns: int) -> None:
        msg = DiagnosticArray(status=[self.status(ns)])
        msg.header.stamp = stamp(ns)
        self.pub.publish(msg)
        self._published = self.signature()
        self.reports += 1

    def _crash(self, ns: int) -> None:
        text = (f"node_crash fault '{self.crash.name}': killing myself (SIGKILL) at "
                f"t={ns * 1e-9:.3f} s")
        self.node.get_logger().error(text)
        print(f"[{self.name}] {text}", flush=True)
        sys.stderr.flush()
        # What the process published before t reaches its readers (the bag): the fault
        # is the node's disappearance at t, not the loss of the ticks before it.
        executor = self.node.executor
        flush(executor.get_nodes() if executor is not None else [self.node])
        os.kill(os.getpid(), signal.SIGKILL)


def _logger_of(node: Node) -> Callable[[str, str], None]:
    """``log(level, text)`` on the node's rclpy logger (one call site per level: rclpy keys
    a logging call's severity by where it is made)."""
    logger = node.get_logger()

    def log(level: str, text: str) -> None:
        if level == "error":
            logger.error(text)
        elif level == "warning":
            logger.warning(text)
        else:
            logger.info(text)
    return log


def _text(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


# ----------------------------------------------------------------- watchdog
class Watchdog:
    """Stale inputs: the clock ``stale_ticks`` ticks past the last completed tick.

    ``completed(ns)`` is called by the node when its TickSync fires; ``check(now)``
    with the simulation time [ns] of the clock returns True while stale and keeps
    the ERROR condition ``stale`` of ``health`` (naming the missing inputs).
    """

    def __init__(self, node: Node, health: Health, sync, tick_ns: int,
                 default_stale_ticks: int = 3):
        if not node.has_parameter("stale_ticks"):
            node.declare_parameter("stale_ticks", default_stale_ticks)
        n = node.get_parameter("stale_ticks").value
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            from sim_bridge.config import ConfigError
            raise ConfigError(f"node '{node.get_name()}' parameters: stale_ticks: must be an "
                              f"integer >= 1, got {n!r}")
        self.node, self.health, self.sync = node, health, sync
        self.tick_ns = tick_ns
        self.stale_ticks = n
        self.last_ns = -1            # last completed tick (-1: not armed yet)
        self.stale_since: int | None = None
        self.episodes = 0
        health.add_source(lambda: {"stale_episodes": self.episodes,
                                   "stale_ticks_limit": self.stale_ticks})

    @property
    def stale(self) -> bool:
        return self.stale_since is not None

    def completed(self, ns: int) -> None:
        if ns > self.last_ns:
            self.last_ns = ns
        if self.stale_since is not None:
            self.node.get_logger().info(f"inputs back at t={ns * 1e-9:.3f} s")
            self.stale_since = None
            self.health.clear("stale")

    def open_tick(self, ns: int, answered_ns: int) -> bool:
        """Start handling tick ``ns`` (health, :meth:`completed`); False when the node had
        already answered it itself because its inputs were stale (counted ``late_inputs``)."""
        self.health.begin(ns)
        self.completed(ns)
        if ns <= answered_ns:
            self.health.count("late_inputs")
            self.health.tick(ns)
            return False
        return True

    def stale_tick(self, ns: int, answered_ns: int) -> bool:
        """At clock tick ``ns``: True when the node must answer it itself (inputs stale,
        the tick neither answered nor fired; health begun, ``stale_answers`` counted)."""
        if not self.check(ns) or ns <= answered_ns or ns <= self.sync.last_fired:
            if self.stale:
                self.health.tick(ns)
            return False
        self.health.begin(ns)
        self.health.count("stale_answers")
        return True

    def check(self, now_ns: int) -> bool:
        if self.last_ns < 0 or now_ns - self.last_ns < self.stale_ticks * self.tick_ns:
            return self.stale
        if self.stale_since is None:
            self.stale_since = now_ns
            self.episodes += 1
            missing = ", ".join(self.missing()) or "?"
            text = (f"inputs stale since t={now_ns * 1e-9:.3f} s: no {missing} for "
                    f"t={(self.last_ns + self.tick_ns) * 1e-9:.3f} s")
            self.health.set("stale", ERROR, text)
            self.node.get_logger().error(text)
        self._prune(now_ns)
        return True

    def missing(self) -> list[str]:
        """The inputs of the first tick after the last completed one that have not come."""
        ns = self.last_ns + self.tick_ns
        try:
            group = self.sync.pending.get(ns, {})
            return [k for k in self.sync.required(ns) if k not in group]
        except (AttributeError, TypeError):
            return []

    def _prune(self, now_ns: int) -> None:
        """Drop the partial groups a stale TickSync accumulates (they will not complete)."""
        horizon = now_ns - 2 * self.stale_ticks * self.tick_ns
        for attr in ("pending", "_expected"):
            groups = getattr(self.sync, attr, None)
            if isinstance(groups, dict):
                for s in [s for s in groups if s < horizon]:
                    del groups[s]


def poll_clock(node: Node, callback: Callable[[int], None], period: float = 0.1) -> None:
    """Call ``callback(ns)`` with the node's simulation time every ``period`` wall seconds
    (nodes that only report stale inputs: no wake-up per tick). Inactive off sim time."""
    def poll():
        clock = node.get_clock()
        if getattr(clock, "ros_time_is_active", False):
            callback(clock.now().nanoseconds)
    node.create_timer(period, poll, clock=Clock(clock_type=ClockType.STEADY_TIME))


def tick_sync_counters(sync) -> Callable[[], dict]:
    """Source of the TickSync counters: messages with a stamp at or before the last fired tick
    (duplicates and out-of-order stamps) and incomplete ticks dropped."""
    return lambda: {"stale_messages": getattr(sync, "stale", 0),
                    "dropped_ticks": getattr(sync, "dropped_ticks", 0)}
