"""Plant simulator node (``freeflyer-plant``): owns simulation time.

Publishes ``/clock`` and every ``/truth/*`` topic once per tick and takes the
actuator commands of the allocator. Time model (BRIEF.md, "Time"):

* lockstep (default): the plant integrates the next tick only once it holds
  the commands stamped with the current tick, or after ``lockstep_timeout``
  wall seconds (counted and logged, never a hang). Until the first tick is
  answered it re-sends tick 0 (downstream nodes drop duplicate stamps), so a
  graph that starts in any order still starts.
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

Parameters: ``plant.*`` (config/plant.yaml), ``robot.*``, ``actuators.*``
and ``scenario.*`` (a file of config/scenarios/, mandatory).
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from msgs_py import topics as T
from msgs_py.convert import (MessageError, accel_msg, clock_msg, joint_state_arrays,
                             joint_state_msg, odometry_msg, point_msg, stamp_ns, wrench_msg)
from nodes.health import WARN, Health, bounded
from nodes.parameters import config_section
from nodes.process import main as run_main
from nodes.transport import LocalBus, TickOutputs, subscribe
from sim_bridge.clock import Deadlines
from sim_bridge.plant import PlantSim, Truth
from sim_bridge.schema import (JOINT_NAMES, ActuatorsConfig, PlantConfig, RobotConfig,
                               ScenarioConfig)

STARTUP_RESEND_PERIOD = 0.25   # [s wall] re-send tick 0 until the graph answers it


class PlantNode(Node):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("plant", automatically_declare_parameters_from_overrides=True,
                         **node_options)
        self.cfg = PlantConfig.from_fields(config_section(self, "plant"))
        actuators = ActuatorsConfig.from_fields(config_section(self, "actuators"))
        self.scenario = ScenarioConfig.from_fields(config_section(self, "scenario", ""))
        self.sim = PlantSim(RobotConfig.from_fields(config_section(self, "robot")), actuators,
                            self.scenario, self.cfg)
        self.thruster_names = actuators.thrusters.names
        self.vscmg_names = actuators.vscmg.names
        self.vscmg_encoders = actuators.vscmg.encoder_names
        self.ended = False      # scenario end reached
        self.finished = False   # tells the spin loop to return (ended and exit_at_end)

        # Outputs
        self.out = TickOutputs(self, (
            T.CLOCK, T.TRUTH_BASE_ODOM, T.TRUTH_JOINT_STATES, T.TRUTH_COM, T.TRUTH_CONTACT,
            T.TRUTH_CONTACT_POINT, T.TRUTH_VSCMG, T.TRUTH_BASE_ACCEL, T.TRUTH_THRUSTERS), bus)
        # Inputs: the allocator's commands, stamped with the tick they answer
        self.expect_commands = not self.scenario.open_loop
        self.received: dict[str, int] = {}   # topic -> stamp of the last command taken
        for topic, handler in ((T.ACTUATORS_THRUSTERS, self._on_thrusters),
                               (T.ACTUATORS_VSCMG, self._on_vscmg),
                               (T.ACTUATORS_JOINT_TORQUES, self._on_joint_torques)):
            subscribe(self, topic, self._command_cb(topic, handler), bus)

        self.timeouts = 0          # lockstep ticks stepped without their commands
        self.deadlines: Deadlines | None = None   # realtime, from the start of the pacing
        self._answered_at: float | None = None    # [s wall] the current tick's commands all in
        self._held = False         # realtime: the next tick integrated, its outputs not yet sent
        self.rejected = 0          # malformed command messages
        self.health = Health(self)  # /diagnostics (nodes/health.py)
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
        self.get_logger().info(
            f"scenario '{self.scenario.name}' ({self.scenario.duration:g} s), mode "
            f"{self.cfg.mode}{' open loop' if not self.expect_commands else ''}, "
            f"{self.cfg.control_rate:g} Hz ticks, {self.cfg.integration_rate:g} Hz RK4")

    # ------------------------------------------------------------- commands
    def _command_cb(self, topic: T.Topic, handler):
        def callback(msg):
            try:
                handler(msg, topic.name)
            except MessageError as exc:
                self.rejected += 1
                self.health.reject(topic.name, exc)
                return
            self.received[topic.name] = stamp_ns(msg.header.stamp)
            if not self._all_commands_in():
                return
            if self._answered_at is None:
                self._answered_at = time.monotonic()
            if not self._recorder_ready():
                return
            if self.cfg.mode == "lockstep":
                self._answered_first = True
                self._advance()
            elif not self._answered_first:
                self._start_pacing()        # realtime: the graph is up, start the clock
            elif not self._held and not self.sim.finished:
                self._advance(send=False)   # realtime, in time: step now, send when due
                self._held = True
        return callback

    def _on_thrusters(self, msg, topic: str) -> None:
        (on_times,) = joint_state_arrays(msg, self.thruster_names, ("effort",), topic)
        self.sim.commands.thruster_on_times = bounded(on_times, topic)

    def _on_vscmg(self, msg, topic: str) -> None:
        rates, accels = joint_state_arrays(msg, self.vscmg_names, ("velocity", "effort"), topic)
        self.sim.commands.gimbal_rates = bounded(rates, topic)
        self.sim.commands.wheel_accelerations = bounded(accels, topic)

    def _on_joint_torques(self, msg, topic: str) -> None:
        (tau,) = joint_state_arrays(msg, JOINT_NAMES, ("effort",), topic)
        self.sim.commands.joint_torques = bounded(tau, topic)

    def _recorder_ready(self) -> bool:
        """With ``wait_for_recorder``: a recorder (the only subscriber of /truth/contact) is in."""
        return (self._answered_first or not self.cfg.wait_for_recorder
                or self.out.pub[T.TRUTH_CONTACT.name].get_subscription_count() > 0)

    def _all_commands_in(self) -> bool:
        now = self.sim.stamp_ns
        return all(self.received.get(t.name) == now for t in T.COMMAND_TOPICS)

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
            self.get_logger().warning(
                f"lockstep timeout at t={self.sim.t:.3f} s: no {self._missing()} after "
                f"{self.cfg.lockstep_timeout:g} s; stepping with the last commands "
                f"(timeouts so far: {self.timeouts})")
            self._advance()

    def _missing(self) -> str:
        now = self.sim.stamp_ns
        return ", ".join(t.name for t in T.COMMAND_TOPICS if self.received.get(t.name) != now)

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
            f"scenario end at t={self.sim.t:.3f} s: {self.sim.tick} ticks in {wall:.2f} s wall "
            f"(real-time factor {self.sim.t / max(wall, 1e-9):.2f}; {stepping:.3f} s from the "
            f"first step: {self.sim.t / max(stepping, 1e-9):.2f}); lockstep timeouts "
            f"{self.timeouts}, missed deadlines {self.missed_deadlines} (skipped frames "
            f"{self.skipped_frames}), rejected commands "
            f"{self.rejected}")
        self.ended = True
        self.finished = self.cfg.exit_at_end

    # --------------------------------------------------------------- outputs
    def _publish_tick(self, send: bool = True) -> None:
        """The current tick's outputs, published (``send=False``: serialized and held)."""
        ns = self.sim.stamp_ns
        self.health.begin(ns)
        tr: Truth = self.sim.truth()
        c = tr.contact
        outputs = (                         # the sensors' four inputs first, then the rest
            (T.TRUTH_BASE_ODOM, odometry_msg(ns, tr.q[0:3], tr.q[3:7], tr.v[0:3], tr.v[3:6])),
            (T.TRUTH_BASE_ACCEL, accel_msg(ns, "base", tr.specific_force_b, tr.angular_accel_b)),
            (T.TRUTH_JOINT_STATES, joint_state_msg(ns, JOINT_NAMES, tr.q[7:14], tr.v[6:13],
                                                   tr.joint_torques)),
            (T.TRUTH_VSCMG, joint_state_msg(
                ns, self.vscmg_encoders,
                position=np.concatenate([tr.gimbal_angles, tr.wheel_angles]),
                velocity=np.concatenate([tr.gimbal_rates, tr.wheel_speeds]))),
            (T.CLOCK, clock_msg(ns)),
            (T.TRUTH_COM, point_msg(ns, "world", tr.com_w)),
            (T.TRUTH_CONTACT, wrench_msg(ns, c.body, c.force_w)),
            (T.TRUTH_CONTACT_POINT, point_msg(ns, c.body, c.point_body)),
            (T.TRUTH_THRUSTERS, joint_state_msg(ns, self.thruster_names,
                                                effort=tr.thruster_forces)))
        for topic, msg in outputs:
            self.out.publish(ns, topic, msg, send)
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
        faults = self.sim.faults
        if faults.faults:
            active = faults.active(ns)
            if active:
                health.set("faults", WARN, "injected: " + ", ".join(f.describe() for f in active))
                health.flags["injected_faults"] = ",".join(f.name for f in active)
            elif health.active("faults"):
                health.clear("faults")
                health.flags.pop("injected_faults", None)
        health.tick(ns)


def main(args=None) -> int:
    return run_main(PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
