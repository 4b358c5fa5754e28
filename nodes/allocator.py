"""Allocator node (``freeflyer-allocator``): control inputs to actuator commands.

Each tick it gathers (by stamp) ``/control/generalized_forces``, the encoders,
the attitude and rate estimates and the VSCMG tachometers, maps (f_t, m_c, τ*)
back to (f_b, m_b, τ) with Γ^T (Eq. 11), and publishes, stamped with the tick
they answer (lockstep): thruster on-times (PWM, latched by the plant at each
50 ms period start), VSCMG gimbal-rate and wheel-acceleration commands
(Eq. 67-71), joint torques, and the base wrench asked for (for the observer).

Parameters: ``allocator.*`` (config/allocator.yaml), ``robot.*``, ``actuators.*``,
``plant.*`` (the tick, for the PWM period boundaries).
"""
from __future__ import annotations

import numpy as np
from rclpy.node import Node

from flight.allocation import Allocator, SteeringConfig
from flight.dynamics import FlightDynamics
from msgs_py import topics as T
from msgs_py.convert import (GENERALIZED_FORCE_NAMES, MessageError, joint_state_arrays,
                             joint_state_msg, quaternion_array, vector3_array, wrench_msg)
from nodes.runtime import (TickOutputs, TickSync, config_section, main as run_main,
                           subscribe_inputs)
from sim_bridge.clock import tick_ns
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.schema import JOINT_NAMES, ActuatorsConfig, PlantConfig, RobotConfig

INPUTS = (T.CONTROL_GENERALIZED_FORCES, T.SENSORS_JOINT_STATES, T.ESTIMATION_ATTITUDE,
          T.ESTIMATION_BASE_TWIST, T.SENSORS_VSCMG)


class AllocatorNode(Node):
    def __init__(self):
        super().__init__("allocator", automatically_declare_parameters_from_overrides=True)
        section = config_section(self, "allocator")
        steering = SteeringConfig.from_fields(section.sub("steering"))
        section.done()
        self.actuators = ActuatorsConfig.from_fields(config_section(self, "actuators"))
        plant = PlantConfig.from_fields(config_section(self, "plant"))
        self.dyn = FlightDynamics(RobotConfig.from_fields(config_section(self, "robot")),
                                  self.actuators.vscmg)
        self.allocator = Allocator(self.actuators, steering, self.dyn)
        self.tick = tick_ns(plant.control_rate)
        self.pwm_ticks = max(1, round(self.actuators.thrusters.pwm_period * plant.control_rate))
        self.rejected = 0
        outputs = (T.ACTUATORS_THRUSTERS, T.ACTUATORS_VSCMG, T.ACTUATORS_JOINT_TORQUES,
                   T.ACTUATORS_BASE_WRENCH)
        self.out = TickOutputs(self, outputs)
        self.sync = TickSync(lambda ns: tuple(t.name for t in INPUTS), self._on_tick,
                             self.out.repeat)
        subscribe_inputs(self, INPUTS, self.sync)

    def _on_tick(self, ns: int, m: dict) -> None:
        vs = self.actuators.vscmg
        try:
            (u,) = joint_state_arrays(m[T.CONTROL_GENERALIZED_FORCES.name],
                                      GENERALIZED_FORCE_NAMES, ("effort",),
                                      T.CONTROL_GENERALIZED_FORCES.name)
            (q,) = joint_state_arrays(m[T.SENSORS_JOINT_STATES.name], JOINT_NAMES,
                                      ("position",), T.SENSORS_JOINT_STATES.name)
            R_tb = quat_to_matrix(quaternion_array(m[T.ESTIMATION_ATTITUDE.name].quaternion,
                                                   T.ESTIMATION_ATTITUDE.name))
            omega_b = vector3_array(m[T.ESTIMATION_BASE_TWIST.name].twist.twist.angular,
                                    T.ESTIMATION_BASE_TWIST.name)
            angles, rates = joint_state_arrays(m[T.SENSORS_VSCMG.name], vs.encoder_names,
                                               ("position", "velocity"), T.SENSORS_VSCMG.name)
        except MessageError as exc:
            # Never leave the plant waiting: answer the tick with everything off.
            self.rejected += 1
            self.get_logger().error(f"invalid input at t={ns * 1e-9:.3f} s: {exc}; "
                                    "commanding zero")
            self._publish(ns, np.zeros(12), np.zeros(vs.count), np.zeros(vs.count),
                          np.zeros(len(JOINT_NAMES)), np.zeros(3), np.zeros(3))
            return
        self.dyn.update(q, angles[:vs.count])
        period_start = (ns // self.tick) % self.pwm_ticks == 0
        cmd = self.allocator.allocate(R_tb, u[0:3], u[3:], omega_b, angles[:vs.count],
                                      rates[vs.count:], period_start=period_start)
        self._publish(ns, cmd.thruster_on_times, cmd.gimbal_rates, cmd.wheel_accelerations,
                      cmd.joint_torques, cmd.f_b, cmd.m_b)

    def _publish(self, ns, on_times, gimbal_rates, wheel_acc, tau, f_b, m_b) -> None:
        vs, th, out = self.actuators.vscmg, self.actuators.thrusters, self.out
        out.publish(ns, T.ACTUATORS_BASE_WRENCH, wrench_msg(ns, "base", f_b, m_b))
        out.publish(ns, T.ACTUATORS_THRUSTERS, joint_state_msg(ns, th.names, effort=on_times))
        out.publish(ns, T.ACTUATORS_VSCMG,
                    joint_state_msg(ns, vs.names, velocity=gimbal_rates, effort=wheel_acc))
        out.publish(ns, T.ACTUATORS_JOINT_TORQUES, joint_state_msg(ns, JOINT_NAMES, effort=tau))


def main(args=None) -> int:
    return run_main(AllocatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
