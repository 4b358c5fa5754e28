"""Attitude estimation (Sect. VI.B): a multiplicative quaternion EKF (MEKF) with gyro bias.

The paper runs "the EKF for quaternions presented in [45]" at 200 Hz (gyro
prediction) and 3 Hz (star-tracker update); this is that filter in its
multiplicative form. Symbols and frames:

* nominal state: ``q_tb`` = q̂, attitude R_tb (x, y, z, w), base to world;
  ``b_omega_b`` = b̂_ω, gyro bias in base [rad/s];
* error state x = [δθ (3), δb_ω (3), ε (3, optional)], with the true attitude
  q_tb = q̂_tb ⊗ exp(δθ) (δθ: small rotation in base, the frame in which the
  star tracker's error is applied) and b_ω = b̂_ω + δb_ω; ε is the star
  tracker's Eq. 77 error when the filter augments its state with it.

Gyro model (Eq. 74): ω_m = ω_b + b_ω + η_ω, ḃ_ω = η_bω, densities σ_ω
[rad/s^½] and σ_bω [rad/s^(3/2)] from ``config/sensors.yaml`` (Table 3).

Prediction, from the sample k-1 to k (dt), with the bias-corrected rates
ω̂_k = ω_m,k - b̂_ω averaged over the step (trapezoid, second order: the
rectangle rule would lag the attitude by ½ dt Δω over any change Δω)::

    ω̄ = ½ (ω̂_{k-1} + ω̂_k)
    q̂ ← q̂ ⊗ exp(ω̄ dt)
    δθ̇ = -[ω̄]^ δθ - δb_ω - η_ω            (error dynamics of Eq. 74)
    Φ = [[R, -Γ1, 0], [0, I, 0], [0, 0, I]],   R = exp(-[ω̄]^ dt),  Γ1 = ∫_0^dt exp(-[ω̄]^ s) ds
    Q_θθ = σ_ω² dt + σ_bω² dt³/3,  Q_θb = -σ_bω² dt²/2,  Q_bb = σ_bω² dt

(the σ_bω terms neglect the rotation over one step: a relative error
O(|ω| dt / 3), 3e-4 at 0.2 rad/s, on a term that is itself 1e-15 of Q_θθ).

Star-tracker update (3 Hz): the sensor measures the Euler angles with the
exponentially correlated error of Eq. 77, applied in the base frame,
q_m = q_tb ⊗ q(ε). To first order (the Euler-angle and rotation-vector
parametrisations agree to O(ε²) ~ 1e-8 rad) the residual is linear::

    z = log(q̂^* ⊗ q_m) = δθ + ε

A Kalman filter assumes white measurement noise; Eq. 77's is not (K = 0.72
between 3 Hz samples with the configured 1 s correlation time), and treating
it as white (R = σ_Φ²) makes the filter overconfident by about
(1 + K) / (1 - K) = 6 in variance, since it averages samples that are not
independent. ``star_tracker_noise`` chooses how the mismatch is handled:

* ``augment`` (default, exact for Eq. 77): ε joins the state as a
  first-order Gauss-Markov process stepped once per sensor epoch,
  ε ← K^n ε, P_εε ← K^{2n} P_εε + (1 - K^{2n}) σ_Φ² (n epochs since the last
  processed sample, so a rejected or missing sample is accounted for); the
  measurement is z = δθ + ε + w with only a small white floor w.
* ``inflate``: the paper's state, R = σ_Φ² (1 + K) / (1 - K): the variance of
  a long average of correlated samples is right, the short-term weight of one
  sample is too low (conservative).
* ``white``: R = σ_Φ² (the literal reading; kept to show the inconsistency).

After each update the error is folded into the nominal state, q̂ ← q̂ ⊗
exp(δθ̂), b̂ ← b̂ + δb̂, and the covariance follows the reset Jacobian
G = blockdiag(I - ½ [δθ̂]^, I, I).

With the native numerics (:mod:`sim_bridge.numerics`, the default) the
filter's state and its two steps are compiled (native/flight_estimators.cpp,
the same equations in the same order); the code here is the reference.

The module also holds the helpers the velocity filter shares:
:func:`rotation_integrals`, :func:`chi2_quantile` and :class:`CoreState`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim_bridge import numerics
from sim_bridge.config import CONFIG_DIR, ConfigError, Fields, load_section
from sim_bridge.rotations import quat_conjugate, quat_multiply, quat_to_rotvec, rotvec_to_quat, skew
from sim_bridge.schema import SensorsConfig

ESTIMATORS_FILE = CONFIG_DIR / "estimators.yaml"
NOISE_MODELS = ("augment", "inflate", "white")
#: A star-tracker quaternion whose norm is further than this from 1 is rejected, not normalised.
QUAT_NORM_TOLERANCE = 1e-3
#: Below this rotation per step |ω| dt [rad] the closed forms give way to their Taylor series.
SERIES_BELOW = 0.1
_EYE3 = np.eye(3)


# ---------------------------------------------------------------- shared maths
def rotation_integrals(omega: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """R = exp(-[ω]^ dt), Γ1 = ∫_0^dt exp(-[ω]^ s) ds, Γ2 = ∫_0^dt s exp(-[ω]^ s) ds.

    With Ω = [ω]^, w = |ω|, θ = w dt (Rodrigues: exp(-Ω s) = I - sin(ws)/w Ω
    + (1 - cos ws)/w² Ω²), integrated term by term::

        R  = I - sin θ / w Ω + (1 - cos θ) / w² Ω²
        Γ1 = dt I - (1 - cos θ) / w² Ω + (θ - sin θ) / w³ Ω²
        Γ2 = dt²/2 I - (sin θ - θ cos θ) / w³ Ω + (θ²/2 + 1 - cos θ - θ sin θ) / w⁴ Ω²

    Below θ = 0.1 (at 200 Hz: |ω| < 20 rad/s, always in practice) the
    coefficients are their Taylor series to θ⁶ (truncation < 1e-14
    relative), which avoids the cancellation of the closed forms; above, 1 -
    cos θ is evaluated as 2 sin²(θ/2).
    Shapes: omega (3,); returns three (3, 3).
    """
    wx, wy, wz = float(omega[0]), float(omega[1]), float(omega[2])
    w2 = wx * wx + wy * wy + wz * wz
    Om = np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])
    Om2 = np.outer(omega, omega) - w2 * _EYE3                  # [ω]^² = ω ω' - |ω|² I
    w = math.sqrt(w2)
    th = w * dt
    th2 = th * th
    if th < SERIES_BELOW:
        t4, t6 = th2 * th2, th2 * th2 * th2
        s1 = dt * (1.0 - th2 / 6.0 + t4 / 120.0 - t6 / 5040.0)                      # sin θ / w
        c1 = dt ** 2 * (0.5 - th2 / 24.0 + t4 / 720.0 - t6 / 40320.0)                # (1 - cos θ) / w²
        c2 = dt ** 3 * (1.0 / 6.0 - th2 / 120.0 + t4 / 5040.0 - t6 / 362880.0)       # (θ - sin θ) / w³
        d1 = dt ** 3 * (1.0 / 3.0 - th2 / 30.0 + t4 / 840.0 - t6 / 45360.0)          # (sin θ - θ cos θ) / w³
        d2 = dt ** 4 * (0.125 - th2 / 144.0 + t4 / 5760.0 - t6 / 403200.0)           # (θ²/2 + 1 - cos θ - θ sin θ) / w⁴
    else:
        s, c = math.sin(th), math.cos(th)
        one_minus_c = 2.0 * math.sin(0.5 * th) ** 2            # 1 - cos θ without cancellation
        s1, c1 = s / w, one_minus_c / w ** 2
        c2 = (th - s) / w ** 3
        d1 = (s - th * c) / w ** 3
        d2 = (0.5 * th2 + one_minus_c - th * s) / w ** 4
    R = _EYE3 - s1 * Om + c1 * Om2
    G1 = dt * _EYE3 - c1 * Om + c2 * Om2
    G2 = (0.5 * dt * dt) * _EYE3 - d1 * Om + d2 * Om2
    return R, G1, G2


def _chi2_cdf(x: float, dof: int) -> float:
    """Chi-square CDF: the regularised lower incomplete gamma P(dof/2, x/2), by its series."""
    if x <= 0.0:
        return 0.0
    a, y = 0.5 * dof, 0.5 * x
    term = 1.0 / a
    total = term
    n = 0
    while term > 1e-17 * total and n < 10_000:
        n += 1
        term *= y / (a + n)
        total += term
    return min(1.0, total * math.exp(-y + a * math.log(y) - math.lgamma(a)))


def chi2_quantile(probability: float, dof: int) -> float:
    """Inverse chi-square CDF by bisection (no scipy in flight code); ~1e-12 absolute."""
    lo, hi = 0.0, 1.0
    while _chi2_cdf(hi, dof) < probability:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _chi2_cdf(mid, dof) < probability:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12:
            break
    return 0.5 * (lo + hi)


def all_finite(*arrays) -> bool:
    return all(np.isfinite(np.asarray(a, dtype=float)).all() for a in arrays)


def markov_factor(correlation_time: float, rate: float) -> float:
    """Eq. 77: K = exp(-1 / (f_a T)), the correlation of successive samples."""
    return math.exp(-1.0 / (rate * correlation_time))


class CoreState:
    """A filter's scalar state, held by its compiled core when it has one (``obj._core``).

    The reference code reads and writes ``self.<name>`` as a plain attribute of
    the instance; with a core, the same name is the core's attribute of that
    name without the leading underscore, so outputs, counters and tests see one
    state whichever numerics run. (The state's arrays need no such help: the
    core writes the instance's own numpy arrays in place.)
    """

    def __set_name__(self, owner: type, name: str) -> None:
        self.name, self.core_name = name, name.lstrip("_")

    def __get__(self, obj, owner: type | None = None):
        if obj is None:
            return self
        core = obj._core
        return obj.__dict__[self.name] if core is None else getattr(core, self.core_name)

    def __set__(self, obj, value) -> None:
        if obj._core is None:
            obj.__dict__[self.name] = value
        else:
            setattr(obj._core, self.core_name, value)


# ------------------------------------------------------------------- config
@dataclass(frozen=True)
class AttitudeEKFConfig:
    """``attitude_ekf`` section of ``config/estimators.yaml`` (all ours; see its comments)."""

    star_tracker_noise: str          # augment | inflate | white
    measurement_noise_floor: float   # [rad] white noise under the augmented Eq. 77 error
    bias_prior_scale: float          # prior σ of each b_ω component = scale x rms(b_ω,0)
    process_noise_scale: float       # factor on σ_ω and σ_bω (1 = Table 3)
    gate_probability: float          # chi-square gate on the 3-dof innovation
    max_consecutive_rejections: int  # then the next out-of-gate sample re-initialises q̂
    max_angular_rate: float          # [rad/s] a gyro sample beyond it is skipped (sensor fault)

    @staticmethod
    def from_fields(f: Fields) -> "AttitudeEKFConfig":
        cfg = AttitudeEKFConfig(
            star_tracker_noise=f.text("star_tracker_noise", choices=NOISE_MODELS),
            measurement_noise_floor=f.number("measurement_noise_floor", gt=0),
            bias_prior_scale=f.number("bias_prior_scale", gt=0),
            process_noise_scale=f.number("process_noise_scale", gt=0),
            gate_probability=f.number("gate_probability", gt=0, lt=1),
            max_consecutive_rejections=f.integer("max_consecutive_rejections", ge=1),
            max_angular_rate=f.number("max_angular_rate", gt=0))
        f.done()
        return cfg


def load_attitude_ekf(path: str | Path = ESTIMATORS_FILE) -> AttitudeEKFConfig:
    return AttitudeEKFConfig.from_fields(load_section(path, "attitude_ekf"))


# ------------------------------------------------------------------- filter
class AttitudeEKF:
    """MEKF for R_tb and the gyro bias: predict at 200 Hz (gyro), update at 3 Hz (star tracker).

    Call :meth:`predict` once per gyro sample with dt = its stamp minus the
    previous sample's (0 for the first: the sample is stored, nothing moves),
    and :meth:`update` with a star-tracker sample after the predict of the
    same stamp. Until the first valid star-tracker sample the filter is not
    :attr:`ready` and its outputs are None. ``numerics_choice``: native |
    python (:mod:`sim_bridge.numerics`).
    """

    # State beside the arrays: the instance's own with the reference numerics, else the core's
    ready = CoreState()
    _omega_m_prev = CoreState()         # last valid gyro sample, None before the first
    _since_sample = CoreState()         # [s] since the last processed star-tracker epoch
    rejected = CoreState()              # counts by reason (the node's diagnostics)
    reinitialised = CoreState()
    consecutive_rejections = CoreState()
    last_nis = CoreState()              # normalised innovation squared of the last sample

    def __init__(self, cfg: AttitudeEKFConfig, sensors: SensorsConfig,
                 numerics_choice: str | None = None):
        g, st = sensors.gyro, sensors.star_tracker
        # Inputs (Table 3 via config/sensors.yaml) --------------------------
        s = cfg.process_noise_scale
        self.q_omega = (s * g["sigma_noise"]) ** 2         # [rad²/s] gyro white-noise PSD
        self.q_bias = (s * g["sigma_bias"]) ** 2           # [rad²/s³] bias random-walk PSD
        self.sigma_phi = st["sigma"]                       # [rad] Eq. 77 σ_Φ
        self.st_rate = st["rate"]                          # [Hz] f_a
        self.K_st = markov_factor(st["correlation_time"], st["rate"])   # Eq. 77 K
        b0 = np.asarray(g["bias_initial"], dtype=float)
        self.sigma_b0 = cfg.bias_prior_scale * float(np.sqrt(np.mean(b0 ** 2)))   # [rad/s]
        if self.sigma_b0 <= 0.0:
            raise ConfigError("attitude_ekf: the gyro-bias prior is scale x rms(sensors.gyro."
                              "bias_initial) and that is 0; set a non-zero bias_initial")
        self.cfg = cfg
        self.augmented = cfg.star_tracker_noise == "augment"
        floor2 = cfg.measurement_noise_floor ** 2
        if cfg.star_tracker_noise == "augment":
            self.R = floor2 * np.eye(3)
        elif cfg.star_tracker_noise == "inflate":
            self.R = (self.sigma_phi ** 2 * (1.0 + self.K_st) / (1.0 - self.K_st) + floor2) * np.eye(3)
        else:
            self.R = (self.sigma_phi ** 2 + floor2) * np.eye(3)
        self.gate = chi2_quantile(cfg.gate_probability, 3)
        self.n = 9 if self.augmented else 6
        self.H = np.zeros((3, self.n))
        self.H[:, 0:3] = np.eye(3)
        if self.augmented:
            self.H[:, 6:9] = np.eye(3)
        # State (and the class attributes) -------------------------------------
        self._q_tb = np.array([0.0, 0.0, 0.0, 1.0])
        self._b = np.zeros(3)                   # b̂_ω [rad/s]
        self._eps = np.zeros(3)                 # ε̂ (augment only) [rad]
        self._P = np.zeros((self.n, self.n))
        self._Phi = np.eye(self.n)              # the reference's workspace
        self._q_cache: tuple[float, np.ndarray] | None = None
        self._core = None                       # compiled: writes the arrays above in place
        if numerics.use_native(numerics_choice):
            self._core = numerics.native_module("flight._native").AttitudeEKF(
                q_tb=self._q_tb, b=self._b, eps=self._eps, P=self._P, omega_m_prev=np.zeros(3),
                q_omega=self.q_omega, q_bias=self.q_bias, sigma_phi=self.sigma_phi,
                st_rate=self.st_rate, K_st=self.K_st, sigma_b0=self.sigma_b0,
                augmented=self.augmented, r=self.R[0, 0], floor=cfg.measurement_noise_floor,
                gate=self.gate, max_consecutive_rejections=cfg.max_consecutive_rejections,
                max_angular_rate=cfg.max_angular_rate, series_below=SERIES_BELOW,
                quat_norm_tolerance=QUAT_NORM_TOLERANCE)
        else:
            self.ready = False
            self._omega_m_prev = None
            self._since_sample = 0.0
            self.rejected = {"nonfinite": 0, "bad_shape": 0, "not_unit": 0, "gate": 0,
                             "predict_nonfinite": 0, "predict_out_of_range": 0,
                             "predict_bad_dt": 0}
            self.reinitialised = 0
            self.consecutive_rejections = 0
            self.last_nis = None

    # ----------------------------------------------------------- outputs
    @property
    def q(self) -> np.ndarray | None:
        """q̂_tb (x, y, z, w), unit, w >= 0; None until ready."""
        if not self.ready:
            return None
        return self._q_tb.copy() if self._q_tb[3] >= 0.0 else -self._q_tb

    @property
    def bias(self) -> np.ndarray | None:
        """b̂_ω [rad/s] in base; None until ready."""
        return self._b.copy() if self.ready else None

    @property
    def omega(self) -> np.ndarray | None:
        """ω̂_b = ω_m - b̂_ω [rad/s] at the last gyro sample; None until ready (or no sample yet)."""
        if not self.ready or self._omega_m_prev is None:
            return None
        return self._omega_m_prev - self._b

    @property
    def P(self) -> np.ndarray | None:
        """(6, 6) covariance of [δθ (rad, base), b_ω (rad/s)]; None until ready."""
        return self._P[:6, :6].copy() if self.ready else None

    @property
    def P_full(self) -> np.ndarray | None:
        """Covariance of the whole error state (9 x 9 with the Eq. 77 error)."""
        return self._P.copy() if self.ready else None

    # -------------------------------------------------------------- steps
    def predict(self, omega_m: np.ndarray, dt: float) -> None:
        """Propagate q̂ and P over dt with the gyro sample ``omega_m`` [rad/s] (Eq. 74)."""
        if self._core is not None:
            self._core.predict(omega_m, dt)
            return
        if not np.isfinite(omega_m).all():
            self.rejected["predict_nonfinite"] += 1
            return
        omega_m = np.array(omega_m, dtype=float)
        if np.abs(omega_m).max() > self.cfg.max_angular_rate:
            self.rejected["predict_out_of_range"] += 1
            return
        if not (math.isfinite(dt) and dt >= 0.0):
            self.rejected["predict_bad_dt"] += 1
            return
        prev = self._omega_m_prev if self._omega_m_prev is not None else omega_m
        self._omega_m_prev = omega_m
        if not self.ready or dt == 0.0:
            return
        self._since_sample += dt
        # ω̄ = ½ (ω̂_{k-1} + ω̂_k),  ω̂ = ω_m - b̂
        omega_bar = 0.5 * (prev + omega_m) - self._b
        # q̂ ← q̂ ⊗ exp(ω̄ dt)
        q = quat_multiply(self._q_tb, rotvec_to_quat(omega_bar * dt))
        R, G1, _ = rotation_integrals(omega_bar, dt)
        # Φ = [[R, -Γ1, 0], [0, I, 0], [0, 0, I]]
        Phi = self._Phi
        Phi[0:3, 0:3] = R
        Phi[0:3, 3:6] = -G1
        # P = Φ P Φ' + Q
        P = Phi @ self._P @ Phi.T + self._q_matrix(dt)
        if not (np.isfinite(q).all() and np.isfinite(P).all()):   # last line of defence
            self.rejected["predict_nonfinite"] += 1
            return
        self._q_tb = q / np.linalg.norm(q)
        self._P = 0.5 * (P + P.T)

    def _q_matrix(self, dt: float) -> np.ndarray:
        """Q: σ_ω² dt on θ, the bias random walk and its single integral into θ (cached per dt)."""
        if self._q_cache is not None and self._q_cache[0] == dt:
            return self._q_cache[1]
        qb, i3 = self.q_bias, np.eye(3)
        Q = np.zeros((self.n, self.n))
        Q[0:3, 0:3] = (self.q_omega * dt + qb * dt ** 3 / 3.0) * i3
        Q[0:3, 3:6] = Q[3:6, 0:3] = -0.5 * qb * dt ** 2 * i3
        Q[3:6, 3:6] = qb * dt * i3
        self._q_cache = (dt, Q)
        return Q

    def update(self, q_meas: np.ndarray) -> bool:
        """Star-tracker update with ``q_meas`` = measured R_tb (x, y, z, w); True if used."""
        if self._core is not None:
            return self._core.update(q_meas)
        if np.size(q_meas) != 4:
            self.rejected["bad_shape"] += 1
            return False
        if not all_finite(q_meas):
            self.rejected["nonfinite"] += 1
            return False
        q_meas = np.array(q_meas, dtype=float)
        norm = float(np.linalg.norm(q_meas))
        if abs(norm - 1.0) > QUAT_NORM_TOLERANCE:
            self.rejected["not_unit"] += 1
            return False
        q_meas = q_meas / norm
        if not self.ready:
            self._initialise(q_meas, keep_bias=False)
            return True
        x_eps, P = self._eps, self._P
        if self.augmented:
            x_eps, P = self._markov_step(x_eps, P)
        # z = log(q̂^* ⊗ q_m) = δθ + ε;   y = z - H x̂ (x̂ = [0, 0, ε̂])
        z = quat_to_rotvec(quat_multiply(quat_conjugate(self._q_tb), q_meas))
        y = z - x_eps if self.augmented else z
        H = self.H
        # S = H P H' + R
        PHt = P @ H.T
        S = H @ PHt + self.R
        nis = float(y @ np.linalg.solve(S, y))
        self.last_nis = nis
        if not nis <= self.gate:
            if self.consecutive_rejections >= self.cfg.max_consecutive_rejections:
                self.reinitialised += 1
                self._initialise(q_meas, keep_bias=True)
                return True
            self.rejected["gate"] += 1
            self.consecutive_rejections += 1
            return False
        # K = P H' S^-1;  δx = K y
        K = np.linalg.solve(S, PHt.T).T
        dx = K @ y
        # P = (I - KH) P (I - KH)' + K R K'   (Joseph form)
        I_KH = np.eye(self.n) - K @ H
        P = I_KH @ P @ I_KH.T + K @ self.R @ K.T
        if not (np.isfinite(dx).all() and np.isfinite(P).all()):  # last line of defence
            self.rejected["nonfinite"] += 1
            return False
        # fold the error into the nominal state: q̂ ← q̂ ⊗ exp(δθ), b̂ ← b̂ + δb, ε̂ ← ε̂ + δε
        dth = dx[0:3]
        q = quat_multiply(self._q_tb, rotvec_to_quat(dth))
        self._q_tb = q / np.linalg.norm(q)
        self._b = self._b + dx[3:6]
        if self.augmented:
            self._eps = x_eps + dx[6:9]
        # reset: P ← G P G',  G = blockdiag(I - ½ [δθ]^, I, I)
        G = np.eye(self.n)
        G[0:3, 0:3] -= 0.5 * skew(dth)
        P = G @ P @ G.T
        self._P = 0.5 * (P + P.T)
        self._since_sample = 0.0
        self.consecutive_rejections = 0
        return True

    # ------------------------------------------------------------ helpers
    def _markov_step(self, eps: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 77 over the n sensor epochs since the last processed sample (new arrays)."""
        n_epochs = max(1, round(self._since_sample * self.st_rate))
        k = self.K_st ** n_epochs
        P = P.copy()
        P[6:9, :] *= k
        P[:, 6:9] *= k
        P[6:9, 6:9] += (1.0 - k * k) * self.sigma_phi ** 2 * np.eye(3)
        return k * eps, P

    def _initialise(self, q_meas: np.ndarray, keep_bias: bool) -> None:
        """q̂ = first sample, b̂ = 0 (or kept), ε̂ = 0; P from σ_Φ and the b_ω,0 prior.

        With augmentation, the sample's error ε is the attitude error with the
        opposite sign (δθ = -ε - w), hence P_θθ = σ_Φ² + floor², P_θε = -σ_Φ².
        """
        self._q_tb = q_meas.copy()
        if not keep_bias:
            self._b = np.zeros(3)
        self._eps = np.zeros(3)
        P = np.zeros((self.n, self.n))
        var_phi = self.sigma_phi ** 2
        if self.augmented:
            P[0:3, 0:3] = (var_phi + self.R[0, 0]) * np.eye(3)
            P[6:9, 6:9] = var_phi * np.eye(3)
            P[0:3, 6:9] = P[6:9, 0:3] = -var_phi * np.eye(3)
        else:
            P[0:3, 0:3] = (var_phi + self.cfg.measurement_noise_floor ** 2) * np.eye(3)
        P[3:6, 3:6] = self.sigma_b0 ** 2 * np.eye(3)
        self._P = P
        self._since_sample = 0.0
        self.consecutive_rejections = 0
        self.ready = True
