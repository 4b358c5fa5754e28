"""Reaction controller (Eq. 35-37), escape set points (Eq. 59-61), profile and mode logic."""
from __future__ import annotations

import numpy as np
import pytest

from flight.reaction import (Mode, ModeConfig, ModeLogic, ReactionGains, TrapezoidProfile,
                             escape_setpoints, reaction_control, tau_ext_hat)
from sim_bridge.rotations import rotvec_to_quat

GAINS = ReactionGains(100.0, 250.0, 750.0, 300.0, np.array([70.0] * 4 + [1.0, 1.0, 0.2]),
                      np.array([10.5] * 4 + [0.7, 0.7, 0.04]))


def test_zero_error_at_rest_gives_zero_command():
    f_t, m_star = reaction_control(GAINS, np.zeros(3), np.zeros(3), np.array([0, 0, 0, 1.0]),
                                   np.zeros(3), np.zeros(7), np.zeros(7))
    assert np.all(f_t == 0) and np.all(m_star == 0)


def test_small_attitude_error_gives_a_restoring_torque_k_eps_times_angle():
    angle = np.array([0.01, -0.02, 0.005])                     # [rad], body frame
    _, m_star = reaction_control(GAINS, np.zeros(3), np.zeros(3), rotvec_to_quat(angle),
                                 np.zeros(3), np.zeros(7), np.zeros(7))
    # 2 eps ~ angle for small angles, J ~ E: m_c ~ -k_eps angle (to 1e-4 relative, O(angle^2)).
    np.testing.assert_allclose(m_star[:3], -750.0 * angle, rtol=1e-3)


def test_large_attitude_error_torque_stays_along_the_error_axis():
    axis = np.array([1.0, 2.0, -1.0]) / np.sqrt(6.0)
    q_err = rotvec_to_quat(2.5 * axis)
    _, m_star = reaction_control(GAINS, np.zeros(3), np.zeros(3), q_err, np.zeros(3),
                                 np.zeros(7), np.zeros(7))
    assert np.allclose(np.cross(m_star[:3], axis), 0.0, atol=1e-12) and m_star[:3] @ axis < 0


def test_joint_and_com_terms_are_spring_dampers_with_the_papers_gains():
    f_t, m_star = reaction_control(GAINS, np.array([0.1, 0, 0]), np.array([0, 0.2, 0]),
                                   np.array([0, 0, 0, 1.0]), np.zeros(3), np.full(7, 0.1),
                                   np.full(7, -0.2))
    assert np.allclose(f_t, [-10.0, -50.0, 0.0])
    assert np.allclose(m_star[3:], -GAINS.k_q * 0.1 + GAINS.d_q * 0.2)


def test_escape_setpoints_follow_the_force_and_handle_zero():
    p_d, q_d = escape_setpoints(np.array([1.0, 2.0, 3.0]), np.zeros(7), np.array([0, -3.0, 4.0]),
                                np.array([1.0, 0, -1.0, 0, 0, 0, 0]), 0.6, 0.26)
    assert np.allclose(p_d, [1.0, 2.0 - 0.36, 3.0 + 0.48])
    assert np.allclose(q_d, 0.26 * np.array([1, 0, -1, 0, 0, 0, 0]) / np.sqrt(2))
    p_d, q_d = escape_setpoints(np.ones(3), np.ones(7), np.zeros(3), np.zeros(7), 0.6, 0.26)
    assert np.all(p_d == 1.0) and np.all(q_d == 1.0)


def test_eq_61_adds_the_base_force_projection():
    rng = np.random.default_rng(1)
    J_v_bar, R = rng.normal(size=(3, 7)), np.linalg.qr(rng.normal(size=(3, 3)))[0]
    f = rng.normal(size=3)
    assert np.allclose(tau_ext_hat(np.zeros(7), J_v_bar, R, f), J_v_bar.T @ R.T @ f)


@pytest.mark.parametrize("distance,v,a", [(0.3, 0.05, 0.02), (0.01, 0.05, 0.02)])
def test_trapezoid_reaches_the_distance_with_bounded_speed(distance, v, a):
    prof = TrapezoidProfile(start=1.0, distance=distance, peak_speed=v, acceleration=a)
    t = np.linspace(0.0, 1.0 + prof.duration + 1.0, 20001)
    s, sd = np.array([prof(tk) for tk in t]).T
    assert s[0] == 0.0 and s[-1] == pytest.approx(distance)
    assert sd.max() <= v + 1e-12 and np.all(np.diff(s) >= -1e-15)
    # s is the integral of s_dot (trapezoid rule, step 1e-4 s relative to a >= 1 s profile)
    assert np.trapezoid(sd, t) == pytest.approx(distance, rel=1e-4)
    assert np.max(np.abs(np.diff(sd))) <= a * (t[1] - t[0]) * 1.0001


def test_mode_logic_nominal_reaction_hold_and_safe():
    logic = ModeLogic(ModeConfig(True, clear_time=0.5, settle_position=0.01, settle_joints=0.01,
                                 settle_speed=0.001))
    assert logic.step(0.0, contact=False, inputs_ok=True, settled=True) == (Mode.NOMINAL, False)
    assert logic.step(1.0, contact=True, inputs_ok=True, settled=False) == (Mode.REACTION, True)
    assert logic.step(1.2, False, True, settled=True)[0] is Mode.REACTION     # not clear long enough
    assert logic.step(1.5, True, True, True)[0] is Mode.REACTION              # contact again
    assert logic.step(1.6, False, True, False)[0] is Mode.REACTION
    assert logic.step(2.2, False, True, False)[0] is Mode.REACTION            # clear, not settled
    assert logic.step(2.3, False, True, True) == (Mode.HOLD, True)
    assert logic.step(2.4, False, inputs_ok=False, settled=True) == (Mode.SAFE, True)
    assert not logic.request("NOMINAL", inputs_ok=False)                   # not while unhealthy
    assert logic.step(2.5, False, True, True)[0] is Mode.SAFE                 # stays until asked
    assert logic.request("HOLD", inputs_ok=True) and logic.mode is Mode.HOLD
    assert not logic.request("REACTION", inputs_ok=True) and not logic.request("FLY", True)


def test_reaction_disabled_keeps_nominal():
    logic = ModeLogic(ModeConfig(False, 0.5, 0.01, 0.01, 0.001))
    assert logic.step(1.0, contact=True, inputs_ok=True, settled=False)[0] is Mode.NOMINAL
