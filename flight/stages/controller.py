"""The controller stage: the mode-switching controller of Sect. V and its fault policy.

Each tick: the estimates, the encoders and the observer's outputs into
:class:`flight.controller.Controller` (NOMINAL, REACTION, HOLD, SAFE); out go
the decoupled control inputs (Eq. 11), the set points, and the mode when it
changes; holding a target, the gripper command (closed, or opened by the
``release`` reaction). A mode is requested with :meth:`ControllerStage.request`
(NOMINAL, HOLD or SAFE); ``RELEASE`` and ``HOLD_EE`` choose the reaction while
holding a target (:mod:`flight.controller`).

Fault policy: SAFE (zero thrust, attitude-rate damping, joints braked) is
entered on any fault and left only on an explicit request once the inputs
are healthy (:class:`flight.reaction.ModeLogic` refuses otherwise):

* an unusable input (missing, non-finite, wrong size, beyond range, the
  velocity KF's "held" marker): the last usable state with this tick's usable
  parts; the rate of an unusable part counts as zero, so SAFE damps only what
  is measured (a damping torque from a held rate would be a constant torque
  that spins the light wrist up);
* a sensor fault reported by the observer;
* stale inputs (the node's watchdog): :meth:`stale` answers the tick with zero
  commands (no fresh rate to damp with), so that the lockstep goes on.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from flight.controller import Controller, ControllerConfig, ControllerInputs
from flight.dynamics import FlightDynamics
from flight.reaction import Mode
from sim_bridge.config import Fields
from sim_bridge.health import WARN, HealthLog, InputError, bounded, finite
from sim_bridge.schema import (GRASP_REACTIONS, N_JOINTS, ActuatorsConfig, ControllerScenario,
                               RobotConfig, ScenarioConfig, VscmgConfig)
from sim_bridge.signals import Joints, ObserverStatus, TwistEstimate, Wrench

#: The health log's flag holding the current mode.
MODE_FLAG = "mode"


@dataclass(frozen=True, slots=True)
class ControllerStageInputs:
    joints: Joints | None                   # position: encoders, velocity: joint rates
    attitude: np.ndarray | None             # R_tb as (x, y, z, w)
    twist: TwistEstimate | None             # v_b, omega_b
    target_position: np.ndarray | None      # [m] p_bt in base
    status: ObserverStatus | None           # contact, sensor fault
    contact: Wrench | None                  # estimated force in world; frame = isolated body
    residual_joints: Joints | None          # effort: tau_ext_star_hat [N m]


@dataclass(frozen=True, slots=True)
class ControllerOutputs:
    generalized_forces: Joints              # effort: f_t (3) world, m_c (3) base, tau* (7)
    setpoint: Joints | None = None          # position: p_tc_d (3) world, q_d (7)
    mode: str | None = None                 # the new mode, when it changed this tick
    gripper: Joints | None = None           # position: 1 closed, 0 open (holding a target only)


class ControllerStage:
    def __init__(self, cfg: ControllerConfig, robot: RobotConfig, vscmg: VscmgConfig,
                 scenario: ControllerScenario, health: HealthLog | None = None,
                 numerics: str | None = None):
        self.controller = Controller(cfg, FlightDynamics(robot, vscmg, numerics), scenario)
        self.holds_target = scenario.holds_target
        self.absent_outputs = () if self.holds_target else ("gripper",)
        self._release_logged = False
        self.health = health or HealthLog()
        self.last_good: ControllerInputs | None = None
        self.healthy = False        # the last tick's inputs: all usable, no sensor fault
        self.safe_reason = ""
        self.health.flags[MODE_FLAG] = self.mode

    @classmethod
    def from_config(cls, section: Callable[[str], Fields], health: HealthLog | None = None,
                    numerics: str | None = None) -> "ControllerStage":
        """Built from the config sections ``controller``, ``robot``, ``actuators`` and
        ``scenario`` (its ``controller`` part: initial mode, reaction on/off, manoeuvre)."""
        scenario = ScenarioConfig.from_fields(section("scenario")).controller
        return cls(ControllerConfig.from_fields(section("controller"), scenario),
                   RobotConfig.from_fields(section("robot")),
                   ActuatorsConfig.from_fields(section("actuators")).vscmg, scenario, health,
                   numerics)

    @property
    def mode(self) -> str:
        return self.controller.logic.mode.value

    # ---------------------------------------------------------------- inputs
    def _twist(self, t: TwistEstimate) -> tuple[np.ndarray, np.ndarray]:
        what = self.health.topic("twist")
        if t.v_b_held or t.omega_b_held:
            held = " ".join(n for n, h in (("v_b", t.v_b_held), ("omega_b", t.omega_b_held)) if h)
            raise InputError(f"{what}: invalid marker (covariance -1: {held} held by the "
                             f"velocity KF)")
        return bounded(t.v_b, what), bounded(t.omega_b, what)

    def _inputs(self, ns: int, u: ControllerStageInputs
                ) -> tuple[ControllerInputs | None, set[str], str | None]:
        """(inputs, the unusable inputs, the observer's sensor fault or None).

        With unusable inputs the state is the last usable one with this tick's usable parts,
        and the rates of an unusable part zero; None when no tick has ever been usable.
        """
        bad: set[str] = {k for k in ControllerStageInputs.__slots__ if getattr(u, k) is None}
        topic = self.health.topic

        def read(key: str, fn):
            if key in bad:
                return None
            try:
                return fn()
            except InputError as exc:
                bad.add(key)
                self.health.reject(key, exc)
                return None

        joints = read("joints", lambda: (bounded(u.joints.position, topic("joints")),
                                         bounded(u.joints.velocity, topic("joints"))))
        p_bt = read("target_position", lambda: bounded(u.target_position, topic("target_position")))
        twist = read("twist", lambda: self._twist(u.twist))
        f_hat = read("contact", lambda: bounded(u.contact.force, topic("contact")))
        tau_star = read("residual_joints", lambda: bounded(u.residual_joints.effort,
                                                           topic("residual_joints")))
        status = u.status
        fault = status.sensor_fault if status is not None else None
        t = ns * 1e-9
        if not bad:
            inputs = ControllerInputs(
                t=t, q_tb=u.attitude, p_bt_b=p_bt, v_b=twist[0], omega_b=twist[1],
                q=joints[0], qd=joints[1], contact=status.contact, f_ext_t_hat=f_hat,
                tau_ext_star_hat=tau_star, contact_isolated=u.contact.frame != "none",
                inputs_ok=fault is None)
            self.last_good = inputs
            return inputs, bad, fault
        if self.last_good is None:
            return None, bad, fault
        g = self.last_good
        return ControllerInputs(
            t=t, q_tb=g.q_tb if u.attitude is None else u.attitude,
            p_bt_b=g.p_bt_b if p_bt is None else p_bt,
            v_b=g.v_b if twist is None else twist[0],
            omega_b=np.zeros(3) if twist is None else twist[1],
            q=g.q if joints is None else joints[0],
            qd=np.zeros(N_JOINTS) if joints is None else joints[1],
            contact=False, f_ext_t_hat=np.zeros(3), tau_ext_star_hat=np.zeros(N_JOINTS),
            contact_isolated=False, inputs_ok=False), bad, fault

    # ------------------------------------------------------------------ ticks
    def step(self, ns: int, u: ControllerStageInputs) -> ControllerOutputs:
        inputs, bad, fault = self._inputs(ns, u)
        self.healthy = not bad and fault is None
        why = (f"invalid input {', '.join(sorted(self.health.topic(k) for k in bad))}" if bad
               else f"observer sensor fault {fault}" if fault else "")
        if inputs is None:
            return self._without_state(ns, why or "no valid input yet")
        out = self.controller.step(inputs)
        if not finite(out.f_t, out.m_star, out.p_tc_d, out.q_d):
            self.health.count("nonfinite_outputs")
            self.controller.logic.step(inputs.t, False, False, False)
            return self._outputs(np.zeros(3), np.zeros(3 + N_JOINTS),
                                 mode=self._mode_changed(ns, "non-finite control output"))
        if out.gripper_open and not self._release_logged:
            self._release_logged = True
            self.health.log("info", f"gripper commanded open at t={ns * 1e-9:.3f} s (release)")
        return self._outputs(out.f_t, out.m_star, out.p_tc_d, out.q_d,
                             mode=self._mode_changed(ns, why) if out.mode_changed else None)

    def stale(self, ns: int) -> ControllerOutputs:
        """The answer to a tick whose inputs are stale: SAFE, zero commands."""
        self.healthy = False
        return self._without_state(ns, "inputs stale")

    def _without_state(self, ns: int, why: str) -> ControllerOutputs:
        """SAFE with nothing to measure: zero thrust, zero torques."""
        logic, c = self.controller.logic, self.controller
        before = logic.mode
        logic.step(ns * 1e-9, False, False, False)
        setpoint = (c.p_tc_d, c.q_d) if c.initialised else (None, None)
        return self._outputs(np.zeros(3), np.zeros(3 + N_JOINTS), *setpoint,
                             mode=self._mode_changed(ns, why) if logic.mode is not before else None)

    def _outputs(self, f_t, m_star, p_tc_d=None, q_d=None, mode: str | None = None
                 ) -> ControllerOutputs:
        setpoint = (Joints(position=np.concatenate([p_tc_d, q_d]))
                    if p_tc_d is not None and finite(p_tc_d, q_d) else None)
        gripper = (Joints(position=np.array([0.0 if self.controller.gripper_open else 1.0]))
                   if self.holds_target else None)
        return ControllerOutputs(Joints(effort=np.concatenate([f_t, m_star])), setpoint, mode,
                                 gripper)

    def _mode_changed(self, ns: int, why: str) -> str:
        """Log and flag the new mode; returns it."""
        mode = self.controller.logic.mode
        self.health.log("info", f"mode {mode.value} at t={ns * 1e-9:.3f} s"
                                + (f": {why}" if why and mode is Mode.SAFE else ""))
        if mode is Mode.SAFE:
            self.safe_reason = why
            self.health.set("mode", WARN, f"SAFE since t={ns * 1e-9:.3f} s ({why}); leaves "
                                          "only on request")
        else:
            self.health.clear("mode")
        self.health.flags[MODE_FLAG] = mode.value
        return mode.value

    # -------------------------------------------------------------- requests
    def request(self, wanted: str, inputs_stale: bool = False) -> bool:
        """A mode request (NOMINAL, HOLD, SAFE): granted only with healthy, fresh inputs
        (SAFE always); True if granted."""
        healthy = self.healthy and not inputs_stale
        reaction = wanted.strip().lower()
        if self.holds_target and reaction in GRASP_REACTIONS:
            self.controller.grasp_reaction = reaction
            self.health.log("info", f"reaction while holding the target: {reaction}")
            return True
        if self.controller.request(wanted.strip().upper(), inputs_ok=healthy):
            self.health.log("info", f"mode request '{wanted}' granted")
            if self.controller.logic.mode is not Mode.SAFE:
                self.health.clear("mode")
            self.health.flags[MODE_FLAG] = self.mode
            return True
        self.health.count("refused_requests")
        self.health.log("warning", f"mode request {wanted[:40]!r} refused in mode {self.mode}"
                                   + ("" if healthy else " (inputs not healthy)"))
        return False
