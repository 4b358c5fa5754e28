"""Momentum observer of the decoupled dynamics (Eq. 20-22, 72-73), discrete time.

Three residuals, each the first-order filter (Eq. 21) of an external force:

* f_ext_t_hat (3) [N], world, Eq. 20a: momentum h_t_t = m v_c, integrand f_t;
* m_ext_c_hat (3) [N m], B axes, Eq. 72: momentum h_c_Omega_r (Eq. 73, VSCMG
  included), integrand m_c - [omega_b]^ h_c_Omega_r;
* tau_ext_star_hat (7) [N m], Eq. 20c: momentum h_j, integrand tau_star + dT/dq,
  dT/dq of T = 1/2 omega_breve^T M* omega_breve (Appendix A.8-A.10).

and, for the isolation only (ours), f_ext_t_iso_hat: Eq. 20a again at the gain
K_f_isolation (near that of the other two), so that the isolation's fit of all
three sees nearly one transient after an onset (at K_f the force lags them).

An estimate's correction is not a force (ours): Eq. 20a takes h_t_t = m v_c from
the velocity KF, whose camera updates (3 Hz) move v_b in one sample by the
correction dv (0.3-17 mm/s while the KF converges). e_k would read it as a
force m dv / dt for that sample, i.e. a spike of (1 - a) m dv / dt in f_ext_t_hat
(54 N at K = 20 s^-1 after the KF's first update at rest, decaying at K). So at a
sample where the KF corrected v_b, told by the drop of its covariance's trace
(propagation only grows it, a measurement update lowers it), the force part of
e_k is held from the sample before (the force is taken as constant over that
tick); ``hold_v_b_corrections: false`` gives Eq. 20a as it is.

A grasp (Sect. VII, beyond the paper's runs) is a planned contact at the end
effector: the wrist F/T sensor's wrench w_e enters the integrands of all three
as a known external force, Gamma^-T J_e^T w_e (Eq. 11-12 inverted, J_e the
end effector's Jacobian, Eq. 3), evaluated at each sample like the state terms,
so the residuals keep only the unexpected contact.

Only the first needs v_b and R_tb; the other two use encoders, joint
velocities, gyro, torque sensors, tachometers and the commanded base force.
The generalized forces come from Eq. 11 inverted: f_t = R_tb f_b, m_c = m_b -
[p_bc]^ f_b (m_b: thruster torque about B; the VSCMG torque is internal, its
momentum is in h_c_Omega_r), tau_star = tau - J_v_bar^T f_b.

Discretisation, per sample k (t_k, dt = t_k - t_{k-1}), for the stacked
momentum p = [h_t_t, h_c_Omega_r, h_j] and residual r (13)::

    beta_k = 1/2 (beta(x_{k-1}, u_k) + beta(x_k, u_k))   trapezoid in the state x,
                                                        inputs u = (tau, f_b, m_b) held
    e_k    = (p_k - p_{k-1}) / dt - beta_k               external force averaged over the step
    r_k    = a r_{k-1} + (1 - a) e_k,   a = exp(-K dt)   (K per residual)

For constant dt this is the standard recursion r_k = K_d (p_k - p_0 -
sum_j (beta_j + r_{j-1}) dt) with K_d = (1 - exp(-K dt)) / dt (19.03 s^-1 for
K = 20 s^-1 at 200 Hz): the discrete pole is exp(-K dt), so the sampled
response to a step force is exactly 1 - exp(-K t) of Eq. 21 with the paper's K.
The inputs are those applied over (t_{k-1}, t_k]: the plant holds each command
for a tick, so pass the torque-sensor reading at t_k and the base force
commanded at t_{k-1}. The first sample initialises (r = 0).

The observer computes with its FlightDynamics' numerics: with the compiled
model, one call of the compiled observer (native/flight_observer.cpp) per
sample updates the model, the residuals and the detection.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flight.dynamics import FlightDynamics, decoupled_forces
from flight.fdir import SensorFaultConfig
from flight.isolation import IsolationConfig
from sim_bridge import numerics
from sim_bridge.clock import tick_ns
from sim_bridge.config import CONFIG_DIR, Fields, load_section
from sim_bridge.rotations import skew
from sim_bridge.schema import N_JOINTS, ThrusterConfig
from sim_bridge.thrusters import ThrusterCluster

F_, M_, TAU = slice(0, 3), slice(3, 6), slice(6, 6 + N_JOINTS)   # blocks of the stacked residual


@dataclass(frozen=True)
class ObserverConfig:
    K_f: float                  # [1/s] Eq. 20a gain
    K_m: float                  # [1/s] Eq. 72 gain
    K_tau: float                # [1/s] Eq. 20c gain
    K_f_isolation: float        # [1/s] Eq. 20a's gain for the isolation's f_ext_t_hat (ours)
    hold_v_b_corrections: bool  # the force part of e_k held where the KF corrected v_b (ours)
    thrust: str                 # the base wrench of the integrands: "pwm_model" (ThrustModel) or
                                # "allocated" (the allocator's f_b, no thruster torque)
    threshold_m: np.ndarray     # (3,) [N m] Eq. 22 epsilon for m_ext_c_hat
    threshold_tau: np.ndarray   # (7,) [N m] Eq. 22 epsilon for tau_ext_star_hat
    isolation: IsolationConfig
    sensor_faults: SensorFaultConfig = SensorFaultConfig()   # flight/fdir.py (ours)

    @staticmethod
    def from_fields(f: Fields) -> "ObserverConfig":
        g, th = f.sub("gains"), f.sub("thresholds")
        cfg = ObserverConfig(
            K_f=g.number("k_f", gt=0), K_m=g.number("k_m", gt=0), K_tau=g.number("k_tau", gt=0),
            K_f_isolation=g.number("k_f_isolation", gt=0),
            hold_v_b_corrections=f.flag("hold_v_b_corrections"),
            thrust=f.text("thrust", choices=THRUST_INPUTS),
            threshold_m=th.vector("m_ext_c", 3, gt=0),
            threshold_tau=th.vector("tau_ext_star", N_JOINTS, gt=0),
            isolation=IsolationConfig.from_fields(f.sub("isolation")),
            sensor_faults=(SensorFaultConfig.from_fields(f.sub("sensor_faults"))
                           if f.has("sensor_faults") else SensorFaultConfig()))
        g.done()
        th.done()
        f.done()
        return cfg


def load_observer(path: str | Path = CONFIG_DIR / "observer.yaml") -> ObserverConfig:
    return ObserverConfig.from_fields(load_section(path, "observer"))


@dataclass(frozen=True)
class ObserverInputs:
    """Flight-software measurements and estimates at one sample (never truth)."""

    q_arm: np.ndarray       # (7,) [rad] encoders
    qd_arm: np.ndarray      # (7,) [rad/s] joint velocity sensors
    omega_b: np.ndarray     # (3,) [rad/s] base angular velocity in B (bias-corrected gyro)
    R_tb: np.ndarray        # (3, 3) attitude estimate, B -> world (Eq. 20a only)
    v_b: np.ndarray         # (3,) [m/s] base velocity estimate in B (Eq. 20a only)
    tau: np.ndarray         # (7,) [N m] joint torques held over the step (torque sensors)
    f_b: np.ndarray         # (3,) [N] base force in B held over the step (thruster command)
    gamma: np.ndarray       # (k,) [rad] gimbal angles
    gamma_dot: np.ndarray   # (k,) [rad/s] gimbal rates
    omega_w: np.ndarray     # (k,) [rad/s] wheel speeds relative to the gimbals
    m_b: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [N m] thruster torque about B
    wrist: np.ndarray | None = None   # (6,) [N, N m] wrist F/T sensor in ee: force at the ee
                                      # origin, torque; None: no grasp (no sensor)
    P_v_b: np.ndarray | None = None   # (3, 3) [m^2/s^2] covariance of v_b (the KF's P_vv);
                                      # None: unknown (no correction seen)


#: Where the observer's base wrench comes from (ObserverConfig.thrust).
THRUST_INPUTS = ("pwm_model", "allocated")


class ThrustModel:
    """The thrusters' wrench over each tick as the flight software models it (ours).

    The allocator asks for f_b and modulates it (Table 2: 50 ms PWM periods,
    valve delay, first-order rise and fall, a dead-zone): over one 5 ms tick
    the thrust is a pulse or nothing, 2 N rms off f_b when holding a pose,
    and e_k of Eq. 20a, 72, 20c takes the difference for an external force
    (the paper's Fig. 8 shows it in m_ext_c_hat; in f_ext_t_hat it is
    ~0.35 N rms at K = 15 s^-1, the base's isolation error, a few cm through
    the lever arm to C). So the observer integrates its own thruster model
    (:class:`sim_bridge.thrusters.ThrusterCluster`, the parameters of
    ``config/actuators.yaml``) under the valve on-times it commanded: the mean
    force and torque about B over the tick, exact but for thruster faults.
    With compiled numerics the cluster is native/thrusters.hpp's, the plant's.
    """

    def __init__(self, cfg: ThrusterConfig, control_rate: float,
                 numerics_choice: str | None = None):
        self.cfg = cfg
        self.tick = tick_ns(control_rate)
        self.pwm_ticks = max(1, round(cfg.pwm_period * control_rate))   # as the plant's
        self._native = numerics.use_native(numerics_choice)
        self.reset()

    def reset(self) -> None:
        """No pulse fired or scheduled."""
        self.cluster = ThrusterCluster(self.cfg)
        self._last_ns = -1
        if self._native:
            c, th = self.cfg, self.cluster
            self.cluster = numerics.native_module("flight._native").ThrusterCluster(
                c.f_max, c.pwm_period, c.valve_delay, c.tau_rise, c.tau_fall, c.min_on_time,
                np.ascontiguousarray(th.force_map), np.ascontiguousarray(th.torque_map))

    def step(self, ns: int, on_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(f_b, m_b) [N, N m], base: the mean over the tick from ``ns`` under the valve
        on-times [s] commanded at ``ns`` (latched if a PWM period starts there). A tick at or
        before the last one (the clock went back: a new run) starts the model afresh."""
        if ns <= self._last_ns:
            self.reset()
        self._last_ns = ns
        t = ns * 1e-9
        if (ns // self.tick) % self.pwm_ticks == 0:
            self.cluster.latch(t, on_times)
        return self.cluster.mean_wrench(t, (ns + self.tick) * 1e-9)


@dataclass(frozen=True)
class Detection:
    """Eq. 22: which residual components reach their thresholds."""

    m_ext_c: np.ndarray        # (3,) bool
    tau_ext_star: np.ndarray   # (7,) bool

    @property
    def collision(self) -> bool:
        return bool(self.m_ext_c.any() or self.tau_ext_star.any())

    def components(self) -> list[str]:
        """Names of the components above threshold, e.g. ``m_ext_c.x``, ``tau_ext_star.joint_3``."""
        return ([f"m_ext_c.{'xyz'[i]}" for i in np.flatnonzero(self.m_ext_c)]
                + [f"tau_ext_star.joint_{i + 1}" for i in np.flatnonzero(self.tau_ext_star)])


@dataclass(frozen=True)
class _Sample:
    """What the next step needs of this one: momenta, state part of the integrand, input map."""

    t: float
    p: np.ndarray        # (13,) [h_t_t, h_c_Omega_r, h_j]
    beta_x: np.ndarray   # (13,) [0, -[omega_b]^ h_c_Omega_r, dT/dq] + the wrist's Gamma^-T J_e^T w_e
    R_tb: np.ndarray
    p_bc_b: np.ndarray
    J_v_bar: np.ndarray

    def beta(self, u: ObserverInputs) -> np.ndarray:
        """Integrand of Eq. 20a/72/20c at this state under the inputs u."""
        f_t, m_c, tau_star = decoupled_forces(self.R_tb, self.p_bc_b, self.J_v_bar,
                                              u.f_b, u.m_b, u.tau)
        return self.beta_x + np.concatenate([f_t, m_c, tau_star])


class MomentumObserver:
    """The residuals of Eq. 20a, 72, 20c at the samples given to :meth:`update`.

    ``dyn`` is the flight software's :class:`FlightDynamics`; after ``update`` it
    holds this sample's configuration (the isolator uses it). With compiled
    numerics the compiled observer updates ``dyn``'s compiled model itself.
    """

    def __init__(self, dyn: FlightDynamics, cfg: ObserverConfig):
        self.dyn = dyn
        self.cfg = cfg
        self._K = np.concatenate([np.full(3, cfg.K_f), np.full(3, cfg.K_m),
                                  np.full(N_JOINTS, cfg.K_tau)])
        self._core = None       # the compiled observer on dyn's compiled model, if it has one
        if dyn.compiled is not None:
            ee = dyn.model.frames[dyn.rm.ee_frame]
            self._core = numerics.native_module("flight._native").MomentumObserver(
                dyn.compiled, self._K, cfg.K_f_isolation,
                np.concatenate([cfg.threshold_m, cfg.threshold_tau]),
                dyn.I_ws, ee.parentJoint, ee.placement.rotation, ee.placement.translation)
        self.reset()

    def reset(self) -> None:
        """Forget the history: the next sample initialises, residuals zero."""
        self._prev: _Sample | None = None
        self.r = np.zeros(6 + N_JOINTS)
        self.f_ext_t_iso_hat = np.zeros(3)   # [N] Eq. 20a at K_f_isolation, world
        self._e_f = np.zeros(3)              # [N] force part of the last sample's e
        self._trace_P: float | None = None   # [m^2/s^2] tr P_v_b of the last sample
        self._detected = np.zeros(3 + N_JOINTS, dtype=bool)   # Eq. 22 of the compiled update
        if self._core is not None:
            self._core.reset()

    @property
    def f_ext_t_hat(self) -> np.ndarray:
        """[N] Eq. 20a, world."""
        return self.r[F_]

    @property
    def m_ext_c_hat(self) -> np.ndarray:
        """[N m] Eq. 72, about C, B axes."""
        return self.r[M_]

    @property
    def tau_ext_star_hat(self) -> np.ndarray:
        """[N m] Eq. 20c."""
        return self.r[TAU]

    @property
    def h_t_t(self) -> np.ndarray:
        """[N s] translational momentum m v_c of the last sample, world (Eq. 20a)."""
        return self._momenta()[F_]

    @property
    def h_c_Omega_r(self) -> np.ndarray:
        """[N m s] rotational momentum about C with the VSCMGs, B axes (Eq. 73)."""
        return self._momenta()[M_]

    @property
    def h_j(self) -> np.ndarray:
        """[N m s] joint momentum (Eq. 20c)."""
        return self._momenta()[TAU]

    def _momenta(self) -> np.ndarray:
        """[h_t_t, h_c_Omega_r, h_j] of the last sample."""
        return self._core.p if self._core is not None else self._prev.p

    def update(self, t: float, u: ObserverInputs) -> None:
        """Advance the residuals to the sample at time t [s] (see the module docstring)."""
        corrected = self._v_b_corrected(u.P_v_b) and self.cfg.hold_v_b_corrections
        if self._core is not None:
            self.r, self._detected, self.f_ext_t_iso_hat = self._core.update(
                t, u.q_arm, u.qd_arm, u.omega_b, u.R_tb, u.v_b, u.tau, u.f_b, u.m_b, u.gamma,
                u.gamma_dot, u.omega_w, u.wrist, corrected)
            return
        dyn = self.dyn
        dyn.update(u.q_arm, u.gamma)
        h_r = dyn.h_c_Omega_r(u.omega_b, u.qd_arm, u.gamma_dot, u.omega_w)
        p = np.concatenate([dyn.m * dyn.v_c_t(u.R_tb, u.v_b, u.omega_b, u.qd_arm), h_r,
                            dyn.h_j(u.omega_b, u.qd_arm)])
        beta_x = np.concatenate([np.zeros(3), -skew(u.omega_b) @ h_r,
                                 dyn.dT_dq(u.omega_b, u.qd_arm)])
        if u.wrist is not None:          # the planned contact: Gamma^-T J_e^T w_e (Eq. 11-12)
            beta_x = beta_x + np.concatenate(dyn.forces_to_decoupled(
                u.R_tb, *dyn.ee_forces(u.wrist)))
        now = _Sample(t, p, beta_x, np.array(u.R_tb), dyn.p_bc_b, dyn.J_v_bar)
        prev, self._prev = self._prev, now
        if prev is None:
            return
        dt = t - prev.t
        if not dt > 0.0:
            raise ValueError(f"observer samples must advance in time: t={t} after {prev.t}")
        e = (p - prev.p) / dt - 0.5 * (prev.beta(u) + now.beta(u))
        if corrected:
            e[F_] = self._e_f                  # an estimate's correction is not a force
        self._e_f = e[F_].copy()
        a = np.exp(-self._K * dt)
        self.r = a * self.r + (1.0 - a) * e
        a_iso = np.exp(-self.cfg.K_f_isolation * dt)
        self.f_ext_t_iso_hat = a_iso * self.f_ext_t_iso_hat + (1.0 - a_iso) * e[F_]

    def _v_b_corrected(self, P_v_b: np.ndarray | None) -> bool:
        """Has the velocity KF corrected v_b since the last sample (tr P_v_b dropped)?"""
        trace = None if P_v_b is None else sum(P_v_b.diagonal().tolist())
        last, self._trace_P = self._trace_P, trace
        return last is not None and self._trace_P is not None and self._trace_P < last

    def detect(self) -> Detection:
        """Eq. 22 on m_ext_c_hat and tau_ext_star_hat: |r_k| >= epsilon_k."""
        if self._core is not None:
            return Detection(self._detected[0:3], self._detected[3:])
        return Detection(np.abs(self.m_ext_c_hat) >= self.cfg.threshold_m,
                         np.abs(self.tau_ext_star_hat) >= self.cfg.threshold_tau)
