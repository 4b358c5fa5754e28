"""Nominal coordinated controller: hold CoM and attitude, move the end effector (ref. [29]).

The paper's ref. [29] controls, in the decoupled coordinates, the CoM, the
spacecraft attitude and the end effector's *circumcentroidal* motion, Eq. 62-63::

    v_e⊕ = v_e - [R_et; 0] v_c = G_ωb ω_b + J⊕ q̇

Here the end-effector twist v_e (linear, angular; world axes) is written with
Pinocchio's frame Jacobian J_e = [J_vb J_ωb J_q] in the base-twist coordinates
and v_b = R_tb^T v_c + [p_bc]^ ω_b - J̄_v q̇ (from Eq. 9), so that

    G_ωb = J_ωb + J_vb [p_bc]^,   J⊕ = J_q - J_vb J̄_v.

The control law (ours, in the spirit of [29]) is a Jacobian-transpose PD on the
task y = [ω_b; v_e⊕] (9 of the 10 rotational/joint velocities ω̆ = [ω_b; q̇])::

    f_t = -K_c x̃_c - D_c v_c                                   (as Eq. 35a)
    m*  = J_y^T (-K_y e_y - D_y (y - y_d)) - D_n ω̆_null,   J_y = [[E, 0], [G_ωb, J⊕]]

with e_y = [2 eps̃ (attitude, Eq. 35b); p_e - p_e,d; rotation-vector error of the
end effector], y_d = [0; v_e,d; 0] from the trapezoidal profile, and a damping
of the arm's one redundant direction (the null space of J_y).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_bridge.config import Fields
from sim_bridge.rotations import matrix_to_quat, quat_to_rotvec, skew


@dataclass(frozen=True)
class NominalGains:
    k_c: float          # [N/m] CoM hold
    d_c: float          # [N s/m]
    k_eps: float        # [N m/rad] attitude, on 2 eps̃
    d_omega: float      # [N m s/rad]
    k_p: float          # [N/m] end-effector position
    d_p: float          # [N s/m]
    k_o: float          # [N m/rad] end-effector orientation
    d_o: float          # [N m s/rad]
    d_null: float       # [N m s/rad] damping of the redundant arm motion

    @staticmethod
    def from_fields(f: Fields) -> "NominalGains":
        g = NominalGains(**{k: f.number(k, gt=0) for k in NominalGains.__dataclass_fields__})
        f.done()
        return g


def circumcentroidal_jacobian(J_e: np.ndarray, p_bc_b: np.ndarray, J_v_bar: np.ndarray
                              ) -> tuple[np.ndarray, np.ndarray]:
    """(G_ωb, J⊕) of Eq. 62 from the end effector's frame Jacobian (6, 6 + n), world axes."""
    J_vb, J_wb, J_q = J_e[:, 0:3], J_e[:, 3:6], J_e[:, 6:]
    return J_wb + J_vb @ skew(p_bc_b), J_q - J_vb @ J_v_bar


def orientation_error(R_te: np.ndarray, R_te_d: np.ndarray) -> np.ndarray:
    """Rotation vector (world axes) of R_te R_te,d^T: zero when the orientations agree."""
    return quat_to_rotvec(matrix_to_quat(R_te @ R_te_d.T))


def nominal_control(g: NominalGains, x_c_err_t: np.ndarray, v_c_t: np.ndarray,
                    att_err: np.ndarray, omega_b: np.ndarray, qd: np.ndarray,
                    G_wb: np.ndarray, J_plus: np.ndarray, p_e_err_t: np.ndarray,
                    o_e_err_t: np.ndarray, v_e_d_t: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(f_t, m*) of the coordinated controller; ``att_err`` is the quaternion error (x, y, z, w)."""
    f_t = -g.k_c * x_c_err_t - g.d_c * v_c_t
    n = qd.size
    J_y = np.zeros((9, 3 + n))
    J_y[0:3, 0:3] = np.eye(3)
    J_y[3:9, 0:3] = G_wb
    J_y[3:9, 3:] = J_plus
    omega_breve = np.concatenate([omega_b, qd])
    y = J_y @ omega_breve
    eps, eta = att_err[:3], att_err[3]
    # Attitude row: -J_phĩ^T K 2eps̃ - D ω_b exactly as Eq. 35b.
    w_att = -(eta * np.eye(3) + skew(eps)).T @ (g.k_eps * 2.0 * eps) - g.d_omega * y[0:3]
    w_pos = -g.k_p * p_e_err_t - g.d_p * (y[3:6] - v_e_d_t)
    w_ori = -g.k_o * o_e_err_t - g.d_o * y[6:9]
    m_star = J_y.T @ np.concatenate([w_att, w_pos, w_ori])
    # Damp the motion J_y cannot see (the arm's redundancy), projected by the null space.
    N = np.eye(3 + n) - np.linalg.pinv(J_y) @ J_y
    m_star -= g.d_null * (N.T @ N) @ omega_breve
    return f_t, m_star
