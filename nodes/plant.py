"""Plant simulator node (``freeflyer-plant``): owns simulation time.

Publishes ``/clock`` and every ``/truth/*`` topic once per tick, the robot's
URDF once on ``/robot_description`` (transient local), and takes the actuator
commands of the allocator. Time model (BRIEF.md, "Time"):

* lockstep (default): the plant integrates the next tick only once it holds
  the commands stamped with the current tick, or after ``lockstep_timeout``
  wall seconds (counted and logged, never a hang; once the graph has answered
  a tick, ``stall_limit`` such ticks in a row end the run with exit code 1 and
  the missing topics named: a graph still starting on a loaded host is slow,
  one that stopped answering has stalled). Until the first tick is answered
  it re-sends tick 0 (downstream nodes drop duplicate stamps), so a graph
  that starts in any order still starts.
* realtime: paced to the wall clock times ``realtime_factor``; whatever
  commands have arrived are applied. A tick answered before its due time is
  integrated at once and its outputs, serialized, are held and sent at the
  due time: the step is off the graph's critical path (same outputs, same
  times, as stepping at the due time). Missed deadlines
  (``sim_bridge.clock.Deadlines``): ticks whose commands came after the step
  was due, and periods the pacing timer skipped because a step came a period
  late. The pacing starts once the graph has answered tick 0 (re-sent until
  then, as in lockstep), so the graph's start-up is not counted and the
  observer gets the allocator's base wrench of each tick.
* open loop (scenario ``open_loop: true``): no command is expected.

Two graphs in one ROS domain and namespace would take each other's messages
(a stall, or a run driven by the other plant's ticks): a second publisher of
``/clock`` (another plant, ``freeflyer replay --clock``) ends the run at
once, exit code 1, with the publishers and the domain named.

Parameters: ``plant.*`` (config/plant.yaml), ``robot.*``, ``actuators.*``
and ``scenario.*`` (a file of config/scenarios/, mandatory).
"""
from __future__ import annotations

import os
import time
from array import array

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

from msgs_py import topics as T
from msgs_py.cdr import DecodeError
from msgs_py.codecs import topic_codecs
from nodes.health import WARN, Health
from nodes.parameters import config_section
from nodes.process import SCENARIO_END, main as run_main
from nodes.recorder import GATE as RECORDER_GATE
from nodes.recorder import NODE_NAME as RECORDER_NODE
from nodes.tick_sync import Trigger
from nodes.transport import LocalBus, TickOutputs, subscribe_raw
from nodes.wiring import WIRING
from sim_bridge.clock import Deadlines
from sim_bridge.health import InputError
from sim_bridge.robot_description import robot_urdf
from sim_bridge.schema import ActuatorsConfig, PlantConfig, RobotConfig, ScenarioConfig
from sim_bridge.stages import PlantStage

STARTUP_RESEND_PERIOD = 0.25   # [s wall] re-send tick 0 until the graph answers it
ALONE_CHECK_PERIOD = 0.5       # [s wall] look for another publisher of our /clock


class PlantNode(Node):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("plant", automatically_declare_parameters_from_overrides=True,
                         **node_options)
        self.wiring = WIRING["plant"]
        self.health = Health(self, self.wiring.input_names())   # /diagnostics (nodes/health.py)

        def section(name: str):
            return config_section(self, name, "" if name == "scenario" else None)
        self.stage = PlantStage.from_config(section, self.health)
        self.sim = self.stage.sim
        self.cfg = PlantConfig.from_fields(section("plant"))
        self.scenario = ScenarioConfig.from_fields(section("scenario"))
        codecs = topic_codecs(ActuatorsConfig.from_fields(section("actuators")))
        # The robot's URDF, once, kept for late joiners (transient local)
        description = T.ROBOT_DESCRIPTION
        self.create_publisher(description.type, description.relative, description.qos).publish(
            String(data=robot_urdf(RobotConfig.from_fields(section("robot")))))
        self.ended = False      # scenario end reached
        self.finished = False   # tells the spin loop to return (ended and exit_at_end)

        # Outputs: the truth topics, in the wiring's order (the sensors' four inputs first)
        self.out = TickOutputs(self, [p.topic for p in self.wiring.outputs   # (a grasp's: with one)
                                      if p.field not in self.stage.absent_outputs], codecs, bus)
        # Inputs: the allocator's commands, stamped with the tick they answer
        self.expect_commands = not self.scenario.open_loop
        self.received: dict[str, int] = {}   # topic -> stamp of the last command taken
        ports = [p for p in self.wiring.inputs   # those this run sends (the gripper: with a grasp)
                 if p.field not in self.stage.absent_inputs]
        self.commands = [p.topic.name for p in ports]
        #: the command that completes the ticks: only it wakes the spin loop (nodes/executor.py)
        self.trigger = Trigger()
        for port in ports:
            subscribe_raw(self, port.topic, self._command_cb(port, codecs[port.topic.name]), bus,
                          wake=self._wakes(port.topic.name))

        self.timeouts = 0          # lockstep ticks stepped without their commands
        self._stalled: int | None = None   # of them, in a row, once the graph has answered
        self.exit_code = 0
        self.deadlines: Deadlines | None = None   # realtime, from the start of the pacing
        self._answered_at: float | None = None    # [s wall] the current tick's commands all in
        #: [s wall] per answered tick: its outputs sent -> its commands all in (the graph's
        #: end-to-end latency, as the plant sees it; tick 0's re-sends excluded; in real time
        #: the ticks answered before their deadline, the others being missed deadlines)
        self.answer_latencies = array("d")     # 8 bytes a tick
        self._held = False         # realtime: the next tick integrated, its outputs not yet sent
        self.rejected = 0          # unusable command messages
        self.health.add_source(lambda: {"lockstep_timeouts": self.timeouts,
                                        "missed_deadlines": self.missed_deadlines,
                                        "skipped_frames": self.skipped_frames,
                                        "ticks": self.sim.tick})
        self._reported_timeouts = 0
        self._answered_first = False
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._t_start = time.monotonic()
        self._t_first_step: float | None = None   # [s wall] when tick 0 was integrated
        self._published_at = time.monotonic()
        self._publish_tick()

        if self.cfg.mode == "realtime" and not self.expect_commands:
            self._start_pacing()
        elif self.expect_commands:     # lockstep, and realtime until tick 0 is answered
            self.create_timer(min(STARTUP_RESEND_PERIOD, self.cfg.lockstep_timeout) / 2,
                              self._lockstep_watchdog, clock=self._wall)
        else:
            self.create_timer(0.0, self._advance, clock=self._wall)   # open loop: flat out
        self.create_timer(ALONE_CHECK_PERIOD, self._check_alone, clock=self._wall)
        self.get_logger().info(
            f"scenario '{self.scenario.name}' ({self.scenario.duration:g} s), mode "
            f"{self.cfg.mode}{' open loop' if not self.expect_commands else ''}, "
            f"{self.cfg.control_rate:g} Hz ticks, {self.cfg.integration_rate:g} Hz RK4")

    # ------------------------------------------------------------- commands
    def _command_cb(self, port, codec):
        name, logger = port.topic.name, self.get_logger()

        def callback(data: bytes):
            try:
                ns, payload = codec.decode(data, name)
            except DecodeError as exc:
                logger.error(f"{name}: message dropped: {exc}", throttle_duration_sec=1.0)
                return
            except InputError as exc:
                self.rejected += 1
                self.health.reject(port.field, exc)
                return
            if not self.stage.command(port.field, payload):
                self.rejected += 1
                return
            self.received[name] = ns
            if not self._all_commands_in():
                return
            self.trigger.completed(name, self.commands)
            if self._answered_at is None:
                self._answered_at = time.monotonic()
                if ns > 0:
                    self.answer_latencies.append(self._answered_at - self._published_at)
            if not self._recorder_ready():
                return
            if self.cfg.mode == "lockstep":
                self._answered_first = True
                self._stalled = 0
                self._advance()
            elif not self._answered_first:
                self._start_pacing()        # realtime: the graph is up, start the clock
            elif not self._held and not self.sim.finished:
                self._advance(send=False)   # realtime, in time: step now, send when due
                self._held = True
        return callback

    def _wakes(self, name: str):
        """Must a command on topic ``name`` wake the spin loop? (:meth:`Trigger.wakes`: the
        trigger came for the current tick, another command is missing)"""
        def wakes() -> bool:
            return self.trigger.wakes(
                name, lambda: self.received.get(self.trigger.key) == self.sim.stamp_ns)
        return wakes

    def _recorder_ready(self) -> bool:
        """With ``wait_for_recorder``: the recorder's subscription of its gate topic (the one
        it takes last, nodes/recorder.py) is matched. Other nodes may read that topic before
        (the scene in its own process, a live view's client, ``freeflyer echo``): only the
        recorder's counts, so it must be in the graph and our publisher must match more
        subscriptions than the others have."""
        if self._answered_first or not self.cfg.wait_for_recorder:
            return True
        subs = self.get_subscriptions_info_by_topic(self.out.pub[RECORDER_GATE.name].topic_name)
        others = sum(s.node_name != RECORDER_NODE for s in subs)
        return (len(subs) > others
                and self.out.pub[RECORDER_GATE.name].get_subscription_count() > others)

    def _all_commands_in(self) -> bool:
        now = self.sim.stamp_ns
        return all(self.received.get(name) == now for name in self.commands)

    # ------------------------------------------------------------------ time
    def _advance(self, send: bool = True) -> None:
        """Integrate one tick and publish it (``send=False``: hold its outputs, see
        :meth:`_release`), or finish at the scenario's end."""
        if self.ended:
            return
        if self.sim.finished:
            self._finish()
            return
        if self._t_first_step is None:
            self._t_first_step = time.monotonic()
        self.sim.step()
        if send:
            self._answered_at = None
        self._publish_tick(send)

    def _lockstep_watchdog(self) -> None:
        waited = time.monotonic() - self._published_at
        if not self._answered_first:
            if time.monotonic() - self._t_start > self.cfg.startup_timeout:
                self.get_logger().error(
                    f"no answer to tick 0 within startup_timeout {self.cfg.startup_timeout:g} s "
                    f"(missing {self._missing()}); is the allocator running?")
                self._answered_first = True   # from now on the ordinary timeout applies
                if self.cfg.mode == "realtime":
                    self._start_pacing()
            elif waited > STARTUP_RESEND_PERIOD:
                self._publish_tick()          # graph still coming up: re-send tick 0
                if self._all_commands_in() and self._recorder_ready():
                    if self.cfg.mode == "lockstep":
                        self._answered_first = True
                        self._advance()
                    else:
                        self._start_pacing()
            return
        if self.cfg.mode == "lockstep" and waited > self.cfg.lockstep_timeout:
            self.timeouts += 1
            if self._stalled is not None:
                self._stalled += 1
                if self._stalled >= self.cfg.stall_limit:
                    self._stall()
                    return
            self.get_logger().warning(
                f"lockstep timeout at t={self.sim.t:.3f} s: no {self._missing()} after "
                f"{self.cfg.lockstep_timeout:g} s; stepping with the last commands "
                f"(timeouts so far: {self.timeouts})")
            self._advance()

    def _stall(self) -> None:
        """End the run, exit code 1: ``stall_limit`` ticks in a row had no commands."""
        self.get_logger().error(
            f"graph stalled at t={self.sim.t:.3f} s: no {self._missing()} for "
            f"{self._stalled} ticks in a row ({self.cfg.lockstep_timeout:g} s each, "
            f"stall_limit {self.cfg.stall_limit}); ending the run")
        self.exit_code = 1
        self.ended = True
        self.finished = True

    def _check_alone(self) -> None:
        """End the run (exit code 1) if another node publishes our /clock (module docstring)."""
        name = self.out.pub[T.CLOCK.name].topic_name
        if self.ended or self.count_publishers(name) <= 1:
            return
        # (a publisher seen before its node's name has come: rclpy's _NODE_NAME_UNKNOWN_)
        nodes = sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                       if not i.node_name.startswith("_NODE_NAME_UNKNOWN") else
                       "a node not yet named" for i in self.get_publishers_info_by_topic(name))
        self.get_logger().error(
            f"{name} has {len(nodes)} publishers ({', '.join(nodes)}) in ROS_DOMAIN_ID="
            f"{os.environ.get('ROS_DOMAIN_ID', '0')}: another graph (or a replay with --clock) "
            f"shares this domain and namespace, and the two would take each other's "
            f"messages; give each run its own ROS_DOMAIN_ID or --namespace. Ending the run")
        self.exit_code = 1
        self.ended = True
        self.finished = True

    def _missing(self) -> str:
        now = self.sim.stamp_ns
        return ", ".join(name for name in self.commands if self.received.get(name) != now)

    def _start_pacing(self) -> None:
        """Realtime: tick at the wall clock times ``realtime_factor`` from now on."""
        self._answered_first = True
        period = self.sim.dt / self.cfg.realtime_factor
        self.deadlines = Deadlines(period, time.monotonic())
        self.create_timer(period, self._realtime_tick, clock=self._wall)

    def _realtime_tick(self) -> None:
        if self.expect_commands:
            self.deadlines.step(time.monotonic(), self._answered_at)
        if self._held:
            self._release()
        else:
            self._advance()

    def _release(self) -> None:
        """Send the held outputs of the tick integrated ahead (realtime, at its due time)."""
        self._held = False
        self._answered_at = None
        ns = self.sim.stamp_ns
        self.out.repeat(ns)
        self._sent(ns)

    @property
    def missed_deadlines(self) -> int:
        return self.deadlines.missed if self.deadlines else 0

    @property
    def skipped_frames(self) -> int:
        return self.deadlines.skipped_frames if self.deadlines else 0

    def _finish(self) -> None:
        now = time.monotonic()
        wall = now - self._t_start
        stepping = now - (self._t_first_step or self._t_start)
        self.get_logger().info(
            f"{SCENARIO_END}{self.sim.t:.3f} s: {self.sim.tick} ticks in {wall:.2f} s wall "
            f"(real-time factor {self.sim.t / max(wall, 1e-9):.2f}; {stepping:.3f} s from the "
            f"first step: {self.sim.t / max(stepping, 1e-9):.2f}); lockstep timeouts "
            f"{self.timeouts}, missed deadlines {self.missed_deadlines} (skipped frames "
            f"{self.skipped_frames}), rejected commands "
            f"{self.rejected}{self._latency_text()}")
        self.ended = True
        self.finished = self.cfg.exit_at_end

    def _latency_text(self) -> str:
        """``, answer latency median M ms, p99 P ms over N ticks`` (none answered: empty)."""
        lat = sorted(self.answer_latencies)
        if not lat:
            return ""
        median, p99 = lat[len(lat) // 2], lat[min(len(lat) - 1, int(0.99 * len(lat)))]
        return (f", answer latency median {median * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms over "
                f"{len(lat)} ticks")

    # --------------------------------------------------------------- outputs
    def _publish_tick(self, send: bool = True) -> None:
        """The current tick's outputs, published (``send=False``: encoded and held)."""
        ns = self.sim.stamp_ns
        self.health.begin(ns)
        truth = self.stage.outputs()
        for p in self.wiring.outputs:
            value = getattr(truth, p.field)
            if value is not None:         # /truth/wrist_wrench: a scenario with a grasp only
                self.out.publish(ns, p.topic.name, value, send)
        if send:
            self._sent(ns)

    def _sent(self, ns: int) -> None:
        """Tick ``ns``'s outputs went out: the lockstep watchdog's reference, the health report."""
        self._published_at = time.monotonic()
        self._report(ns)

    def _report(self, ns: int) -> None:
        """Health report: lockstep time-outs since the last report, injected faults active."""
        health = self.health
        if self.timeouts != self._reported_timeouts:
            self._reported_timeouts = self.timeouts
            health.note("lockstep", WARN, f"{self.timeouts} lockstep time-outs so far (last "
                                          f"before t={ns * 1e-9:.3f} s)")
        self.stage.report(ns)
        health.tick(ns)


def main(args=None) -> int:
    return run_main(PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
