"""The simulated world's two stages: the plant and the sensors (no ROS here).

* :class:`PlantStage`: :class:`sim_bridge.plant.PlantSim` fed with the
  actuator commands as the graph carries them and read out as the truth
  topics' payloads. A command that is unusable (non-finite, beyond range) is
  refused and counted; the plant keeps the last usable one.
* :class:`SensorsStage`: the truth through :class:`sim_bridge.sensors.SensorSuite`
  and the scenario's sensor faults (:mod:`sim_bridge.faults`). When the tick's
  truth is unusable every sensor reports its invalid-measurement marker (NaN),
  3 Hz sensors on their ticks, so the flight software is never left waiting.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from sim_bridge.clock import due
from sim_bridge.config import Fields
from sim_bridge.faults import SensorFaults
from sim_bridge.health import WARN, HealthLog, InputError, bounded
from sim_bridge.plant import PlantSim
from sim_bridge.schema import (N_JOINTS, ActuatorsConfig, PlantConfig, RobotConfig,
                               ScenarioConfig, SensorsConfig)
from sim_bridge.sensors import Measurements, SensorSuite, TrueSignals
from sim_bridge.signals import Accel, ImuSample, Joints, Located, Odometry, Wrench

#: The health log's flag naming the injected faults active now.
FAULTS_FLAG = "injected_faults"


def report_faults(health: HealthLog, active) -> None:
    """The injected faults active now as the WARN condition ``faults`` (or cleared)."""
    if active:
        health.set("faults", WARN, "injected: " + ", ".join(f.describe() for f in active))
        health.flags[FAULTS_FLAG] = ",".join(f.name for f in active)
    elif health.active("faults"):
        health.clear("faults")
        health.flags.pop(FAULTS_FLAG, None)


# ==================================================================== plant
@dataclass(frozen=True, slots=True)
class PlantOutputs:
    """The truth of one tick, in publishing order: the sensors' four inputs first."""

    base_odom: Odometry
    base_accel: Accel
    joint_states: Joints        # q, qd, motor torques
    vscmg: Joints               # position: gimbal then wheel angles, velocity: their rates
    wrist_wrench: Wrench | None  # the grasped target's wrench on the ee, in ee (None: no grasp)
    clock: int                  # [ns]
    com: np.ndarray             # [m] CoM in world
    contact: Wrench             # total unexpected force in world, frame = body or none
    contact_point: Located      # in the body's frame
    thrusters: Joints           # effort: actual thrust [N]


class PlantStage:
    """The plant, commanded and read out as the graph's payloads."""

    def __init__(self, robot: RobotConfig, actuators: ActuatorsConfig, scenario: ScenarioConfig,
                 plant: PlantConfig, health: HealthLog | None = None,
                 numerics: str | None = None):
        self.sim = PlantSim(robot, actuators, scenario, plant, numerics)
        self.health = health or HealthLog()
        #: without a grasp: no gripper command comes, no wrist wrench goes
        grasp = scenario.grasp is not None
        self.absent_inputs = () if grasp else ("gripper",)
        self.absent_outputs = () if grasp else ("wrist_wrench",)

    @classmethod
    def from_config(cls, section: Callable[[str], Fields], health: HealthLog | None = None,
                    numerics: str | None = None) -> "PlantStage":
        """Built from the config sections ``robot``, ``actuators``, ``scenario``, ``plant``."""
        return cls(RobotConfig.from_fields(section("robot")),
                   ActuatorsConfig.from_fields(section("actuators")),
                   ScenarioConfig.from_fields(section("scenario")),
                   PlantConfig.from_fields(section("plant")), health, numerics)

    def command(self, key: str, payload: Joints | None) -> bool:
        """Take the command ``key`` (the allocator's ``thrusters``, ``vscmg``,
        ``joint_torques``; the controller's ``gripper``: open below 0.5, a release is final);
        False when it is unusable (refused and counted: the last usable one stays)."""
        if payload is None:
            return False
        c, what = self.sim.commands, self.health.topic(key)
        try:
            if key == "thrusters":
                c.thruster_on_times = bounded(payload.effort, what)
            elif key == "vscmg":
                rates, accels = bounded(payload.velocity, what), bounded(payload.effort, what)
                c.gimbal_rates, c.wheel_accelerations = rates, accels
            elif key == "gripper":
                if bounded(payload.position, what)[0] < 0.5:
                    self.sim.release()
            else:
                c.joint_torques = bounded(payload.effort, what)
        except InputError as exc:
            self.health.reject(key, exc)
            return False
        return True

    def step(self) -> None:
        self.sim.step()

    def outputs(self) -> PlantOutputs:
        """The current tick's truth."""
        sim = self.sim
        ns, tr = sim.stamp_ns, sim.truth()
        c = tr.contact
        return PlantOutputs(
            Odometry(tr.q[0:3], tr.q[3:7], tr.v[0:3], tr.v[3:6]),
            Accel(tr.specific_force_b, tr.angular_accel_b),
            Joints(tr.q[7:14], tr.v[6:13], tr.joint_torques),
            Joints(np.concatenate([tr.gimbal_angles, tr.wheel_angles]),
                   np.concatenate([tr.gimbal_rates, tr.wheel_speeds])),
            (None if tr.wrist_force_e is None
             else Wrench("ee", tr.wrist_force_e, tr.wrist_torque_e)),
            ns, tr.com_w, Wrench(c.body, c.force_w, np.zeros(3)), Located(c.body, c.point_body),
            Joints(effort=tr.thruster_forces))

    def report(self, ns: int) -> None:
        """The injected actuator faults active at ``ns`` in the health log."""
        if self.sim.faults.faults:
            report_faults(self.health, self.sim.faults.active(ns))


# ================================================================== sensors
@dataclass(frozen=True, slots=True)
class SensorsInputs:
    base_odom: Odometry | None
    base_accel: Accel | None
    joint_states: Joints | None
    vscmg: Joints | None
    wrist_wrench: Wrench | None = None   # published in a scenario with a grasp only


@dataclass(frozen=True, slots=True)
class SensorsOutputs:
    """In publishing order: the attitude EKF's inputs first, then the velocity KF's."""

    star_tracker: np.ndarray | None     # R_tb measured (x, y, z, w), on its 3 Hz ticks
    imu: ImuSample
    camera: np.ndarray | None           # [m] p_bt in base, on its 3 Hz ticks
    joint_states: Joints                # encoders, joint velocities, torque sensors
    vscmg: Joints                       # gimbal then wheel encoders; their tachometers
    wrist_wrench: Wrench | None = None  # the wrist F/T sensor in ee (a scenario with a grasp)


class SensorsStage:
    def __init__(self, cfg: SensorsConfig, plant: PlantConfig, vscmg_count: int,
                 scenario: ScenarioConfig, health: HealthLog | None = None,
                 numerics: str | None = None):
        self.cfg, self.n_vscmg = cfg, vscmg_count
        self.suite = SensorSuite(cfg, scenario.seed, plant.control_rate, numerics)
        self.faults = SensorFaults(scenario)
        self.health = health or HealthLog()
        self.wrist = scenario.grasp is not None     # the wrist F/T sensor is fitted
        self.absent_inputs = self.absent_outputs = () if self.wrist else ("wrist_wrench",)
        dt = plant.dt
        self.gyro_var = (cfg.gyro["sigma_noise"] ** 2) / dt        # per-sample variances
        self.accel_var = (cfg.accelerometer["sigma_noise"] ** 2) / dt

    @classmethod
    def from_config(cls, section: Callable[[str], Fields], health: HealthLog | None = None,
                    numerics: str | None = None) -> "SensorsStage":
        """Built from the config sections ``sensors``, ``plant`` (the tick), ``actuators``
        (the VSCMG count) and ``scenario`` (the seed, the sensor faults)."""
        return cls(SensorsConfig.from_fields(section("sensors")),
                   PlantConfig.from_fields(section("plant")),
                   ActuatorsConfig.from_fields(section("actuators")).vscmg.count,
                   ScenarioConfig.from_fields(section("scenario")), health, numerics)

    def step(self, ns: int, u: SensorsInputs) -> SensorsOutputs:
        if any(x is None for x in (u.base_odom, u.base_accel, u.joint_states, u.vscmg)):
            return self._outputs(self._invalid(ns))   # no truth, no measurement
        n, o = self.n_vscmg, u.base_odom
        wrist = u.wrist_wrench if self.wrist else None
        nan = np.full(3, np.nan) if self.wrist else None   # the wrist's truth missing: invalid
        truth = TrueSignals(
            q_tb=o.q_tb, p_tb_t=o.p_tb_t, omega_b=o.omega_b, specific_force_b=u.base_accel.linear,
            q=u.joint_states.position, qd=u.joint_states.velocity, tau=u.joint_states.effort,
            gimbal_angles=u.vscmg.position[:n], gimbal_rates=u.vscmg.velocity[:n],
            wheel_angles=u.vscmg.position[n:], wheel_speeds=u.vscmg.velocity[n:],
            wrist_force_e=(None if not self.wrist else nan if wrist is None else wrist.force),
            wrist_torque_e=(None if not self.wrist else nan if wrist is None else wrist.torque))
        m = self.suite.sample(ns, truth)
        active = self.faults.active(ns)
        if active or self.health.active("faults"):
            report_faults(self.health, active)
            m = self.faults.apply(ns, m)
        return self._outputs(m)

    def _invalid(self, ns: int) -> Measurements:
        """Every sensor's invalid-measurement marker (NaN), 3 Hz sensors on their ticks."""
        nan = np.full(3, np.nan)
        k, tick = self.n_vscmg, self.suite.tick
        return Measurements(
            omega_m=nan, accel_m=nan,
            star_tracker=(np.full(4, np.nan) if due(ns, self.cfg.star_tracker["rate"], tick)
                          else None),
            camera=nan if due(ns, self.cfg.camera["rate"], tick) else None,
            q_m=np.full(N_JOINTS, np.nan), qd_m=np.full(N_JOINTS, np.nan),
            tau_m=np.full(N_JOINTS, np.nan), gimbal_angles_m=np.full(k, np.nan),
            gimbal_rates_m=np.full(k, np.nan), wheel_angles_m=np.full(k, np.nan),
            wheel_speeds_m=np.full(k, np.nan),
            wrist_force_m=nan if self.wrist else None, wrist_torque_m=nan if self.wrist else None)

    def _outputs(self, m: Measurements) -> SensorsOutputs:
        return SensorsOutputs(
            m.star_tracker, ImuSample(m.omega_m, m.accel_m, self.gyro_var, self.accel_var),
            m.camera, Joints(m.q_m, m.qd_m, m.tau_m),
            Joints(np.concatenate([m.gimbal_angles_m, m.wheel_angles_m]),
                   np.concatenate([m.gimbal_rates_m, m.wheel_speeds_m])),
            None if m.wrist_force_m is None else Wrench("ee", m.wrist_force_m, m.wrist_torque_m))
