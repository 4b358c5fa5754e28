"""The attitude MEKF (flight/attitude_ekf.py): maths, robustness, consistency, bias convergence.

Independent answers: scipy's matrix exponential for the closed-form rotation
integrals, scipy's chi-square quantile for the gate, a filterpy
``KalmanFilter`` on the linear error-state model for the MEKF itself, and the
truth of the plant and of the SensorSuite (its ``gyro_bias``) for the Monte
Carlo. Every figure quoted in a docstring was measured with the seeds below.
"""
from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy.linalg import expm
from scipy.stats import chi2

from estimation_data import SENSORS, constant_rate_samples, monte_carlo
from flight.attitude_ekf import (AttitudeEKF, AttitudeEKFConfig, chi2_quantile,
                                 load_attitude_ekf, markov_factor, rotation_integrals)
from sim_bridge.config import CONFIG_DIR, ConfigError, Fields
from sim_bridge.rotations import (quat_conjugate, quat_multiply, quat_to_rotvec, rotvec_to_quat,
                                  skew)

CFG = load_attitude_ekf()
DT = 0.005
Q0 = np.array([0.1, -0.2, 0.3, 0.927362]) / np.linalg.norm([0.1, -0.2, 0.3, 0.927362])
T_SETTLED = 3.0   # [s] start of the NEES window (see test_nees_inside_chi2_bounds)


def make(cfg: AttitudeEKFConfig = CFG, sensors=SENSORS) -> AttitudeEKF:
    return AttitudeEKF(cfg, sensors)


def ready_filter(cfg: AttitudeEKFConfig = CFG) -> AttitudeEKF:
    ekf = make(cfg)
    ekf.predict(np.array([1e-3, -2e-3, 5e-4]), 0.0)
    assert ekf.update(Q0)
    for _ in range(60):
        ekf.predict(np.array([1e-3, -2e-3, 5e-4]), DT)
    return ekf


def snapshot(ekf: AttitudeEKF):
    return ekf._q_tb.copy(), ekf._b.copy(), ekf._eps.copy(), ekf._P.copy()


# ------------------------------------------------------------------ maths
@pytest.mark.parametrize("theta", [0.0, 1e-9, 1e-4, 0.005, 0.05, 0.0999, 0.1001, 0.7, 3.0])
def test_rotation_integrals_match_the_matrix_exponential(theta):
    """R, Γ1, Γ2 against expm of M = [[-Ω, I, 0], [0, 0, I], [0, 0, 0]] dt, on both branches.

    exp(M dt) = [[R, Γ1, dt Γ1 - Γ2], ...]; 1e-14 absolute on blocks of size <= 1 is
    float rounding in expm and in the closed forms (measured < 3e-15).
    """
    axis = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    dt = 0.3
    omega = axis * theta / dt
    M = np.zeros((9, 9))
    M[0:3, 0:3] = -skew(omega)
    M[0:3, 3:6] = M[3:6, 6:9] = np.eye(3)
    E = expm(M * dt)
    R, G1, G2 = rotation_integrals(omega, dt)
    np.testing.assert_allclose(R, E[0:3, 0:3], rtol=0, atol=1e-14)
    np.testing.assert_allclose(G1, E[0:3, 3:6], rtol=0, atol=1e-14)
    np.testing.assert_allclose(G2, dt * E[0:3, 3:6] - E[0:3, 6:9], rtol=0, atol=1e-14)
    np.testing.assert_allclose(R @ R.T, np.eye(3), rtol=0, atol=1e-14)


@pytest.mark.parametrize("p,dof", [(0.9999, 3), (0.99, 3), (0.5, 3), (0.95, 6), (0.999, 1)])
def test_gate_quantile_matches_scipy(p, dof):
    assert chi2_quantile(p, dof) == pytest.approx(chi2.ppf(p, dof), abs=1e-9)


def test_shipped_config_and_derived_constants():
    ekf = make()
    assert CFG.star_tracker_noise == "augment"
    assert ekf.gate == pytest.approx(21.108, abs=1e-3)             # chi2.ppf(0.9999, 3)
    assert ekf.K_st == pytest.approx(np.exp(-1.0 / 3.0))            # Eq. 77, 3 Hz, T = 1 s
    assert ekf.sigma_b0 == pytest.approx(0.0017 / 3600.0, rel=1e-4)  # Table 3 b_omega,0
    assert ekf.q_omega == pytest.approx(SENSORS.gyro["sigma_noise"] ** 2)
    inflated = make(dataclasses.replace(CFG, star_tracker_noise="inflate"))
    K = inflated.K_st
    assert inflated.R[0, 0] == pytest.approx(1.04e-4 ** 2 * (1 + K) / (1 - K) + 1e-12)


BAD = [
    ({"star_tracker_noise": "colored"}, "attitude_ekf.star_tracker_noise: must be one of"),
    ({"gate_probability": 1.0}, "attitude_ekf.gate_probability: must be < 1"),
    ({"bias_prior_scale": 0.0}, "attitude_ekf.bias_prior_scale: must be > 0"),
    ({"max_consecutive_rejections": 0}, "attitude_ekf.max_consecutive_rejections: must be >= 1"),
    ({"gate_probabilty": 0.99},
     "attitude_ekf.gate_probabilty: unknown field (did you mean 'gate_probability'?)"),
    ({"measurement_noise_floor": None}, "attitude_ekf.measurement_noise_floor: missing"),
]


@pytest.mark.parametrize("edit,message", BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_config_is_rejected_with_the_field_named(edit, message):
    import yaml
    doc = yaml.safe_load((CONFIG_DIR / "estimators.yaml").read_text())
    section = dict(doc["/**/attitude_ekf"]["ros__parameters"]["attitude_ekf"])
    section.update(edit)
    with pytest.raises(ConfigError, match=re.escape(message)):
        AttitudeEKFConfig.from_fields(Fields(section, "estimators.yaml", "attitude_ekf"))


def test_zero_bias_prior_fails_at_start_up():
    zero = dataclasses.replace(SENSORS, gyro={**SENSORS.gyro, "bias_initial": np.zeros(3)})
    with pytest.raises(ConfigError, match="bias_initial"):
        AttitudeEKF(CFG, zero)


# ------------------------------------------------------- initialisation, robustness
def test_not_ready_until_the_first_star_tracker_sample_then_initialised_from_it():
    ekf = make()
    ekf.predict(np.array([0.01, 0.0, 0.0]), 0.0)
    ekf.predict(np.array([0.01, 0.0, 0.0]), DT)
    assert not ekf.ready
    assert ekf.q is None and ekf.omega is None and ekf.bias is None and ekf.P is None
    assert not ekf.update(np.array([np.nan, 0.0, 0.0, 1.0]))           # not usable for init
    assert not ekf.ready and ekf.rejected["nonfinite"] == 1
    assert ekf.update(-Q0)                                             # either sign
    assert ekf.ready
    np.testing.assert_allclose(ekf.q, Q0, atol=1e-15)
    np.testing.assert_array_equal(ekf.bias, np.zeros(3))
    np.testing.assert_allclose(ekf.omega, [0.01, 0.0, 0.0])
    sigma_b0 = 0.0017 / 3600.0
    np.testing.assert_allclose(ekf.P[3:6, 3:6], sigma_b0 ** 2 * np.eye(3), rtol=1e-4)
    np.testing.assert_allclose(ekf.P[0:3, 0:3], (1.04e-4 ** 2 + 1e-12) * np.eye(3))
    np.testing.assert_allclose(ekf.P_full[0:3, 6:9], -1.04e-4 ** 2 * np.eye(3))   # δθ = -ε


def test_non_finite_or_absurd_predict_is_skipped_and_counted():
    ekf = ready_filter()
    before = snapshot(ekf)
    ekf.predict(np.array([np.nan, 0.0, 0.0]), DT)
    ekf.predict(np.array([0.0, np.inf, 0.0]), DT)
    ekf.predict(np.zeros(3), float("nan"))
    ekf.predict(np.zeros(3), -DT)
    ekf.predict(np.array([0.0, 0.0, 1e5]), DT)                           # beyond max_angular_rate
    assert ekf.rejected["predict_nonfinite"] == 2 and ekf.rejected["predict_bad_dt"] == 2
    assert ekf.rejected["predict_out_of_range"] == 1
    for a, b in zip(before, snapshot(ekf)):
        np.testing.assert_array_equal(a, b)


def test_wild_star_tracker_outlier_is_gated_counted_and_leaves_the_state_unchanged():
    ekf = ready_filter()
    before = snapshot(ekf)
    wild = quat_multiply(ekf.q, rotvec_to_quat(np.array([0.0, 0.02, 0.0])))   # 0.02 rad = 190 σ
    assert not ekf.update(wild)
    assert ekf.rejected["gate"] == 1 and ekf.last_nis > 40 * ekf.gate
    for a, b in zip(before, snapshot(ekf)):
        np.testing.assert_array_equal(a, b)
    assert not ekf.update(2.0 * Q0)                                     # not a unit quaternion
    assert not ekf.update(np.array([0.0, np.inf, 0.0, 1.0]))
    assert not ekf.update(np.array([0.0, 0.0, 1.0]))
    assert ekf.rejected["not_unit"] == 1 and ekf.rejected["nonfinite"] == 1
    assert ekf.rejected["bad_shape"] == 1
    assert ekf.update(ekf.q)                                            # a sane sample is used


def test_persistent_jump_reinitialises_after_the_configured_rejections():
    ekf = ready_filter()
    jumped = quat_multiply(Q0, rotvec_to_quat(np.array([0.05, 0.0, 0.0])))
    n = CFG.max_consecutive_rejections
    results = [ekf.update(jumped) for _ in range(n + 1)]
    assert results == [False] * n + [True]
    assert ekf.rejected["gate"] == n and ekf.reinitialised == 1
    np.testing.assert_allclose(ekf.q, jumped, atol=1e-15)


def test_garbage_in_never_gives_nan_out():
    ekf = make()
    rng = np.random.default_rng(3)
    bad = [np.nan, np.inf, -np.inf, 1e308]
    for k in range(2000):
        omega = rng.normal(0.0, 0.02, 3)
        if k % 7 == 3:
            omega[k % 3] = bad[k % 4]
        ekf.predict(omega, 0.0 if k == 0 else DT)
        if k % 67 == 0:
            q = quat_multiply(Q0, rotvec_to_quat(rng.normal(0.0, 1e-4, 3)))
            if k % 201 == 0:
                q = np.array([np.nan, 0.0, 0.0, 1.0])
            elif k % 134 == 0:
                q = quat_multiply(q, rotvec_to_quat(np.array([0.5, 0.0, 0.0])))
            ekf.update(q)
        if ekf.ready:
            for out in (ekf.q, ekf.bias, ekf.P, ekf.omega):
                assert out is None or np.all(np.isfinite(out))
    skipped = ekf.rejected["predict_nonfinite"] + ekf.rejected["predict_out_of_range"]
    assert ekf.ready and skipped == sum(1 for k in range(2000) if k % 7 == 3)


# -------------------------------------------------------- independent filter
def test_mekf_matches_a_filterpy_kalman_filter_on_the_linear_error_model():
    """Spacecraft at rest: the MEKF is then (to O(|ω̂| dt) ~ 3e-8) the linear KF below.

    x = [φ, b, ε] with φ = log(q_ref* ⊗ q): φ⁺ = φ + (ω̄_m - b) dt, the Eq. 77 step
    ε ← K ε at each star-tracker epoch, z = φ + ε. Both start from the same
    prior; after 10 s (30 updates) the states agree to 1e-3 of their σ and the
    covariances to 1e-4 in correlation units, |ΔP_ij| / (σ_i σ_j) (measured
    2e-4 σ and 6e-6). What differs is the MEKF's own: the rotation of the error by
    the spin (|ω̂| dt ~ 3e-8 per step) and the reset Jacobian I - ½[δθ]^
    (δθ ~ 1e-5 rad).
    """
    sigma = SENSORS.star_tracker["sigma"]
    K = markov_factor(SENSORS.star_tracker["correlation_time"], SENSORS.star_tracker["rate"])
    ekf = make()
    kf = KalmanFilter(dim_x=9, dim_z=3, dim_u=3)
    H = np.hstack([np.eye(3), np.zeros((3, 3)), np.eye(3)])
    F = np.eye(9)
    F[0:3, 3:6] = -DT * np.eye(3)
    Bu = np.vstack([DT * np.eye(3), np.zeros((6, 3))])
    F_eps = np.eye(9)
    F_eps[6:9, 6:9] = K * np.eye(3)
    Q_eps = np.zeros((9, 9))
    Q_eps[6:9, 6:9] = (1.0 - K * K) * sigma ** 2 * np.eye(3)
    q_ref = None
    prev = None
    for k, omega_m, q_meas, _, _ in constant_rate_samples(5, 10.0, np.zeros(3), Q0):
        ekf.predict(omega_m, 0.0 if k == 0 else DT)
        if prev is not None and q_ref is not None:
            kf.predict(u=(0.5 * (prev + omega_m)).reshape(3, 1), B=Bu, F=F,
                       Q=ekf._q_matrix(DT))
        prev = omega_m
        if q_meas is None:
            continue
        ekf.update(q_meas)
        z = None
        if q_ref is None:
            q_ref = q_meas.copy()
            kf.x = np.zeros((9, 1))
            kf.P = ekf.P_full                         # the same prior (tested above)
            continue
        z = quat_to_rotvec(quat_multiply(quat_conjugate(q_ref), q_meas)).reshape(3, 1)
        kf.predict(F=F_eps, Q=Q_eps)
        kf.update(z, R=ekf.R, H=H)
    phi = quat_to_rotvec(quat_multiply(quat_conjugate(q_ref), ekf.q))
    sd = np.sqrt(np.diag(kf.P))
    x_ekf = np.concatenate([phi, ekf.bias, ekf._eps])
    assert np.all(np.abs(x_ekf - kf.x[:, 0]) < 1e-3 * sd)
    dP = np.abs(ekf.P_full - kf.P) / np.outer(sd, sd)        # in units of correlation
    assert dP.max() < 1e-4


# --------------------------------------------------------------- Monte Carlo
def nees_bounds(runs: int, n: int, p: float) -> tuple[float, float]:
    return chi2.ppf((1 - p) / 2, runs * n) / runs, chi2.ppf((1 + p) / 2, runs * n) / runs


def test_nees_inside_chi2_bounds():
    """20 seeded runs on the 20 s plant trajectory (arm, VSCMGs, thrusters, push), n = 6 (δθ, b_ω).

    Window: t >= 3 s, i.e. after 9 star-tracker samples = 3 Eq. 77 correlation
    times, once the initial attitude (one sample, σ_Φ) has been averaged down
    (σ_θ 1.04e-4 -> 6.6e-5 rad; 3.2e-5 at 20 s). The average NEES over the
    window lies in the 95 % bounds [4.58, 7.61] (measured 5.45); at every
    instant it lies in the 99.9 % bounds [3.77, 8.88] (measured 5.09 .. 6.05;
    no instant outside the 95 % band either). The per-instant values are
    correlated over seconds (the bias error hardly moves in 20 s), so the
    95 % band is asserted on the window average and the 99.9 % band on every
    instant. Each run draws its initial biases from the filter's prior
    (estimation_data.monte_carlo says why).
    """
    mc = monte_carlo()
    runs = mc.nees_att.shape[0]
    window = mc.t >= T_SETTLED
    anees = mc.nees_att.mean(axis=0)[window]
    lo, hi = nees_bounds(runs, 6, 0.95)
    assert lo < anees.mean() < hi
    lo3, hi3 = nees_bounds(runs, 6, 0.999)
    assert lo3 < anees.min() and anees.max() < hi3
    assert all(r[0]["gate"] == 0 for r in mc.rejected)                # no false rejections


def test_white_noise_treatment_of_eq_77_is_overconfident():
    """Negative control: the same test on R = σ_Φ² (white) fails, the augmented filter passes.

    8 runs: average NEES over t >= 3 s measured 20.7 against the 95 % upper
    bound 8.63: the correlated error is averaged as if independent.
    """
    mc = monte_carlo(runs=8, first_seed=3000, noise="white")
    anees = mc.nees_att.mean(axis=0)[mc.t >= T_SETTLED]
    assert anees.mean() > 1.3 * nees_bounds(8, 6, 0.95)[1]


# -------------------------------------------------------------- bias convergence
def run_bias(seed: int, duration: float, sensors=SENSORS):
    ekf = make(sensors=sensors)
    sigma_hist = []
    for k, omega_m, q_meas, bias, _ in constant_rate_samples(
            seed, duration, np.array([0.01, -0.02, 0.015]), Q0, sensors):
        ekf.predict(omega_m, 0.0 if k == 0 else DT)
        if q_meas is not None:
            ekf.update(q_meas)
        if k % 2000 == 0:
            sigma_hist.append(np.sqrt(np.diag(ekf.P)[3:6]))
    return ekf, bias, np.array(sigma_hist)


def test_gyro_bias_converges_to_the_suites_true_bias():
    """Table 3's bias (0.0017 rad/h) against the star tracker (σ_Φ = 1e-4 rad, correlated 1 s).

    The bias drifts the attitude by only 1e-5 rad in 20 s (a tenth of σ_Φ),
    so it is learnt slowly: over 600 s of a constant 0.027 rad/s spin the
    filter's σ_b falls monotonically to under 0.35 of the prior (measured
    0.23 .. 0.31) and the error |b̂ - b| to under half of |b| (measured 0.19,
    from 1.0 at the start; 0.05 .. 0.34 over three other seeds), each
    component within 3 σ_b (measured 0.4 .. 0.8 σ_b).
    """
    ekf, bias, sig = run_bias(11, 600.0)
    err = ekf.bias - bias
    sigma_b = np.sqrt(np.diag(ekf.P)[3:6])
    assert np.all(np.diff(sig, axis=0) <= 1e-15)
    assert np.all(sigma_b < 0.35 * ekf.sigma_b0)
    assert np.linalg.norm(err) < 0.5 * np.linalg.norm(bias)
    assert np.all(np.abs(err) < 3.0 * sigma_b)


def test_a_hundred_times_larger_bias_is_learnt_within_a_minute():
    """A tactical-grade gyro (0.17 rad/h, the prior scaled with it): the attitude-bias coupling.

    Here the bias drifts the attitude by 1e-3 rad in 20 s and a sign error in
    Φ_θb = -Γ1 would diverge: after 60 s the error is under 5 % of |b|
    (measured 2.3 %, within 1.5 σ_b per component).
    """
    gyro = {**SENSORS.gyro, "bias_initial": 100.0 * np.asarray(SENSORS.gyro["bias_initial"])}
    ekf, bias, _ = run_bias(12, 60.0, dataclasses.replace(SENSORS, gyro=gyro))
    err = ekf.bias - bias
    assert np.linalg.norm(err) < 0.05 * np.linalg.norm(bias)
    assert np.all(np.abs(err) < 3.0 * np.sqrt(np.diag(ekf.P)[3:6]))
