"""Allocator node (``freeflyer-allocator``): control inputs to actuator commands.

Each tick it gathers (by stamp) ``/control/generalized_forces``, the encoders,
the attitude and rate estimates and the VSCMG tachometers, maps (f_t, m_c, τ*)
back to (f_b, m_b, τ) with Γ^T (Eq. 11), and publishes, stamped with the tick
they answer (lockstep): thruster on-times (PWM, latched by the plant at each
50 ms period start), VSCMG gimbal-rate and wheel-acceleration commands
(Eq. 67-71), joint torques, and the base wrench asked for (for the observer).

Never leaves the plant waiting, never sends NaN: a tick with a rejected input
(NaN/Inf, wrong size, beyond range) or a non-finite allocation is answered with
every actuator off (zero commands), and so is every clock tick once its inputs
are stale (watchdog, nodes/health.py: ``stale_ticks``, default 4, one more than
the controller's, so that a controller answering a stale tick on its own in
SAFE is always heard first and the outcome does not depend on message timing).

Parameters: ``allocator.*`` (config/allocator.yaml), ``robot.*``, ``actuators.*``,
``plant.*`` (the tick, for the PWM period boundaries), ``stale_ticks``.
"""
from __future__ import annotations

import numpy as np
from rclpy.node import Node

from flight.allocation import Allocator, SteeringConfig
from flight.dynamics import FlightDynamics
from msgs_py import topics as T
from msgs_py.convert import (GENERALIZED_FORCE_NAMES, MessageError, joint_state_arrays,
                             joint_state_msg, quaternion_array, vector3_array, wrench_msg)
from nodes.health import Health, Watchdog, bounded, finite, tick_sync_counters, watch_clock
from nodes.parameters import config_section
from nodes.process import main as run_main
from nodes.tick_sync import TickSync
from nodes.transport import LocalBus, TickOutputs, subscribe_inputs
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.schema import JOINT_NAMES, ActuatorsConfig, PlantConfig, RobotConfig

INPUTS = (T.CONTROL_GENERALIZED_FORCES, T.SENSORS_JOINT_STATES, T.ESTIMATION_ATTITUDE,
          T.ESTIMATION_BASE_TWIST, T.SENSORS_VSCMG)


class AllocatorNode(Node):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("allocator", automatically_declare_parameters_from_overrides=True,
                         **node_options)
        section = config_section(self, "allocator")
        steering = SteeringConfig.from_fields(section.sub("steering"))
        section.done()
        self.actuators = ActuatorsConfig.from_fields(config_section(self, "actuators"))
        plant = PlantConfig.from_fields(config_section(self, "plant"))
        self.dyn = FlightDynamics(RobotConfig.from_fields(config_section(self, "robot")),
                                  self.actuators.vscmg)
        self.allocator = Allocator(self.actuators, steering, self.dyn)
        self.tick = plant.tick_ns
        self.pwm_ticks = max(1, round(self.actuators.thrusters.pwm_period * plant.control_rate))
        outputs = (T.ACTUATORS_THRUSTERS, T.ACTUATORS_VSCMG, T.ACTUATORS_JOINT_TORQUES,
                   T.ACTUATORS_BASE_WRENCH)
        self.out = TickOutputs(self, outputs, bus)
        self.sync = TickSync(lambda ns: tuple(t.name for t in INPUTS), self._on_tick,
                             self.out.repeat)
        subscribe_inputs(self, INPUTS, self.sync, bus)
        self.answered_ns = -1       # last tick answered by the watchdog (inputs stale)
        self.health = Health(self)
        self.health.add_source(tick_sync_counters(self.sync))
        self.watchdog = Watchdog(self, self.health, self.sync, self.tick, default_stale_ticks=4)
        watch_clock(self, self._on_clock)

    def _on_tick(self, ns: int, m: dict) -> None:
        if not self.watchdog.open_tick(ns, self.answered_ns):
            return                            # inputs came after the watchdog answered
        health = self.health
        vs = self.actuators.vscmg
        GF, JS, ATT, TW, VS = (T.CONTROL_GENERALIZED_FORCES.name, T.SENSORS_JOINT_STATES.name,
                               T.ESTIMATION_ATTITUDE.name, T.ESTIMATION_BASE_TWIST.name,
                               T.SENSORS_VSCMG.name)
        topic = GF
        try:
            (u,) = joint_state_arrays(m[GF], GENERALIZED_FORCE_NAMES, ("effort",), GF)
            u = bounded(u, GF)
            topic = JS
            (q,) = joint_state_arrays(m[JS], JOINT_NAMES, ("position",), JS)
            q = bounded(q, JS)
            topic = ATT
            R_tb = quat_to_matrix(quaternion_array(m[ATT].quaternion, ATT))
            topic = TW
            omega_b = bounded(vector3_array(m[TW].twist.twist.angular, TW), TW)
            topic = VS
            angles, rates = joint_state_arrays(m[VS], vs.encoder_names,
                                               ("position", "velocity"), VS)
            bounded(angles[:vs.count], VS)
            bounded(rates, VS)
        except MessageError as exc:
            # Never leave the plant waiting: answer the tick with everything off.
            health.reject(topic, exc)
            self._publish_zero(ns)
            health.tick(ns)
            return
        self.dyn.update(q, angles[:vs.count])
        period_start = (ns // self.tick) % self.pwm_ticks == 0
        cmd = self.allocator.allocate(R_tb, u[0:3], u[3:], omega_b, angles[:vs.count],
                                      rates[vs.count:], period_start=period_start)
        if finite(cmd.thruster_on_times, cmd.gimbal_rates, cmd.wheel_accelerations,
                  cmd.joint_torques, cmd.f_b, cmd.m_b):
            self._publish(ns, cmd.thruster_on_times, cmd.gimbal_rates, cmd.wheel_accelerations,
                          cmd.joint_torques, cmd.f_b, cmd.m_b)
        else:
            health.count("nonfinite_outputs")
            self._publish_zero(ns)
        health.tick(ns)

    def _on_clock(self, ns: int) -> None:
        """Watchdog: inputs stale at this clock tick: answer it with zero commands."""
        if not self.watchdog.stale_tick(ns, self.answered_ns):
            return
        self.answered_ns = ns
        self._publish_zero(ns)
        self.health.tick(ns)

    def _publish_zero(self, ns: int) -> None:
        """Every actuator off for this tick."""
        vs = self.actuators.vscmg
        self._publish(ns, np.zeros(len(self.actuators.thrusters.names)), np.zeros(vs.count),
                      np.zeros(vs.count), np.zeros(len(JOINT_NAMES)), np.zeros(3), np.zeros(3))

    def _publish(self, ns, on_times, gimbal_rates, wheel_acc, tau, f_b, m_b) -> None:
        """The plant's three commands first (it steps on the last), then the base wrench that
        the observer files for the next tick (every node publishes in that order: what the
        next stage waits for first, so it computes while the rest goes out)."""
        vs, th, out = self.actuators.vscmg, self.actuators.thrusters, self.out
        out.publish(ns, T.ACTUATORS_THRUSTERS, joint_state_msg(ns, th.names, effort=on_times))
        out.publish(ns, T.ACTUATORS_VSCMG,
                    joint_state_msg(ns, vs.names, velocity=gimbal_rates, effort=wheel_acc))
        out.publish(ns, T.ACTUATORS_JOINT_TORQUES, joint_state_msg(ns, JOINT_NAMES, effort=tau))
        out.publish(ns, T.ACTUATORS_BASE_WRENCH, wrench_msg(ns, "base", f_b, m_b))


def main(args=None) -> int:
    return run_main(AllocatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
