"""flight.dynamics is exact: Sect. III quantities against independent Pinocchio answers.

Random states, seeded. Tolerances: the quantities are a few matrix products
and one 3x3 solve on O(1-100) numbers, so they agree with Pinocchio's own
algorithms to rounding: 1e-12 of max(1, |reference|) (measured <= 2.2e-14 on
I_c of O(30) kg m^2, <= 2.5e-16 relative on T); the finite-difference reference
for dT/dq has its own error (central differences, step 1e-5: truncation ~1e-10
T''', rounding ~1e-11), so that comparison allows 1e-7 relative (measured 1e-10).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from flight.dynamics import FlightDynamics, decoupled_forces, physical_forces
from sim_bridge.model import build_model
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.schema import load_actuators, load_robot

ROBOT, ACT = load_robot(), load_actuators()
SEEDS = [0, 1, 2, 3]


def random_state(seed: int):
    """Flight-model q (random base pose) and v, R_tb, gimbal angles."""
    rng = np.random.default_rng(seed)
    dyn = FlightDynamics(ROBOT, ACT.vscmg)
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    q = pin.neutral(dyn.model)
    q[0:3], q[3:7], q[7:] = rng.normal(size=3), quat, rng.uniform(-2.5, 2.5, 7)
    v = np.concatenate([rng.normal(0, 0.1, 3), rng.normal(0, 0.2, 3), rng.normal(0, 1.0, 7)])
    gamma = rng.uniform(-np.pi, np.pi, 4)
    dyn.update(q[7:], gamma)
    return dyn, q, v, quat_to_matrix(quat), gamma, rng


def close(a, b, rel=1e-12):
    scale = max(1.0, float(np.max(np.abs(b))))
    np.testing.assert_allclose(a, b, rtol=0, atol=rel * scale)


@pytest.mark.parametrize("seed", SEEDS)
def test_com_mass_and_com_jacobian(seed):
    dyn, q, v, R_tb, _, _ = random_state(seed)
    data = dyn.model.createData()
    c_t = pin.centerOfMass(dyn.model, data, q)
    assert dyn.m == pytest.approx(dyn.rm.total_mass, rel=1e-14)
    close(dyn.p_bc_b, R_tb.T @ (c_t - q[0:3]))
    # CoM Jacobian (LOCAL base twist columns, world rows): the arm columns are R_tb J_v_bar
    J_com = pin.jacobianCenterOfMass(dyn.model, data, q)
    close(J_com[:, 6:], R_tb @ dyn.J_v_bar)


@pytest.mark.parametrize("seed", SEEDS)
def test_Gamma_gives_the_com_velocity(seed):
    """Eq. 9 row 1 against Pinocchio's CoM velocity; rows 2-3 are the identity."""
    dyn, q, v, R_tb, _, _ = random_state(seed)
    data = dyn.model.createData()
    pin.centerOfMass(dyn.model, data, q, v)
    x = dyn.Gamma(R_tb) @ v
    close(x[0:3], data.vcom[0])
    close(dyn.v_c_t(R_tb, v[0:3], v[3:6], v[6:]), data.vcom[0])
    close(x[3:], v[3:])


@pytest.mark.parametrize("seed", SEEDS)
def test_I_c_J_w_bar_against_centroidal_map_and_ccrba(seed):
    """Angular rows of Ag (about C): [0, I_c, I_c J_w_bar] (world axes); Ig = I_c."""
    dyn, q, v, R_tb, _, _ = random_state(seed)
    data = dyn.model.createData()
    Ag = pin.computeCentroidalMap(dyn.model, data, q)
    close(R_tb.T @ Ag[3:6, 0:3], np.zeros((3, 3)))
    close(R_tb.T @ Ag[3:6, 3:6], dyn.I_c)
    close(R_tb.T @ Ag[3:6, 6:], dyn.I_c @ dyn.J_w_bar)
    close(R_tb.T @ Ag[0:3, 6:] / dyn.m, dyn.J_v_bar)       # linear rows: m J_v_bar (Eq. 10)
    pin.ccrba(dyn.model, data, q, v)
    close(R_tb.T @ data.Ig.inertia @ R_tb, dyn.I_c)
    close(R_tb.T @ data.hg.angular, dyn.h_c_r(v[3:6], v[6:]))


@pytest.mark.parametrize("seed", SEEDS)
def test_M_star_and_M_m_tilde_reproduce_the_kinetic_energy(seed):
    """T = 1/2 m v_c^2 + 1/2 w^T M* w (Eq. A.8) for any v; with v_c = 0 and omega = 0 only M_m_tilde."""
    dyn, q, v, R_tb, _, _ = random_state(seed)
    data = dyn.model.createData()
    w = v[3:]
    v_c = dyn.v_c_t(R_tb, v[0:3], v[3:6], v[6:])
    T = pin.computeKineticEnergy(dyn.model, data, q, v)
    close(0.5 * dyn.m * v_c @ v_c + 0.5 * w @ dyn.M_star @ w, T)
    qd = v[6:]
    v0 = np.concatenate([-dyn.J_v_bar @ qd, np.zeros(3), qd])      # v_c = 0, omega_b = 0
    close(0.5 * qd @ dyn.M_m_tilde @ qd, pin.computeKineticEnergy(dyn.model, data, q, v0))
    # Eq. 14-15 written out from the Eq. 2 blocks
    M, m = dyn.M, dyn.m
    M_tr, M_tm, M_r, M_rm, M_m = M[0:3, 3:6], M[0:3, 6:], M[3:6, 3:6], M[3:6, 6:], M[6:, 6:]
    close(dyn.J_w_bar, np.linalg.solve(M_r - M_tr.T @ M_tr / m, M_rm - M_tr.T @ M_tm / m))
    close(dyn.M_m_tilde, M_m - M_tm.T @ M_tm / m)


@pytest.mark.parametrize("seed", SEEDS)
def test_joint_momentum_is_Gamma_inverse_transpose_of_pinocchio_momentum(seed):
    """Momenta transform like forces: [h_t; h_c_r; h_j] = Gamma^-T M v (Eq. 11 applied to M v)."""
    dyn, q, v, R_tb, _, _ = random_state(seed)
    Mv = dyn.M @ v
    h_t, h_c, h_j = dyn.forces_to_decoupled(R_tb, Mv[0:3], Mv[3:6], Mv[6:])
    close(h_t, dyn.m * dyn.v_c_t(R_tb, v[0:3], v[3:6], v[6:]))
    close(h_c, dyn.h_c_r(v[3:6], v[6:]))
    close(h_j, dyn.h_j(v[3:6], v[6:]))


@pytest.mark.parametrize("seed", SEEDS)
def test_force_maps_are_Gamma_transpose(seed):
    """Eq. 11: physical = Gamma^T decoupled; the two maps invert each other; power is invariant."""
    dyn, q, v, R_tb, _, rng = random_state(seed)
    f_t, m_c, tau_s = rng.normal(size=3), rng.normal(size=3), rng.normal(size=7)
    phys = np.concatenate(dyn.forces_from_decoupled(R_tb, f_t, m_c, tau_s))
    close(phys, dyn.Gamma(R_tb).T @ np.concatenate([f_t, m_c, tau_s]))
    back = dyn.forces_to_decoupled(R_tb, phys[0:3], phys[3:6], phys[6:])
    close(np.concatenate(back), np.concatenate([f_t, m_c, tau_s]))
    x = dyn.Gamma(R_tb) @ v
    assert x @ np.concatenate([f_t, m_c, tau_s]) == pytest.approx(v @ phys, rel=1e-12)
    # the pure functions are what the methods call
    close(np.concatenate(decoupled_forces(R_tb, dyn.p_bc_b, dyn.J_v_bar, *np.split(phys, [3, 6]))),
          np.concatenate(back))
    close(np.concatenate(physical_forces(R_tb, dyn.p_bc_b, dyn.J_v_bar, f_t, m_c, tau_s)), phys)


@pytest.mark.parametrize("seed", SEEDS)
def test_dT_dq_against_finite_differences_of_M_star(seed):
    """Eq. 20c integrand: d/dq of 1/2 w^T M*(q) w at fixed w = [omega_b, qd] (Eq. A.8-A.10)."""
    dyn, q, v, _, gamma, _ = random_state(seed)
    w = v[3:]
    got = dyn.dT_dq(w[0:3], w[3:])
    q_arm, h = q[7:].copy(), 1e-5

    def T(qa):
        dyn.update(qa, gamma)
        return 0.5 * w @ dyn.M_star @ w

    ref = np.array([(T(q_arm + h * e) - T(q_arm - h * e)) / (2 * h) for e in np.eye(7)])
    assert np.abs(ref).max() > 1e-2                    # a real, non-trivial term
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-7 * np.abs(ref).max())


@pytest.mark.parametrize("seed", SEEDS)
def test_vscmg_terms_against_the_plant_model(seed):
    """Eq. 65/73 against Pinocchio's centroidal momentum of the model WITH the VSCMG joints."""
    dyn, q, v, R_tb, gamma, rng = random_state(seed)
    pm = build_model(ROBOT, ACT, with_vscmg=True)
    data = pm.model.createData()
    qp = pin.neutral(pm.model)
    qp[0:14] = q
    qp[pm.vscmg_gimbal_q], qp[pm.vscmg_wheel_q] = gamma, rng.uniform(-3, 3, 4)
    gamma_dot, omega_w = rng.normal(0, 0.5, 4), rng.uniform(100, 200, 4)
    vp = np.zeros(pm.model.nv)
    vp[0:13], vp[pm.vscmg_gimbal_v], vp[pm.vscmg_wheel_v] = v, gamma_dot, omega_w
    hg = pin.computeCentroidalMomentum(pm.model, data, qp, vp)
    close(R_tb.T @ hg.angular, dyn.h_c_Omega_r(v[3:6], v[6:], gamma_dot, omega_w))
    pin.ccrba(pm.model, data, qp, vp)
    close(R_tb.T @ data.Ig.inertia @ R_tb, dyn.I_c_Omega)
    # Eq. 64 alone: the momentum the units add with the base and arm at rest
    v_rest = np.zeros(pm.model.nv)
    v_rest[pm.vscmg_gimbal_v], v_rest[pm.vscmg_wheel_v] = gamma_dot, omega_w
    close(R_tb.T @ pin.computeCentroidalMomentum(pm.model, data, qp, v_rest).angular,
          dyn.h_Omega(gamma_dot, omega_w))


def test_body_kinematics_match_frame_placements_and_jacobians():
    dyn, q, v, R_tb, _, _ = random_state(5)
    R, p, J = dyn.body_kinematics()
    data = dyn.model.createData()
    q0 = q.copy()
    q0[0:7] = pin.neutral(dyn.model)[0:7]            # base at the origin: world = B
    pin.computeJointJacobians(dyn.model, data, q0)
    pin.updateFramePlacements(dyn.model, data)
    for k, name in enumerate(["base"] + [f"link_{i}" for i in range(1, 8)]):
        fid = dyn.model.getFrameId(name)
        close(R[k], data.oMf[fid].rotation)
        close(p[k], data.oMf[fid].translation)
        Jf = pin.getFrameJacobian(dyn.model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        close(J[k], Jf[:, 6:])
    assert np.all(J[0] == 0.0)
