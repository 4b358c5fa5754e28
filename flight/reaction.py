"""Reaction to a collision (Sect. V): the compliant controller, escape set points, mode logic.

Coordinates are the decoupled ones of Sect. III: the CoM position p_tc and
velocity v_c in world (frame T), the attitude quaternion error of the base,
and the joint angles. Symbols:

* ``x_c_err_t`` = x̃_c, CoM position error in world;  ``v_c_t`` = v_c
* ``q_err`` = quaternion error (x, y, z, w) of R_bdb = R_tbd^T R_tb (Eq. 35b): eps̃, η̃
* ``omega_breve`` = ω̆ = [ω_b; q̇] (Eq. 32)
* ``f_t`` (world) and ``m_star`` = m* = [m_c; τ*] (base axes; joints): the new control
  inputs, mapped back to (f_b, m_b, τ) by Γ^T (Eq. 11) in the allocator.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from sim_bridge.config import Fields
from sim_bridge.rotations import skew
from sim_bridge.schema import N_JOINTS


@dataclass(frozen=True)
class ReactionGains:
    """Gains of Eq. 35 (Sect. VI.A): isotropic CoM and attitude gains, per-joint gains."""

    k_c: float            # [N/m]
    d_c: float            # [N s/m]
    k_eps: float          # [N m/rad] on 2 eps̃
    d_omega: float        # [N m s/rad]
    k_q: np.ndarray       # [N m/rad] (7,)
    d_q: np.ndarray       # [N m s/rad] (7,)

    @staticmethod
    def from_fields(f: Fields) -> "ReactionGains":
        g = ReactionGains(k_c=f.number("k_c", gt=0), d_c=f.number("d_c", gt=0),
                          k_eps=f.number("k_eps", gt=0), d_omega=f.number("d_omega", gt=0),
                          k_q=f.vector("k_q", N_JOINTS, gt=0), d_q=f.vector("d_q", N_JOINTS, gt=0))
        f.done()
        return g


def reaction_control(g: ReactionGains, x_c_err_t: np.ndarray, v_c_t: np.ndarray,
                     q_err: np.ndarray, omega_b: np.ndarray, q_joint_err: np.ndarray,
                     qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 35-37: f_t = -K_c x̃_c - D_c v_c;  m* = -J_phĩ^T K* phĩ - D* ω̆.

    phĩ = [2 eps̃; q̃] and J_phĩ = blockdiag(η̃ E + [eps̃]^, E) (Eq. 36-37).
    """
    f_t = -g.k_c * x_c_err_t - g.d_c * v_c_t                                   # Eq. 35a
    eps, eta = q_err[:3], q_err[3]
    J_eps = eta * np.eye(3) + skew(eps)                                        # Eq. 37
    m_c = -J_eps.T @ (g.k_eps * 2.0 * eps) - g.d_omega * omega_b               # Eq. 35b, rows 1-3
    tau_star = -g.k_q * q_joint_err - g.d_q * qd                               # Eq. 35b, joints
    return f_t, np.concatenate([m_c, tau_star])


def tau_ext_hat(tau_ext_star_hat: np.ndarray, J_v_bar: np.ndarray, R_tb: np.ndarray,
                f_ext_t_hat: np.ndarray) -> np.ndarray:
    """Eq. 61: the joint contact torques from τ̂*_ext and the world force f̂_ext,t."""
    return tau_ext_star_hat + J_v_bar.T @ R_tb.T @ f_ext_t_hat


def escape_setpoints(p_tc_td: np.ndarray, q_td: np.ndarray, f_ext_t_hat: np.ndarray,
                     tau_ext: np.ndarray, delta_p: float, delta_q: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 59-60: move the CoM and the joints along the estimated contact force.

    ``p_tc_td``, ``q_td``: CoM position and joint angles at the detection time.
    A zero force (or torque) leaves that set point at its detection value.
    """
    def along(v: np.ndarray) -> np.ndarray:
        n = float(np.linalg.norm(v))
        return v / n if n > 1e-12 else np.zeros_like(v)

    return p_tc_td + delta_p * along(f_ext_t_hat), q_td + delta_q * along(tau_ext)


@dataclass(frozen=True)
class TrapezoidProfile:
    """Distance s(t) along a unit axis with a trapezoidal (or triangular) velocity profile."""

    start: float          # [s]
    distance: float       # [m]
    peak_speed: float     # [m/s]
    acceleration: float   # [m/s^2]

    def __call__(self, t: float) -> tuple[float, float]:
        """(s, s_dot) at time t; before the start (0, 0), after the end (distance, 0)."""
        a = self.acceleration
        v = min(self.peak_speed, np.sqrt(a * self.distance))   # triangular if too short
        t_acc = v / a
        t_flat = self.distance / v - t_acc
        tau = t - self.start
        if tau <= 0.0:
            return 0.0, 0.0
        if tau < t_acc:
            return 0.5 * a * tau ** 2, a * tau
        if tau < t_acc + t_flat:
            return 0.5 * a * t_acc ** 2 + v * (tau - t_acc), v
        rest = tau - t_acc - t_flat
        if rest < t_acc:
            return self.distance - 0.5 * a * (t_acc - rest) ** 2, a * (t_acc - rest)
        return self.distance, 0.0

    @property
    def duration(self) -> float:
        v = min(self.peak_speed, np.sqrt(self.acceleration * self.distance))
        return self.distance / v + v / self.acceleration


class Mode(str, Enum):
    NOMINAL = "NOMINAL"
    REACTION = "REACTION"
    HOLD = "HOLD"
    SAFE = "SAFE"


@dataclass(frozen=True)
class ModeConfig:
    reaction_enabled: bool     # False: the robot keeps pursuing its task (the paper's comparison)
    clear_time: float          # [s] contact absent this long before REACTION -> HOLD
    settle_position: float     # [m] CoM error below which REACTION has settled
    settle_joints: float       # [rad] joint error below which REACTION has settled
    settle_speed: float        # [m/s] CoM speed below which REACTION has settled


class ModeLogic:
    """NOMINAL -> REACTION -> HOLD, SAFE on bad inputs (left only on request).

    ``step`` returns the mode for this tick and whether it just changed; the
    caller freezes the escape set points when REACTION is entered.
    """

    def __init__(self, cfg: ModeConfig, initial: Mode = Mode.NOMINAL):
        self.cfg = cfg
        self.mode = initial
        self._clear_since: float | None = None

    def request(self, wanted: str, inputs_ok: bool) -> bool:
        """An explicit request (``NOMINAL``, ``HOLD``, ``SAFE``); True if granted."""
        try:
            target = Mode(wanted)
        except ValueError:
            return False
        if target is Mode.REACTION or (not inputs_ok and target is not Mode.SAFE):
            return False
        self.mode = target
        self._clear_since = None
        return True

    def step(self, t: float, contact: bool, inputs_ok: bool, settled: bool) -> tuple[Mode, bool]:
        before = self.mode
        if not inputs_ok:
            self.mode = Mode.SAFE
        elif self.mode is Mode.NOMINAL and contact and self.cfg.reaction_enabled:
            self.mode = Mode.REACTION
            self._clear_since = None
        elif self.mode is Mode.REACTION:
            if contact:
                self._clear_since = None
            else:
                self._clear_since = t if self._clear_since is None else self._clear_since
                if t - self._clear_since >= self.cfg.clear_time and settled:
                    self.mode = Mode.HOLD
        return self.mode, self.mode is not before
