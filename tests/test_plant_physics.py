"""The plant is physically right: conservation laws, Eq. 66, J^T F, contact law.

These run sim_bridge directly (no DDS). Tolerances are set from the
integrator: RK4 at 1 kHz has a local error O(h^5); over 10 s its drift in
momentum stays below 1e-6 N s (measured ~3e-7) on a system whose momentum is
O(1) N s, and the arm's joint speeds stay O(1-10) rad/s.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from sim_bridge.plant import PlantSim
from sim_bridge.schema import (ScriptedForce, load_actuators, load_plant, load_robot,
                               load_scenario)
from sim_bridge.config import CONFIG_DIR

ROBOT, ACT, PLANT = load_robot(), load_actuators(), load_plant()
BASE_SCENARIO = load_scenario(CONFIG_DIR / "scenarios" / "plant_free_drift.yaml")


def make_sim(duration=10.0, forces=(), obstacles=(), numerics=None, **initial) -> PlantSim:
    ini = dataclasses.replace(BASE_SCENARIO.initial, **initial)
    sc = dataclasses.replace(BASE_SCENARIO, duration=duration, forces=tuple(forces),
                             obstacles=tuple(obstacles), initial=ini)
    return PlantSim(ROBOT, ACT, sc, PLANT, numerics)


def drive(sim: PlantSim) -> None:
    """Joint torques and VSCMG commands that keep everything moving (internal forces only)."""
    t = sim.t
    sim.commands.joint_torques = (np.array([2.0, -1.5, 1.0, 1.0, 0.3, 0.2, 0.05])
                                  * np.sin(np.pi * t + np.arange(7)))
    sim.commands.gimbal_rates = 0.3 * np.sin(0.4 * np.pi * t + np.arange(4))
    sim.commands.wheel_accelerations = np.array([1.0, -1.0, 2.0, -2.0])


def test_momentum_conserved_and_com_fixed_while_joints_and_gimbals_move():
    sim = make_sim(joint_velocities=np.zeros(7))      # at rest: the CoM must not move
    L0, H0, c0 = sim.momentum()
    assert np.allclose(L0, 0.0)
    moved = 0.0
    while not sim.finished:
        drive(sim)
        sim.step()
        moved = max(moved, np.abs(sim.q[7:14] - BASE_SCENARIO.initial.joint_positions).max())
    L, H, c = sim.momentum()
    assert moved > 1.0, "the test must really move the arm"
    assert np.abs(sim.v[sim.rm.vscmg_gimbal_v]).max() > 0.1
    assert np.abs(L - L0).max() < 1e-6      # [N s]
    assert np.abs(H - H0).max() < 1e-6      # [N m s] about the CoM, world axes
    assert np.abs(c - c0).max() < 1e-7      # [m]


def test_kinetic_energy_conserved_when_no_actuator_does_work():
    # Zero joint torques, gimbals held (zero rate), wheels not spinning: the
    # prescribed VSCMG motion does no work, so T must stay constant.
    sim = make_sim(wheel_speeds=np.zeros(4), base_linear_velocity=np.array([0.01, 0.0, 0.0]),
                   base_angular_velocity=np.array([0.02, -0.01, 0.03]),
                   joint_velocities=np.array([0.3, -0.2, 0.4, 0.1, -0.5, 0.3, 0.2]))
    T0 = sim.kinetic_energy()
    L0, H0, c0 = sim.momentum()
    while not sim.finished:
        sim.step()
    assert abs(sim.kinetic_energy() - T0) / T0 < 1e-9
    L, H, c = sim.momentum()
    assert np.abs(H - H0).max() < 1e-7
    assert np.allclose(c - c0, L0 / sim.rm.total_mass * sim.t, atol=1e-9)   # uniform drift


def test_quaternion_stays_unit():
    sim = make_sim(duration=2.0, base_angular_velocity=np.array([0.5, -0.3, 0.8]))
    while not sim.finished:
        drive(sim)
        sim.step()
    assert abs(np.linalg.norm(sim.q[3:7]) - 1.0) < 1e-12


def _vscmg_axes_now(sim: PlantSim):
    """U_s, U_t, U_g (rows, base frame) at the current gimbal angles."""
    U_s0, U_t0, U_g = ACT.vscmg.axes()
    gam = sim.q[sim.rm.vscmg_gimbal_q][:, None]
    return np.cos(gam) * U_s0 + np.sin(gam) * U_t0, -np.sin(gam) * U_s0 + np.cos(gam) * U_t0, U_g


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vscmg_torque_on_the_spacecraft_is_eq_66(seed):
    """Eq. 66: m_b = -dI_bO/dt w_b - dh_O/dt - w_b x h_O, from gimbal-rate and wheel commands.

    m_b is the torque on the body of inertia I_b,Omega (spacecraft with the
    gimbal structures locked, Eq. 65). Independently, Pinocchio's RNEA gives the
    torque m_react the gimbal joints transmit to the bare spacecraft; Euler's law
    for the gimbal structures links the two: m_b = m_react + I_cw w_dot + w x I_cw w.
    """
    rng = np.random.default_rng(seed)
    sim = make_sim(base_angular_velocity=rng.normal(0, 0.05, 3),
                   gimbal_angles=rng.uniform(-1, 1, 4), wheel_speeds=rng.uniform(100, 200, 4))
    sim.commands.gimbal_rates = rng.uniform(-0.5, 0.5, 4)
    sim.commands.wheel_accelerations = rng.uniform(-5, 5, 4)
    for _ in range(3):
        sim.step()              # gimbal rates away from zero, servo still accelerating
    q, v, rm, vs = sim.q, sim.v, sim.rm, ACT.vscmg
    a = sim.acceleration(sim.t, q, v)
    w, w_dot = v[3:6], a[3:6]
    g_dot, g_ddot = v[rm.vscmg_gimbal_v], a[rm.vscmg_gimbal_v]
    om_w, om_w_dot = v[rm.vscmg_wheel_v], a[rm.vscmg_wheel_v]
    U_s, U_t, U_g = _vscmg_axes_now(sim)
    (I_ws, _, _), (I_cs, I_ct, I_cg) = vs.I_w, vs.I_c

    h_O = U_g.T @ (I_cg * g_dot) + U_s.T @ (I_ws * om_w)                          # Eq. 64
    I_cw = I_cs * U_s.T @ U_s + I_ct * U_t.T @ U_t + I_cg * U_g.T @ U_g            # Eq. 65 - I_b
    I_dot = sum((I_cs - I_ct) * g_dot[i] * (np.outer(U_t[i], U_s[i]) + np.outer(U_s[i], U_t[i]))
                for i in range(4))
    h_O_dot = U_g.T @ (I_cg * g_ddot) + U_t.T @ (I_ws * g_dot * om_w) + U_s.T @ (I_ws * om_w_dot)
    m_b = -I_dot @ w - h_O_dot - np.cross(w, h_O)                                 # Eq. 66

    pin.rnea(sim.model, sim.data, q, v, a)
    m_react = np.zeros(3)
    for k in range(4):
        gid = sim.model.getJointId(f"vscmg_{k + 1}_gimbal")
        R_bg = sim.model.jointPlacements[gid].rotation @ pin.exp3(
            np.array([0.0, 0.0, q[sim.model.joints[gid].idx_q]]))
        f = sim.data.f[gid]
        assert np.linalg.norm(f.linear) < 1e-9          # massless units: a pure torque
        m_react -= R_bg @ f.angular
    assert np.linalg.norm(m_b) > 0.05                    # a real torque [N m]
    np.testing.assert_allclose(m_react + I_cw @ w_dot + np.cross(w, I_cw @ w), m_b,
                               atol=1e-9 * max(1.0, np.linalg.norm(m_b)) + 1e-10)


@pytest.mark.parametrize("body,point", [("link_5", [0.05, 0.0, 0.095]),
                                        ("link_2", [0.0, -0.07, 0.1]),
                                        ("base", [0.6, 0.2, -0.3])])
def test_scripted_force_is_J_transpose_F_at_its_point(body, point):
    force_w = np.array([-4.0, -10.0, -6.0])
    sim = make_sim(forces=[ScriptedForce("f", body, np.array(point), force_w, 0.0, 1.0)])
    model, data, q, v = sim.model, sim.data, sim.q, sim.v
    pin.forwardKinematics(model, data, q, v)
    fext = sim._external_wrenches(0.0, q, v)
    generalized = pin.rnea(model, data, q, v, np.zeros(model.nv)) - pin.rnea(
        model, data, q, v, np.zeros(model.nv), fext)                       # = J^T F
    # Independent answer: a frame at the point, its Jacobian in world-aligned axes.
    joint = sim.rm.body_joints[body]
    frame = model.addFrame(pin.Frame("probe", joint, 0, pin.SE3(np.eye(3), np.array(point)),
                                     pin.FrameType.OP_FRAME))
    data = model.createData()
    J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
    np.testing.assert_allclose(generalized, J[:3].T @ force_w, atol=1e-10)
