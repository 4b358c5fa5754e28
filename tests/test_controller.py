"""Controller + allocator closed on the exact plant (no DDS, exact state): Sect. V.B behaviour.

The loop is the flight software's, with the truth standing in for the
estimates: PlantSim truth -> Controller -> Allocator (Eq. 11, PWM thrusters,
VSCMG steering) -> PlantSim commands. Thrusters are real (PWM, delay,
rise/fall, dead-zone) and the VSCMG gimbals have their servo lag.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flight.allocation import Allocator, load_steering
from flight.controller import Controller, ControllerInputs, load_controller
from flight.dynamics import FlightDynamics
from flight.reaction import Mode
from sim_bridge.config import CONFIG_DIR
from sim_bridge.plant import PlantSim
from sim_bridge.rotations import quat_to_matrix, quat_to_rotvec, attitude_error
from sim_bridge.schema import (ControllerScenario, Manoeuvre, load_actuators,
                               load_plant, load_robot, load_scenario)

ROBOT, ACT, PLANT = load_robot(), load_actuators(), load_plant()
BASE = load_scenario(CONFIG_DIR / "scenarios" / "observer_validation.yaml")


def run(scenario, duration, contact_flag=lambda t: False):
    sim = PlantSim(ROBOT, ACT, dataclasses.replace(scenario, duration=duration), PLANT)
    dyn = FlightDynamics(ROBOT, ACT.vscmg)
    ctrl = Controller(load_controller(scenario.controller), dyn, scenario.controller)
    alloc = Allocator(ACT, load_steering(), dyn)
    log = []
    while not sim.finished:
        tr = sim.truth()
        R = quat_to_matrix(tr.q[3:7])
        u = ControllerInputs(t=tr.t, q_tb=tr.q[3:7], p_bt_b=-R.T @ tr.q[0:3], v_b=tr.v[0:3],
                             omega_b=tr.v[3:6], q=tr.q[7:14], qd=tr.v[6:13],
                             contact=contact_flag(tr.t), f_ext_t_hat=np.zeros(3),
                             tau_ext_star_hat=np.zeros(7))
        out = ctrl.step(u)
        cmd = alloc.allocate(R, out.f_t, out.m_star, tr.v[3:6], tr.gimbal_angles, tr.wheel_speeds,
                             period_start=sim.tick % sim.pwm_ticks == 0)
        sim.commands.joint_torques = cmd.joint_torques
        sim.commands.gimbal_rates = cmd.gimbal_rates
        sim.commands.wheel_accelerations = cmd.wheel_accelerations
        sim.commands.thruster_on_times = cmd.thruster_on_times
        ee = ctrl._ee_pose_jacobian(u, R, tr.q[0:3])[0]
        log.append((tr.t, tr.com_w.copy(), quat_to_rotvec(attitude_error(ctrl.q_tb_d, tr.q[3:7])),
                    tr.q[7:14] - ctrl.q_d, ee, out.mode))
        sim.step()
    return log


def test_hold_drives_an_initial_disturbance_to_zero():
    """Initial base and joint rates: the errors decay back to zero (Eq. 38 is ISS, u = 0)."""
    sc = dataclasses.replace(BASE, forces=(), initial=dataclasses.replace(
        BASE.initial, base_angular_velocity=np.array([0.01, -0.01, 0.005]),
        joint_velocities=np.array([0.05, -0.05, 0.05, 0.05, 0.1, 0.1, 0.1])))
    log = run(sc, 12.0)
    com0 = log[0][1]
    att = np.array([np.linalg.norm(e[2]) for e in log])
    joints = np.array([np.abs(e[3]).max() for e in log])
    com = np.array([np.linalg.norm(e[1] - com0) for e in log])
    assert att.max() > 1e-3 and joints.max() > 2e-3          # the disturbance was real
    # Back near zero at the end (residual ~ thruster PWM quantisation):
    assert att[-1] < 0.05 * att.max() and joints[-1] < 0.05 * joints.max()
    assert com.max() < 5e-3                                   # CoM held within 5 mm


def test_bounded_disturbance_bounded_error_then_back_to_zero():
    """The paper's validation force for 1 s: errors stay bounded, then return (ISS, Sect. V.B)."""
    log = run(BASE, 10.0)
    t = np.array([e[0] for e in log])
    com0 = log[0][1]
    com = np.array([np.linalg.norm(e[1] - com0) for e in log])
    joints = np.array([np.abs(e[3]).max() for e in log])
    during = (t > 1.5) & (t < 2.5)
    assert com[during].max() > 1e-3                           # the force moved the robot
    assert com.max() < 0.1 and joints.max() < 0.3             # bounded (k_c = 100 N/m, 12 N)
    assert com[-1] < 0.25 * com.max() and joints[-1] < 0.25 * joints.max()


def test_nominal_manoeuvre_moves_the_end_effector_along_y():
    man = Manoeuvre(axis=np.array([0.0, 1.0, 0.0]), distance=0.15, peak_speed=0.05,
                    acceleration=0.05, start=0.5)
    sc = dataclasses.replace(BASE, forces=(), controller=ControllerScenario(
        "NOMINAL", reaction_enabled=True, manoeuvre=man))
    log = run(sc, 6.5)
    ee0, ee1 = log[0][4], log[-1][4]
    moved = ee1 - ee0
    assert moved[1] == pytest.approx(0.15, abs=0.015)          # 10 % of the distance
    assert abs(moved[0]) < 0.02 and abs(moved[2]) < 0.02
    assert np.linalg.norm(log[-1][1] - log[0][1]) < 0.01       # CoM held
    assert max(np.linalg.norm(e[2]) for e in log) < 0.01        # attitude held [rad]
    assert all(e[5] is Mode.NOMINAL for e in log)


def test_reaction_holds_the_detection_pose_until_the_force_is_isolated():
    """Eq. 59-60 use the positions at the detection time and the first isolated estimate."""
    sc = dataclasses.replace(BASE, forces=(), controller=ControllerScenario(
        "NOMINAL", reaction_enabled=True, manoeuvre=None))
    dyn = FlightDynamics(ROBOT, ACT.vscmg)
    ctrl = Controller(load_controller(sc.controller), dyn, sc.controller)
    q0 = sc.initial.joint_positions
    base = dict(q_tb=np.array([0, 0, 0, 1.0]), p_bt_b=np.array([0.0, 0.0, 0.0]),
                v_b=np.zeros(3), omega_b=np.zeros(3), qd=np.zeros(7),
                tau_ext_star_hat=np.array([1.0, 0, 0.5, 0, 0, 0, 0]))
    ctrl.step(ControllerInputs(t=0.0, q=q0, contact=False, f_ext_t_hat=np.zeros(3), **base))
    # Detected, not yet isolated (a slow Eq. 20a guess pointing the wrong way): hold.
    out = ctrl.step(ControllerInputs(t=1.0, q=q0, contact=True, f_ext_t_hat=np.array([0, 5.0, 0]),
                                     **base))
    assert out.mode is Mode.REACTION and ctrl.detection_time == 1.0
    p_td = out.p_tc_d.copy()
    np.testing.assert_allclose(out.q_d, q0)
    # Isolated two ticks later while the arm has moved on: positions at detection, new force.
    moved = q0 + 0.01
    out = ctrl.step(ControllerInputs(t=1.01, q=moved, contact=True, contact_isolated=True,
                                     f_ext_t_hat=np.array([0, -3.0, 4.0]), **base))
    np.testing.assert_allclose(out.p_tc_d, p_td + 0.6 * np.array([0, -0.6, 0.8]), atol=1e-12)
    assert np.linalg.norm(out.q_d - q0) == pytest.approx(0.26)
    later = ctrl.step(ControllerInputs(t=1.02, q=moved, contact=True, contact_isolated=True,
                                       f_ext_t_hat=np.array([5.0, 0, 0]), **base))
    np.testing.assert_allclose(later.p_tc_d, out.p_tc_d)        # frozen once
