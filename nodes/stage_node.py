"""A node that runs one stage of the graph: its inputs decoded by tick, the stage, its outputs.

What each node adds to its stage (``nodes/wiring.py`` says which topics feed and
fill which fields; ``sim_bridge/stages.py`` and ``flight/stages/`` hold the
maths and the fault policy):

* its config sections from its ROS parameters (``--params-file``), built into
  the stage with the node's :class:`~nodes.health.Health` as the stage's
  health log;
* a :class:`~nodes.tick_sync.TickSync` over the stage's inputs: a tick is
  handled once every input expected at its stamp is in (a 3 Hz input only on
  its ticks: the stage's ``slow_inputs``; a ``previous`` input from the second
  tick on; none of the stage's ``absent_inputs``, which this run does not publish and
  the node does not subscribe to: a grasp's topics without one, which get no publisher
  either, the stages' ``absent_outputs``),
  an unusable one counted as a rejection and handed over as None; a
  stage that runs on some ticks only (the scene: its ``runs_at``) gets no input
  of the others, and its watchdog counts in its own periods (``period_ticks``);
* the outputs published in field order, each by its topic's codec (the next
  stage's inputs first), and sent again when the tick is repeated;
* the watchdog (``stale_ticks``, nodes/health.py): stale inputs reported, or
  answered by the stage itself (``answers_stale``: :meth:`answer_stale`).
"""
from __future__ import annotations

from rclpy.node import Node

from flight.attitude_ekf import ESTIMATORS_FILE
from msgs_py.codecs import NEEDS_ACTUATORS, topic_codecs
from nodes.health import Health, Watchdog, poll_clock, tick_sync_counters
from nodes.parameters import config_section
from nodes.tick_sync import TickSync
from nodes.transport import LocalBus, Rejected, TickOutputs, subscribe_clock, subscribe_payloads
from nodes.wiring import WIRING
from sim_bridge.clock import due
from sim_bridge.config import Fields
from sim_bridge.schema import ActuatorsConfig, PlantConfig

#: Config sections whose default file is not config/<section>.yaml ("": no default).
DEFAULT_FILES = {"attitude_ekf": ESTIMATORS_FILE, "velocity_kf": ESTIMATORS_FILE,
                 "scenario": ""}


class StageNode(Node):
    """The graph node ``name`` running its stage (module docstring)."""

    def __init__(self, name: str, bus: LocalBus | None = None, *, answers_stale: bool = False,
                 stale_ticks: int = 3, **node_options):
        super().__init__(name, automatically_declare_parameters_from_overrides=True,
                         **node_options)
        self.wiring = WIRING[name]
        self.health = Health(self, self.wiring.input_names())
        self.stage = self.wiring.stage.from_config(self.section, self.health)
        self.tick = PlantConfig.from_fields(self.section("plant")).tick_ns
        ports = self.wiring.inputs + self.wiring.outputs
        codecs = topic_codecs(ActuatorsConfig.from_fields(self.section("actuators"))
                              if any(p.topic.name in NEEDS_ACTUATORS for p in ports) else None)
        absent = getattr(self.stage, "absent_outputs", ())   # never given in this run
        ticked = [p.topic for p in self.wiring.outputs
                  if p.topic.name in codecs and p.field not in absent]
        self.out = TickOutputs(self, ticked, codecs, bus)
        #: (field, topic) of the inputs, and of the outputs published, in field order
        self._inputs = tuple((p.field, p.topic.name) for p in self.wiring.inputs)
        self._outputs = tuple((p.field, p.topic.name) for p in self.wiring.outputs
                              if p.topic.name in self.out.pub)
        absent_inputs = getattr(self.stage, "absent_inputs", ())
        slow = getattr(self.stage, "slow_inputs", {})      # field -> rate [Hz]
        #: (topic, previous, rate [Hz] if a slow input) of the inputs this run sends
        self._expected = tuple((p.topic.name, p.previous, slow.get(p.field))
                               for p in self.wiring.inputs if p.field not in absent_inputs)
        self._required: dict[tuple[bool, ...], tuple[str, ...]] = {}
        self.sync = TickSync(self.required, self._on_tick, self.out.repeat)
        runs_at = getattr(self.stage, "runs_at", None)     # a stage that skips ticks
        for p in self.wiring.inputs:
            if p.field not in absent_inputs:
                subscribe_payloads(self, p.topic, codecs[p.topic.name], self.sync, bus,
                                   delay_ns=self.tick if p.previous else 0, accept=runs_at,
                                   period_ns=self.tick)
        self.health.add_source(tick_sync_counters(self.sync))
        self.watchdog = Watchdog(self, self.health, self.sync, self.tick,
                                 stale_ticks * getattr(self.stage, "period_ticks", 1))
        self.answered_ns = -1            # last tick the node answered itself (inputs stale)
        self.clock_ns = -1               # the last /clock taken (answering nodes)
        if answers_stale:
            subscribe_clock(self, self._on_clock, bus, wake=self._behind)
        else:
            poll_clock(self, self._on_clock)

    def section(self, name: str) -> Fields:
        return config_section(self, name, DEFAULT_FILES.get(name))

    def required(self, ns: int) -> tuple[str, ...]:
        """The inputs expected at stamp ``ns`` (TickSync: the first one's repeats are answered):
        a ``previous`` input from the second tick on, a slow one on its ticks."""
        key = tuple(ns > 0 if previous else rate is None or due(ns, rate, self.tick)
                    for _, previous, rate in self._expected)
        names = self._required.get(key)
        if names is None:
            names = self._required[key] = tuple(
                name for (name, _, _), expected in zip(self._expected, key) if expected)
        return names

    # ------------------------------------------------------------------ ticks
    def _on_tick(self, ns: int, group: dict) -> None:
        if not self.watchdog.open_tick(ns, self.answered_ns):
            return                            # inputs came after the node answered the tick
        values = {}
        for field, name in self._inputs:
            value = group.get(name)
            if isinstance(value, Rejected):
                self.health.reject(field, value.error)
                value = None
            values[field] = value
        self.publish(ns, self.stage.step(ns, self.wiring.inputs_type(**values)))
        self.health.tick(ns)

    def publish(self, ns: int, outputs, send: bool = True) -> None:
        """The stage's outputs of tick ``ns``, in field order (those it gives this tick)."""
        for field, name in self._outputs:
            value = getattr(outputs, field)
            if value is not None:
                self.out.publish(ns, name, value, send)

    def _on_clock(self, ns: int) -> None:
        """Watchdog at the clock's time ``ns``: stale inputs reported."""
        if self.watchdog.check(ns):
            self.health.tick(ns)


class AnsweringNode(StageNode):
    """A stage node that answers the clock's ticks itself once its inputs are stale, so that
    the lockstep goes on (the controller: SAFE; the allocator: every actuator off)."""

    def __init__(self, name: str, bus: LocalBus | None = None, stale_ticks: int = 3,
                 **node_options):
        super().__init__(name, bus, answers_stale=True, stale_ticks=stale_ticks, **node_options)

    def _on_clock(self, ns: int) -> None:
        """Watchdog at the clock tick ``ns``: answer it if the inputs are stale."""
        self.clock_ns = ns
        if self.watchdog.stale_tick(ns, self.answered_ns):
            self.answered_ns = ns
            self.publish(ns, self.answer_stale(ns))
            self.health.tick(ns)

    def _behind(self) -> bool:
        """Must /clock wake the spin loop? While the inputs are stale (the node answers
        each clock tick) or once the node is behind the clock (its last clock neither fired
        nor answered: inputs late); otherwise the next clock is taken when the tick's inputs
        wake the loop."""
        return self.watchdog.stale or self.clock_ns > max(self.sync.last_fired,
                                                          self.answered_ns)

    def answer_stale(self, ns: int):
        """The outputs answering a tick whose inputs are stale."""
        raise NotImplementedError
