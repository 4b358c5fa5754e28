"""The collision observer stage: residuals, detection, isolation and its sensor checks (Sect. IV).

Each tick: the momentum residuals of Eq. 20a, 72, 20c
(:class:`flight.observer.MomentumObserver`) from the encoders, joint
velocities, torque sensors, VSCMG tachometers, the attitude and velocity
estimates and the thrusters' wrench over the step just ended, modelled from
the valve on-times the allocator commanded for it (``thrust: pwm_model``,
:class:`flight.observer.ThrustModel`; ``allocated``: the base force it asked
for, the paper's); detection by Eq. 22; while a contact
is detected, isolation (Eq. 26-30, averaged over the episode by
:class:`flight.isolation.ContactTracker`) and the force (Eq. 25). A contact
detected but not isolated reports the translational residual f̂_ext,t
(Eq. 20a) with body ``none``. Inputs are measurements and estimates only,
never the truth. In a scenario with a grasp the wrist F/T sensor's wrench (the
planned contact) enters the residuals as a known force
(:mod:`flight.observer`); an unusable wrist sample is a sensor fault like the
others (every residual suspended).

Fault policy (ours, :mod:`flight.fdir` says what can and cannot be told
apart): before a sample is used its inputs must be usable (finite, sizes,
within range, the base twist's rate not held by the estimators) and each
encoder must agree with its joint-velocity sensor
(:class:`flight.fdir.EncoderCheck`). While a fault is flagged, detection is
suppressed on what it affects: an unusable joint sample, gyro, base twist or
commanded force, or an inconsistent encoder, suspends every residual (held at
zero); an unusable VSCMG sample masks m̂_ext,c only (the last usable VSCMG
sample keeps the joint residuals exact). The status says so (the message,
``sensor_fault`` and ``suppressed``) while its level stays the ICD's (WARN =
contact); the health log has it as a WARN condition. When the fault clears
the residuals restart from zero (a contact still there is seen again within
about 1/K).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from flight.dynamics import FlightDynamics
from flight.fdir import EncoderCheck
from flight.isolation import ContactTracker, Isolator
from flight.observer import (Detection, MomentumObserver, ObserverConfig, ObserverInputs,
                             ThrustModel)
from sim_bridge.config import Fields, MissingSection
from sim_bridge.health import WARN, HealthLog, InputError, bounded, finite
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.schema import (JOINT_NAMES, ActuatorsConfig, PlantConfig, RobotConfig,
                               ScenarioConfig, VscmgConfig)
from sim_bridge.signals import Joints, Located, ObserverStatus, TwistEstimate, Wrench

#: The health log's flag naming the sensor faults flagged now.
SENSOR_FAULT_FLAG = "sensor_fault"
#: The fault of an unusable base-wrench input, by input.
_COMMAND_FAULT = {"base_wrench": "commanded base force invalid",
                  "thrusters": "thruster commands invalid"}


@dataclass(frozen=True, slots=True)
class ObserverStageInputs:
    joints: Joints | None              # encoders, joint velocities, torque sensors
    vscmg: Joints | None               # gimbal angles (first k positions), gimbal rates then
                                       # wheel speeds (velocity)
    attitude: np.ndarray | None        # R_tb as (x, y, z, w)
    twist: TwistEstimate | None        # v_b, omega_b
    base_wrench: Wrench | None = None  # the allocator's f_b of the previous tick (none at tick 0)
    thrusters: Joints | None = None    # effort: the valve on-times [s] of the previous tick
    wrist_wrench: Wrench | None = None  # the wrist F/T sensor, in ee (a scenario with a grasp)


@dataclass(frozen=True, slots=True)
class ObserverOutputs:
    """In publishing order: the controller's three inputs first."""

    status: ObserverStatus
    contact: Wrench                    # estimated force in world; frame = isolated body or none
    residual_joints: Joints            # effort: tau_ext_star_hat [N m] (Eq. 20c)
    residual_momentum: np.ndarray      # [N m] m_ext_c_hat, base axes (Eq. 72)
    residual_force: np.ndarray         # [N] f_ext_t_hat, world (Eq. 20a)
    contact_point: Located             # isolated point in the body's frame, or none


class ObserverStage:
    def __init__(self, cfg: ObserverConfig, robot: RobotConfig, vscmg: VscmgConfig,
                 health: HealthLog | None = None, numerics: str | None = None,
                 wrist: bool = False, thrust: ThrustModel | None = None):
        """``wrist``: the wrist F/T sensor is fitted (the scenario has a grasp); ``thrust``:
        the thrusters' model (``cfg.thrust`` pwm_model), None: the allocated f_b."""
        self.cfg, self.vscmg = cfg, vscmg
        self.wrist, self.thrust = wrist, thrust
        self.absent_inputs = (() if wrist else ("wrist_wrench",)) + (
            ("base_wrench",) if thrust is not None else ("thrusters",))
        self.dyn = FlightDynamics(robot, vscmg, numerics)
        self.observer = MomentumObserver(self.dyn, cfg)
        self.tracker = ContactTracker(Isolator(robot, cfg.isolation, numerics))
        self.encoders = EncoderCheck(cfg.sensor_faults, len(JOINT_NAMES), numerics)
        self.health = health or HealthLog()
        self.suspended = False          # a sensor fault holds every residual at zero
        self.m_masked = False           # the VSCMG sample is unusable: m_ext_c not detected
        self._fault_keys: set[str] = set()
        self._last_vscmg: tuple[np.ndarray, np.ndarray] | None = None
        self._last_R_tb: np.ndarray | None = None

    @classmethod
    def from_config(cls, section: Callable[[str], Fields], health: HealthLog | None = None,
                    numerics: str | None = None) -> "ObserverStage":
        """Built from the config sections ``observer``, ``robot``, ``actuators``, ``plant``
        (the control rate, with the thrust model) and, when given, ``scenario`` (a grasp
        fits the wrist F/T sensor; an observer run alone on recorded inputs may have none)."""
        try:
            wrist = ScenarioConfig.from_fields(section("scenario")).grasp is not None
        except MissingSection:
            wrist = False
        cfg = ObserverConfig.from_fields(section("observer"))
        actuators = ActuatorsConfig.from_fields(section("actuators"))
        thrust = (ThrustModel(actuators.thrusters,
                              PlantConfig.from_fields(section("plant")).control_rate, numerics)
                  if cfg.thrust == "pwm_model" else None)
        return cls(cfg, RobotConfig.from_fields(section("robot")), actuators.vscmg, health,
                   numerics, wrist, thrust)

    # ---------------------------------------------------------------- inputs
    def _checked(self, key: str, *arrays) -> list | None:
        """The arrays bounded (None and a rejection counted if one is not)."""
        try:
            return [bounded(a, self.health.topic(key)) for a in arrays]
        except InputError as exc:
            self.health.reject(key, exc)
            return None

    def _sample(self, ns: int, u: ObserverStageInputs
                ) -> tuple[ObserverInputs | None, dict[str, str], bool]:
        """The tick's observer inputs; the sensor faults found (key -> text), which suspend
        every residual; whether m_ext_c is masked (VSCMG sample unusable: the last usable one
        is used, exact for the joint residuals, Eq. 20c, and wrong for Eq. 72)."""
        k, faults, masked = self.vscmg.count, {}, False
        js = None if u.joints is None else self._checked(
            "joints", u.joints.position, u.joints.velocity, u.joints.effort)
        if js is None:
            faults["joint_states"] = "joint sensors invalid"
            self.encoders.reset()
        vs = None if u.vscmg is None else self._checked(
            "vscmg", u.vscmg.position[:k], u.vscmg.velocity)
        if vs is not None:
            self._last_vscmg = vs
        elif self._last_vscmg is not None:
            masked, vs = True, self._last_vscmg
        else:
            faults["vscmg"] = "VSCMG tachometers invalid"
        twist = None if u.twist is None else self._checked("twist", u.twist.v_b, u.twist.omega_b)
        if twist is None:
            faults["base_twist"] = "base rate estimate invalid"
        elif u.twist.omega_b_held:
            faults["gyro"] = "gyro invalid (rate held by the estimators)"
        if u.attitude is not None:
            self._last_R_tb = quat_to_matrix(u.attitude)
        R_tb = self._last_R_tb              # only Eq. 20a needs it (not used for detection)
        if R_tb is None:
            faults["attitude"] = "attitude estimate invalid"
        f_b, m_b = self._base_wrench(ns, u, faults)
        wrist = None
        if self.wrist:
            wrist = None if u.wrist_wrench is None else self._checked(
                "wrist_wrench", u.wrist_wrench.force, u.wrist_wrench.torque)
            if wrist is None:
                faults["wrist_wrench"] = "wrist F/T sensor invalid"
            else:
                wrist = np.concatenate(wrist)
        if js is not None:
            q, qd, tau = js
            flagged = self.encoders.update(ns * 1e-9, q, qd)
            if flagged.any():
                joints = [JOINT_NAMES[i] for i in np.flatnonzero(flagged)]
                misfit = self.encoders.peak[flagged].max()
                faults["encoder." + ",".join(joints)] = (
                    f"encoder {', '.join(joints)} inconsistent with its joint velocity "
                    f"(|dq - integral of qd| up to {misfit:.2g} rad over "
                    f"{self.cfg.sensor_faults.encoder_window:g} s)")
        if faults:
            return None, faults, masked
        angles, rates = vs
        P_v_b = None if u.twist.v_b_held else u.twist.covariance[0:3, 0:3]   # held: no P
        return ObserverInputs(q_arm=q, qd_arm=qd, omega_b=twist[1], R_tb=R_tb, v_b=twist[0],
                              tau=tau, f_b=f_b, m_b=m_b, gamma=angles[:k], gamma_dot=rates[:k],
                              omega_w=rates[k:], wrist=wrist, P_v_b=P_v_b), faults, masked

    def _base_wrench(self, ns: int, u: ObserverStageInputs, faults: dict[str, str]
                     ) -> tuple[np.ndarray, np.ndarray]:
        """(f_b, m_b) held over the step that ended at ``ns``: the thrust model's under the
        previous tick's valve on-times, or the allocated f_b; zeros at the first tick and for
        an unusable input (a fault added, keyed by the input)."""
        key = "base_wrench" if self.thrust is None else "thrusters"
        message = getattr(u, key)
        checked = None if message is None else self._checked(
            key, message.force if self.thrust is None else message.effort)
        if checked is None:
            if message is not None or ns > 0:      # expected, and unusable
                faults[key] = _COMMAND_FAULT[key]
            return np.zeros(3), np.zeros(3)
        if self.thrust is None:
            return checked[0], np.zeros(3)
        return self.thrust.step(ns - self.thrust.tick, checked[0])

    # ------------------------------------------------------------------ tick
    def _restart(self) -> None:
        self.observer.reset()
        self.tracker.reset()

    def step(self, ns: int, u: ObserverStageInputs) -> ObserverOutputs:
        health, obs = self.health, self.observer
        sample, faults, masked = self._sample(ns, u)
        detection = None
        if faults:                       # suspended: residuals held at zero
            if not self.suspended:
                self._restart()
            self.suspended = True
            health.count("suspended_ticks")
        else:
            if self.m_masked and not masked:   # VSCMG back: Eq. 72's history is wrong, restart
                self._restart()
            self.suspended, self.m_masked = False, masked
            obs.update(ns * 1e-9, sample)
            detection = obs.detect()
            if masked:
                detection = Detection(np.zeros(3, dtype=bool), detection.tau_ext_star)
                health.count("masked_ticks")
        self._report_faults(ns, faults, masked)
        body, point, force = "none", np.zeros(3), np.zeros(3)
        if detection is not None and detection.collision:
            if not masked:
                iso = self.tracker.update(self.dyn, sample.R_tb, obs.m_ext_c_hat,
                                          obs.tau_ext_star_hat, True, obs.f_ext_t_iso_hat)
                body, point, force = iso.body, iso.point_i, iso.f_ext_t
            if body == "none":
                force = obs.f_ext_t_hat              # detected, not isolated: Eq. 20a
        elif detection is not None:
            self.tracker.update(self.dyn, sample.R_tb, obs.m_ext_c_hat, obs.tau_ext_star_hat,
                                False)
        m_hat = np.zeros(3) if masked else obs.m_ext_c_hat.copy()
        if not finite(m_hat, obs.tau_ext_star_hat, obs.f_ext_t_hat, point, force):
            health.count("nonfinite_outputs")        # last line of defence: restart
            self._restart()
            detection, m_hat, body = None, np.zeros(3), "none"
            point, force = np.zeros(3), np.zeros(3)
        return ObserverOutputs(
            self._status(detection, body, faults, masked), Wrench(body, force, np.zeros(3)),
            Joints(effort=obs.tau_ext_star_hat.copy()), m_hat, obs.f_ext_t_hat.copy(),
            Located(body, point))

    # ------------------------------------------------------------- reporting
    def _report_faults(self, ns: int, faults: dict[str, str], masked: bool) -> None:
        """Log and count sensor-fault onsets and ends; keep the health condition."""
        keys = set(faults) | ({"vscmg"} if masked else set())
        if keys == self._fault_keys:
            return
        t, health = ns * 1e-9, self.health
        for key in sorted(keys - self._fault_keys):
            health.count(f"sensor_fault.{key.split('.')[0]}")
            health.log("warning", f"sensor fault at t={t:.3f} s: "
                                  f"{faults.get(key, 'VSCMG tachometers invalid')}; detection "
                                  f"suppressed on {'m_ext_c' if key not in faults else 'all'}")
        if not keys:
            health.log("info", f"sensor faults cleared at t={t:.3f} s: the residuals restart")
            health.clear("sensor_fault")
            health.flags.pop(SENSOR_FAULT_FLAG, None)
        else:
            health.set("sensor_fault", WARN, self._fault_text(faults))
            health.flags[SENSOR_FAULT_FLAG] = ",".join(sorted(keys))
        self._fault_keys = keys

    @staticmethod
    def _fault_text(faults: dict[str, str]) -> str:
        if faults:
            return ("sensor fault: " + "; ".join(faults[k] for k in sorted(faults))
                    + "; detection suppressed on all components")
        return "sensor fault: VSCMG tachometers invalid; detection suppressed on m_ext_c"

    def _status(self, detection: Detection | None, body: str, faults: dict[str, str],
                masked: bool) -> ObserverStatus:
        """ICD: a contact (WARN) names the isolated body and the components above threshold;
        a sensor fault (detection suspended) is told in the message and the fault keys."""
        obs = self.observer
        contact = detection is not None and detection.collision
        parts, components = [], ()
        if contact:
            residual = {**{f"m_ext_c.{'xyz'[i]}": obs.m_ext_c_hat[i] for i in range(3)},
                        **{f"tau_ext_star.joint_{i + 1}": obs.tau_ext_star_hat[i]
                           for i in range(len(JOINT_NAMES))}}
            parts.append(f"contact on {body}" if body != "none"
                         else "contact detected, not isolated")
            components = tuple((k, float(residual[k])) for k in detection.components())
        fault = suppressed = None
        if faults or masked:
            parts.append(self._fault_text(faults))
            fault = ",".join(sorted(faults) if faults else ["vscmg"])
            suppressed = "m_ext_c,tau_ext_star" if faults else "m_ext_c"
        return ObserverStatus(contact, "; ".join(parts if contact else ["no contact"] + parts),
                              components, fault, suppressed)
