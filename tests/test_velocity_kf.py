"""The base-velocity Kalman filter (flight/velocity_kf.py): discretisation, robustness, consistency.

Independent answers: scipy's matrix exponential (Van Loan) for F, B and Q of
Eq. 75, the plant's truth for the Monte Carlo (shared with the attitude EKF's
tests, tests/estimation_data.py), and the plain camera differencing as the
baseline the filter must beat. Every figure quoted was measured with these seeds.
"""
from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
import yaml
from scipy.linalg import expm
from scipy.stats import chi2

from estimation_data import SENSORS, draw_biases, measure, monte_carlo, plant_trajectory, run_filters
from flight.attitude_ekf import AttitudeEKF, load_attitude_ekf, markov_factor
from flight.velocity_kf import (RateCorrector, VelocityKF, VelocityKFConfig, cold_prior,
                                load_velocity_kf)
from sim_bridge.config import CONFIG_DIR, ConfigError, Fields
from sim_bridge.rotations import skew

SHIPPED = load_velocity_kf()
#: The data-sheet prior: these tests draw the biases from it (estimation_data.draw_biases).
CFG = cold_prior(SHIPPED, SENSORS)
DT = 0.005
P_BT = np.array([1.1, -1.8, 0.3])
T_SETTLED = 3.0   # [s] start of the NEES and RMS window (see test_nees_inside_chi2_bounds)


def make(cfg: VelocityKFConfig = CFG, sensors=SENSORS) -> VelocityKF:
    return VelocityKF(cfg, sensors)


def ready_filter(cfg: VelocityKFConfig = CFG) -> VelocityKF:
    kf = make(cfg)
    w, a = np.array([0.01, -0.02, 0.015]), np.array([0.002, 0.0, -0.001])
    kf.predict(w, a, 0.0)
    assert kf.update(P_BT)
    for _ in range(67):
        kf.predict(w, a, DT)
    return kf


def continuous_model(kf: VelocityKF, omega, p, v):
    """Eq. 75 with the accelerometer bias, as dx/dt = A x + Bc a_m + G η (no ε)."""
    W = skew(omega)
    A = np.zeros((9, 9))
    A[0:3, 0:3], A[0:3, 3:6] = -W, -np.eye(3)
    A[3:6, 3:6], A[3:6, 6:9] = -W, -np.eye(3)
    Bc = np.zeros((9, 3))
    Bc[3:6] = np.eye(3)
    # noises: η_a on v̇ (-1), η_ba on ḃ, gyro error n on ṗ (-[p]^ n) and v̇ (-[v]^ n)
    G = np.zeros((9, 9))
    G[3:6, 0:3] = -np.eye(3)
    G[6:9, 3:6] = np.eye(3)
    G[0:3, 6:9], G[3:6, 6:9] = -skew(p), -skew(v)
    Qc = np.diag([kf.q_a] * 3 + [kf.q_ba] * 3 + [kf.q_omega] * 3)
    return A, Bc, G @ Qc @ G.T


def van_loan(A, Bc, Qc, dt):
    n = A.shape[0]
    M = np.zeros((n + 3, n + 3))
    M[:n, :n], M[:n, n:] = A, Bc
    E = expm(M * dt)
    C = expm(np.block([[-A, Qc], [np.zeros_like(A), A.T]]) * dt)
    return E[:n, :n], E[:n, n:], C[n:, n:].T @ C[:n, n:]


# ------------------------------------------------------------------ maths
@pytest.mark.parametrize("omega", [[0.0, 0.0, 0.0], [0.05, -0.1, 0.2], [1.5, -2.0, 0.7]])
def test_transition_is_the_exact_discretisation_of_eq_75(omega):
    """F, B against expm (Van Loan); Q in correlation units |ΔQ_ij| / sqrt(Q_ii Q_jj).

    F and B: 1e-13 (float rounding). Q neglects the rotation within a step in
    the bias terms and the gyro noise's path through v̇ into p: relative
    O(|ω| dt + dt |v| / |p|), asserted below twice that (1e-4 .. 2.6e-2 here;
    measured 4e-5, 9e-4, 1.4e-3 for the three rates).
    """
    kf = make()
    omega = np.array(omega)
    p, v = np.array([1.0, -2.0, 0.5]), np.array([0.01, 0.02, -0.005])
    F, B, Q = kf.transition(omega, DT, p, v)
    A, Bc, Qc = continuous_model(kf, omega, p, v)
    F_ref, B_ref, Q_ref = van_loan(A, Bc, Qc, DT)
    np.testing.assert_allclose(F[:9, :9], F_ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(B[:9], B_ref, rtol=0, atol=1e-13)
    d = np.sqrt(np.diag(Q_ref))
    neglected = np.linalg.norm(omega) * DT + DT * np.linalg.norm(v) / np.linalg.norm(p)
    assert np.max(np.abs(Q[:9, :9] - Q_ref) / np.outer(d, d)) < 2.0 * neglected


def test_predict_matches_a_direct_matrix_exponential_propagation():
    """One filterpy predict against x' = e^{A dt} x + ∫e^{As}ds Bc a, P' = F P F' + Q (Van Loan).

    The inputs are held (two equal samples, so the trapezoid is the sample);
    x' to 1e-14 m (measured 2e-16), P' to 1e-12 in correlation units
    (measured 2.5e-14): Q's approximation is far below P.
    """
    kf = ready_filter()
    kf.kf.x[3:6, 0] = [0.012, -0.006, 0.004]
    kf.kf.x[6:9, 0] = [0.002, 0.003, -0.001]
    x0, P0 = kf.kf.x[:9, 0].copy(), kf.kf.P[:9, :9].copy()
    omega, accel = np.array([0.03, -0.05, 0.02]), np.array([0.01, -0.02, 0.03])
    kf.predict(omega, accel, 0.0)                       # stores the sample, moves nothing
    np.testing.assert_array_equal(kf.kf.x[:9, 0], x0)
    kf.predict(omega, accel, DT)
    A, Bc, Qc = continuous_model(kf, omega, x0[0:3], x0[3:6])
    F, B, Q = van_loan(A, Bc, Qc, DT)
    np.testing.assert_allclose(kf.kf.x[:9, 0], F @ x0 + B @ accel, rtol=0, atol=1e-14)
    P_ref = F @ P0 @ F.T + Q
    d = np.sqrt(np.diag(P_ref))
    assert np.max(np.abs(kf.kf.P[:9, :9] - P_ref) / np.outer(d, d)) < 1e-12


def test_eq_77_step_counts_the_sensor_epochs_since_the_last_used_sample():
    """ε ← K^n ε with n = epochs elapsed: one after a normal interval, two after a rejected sample."""
    kf = ready_filter()
    K = markov_factor(SENSORS.camera["correlation_time"], SENSORS.camera["rate"])
    sigma2 = SENSORS.camera["sigma"] ** 2
    P_ee = kf.kf.P[9:12, 9:12].copy()
    for n, since in ((1, 0.335), (2, 0.665), (3, 1.0)):
        kf._since_sample = since
        _, P = kf._markov_step(kf.kf.x, kf.kf.P)
        np.testing.assert_allclose(P[9:12, 9:12], K ** (2 * n) * P_ee + (1 - K ** (2 * n)) * sigma2
                                   * np.eye(3), rtol=1e-12)


# ------------------------------------------------------------------ config
def test_shipped_config():
    kf = make(SHIPPED)
    assert SHIPPED.estimate_accel_bias and SHIPPED.camera_noise == "augment"
    assert kf.n == 12 and kf.gate == pytest.approx(21.108, abs=1e-3)
    # the prior is a commissioning calibration (freeflyer calibrate-accel-bias), tighter
    # than the cold start's σ = rms(b_a,0) = 0.003 of Table 3, and near b_a,0
    assert make().sigma_ba0 == pytest.approx(0.003)
    assert 0.0 < kf.sigma_ba0 < 0.2 * 0.003
    np.testing.assert_allclose(kf.b_a0, SENSORS.accelerometer["bias_initial"],
                               atol=3 * kf.sigma_ba0)
    assert kf.q_a == pytest.approx(9.81e-5 ** 2) and kf.q_ba == pytest.approx(6e-5 ** 2)
    assert make(dataclasses.replace(CFG, estimate_accel_bias=False, camera_noise="white")).n == 6


@pytest.mark.parametrize("numerics", ["python", "native"])
def test_initialisation_starts_from_the_configured_bias_prior(numerics):
    cfg = dataclasses.replace(CFG, accel_bias_prior=(0.001, -0.002, 0.0031),
                              accel_bias_prior_sigma=4e-4)
    kf = VelocityKF(cfg, SENSORS, numerics)
    kf.predict(np.zeros(3), np.zeros(3), 0.0)
    assert kf.update(P_BT)
    np.testing.assert_array_equal(kf.accel_bias, [0.001, -0.002, 0.0031])
    np.testing.assert_array_equal(kf.v_b, np.zeros(3))
    np.testing.assert_allclose(kf.P_full[kf.i_b, kf.i_b], 4e-4 ** 2 * np.eye(3), rtol=1e-15)


BAD = [
    ({"camera_noise": "pink"}, "velocity_kf.camera_noise: must be one of"),
    ({"estimate_accel_bias": "yes"}, "velocity_kf.estimate_accel_bias: must be true or false"),
    ({"initial_velocity_sigma": -1.0}, "velocity_kf.initial_velocity_sigma: must be > 0"),
    ({"gate_probability": 0.0}, "velocity_kf.gate_probability: must be > 0"),
    ({"max_specific_force": None}, "velocity_kf.max_specific_force: missing"),
    ({"process_noise": 1.0}, "velocity_kf.process_noise: unknown field (did you mean "
                             "'process_noise_scale'?)"),
]


@pytest.mark.parametrize("edit,message", BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_config_is_rejected_with_the_field_named(edit, message):
    doc = yaml.safe_load((CONFIG_DIR / "estimators.yaml").read_text())
    section = dict(doc["/**/velocity_kf"]["ros__parameters"]["velocity_kf"])
    section.update(edit)
    with pytest.raises(ConfigError, match=re.escape(message)):
        VelocityKFConfig.from_fields(Fields(section, "estimators.yaml", "velocity_kf"))


# ------------------------------------------------------- initialisation, robustness
def test_not_ready_until_the_first_camera_sample_then_initialised_from_it():
    kf = make()
    kf.predict(np.zeros(3), np.zeros(3), 0.0)
    kf.predict(np.zeros(3), np.array([0.1, 0.0, 0.0]), DT)
    assert not kf.ready and kf.p_bt is None and kf.v_b is None and kf.P is None
    assert not kf.update(np.array([1.0, np.nan, 0.0]))
    assert not kf.ready and kf.rejected["nonfinite"] == 1
    assert kf.update(P_BT)
    np.testing.assert_array_equal(kf.p_bt, P_BT)
    np.testing.assert_array_equal(kf.v_b, np.zeros(3))
    np.testing.assert_array_equal(kf.accel_bias, np.zeros(3))
    sigma2 = SENSORS.camera["sigma"] ** 2
    np.testing.assert_allclose(kf.P[0:3, 0:3], (sigma2 + 1e-8) * np.eye(3))
    np.testing.assert_allclose(kf.P[3:6, 3:6], 0.05 ** 2 * np.eye(3))
    np.testing.assert_allclose(kf.P_full[6:9, 6:9], 0.003 ** 2 * np.eye(3))
    np.testing.assert_allclose(kf.P_full[0:3, 9:12], -sigma2 * np.eye(3))      # p - z = -ε


def test_non_finite_or_absurd_predict_is_skipped_and_counted():
    kf = ready_filter()
    x, P = kf.kf.x.copy(), kf.kf.P.copy()
    kf.predict(np.array([np.nan, 0.0, 0.0]), np.zeros(3), DT)
    kf.predict(np.zeros(3), np.array([0.0, -np.inf, 0.0]), DT)
    kf.predict(np.zeros(3), np.array([0.0, 0.0, 1e6]), DT)
    kf.predict(np.zeros(3), np.zeros(3), float("inf"))
    assert kf.rejected["predict_nonfinite"] == 2 and kf.rejected["predict_out_of_range"] == 1
    assert kf.rejected["predict_bad_dt"] == 1
    np.testing.assert_array_equal(kf.kf.x, x)
    np.testing.assert_array_equal(kf.kf.P, P)


def test_wild_camera_outlier_is_gated_counted_and_leaves_the_state_unchanged():
    kf = ready_filter()
    x, P = kf.kf.x.copy(), kf.kf.P.copy()
    assert not kf.update(kf.p_bt + np.array([0.0, 0.5, 0.0]))    # 0.5 m: 29 σ of the innovation
    assert kf.rejected["gate"] == 1 and kf.last_nis > 40 * kf.gate
    np.testing.assert_array_equal(kf.kf.x, x)
    np.testing.assert_array_equal(kf.kf.P, P)
    assert not kf.update(np.array([np.inf, 0.0, 0.0]))
    assert not kf.update(np.zeros(2))
    assert kf.rejected["nonfinite"] == 1 and kf.rejected["bad_shape"] == 1
    assert kf.update(kf.p_bt + 0.002)                                    # a sane sample is used


def test_persistent_jump_reinitialises_p_bt_and_keeps_v_b():
    kf = ready_filter()
    kf.kf.x[3:6, 0] = v = np.array([0.01, 0.0, -0.01])
    n = CFG.max_consecutive_rejections
    jumped = kf.p_bt + np.array([0.3, 0.0, 0.0])
    assert [kf.update(jumped) for _ in range(n + 1)] == [False] * n + [True]
    assert kf.rejected["gate"] == n and kf.reinitialised == 1
    np.testing.assert_array_equal(kf.p_bt, jumped)
    np.testing.assert_array_equal(kf.v_b, v)
    np.testing.assert_allclose(kf.P[3:6, 3:6], 0.05 ** 2 * np.eye(3))


def test_garbage_in_never_gives_nan_out():
    kf = make()
    rng = np.random.default_rng(4)
    bad = [np.nan, np.inf, -np.inf, 1e308]
    for k in range(2000):
        w, a = rng.normal(0.0, 0.02, 3), rng.normal(0.0, 0.01, 3)
        if k % 5 == 2:
            (w if k % 2 else a)[k % 3] = bad[k % 4]
        kf.predict(w, a, 0.0 if k == 0 else DT)
        if k % 67 == 0:
            z = P_BT + rng.normal(0.0, 0.005, 3)
            if k % 201 == 0:
                z[1] = np.nan
            elif k % 134 == 0:
                z = z + 10.0
            kf.update(z)
        for out in (kf.p_bt, kf.v_b, kf.P, kf.accel_bias):
            assert out is None or np.all(np.isfinite(out))
    skipped = sum(kf.rejected[k] for k in ("predict_nonfinite", "predict_out_of_range"))
    assert kf.ready and skipped == sum(1 for k in range(2000) if k % 5 == 2)


# --------------------------------------------------------------- Monte Carlo
def nees_bounds(runs: int, n: int, p: float) -> tuple[float, float]:
    return chi2.ppf((1 - p) / 2, runs * n) / runs, chi2.ppf((1 + p) / 2, runs * n) / runs


@pytest.mark.parametrize("name,n", [("nees_vel", 6), ("nees_vel9", 9)])
def test_nees_inside_chi2_bounds(name, n):
    """20 seeded runs on the 20 s plant trajectory; n = 6 (p_bt, v_b) and n = 9 (with b_a).

    Window t >= 3 s: 9 camera samples = 3 Eq. 77 correlation times, once the
    initial v_b = 0 guess (σ 0.05 m/s, 3.5 times the true 0.014 m/s, so the
    first NEES are low by construction) has given way to the camera (σ_v
    0.05 -> 0.0045 m/s). Average NEES over the window inside the 95 % bounds
    (n = 6: [4.58, 7.61], measured 5.44; n = 9: [7.24, 10.95], measured 8.62)
    and every instant inside the 99.9 % bounds (n = 6: [3.77, 8.88], measured
    4.25 .. 7.95, 19 % of the instants outside the 95 % band; n = 9: [6.20,
    12.45], measured 6.67 .. 10.83, 11 % outside the 95 % band). The instants
    are correlated over seconds (v_b and b_a errors are slow), so with 20
    runs a fraction outside the 95 % band well above 5 % is ordinary (the
    seeds 5000-5019 give 2 %); hence 95 % on the window average, 99.9 % on
    every instant.
    """
    mc = monte_carlo()
    anees = getattr(mc, name).mean(axis=0)[mc.t >= T_SETTLED]
    runs = getattr(mc, name).shape[0]
    lo, hi = nees_bounds(runs, n, 0.95)
    assert lo < anees.mean() < hi
    lo3, hi3 = nees_bounds(runs, n, 0.999)
    assert lo3 < anees.min() and anees.max() < hi3
    assert all(r[1]["gate"] == 0 for r in mc.rejected)                 # no false rejections


def test_white_noise_treatment_of_eq_77_is_overconfident():
    """Negative control: R = σ² (white) on the correlated camera error fails the NEES test.

    8 runs, t >= 3 s: average NEES measured 19.6 against the 95 % upper bound 8.63.
    """
    mc = monte_carlo(runs=8, first_seed=3000, noise="white")
    anees = mc.nees_vel.mean(axis=0)[mc.t >= T_SETTLED]
    assert anees.mean() > 1.5 * nees_bounds(8, 6, 0.95)[1]


def test_velocity_error_is_several_times_below_camera_differencing():
    """v_b error RMS (every tick, t >= 3 s, 20 runs, 3 axes) against differencing the 3 Hz camera.

    Differencing successive samples, v = -Δz/Δt - ω̄ x z̄ (Eq. 75), compared
    with the true mean v_b over each interval, errs by σ sqrt(2 (1 - K)) / Δt
    = 0.0112 m/s (Eq. 77 with K = 0.72: correlated samples difference better
    than white ones; measured 0.0113). The filter: 0.00225 m/s, a factor 5.0
    (0.0040 m/s over 3-4 s, 0.0012-0.0013 m/s after 15 s: a factor 9), limited over
    20 s by the accelerometer bias it is still learning (σ_v falls from
    4.5e-3 at 3 s to 1.1e-3 m/s at 20 s). Asserted: a factor >= 4.
    """
    mc = monte_carlo()
    rms_kf = np.sqrt(np.mean(mc.err_v_b[:, mc.t >= T_SETTLED] ** 2))
    rms_diff = np.sqrt(np.mean(mc.err_v_diff[:, mc.diff_t >= T_SETTLED] ** 2))
    cam = SENSORS.camera
    K = markov_factor(cam["correlation_time"], cam["rate"])
    expected = cam["sigma"] * np.sqrt(2 * (1 - K)) / (201 / 3 * 0.005)
    assert rms_diff == pytest.approx(expected, rel=0.1)        # the baseline is what Eq. 77 says
    assert rms_diff / rms_kf >= 4.0


def test_accelerometer_bias_is_learnt():
    """b̂_a over the 20 runs at 20 s: RMS error under 0.15 of the prior σ 0.003 m/s².

    Measured 0.067 (0.88 at the start: the biases are drawn from the prior).
    """
    mc = monte_carlo()
    rms_end = np.sqrt(np.mean(mc.err_b_a[:, -1] ** 2))
    assert rms_end < 0.15 * 0.003


def test_without_the_bias_state_the_papers_filter_is_inconsistent():
    """The reason for estimate_accel_bias: with Table 3's b_a unmodelled, NEES and RMS blow up.

    Same run, same measurements (seed 300): NEES over t >= 3 s measured 424
    (bias off) against 4.0 (on); v_b RMS 7.7e-3 against 2.2e-3 m/s.
    """
    traj = plant_trajectory()
    run = measure(traj, 300, draw_biases(300))
    ekf_cfg = load_attitude_ekf()
    window = traj.t >= T_SETTLED
    out = {}
    for on in (True, False):
        kf = make(dataclasses.replace(CFG, estimate_accel_bias=on))
        o = run_filters(traj, run, AttitudeEKF(ekf_cfg, SENSORS), kf)
        out[on] = (o["nees_vel"][window].mean(), np.sqrt(np.mean(o["err_v_b"][window] ** 2)))
    assert out[False][0] > 20 * nees_bounds(1, 6, 0.95)[1]
    assert out[True][0] < nees_bounds(1, 6, 0.95)[1]
    assert out[False][1] > 2.5 * out[True][1]


def test_rate_corrector_subtracts_the_ekf_bias_of_the_previous_tick():
    """ω_b(k) = ω_m(k) - b̂(k-1) with b̂(k-1) recovered from the EKF's ω̂(k-1) (exact to
    rounding: 1e-18 rad/s); an invalid gyro sample or EKF rate keeps the last estimate."""
    rng = np.random.default_rng(7)
    gyro = rng.normal(0.0, 1e-3, (6, 3))
    bias = np.cumsum(rng.normal(0.0, 1e-7, (6, 3)), axis=0)     # the EKF's b̂ at each tick
    ekf_rate = gyro - bias
    rc = RateCorrector()
    assert np.array_equal(rc.correct(gyro[0]), gyro[0])          # no bias estimate yet: zero
    for k in range(1, 6):
        rc.file_ekf_rate(ekf_rate[k - 1])
        if k == 3:
            assert rc.correct(None) is None                      # invalid gyro sample
            continue
        expected = gyro[k] - (bias[k - 1] if k != 4 else bias[2])  # k = 4: b̂(2) kept
        assert np.allclose(rc.correct(gyro[k]), expected, rtol=0, atol=1e-18)
    rc.file_ekf_rate(None)                                       # a rejected EKF rate
    assert np.allclose(rc.bias, bias[4], rtol=0, atol=1e-18)
