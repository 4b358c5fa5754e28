"""Allocation: thrusters reproduce the base force (never pulling), VSCMG steering gives m_b."""
from __future__ import annotations

import numpy as np
import pytest

from flight.allocation import SteeringConfig, ThrusterAllocator, VscmgSteering
from sim_bridge.config import CONFIG_DIR, load_section
from sim_bridge.schema import load_actuators
from sim_bridge.thrusters import ThrusterCluster

ACT = load_actuators()
STEERING = SteeringConfig.from_fields(
    load_section(CONFIG_DIR / "allocator.yaml", "allocator").sub("steering"))
RNG = np.random.default_rng(42)


@pytest.mark.parametrize("f_b", list(RNG.uniform(-3.5, 3.5, size=(20, 3))))
def test_thrusters_give_the_force_with_zero_torque_and_no_negative_thrust(f_b):
    alloc = ThrusterAllocator(ACT.thrusters)
    u = alloc.forces(f_b)
    assert np.all(u >= 0.0) and u.max() <= ACT.thrusters.f_max
    np.testing.assert_allclose(alloc.A @ u, np.concatenate([f_b, np.zeros(3)]), atol=1e-9)


def test_saturation_keeps_the_force_direction():
    alloc = ThrusterAllocator(ACT.thrusters)
    f_b = np.array([30.0, -12.0, 5.0])              # beyond 2 x 4 N per axis
    achieved = alloc.A[:3] @ alloc.forces(f_b)
    assert alloc.forces(f_b).max() == pytest.approx(ACT.thrusters.f_max)
    assert np.allclose(np.cross(achieved, f_b), 0.0, atol=1e-9) and achieved @ f_b > 0


def test_pwm_mean_force_over_a_period_matches_the_request():
    """The plant's thrusters deliver the allocated mean force up to their non-idealities.

    Per fired thruster the impulse differs from f_max t_on by f_max (tau_fall - tau_rise)
    (1 - exp(-t_on/tau_rise)) <= 4 N x 1.5 ms = 6 mN s, i.e. 0.12 N of mean force over 50 ms.
    """
    th = ACT.thrusters
    alloc = ThrusterAllocator(th)
    f_b = np.array([1.2, -2.5, 0.8])                 # every thrust above the dead-zone
    cluster = ThrusterCluster(th)
    cluster.latch(0.0, alloc.on_times(f_b))
    dt = 1e-5
    impulse = sum(cluster.force_map @ cluster.forces(t) * dt
                  for t in np.arange(0.0, th.pwm_period + 0.03, dt))
    per_thruster = th.f_max * (th.tau_fall - th.tau_rise) / th.pwm_period
    assert np.all(np.abs(impulse / th.pwm_period - f_b) <= 2 * per_thruster + 1e-3)


@pytest.mark.parametrize("seed", range(5))
def test_steering_law_produces_the_requested_torque(seed):
    rng = np.random.default_rng(seed)
    steer = VscmgSteering(ACT.vscmg, STEERING)
    m_b = rng.normal(0.0, 0.5, 3)                                     # [N m]
    omega_b = rng.normal(0.0, 0.01, 3)
    gamma, omega_w = rng.uniform(-1.0, 1.0, 4), rng.uniform(140.0, 160.0, 4)
    g_dot, w_dot = steer.commands(m_b, omega_b, gamma, omega_w)
    # Eq. 66 (no gimbal acceleration) of the commands gives m_b up to the SR damping: the
    # damped least-squares residual is lambda (G Wt G^T + lambda E)^-1 rhs, so its norm is at
    # most lambda / (lambda_min + lambda) |rhs| (and ~0 away from singularities).
    G = steer.G(omega_b, gamma, omega_w)
    GWG = G @ steer.Wt @ G.T
    lam = STEERING.sr_lambda0 * np.exp(-STEERING.sr_mu * np.linalg.det(GWG))
    U_s, _ = steer.axes(gamma)
    rhs = m_b + np.cross(omega_b, U_s @ (ACT.vscmg.I_w[0] * omega_w))
    bound = lam / (np.linalg.eigvalsh(GWG)[0] + lam) * np.linalg.norm(rhs) + 1e-12
    error = steer.torque(g_dot, w_dot, omega_b, gamma, omega_w) - m_b
    assert np.linalg.norm(error) <= bound
    assert np.abs(g_dot).max() < ACT.vscmg.max_gimbal_rate


def test_singularity_robust_inverse_stays_bounded_near_a_singularity():
    steer = VscmgSteering(ACT.vscmg, STEERING)
    omega_w, zero = np.full(4, 150.0), np.zeros(3)

    def det(gamma):
        G = steer.G(zero, gamma, omega_w)
        return np.linalg.det(G @ steer.Wt @ G.T)

    # Search a grid of symmetric gimbal patterns for the most singular one.
    grid = np.linspace(-np.pi, np.pi, 73)
    gamma = min((np.array([a, b, a, b]) for a in grid for b in grid), key=det)
    assert det(gamma) < 1e-3 * det(np.zeros(4))            # really near a singularity
    g_dot, w_dot = steer.commands(np.array([0.3, -0.2, 0.4]), zero, gamma, omega_w)
    assert np.all(np.isfinite(g_dot)) and np.all(np.isfinite(w_dot))
    assert np.abs(g_dot).max() <= ACT.vscmg.max_gimbal_rate
