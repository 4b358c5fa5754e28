"""Sensor noise statistics match config/sensors.yaml (Table 3, Eq. 74, Eq. 77).

Tolerances come from the sampling error of each estimate: the relative
standard error of a sample standard deviation over N independent samples is
1/sqrt(2N); tolerances are about 5 of those. For Eq. 77 the effective number
of samples is N (1 - K) / (1 + K).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim_bridge.clock import due
from sim_bridge.rotations import (euler_xyz_to_quat, quat_conjugate, quat_multiply,
                                  quat_to_euler_xyz, quat_to_matrix)
from sim_bridge.sensors import CorrelatedNoise, RandomWalkBias, SensorSuite, TrueSignals
from sim_bridge.schema import load_sensors

CFG = load_sensors()
DT = 0.005


def still(q_tb=np.array([0.0, 0.0, 0.0, 1.0]), p=np.zeros(3)) -> TrueSignals:
    z = np.zeros(3)
    return TrueSignals(q_tb, p, z, z, np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(4),
                       np.zeros(4), np.zeros(4), np.full(4, 150.0))


def test_gyro_white_noise_density_is_discretised_as_sigma_over_sqrt_dt():
    g = CFG.gyro
    n = 60_000
    rw = RandomWalkBias(g["sigma_noise"], 0.0, np.zeros(3), DT, np.random.default_rng(1),
                        np.random.default_rng(2))
    y = np.array([rw.measure(np.zeros(3)) for _ in range(n)])
    expected = g["sigma_noise"] / np.sqrt(DT)
    assert np.allclose(y.std(axis=0), expected, rtol=5 / np.sqrt(2 * n))


@pytest.mark.parametrize("name", ["gyro", "accelerometer"])
def test_bias_random_walk_grows_as_sigma_b_sqrt_t(name):
    c = CFG.gyro if name == "gyro" else CFG.accelerometer
    n = 40_000
    rw = RandomWalkBias(0.0, c["sigma_bias"], c["bias_initial"], DT, np.random.default_rng(3),
                        np.random.default_rng(4))
    biases = []
    for _ in range(n):
        biases.append(rw.bias.copy())
        rw.measure(np.zeros(3))
    b = np.array(biases)
    assert np.allclose(b[0], c["bias_initial"])
    steps = np.diff(b, axis=0)
    assert np.allclose(steps.std(axis=0), c["sigma_bias"] * np.sqrt(DT), rtol=5 / np.sqrt(2 * n))
    # Var(b(t) - b(0)) = sigma_b^2 t, over 200 independent 1 s windows (~10 % sampling error).
    windows = b[::200][1:] - b[::200][:-1]
    assert np.allclose(windows.std(axis=0).mean(), c["sigma_bias"] * np.sqrt(1.0), rtol=0.2)


def test_eq_77_noise_has_sigma_and_decays_with_the_correlation_time():
    st = CFG.star_tracker
    n = 60_000
    noise = CorrelatedNoise(st["sigma"], st["rate"], st["correlation_time"], 3,
                            np.random.default_rng(5))
    e = np.array([noise.sample() for _ in range(n)])[:, 0]
    K = np.exp(-1.0 / (st["rate"] * st["correlation_time"]))
    n_eff = n * (1 - K) / (1 + K)
    assert e.std() == pytest.approx(st["sigma"], rel=5 / np.sqrt(2 * n_eff))
    e = e - e.mean()
    acf = [np.dot(e[:-lag], e[lag:]) / np.dot(e, e) for lag in (1, 3, 6)]
    # lag L samples = L / f_a seconds: correlation exp(-L / (f_a T)); ACF error ~ 1/sqrt(n_eff)
    for lag, value in zip((1, 3, 6), acf):
        assert value == pytest.approx(K ** lag, abs=5 / np.sqrt(n_eff))
    assert acf[1] == pytest.approx(np.exp(-1.0), abs=0.03)   # T = 1 s = 3 samples at 3 Hz


def test_per_sample_sensors_and_uniform_torque_noise():
    suite = SensorSuite(CFG, seed=11, control_rate=200.0)
    n = 20_000
    samples = [suite.sample(k * 5_000_000, still()) for k in range(n)]
    q = np.array([m.q_m for m in samples])
    qd = np.array([m.qd_m for m in samples])
    tau = np.array([m.tau_m for m in samples])
    tol = 5 / np.sqrt(2 * n * 7)
    assert q.std() == pytest.approx(CFG.encoders["sigma"], rel=tol)
    assert qd.std() == pytest.approx(CFG.joint_velocity["sigma"], rel=tol)
    sigma_tau = CFG.joint_torque["sigma"]
    assert tau.std() == pytest.approx(sigma_tau, rel=tol)
    assert np.abs(tau).max() <= np.sqrt(3) * sigma_tau             # uniform: bounded
    kurtosis = np.mean(tau ** 4) / np.mean(tau ** 2) ** 2
    assert kurtosis == pytest.approx(1.8, abs=0.05)                # uniform, not Gaussian (3)
    st = [m.star_tracker is not None for m in samples[:401]]
    assert [k for k, s in enumerate(st) if s] == [0, 67, 134, 200, 267, 334, 400]


def test_star_tracker_error_is_on_the_euler_angles_and_camera_sees_the_target():
    q_tb = euler_xyz_to_quat(np.array([0.3, -0.2, 1.1]))
    p = np.array([1.0, -2.0, 0.5])
    suite = SensorSuite(CFG, seed=2, control_rate=200.0)
    errs, cams = [], []
    due_ticks = [k for k in range(200 * 1000) if due(k * 5_000_000, 3.0, 5_000_000)]
    for k in due_ticks[:3000]:             # only the ticks where the 3 Hz sensors sample
        m = suite.sample(k * 5_000_000, still(q_tb, p))
        errs.append(quat_to_euler_xyz(quat_multiply(quat_conjugate(q_tb), m.star_tracker)))
        cams.append(m.camera)
    errs, cams = np.array(errs), np.array(cams)
    K = np.exp(-1.0 / (3.0 * CFG.star_tracker["correlation_time"]))
    tol = 5 / np.sqrt(2 * 3000 * (1 - K) / (1 + K))
    assert np.allclose(errs.std(axis=0), CFG.star_tracker["sigma"], rtol=tol)
    p_bt = quat_to_matrix(q_tb).T @ (-p)
    assert np.allclose(cams.mean(axis=0), p_bt, atol=5 * CFG.camera["sigma"] / np.sqrt(300))
    assert np.allclose(cams.std(axis=0), CFG.camera["sigma"], rtol=tol)


def test_one_seed_reproduces_a_run_and_streams_are_independent():
    a = SensorSuite(CFG, seed=7, control_rate=200.0)
    b = SensorSuite(CFG, seed=7, control_rate=200.0)
    louder = dataclasses.replace(CFG, encoders={"sigma": 1e-3})
    c = SensorSuite(louder, seed=7, control_rate=200.0)
    for k in range(300):
        ma, mb, mc = (s.sample(k * 5_000_000, still()) for s in (a, b, c))
        assert np.array_equal(ma.omega_m, mb.omega_m) and np.array_equal(ma.q_m, mb.q_m)
        assert np.array_equal(ma.omega_m, mc.omega_m)      # encoder change leaves the gyro as is
        assert np.array_equal(ma.tau_m, mc.tau_m)
    other = SensorSuite(CFG, seed=8, control_rate=200.0).sample(0, still())
    assert not np.array_equal(other.omega_m, SensorSuite(CFG, 7, 200.0).sample(0, still()).omega_m)
