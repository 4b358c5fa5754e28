"""The allocator stage: control inputs to actuator commands (Eq. 11, thruster PWM, Eq. 67-71).

Maps (f_t, m_c, tau*) back to (f_b, m_b, tau) with Gamma^T at this tick's
joint angles, splits f_b over the thrusters (on-times for the PWM period
starting at the tick, latched by the plant on period boundaries) and m_b
over the VSCMGs (gimbal rates, wheel accelerations), and passes the joint
torques on; the base wrench asked for goes to the observer (the command held
over the next step).

Fault policy: the plant must never wait and never get a NaN. A tick with an
unusable input (missing, non-finite, wrong size, beyond range) or a
non-finite allocation is answered with every actuator off, and so is every
tick the node answers because its inputs are stale (:meth:`zero`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from flight.allocation import Allocator, SteeringConfig
from flight.dynamics import FlightDynamics
from sim_bridge.clock import tick_ns
from sim_bridge.config import Fields
from sim_bridge.health import HealthLog, InputError, bounded, finite
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.schema import N_JOINTS, ActuatorsConfig, PlantConfig, RobotConfig
from sim_bridge.signals import Joints, TwistEstimate, Wrench


@dataclass(frozen=True, slots=True)
class AllocatorInputs:
    generalized_forces: Joints | None   # effort (13): f_t [N] world, m_c [N m] base, tau* [N m]
    joints: Joints | None               # position: encoders [rad]
    attitude: np.ndarray | None         # R_tb as (x, y, z, w)
    twist: TwistEstimate | None         # omega_b [rad/s]
    vscmg: Joints | None                # position: gimbal angles first; velocity: gimbal rates,
                                        # then wheel speeds [rad/s]


@dataclass(frozen=True, slots=True)
class AllocatorOutputs:
    """In publishing order: the plant's three commands, then the observer's base wrench."""

    thrusters: Joints          # effort: valve on-times [s] in the PWM period starting now
    vscmg: Joints              # velocity: gimbal rates [rad/s], effort: wheel accelerations
    joint_torques: Joints      # effort [N m]
    base_wrench: Wrench        # base: f_b [N] allocated, m_b [N m] asked of the VSCMGs


class AllocatorStage:
    def __init__(self, robot: RobotConfig, actuators: ActuatorsConfig, steering: SteeringConfig,
                 plant: PlantConfig, health: HealthLog | None = None,
                 numerics: str | None = None):
        self.actuators = actuators
        self.dyn = FlightDynamics(robot, actuators.vscmg, numerics)
        self.allocator = Allocator(actuators, steering, self.dyn)
        self.tick = tick_ns(plant.control_rate)
        self.pwm_ticks = max(1, round(actuators.thrusters.pwm_period * plant.control_rate))
        self.health = health or HealthLog()

    @classmethod
    def from_config(cls, section: Callable[[str], Fields], health: HealthLog | None = None,
                    numerics: str | None = None) -> "AllocatorStage":
        """Built from the config sections ``allocator``, ``robot``, ``actuators``, ``plant``."""
        steering = SteeringConfig.from_allocator(section("allocator"))
        return cls(RobotConfig.from_fields(section("robot")),
                   ActuatorsConfig.from_fields(section("actuators")), steering,
                   PlantConfig.from_fields(section("plant")), health, numerics)

    def step(self, ns: int, u: AllocatorInputs) -> AllocatorOutputs:
        """The commands answering tick ``ns``."""
        k, health = self.actuators.vscmg.count, self.health
        if any(x is None for x in (u.generalized_forces, u.joints, u.attitude, u.twist, u.vscmg)):
            return self.zero()              # the node counted the rejection
        key = "generalized_forces"
        try:
            gf = bounded(u.generalized_forces.effort, health.topic(key))
            key = "joints"
            q = bounded(u.joints.position, health.topic(key))
            key = "twist"
            omega_b = bounded(u.twist.omega_b, health.topic(key))
            key = "vscmg"
            gamma = bounded(u.vscmg.position[:k], health.topic(key))
            rates = bounded(u.vscmg.velocity, health.topic(key))
        except InputError as exc:
            health.reject(key, exc)
            return self.zero()
        self.dyn.update(q, gamma)
        cmd = self.allocator.allocate(quat_to_matrix(u.attitude), gf[0:3], gf[3:], omega_b,
                                      gamma, rates[k:],
                                      period_start=(ns // self.tick) % self.pwm_ticks == 0)
        if not finite(cmd.thruster_on_times, cmd.gimbal_rates, cmd.wheel_accelerations,
                      cmd.joint_torques, cmd.f_b, cmd.m_b):
            health.count("nonfinite_outputs")
            return self.zero()
        return self._outputs(cmd.thruster_on_times, cmd.gimbal_rates, cmd.wheel_accelerations,
                             cmd.joint_torques, cmd.f_b, cmd.m_b)

    def zero(self) -> AllocatorOutputs:
        """Every actuator off for this tick."""
        k = self.actuators.vscmg.count
        return self._outputs(np.zeros(len(self.actuators.thrusters.names)), np.zeros(k),
                             np.zeros(k), np.zeros(N_JOINTS), np.zeros(3), np.zeros(3))

    @staticmethod
    def _outputs(on_times, gimbal_rates, wheel_acc, tau, f_b, m_b) -> AllocatorOutputs:
        return AllocatorOutputs(Joints(effort=on_times),
                                Joints(velocity=gimbal_rates, effort=wheel_acc),
                                Joints(effort=tau), Wrench("base", f_b, m_b))
