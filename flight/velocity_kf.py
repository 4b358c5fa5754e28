"""Base-velocity Kalman filter (Sect. VI.B, Eq. 75-76) on filterpy's ``KalmanFilter``.

State (frames in the names, all in base B)::

    x = [p_bt_b (3), v_b (3), b_a (3, optional), ε (3, optional)]

p_bt_b: target (world origin) relative to the base CoM [m]; v_b: base CoM
velocity [m/s]; b_a: accelerometer bias [m/s²] (ours, beyond the paper, on
by default); ε: the camera's Eq. 77 error [m] (ours, on by default).

Model (Eq. 75 with the accelerometer of Eq. 74, a_m = a_b + b_a + η_a)::

    ṗ_bt = -[ω_b]^ p_bt - v_b
    v̇_b  = -[ω_b]^ v_b + a_m - b_a - η_a
    ḃ_a  = η_ba

ω_b is the bias-corrected rate (the filter takes it as known): the gyro
sample minus the attitude EKF's gyro-bias estimate of the previous tick
(:class:`RateCorrector`), so the two estimators run side by side, as in the
design's graph; a_m the specific force measured in base. Both are averaged
over the step from sample k-1 to k (trapezoid: ω̄, ā), held over dt; then Eq. 75 is
linear with constant coefficients and its exact discretisation is, with
R = exp(-[ω̄]^ dt), Γ1 = ∫_0^dt exp(-[ω̄]^ s) ds, Γ2 = ∫_0^dt s exp(-[ω̄]^ s) ds
(closed forms in :func:`flight.attitude_ekf.rotation_integrals`)::

    p⁺ = R p - dt R v + Γ2 b_a - Γ2 ā
    v⁺ = R v - Γ1 b_a + Γ1 ā
    b⁺ = b_a,   ε⁺ = ε (ε steps at the camera epochs, below)

i.e. F = [[R, -dt R, Γ2], [0, R, -Γ1], [0, 0, I]], B = [-Γ2; Γ1; 0], u = ā.

Process noise, from the Table 3 densities in ``config/sensors.yaml``
(σ_a [m/s^(3/2)], σ_ba [m/s^(5/2)], σ_ω [rad/s^½]), q = σ²::

    accelerometer white noise:   Q_pp = q_a dt³/3,   Q_pv = -q_a dt²/2,   Q_vv = q_a dt
    bias random walk:            Q_pp += q_ba dt⁵/20, Q_pv += -q_ba dt⁴/8, Q_vv += q_ba dt³/3,
                                 Q_pb = q_ba dt³/6,   Q_vb = -q_ba dt²/2,  Q_bb = q_ba dt
    gyro noise in -[ω]^ p, v:    Q_pp += q_ω dt [p]^[p]^',  Q_pv += q_ω dt [p]^[v]^',
                                 Q_vv += q_ω dt [v]^[v]^'

The isotropic accelerometer terms are exact (a rotation leaves σ² I
unchanged); the bias terms neglect the rotation within a step and the gyro
terms the path of the noise through v̇ into p: relative errors O(|ω| dt)
and O(dt |v| / |p|), 1e-3 and 5e-5 here (tests/test_velocity_kf.py checks Q
against Van Loan's matrix exponential). The trapezoid makes the per-step
noise an MA(1) sequence; its long-run growth is that of the continuous
density, which is what Q carries. q_ω dt |p|² (gyro noise times the 2 m
lever of p_bt) is the largest term of Q_pp per step, which is why it is in.

Without ``estimate_accel_bias`` the state is the paper's [p_bt, v_b] and the
bias b_a,0 = 0.003 m/s² of Table 3 is unmodelled: it would shift p_bt by
½ b_a t² (0.15 m in 10 s, thirty times the camera's σ) and the velocity
would lag the camera by a bias the filter cannot see. With it, the bias is
observable through the camera within a few seconds (the accelerometer
integrates twice into the measured position).

Camera update (3 Hz, Eq. 76 with the Eq. 77 error): z = p_bt + ε + w.
``camera_noise`` chooses how the coloured error is handled, as in the
attitude EKF: ``augment`` (ε in the state, Gauss-Markov ε ← K^n ε with n
sensor epochs since the last processed sample, P_εε ← K^{2n} P_εε +
(1 - K^{2n}) σ²; w a small white floor), ``inflate`` (R = σ² (1+K)/(1-K)) or
``white`` (R = σ²).

With the native numerics (:mod:`sim_bridge.numerics`, the default) the state
and the two steps are compiled (native/flight_estimators.cpp: the arithmetic
of the filterpy calls below, in the same order); the code here is the reference.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from flight.attitude_ekf import (ESTIMATORS_FILE, NOISE_MODELS, SERIES_BELOW, CoreState,
                                 all_finite, chi2_quantile, markov_factor, rotation_integrals)
from sim_bridge import numerics
from sim_bridge.config import ConfigError, Fields, load_section
from sim_bridge.rotations import skew
from sim_bridge.schema import SensorsConfig


@dataclass(frozen=True)
class VelocityKFConfig:
    """``velocity_kf`` section of ``config/estimators.yaml`` (all ours; see its comments)."""

    estimate_accel_bias: bool        # augment the state with b_a (beyond the paper)
    camera_noise: str                # augment | inflate | white
    measurement_noise_floor: float   # [m] white noise under the augmented Eq. 77 error
    initial_velocity_sigma: float    # [m/s] σ of v_b = 0 at initialisation
    accel_bias_prior: tuple          # [m/s²] b̂_a at initialisation (a calibration, or 0)
    accel_bias_prior_sigma: float    # [m/s²] its σ per component
    process_noise_scale: float       # factor on σ_a, σ_ba, σ_ω (1 = Table 3)
    gate_probability: float          # chi-square gate on the 3-dof innovation
    max_consecutive_rejections: int  # then the next out-of-gate sample re-initialises p_bt
    max_angular_rate: float          # [rad/s] an IMU sample beyond either limit is skipped
    max_specific_force: float        # [m/s²]

    @staticmethod
    def from_fields(f: Fields) -> "VelocityKFConfig":
        cfg = VelocityKFConfig(
            estimate_accel_bias=f.flag("estimate_accel_bias"),
            camera_noise=f.text("camera_noise", choices=NOISE_MODELS),
            measurement_noise_floor=f.number("measurement_noise_floor", gt=0),
            initial_velocity_sigma=f.number("initial_velocity_sigma", gt=0),
            accel_bias_prior=tuple(f.vector("accel_bias_prior", 3)),
            accel_bias_prior_sigma=f.number("accel_bias_prior_sigma", gt=0),
            process_noise_scale=f.number("process_noise_scale", gt=0),
            gate_probability=f.number("gate_probability", gt=0, lt=1),
            max_consecutive_rejections=f.integer("max_consecutive_rejections", ge=1),
            max_angular_rate=f.number("max_angular_rate", gt=0),
            max_specific_force=f.number("max_specific_force", gt=0))
        f.done()
        return cfg


def load_velocity_kf(path: str | Path = ESTIMATORS_FILE) -> VelocityKFConfig:
    return VelocityKFConfig.from_fields(load_section(path, "velocity_kf"))


def cold_prior(cfg: VelocityKFConfig, sensors: SensorsConfig) -> VelocityKFConfig:
    """``cfg`` with the data-sheet bias prior instead of a calibration: b̂_a = 0 with σ =
    rms(b_a,0) of Table 3 (config/sensors.yaml), the spread of an uncalibrated sensor."""
    b0 = np.asarray(sensors.accelerometer["bias_initial"], dtype=float)
    return replace(cfg, accel_bias_prior=(0.0, 0.0, 0.0),
                   accel_bias_prior_sigma=float(np.sqrt(np.mean(b0 ** 2))))


class VelocityKF:
    """Kalman filter for p_bt_b and v_b: predict at 200 Hz (IMU), update at 3 Hz (camera).

    Call :meth:`predict` once per IMU sample with dt = its stamp minus the
    previous sample's (0 for the first: the sample is stored, nothing moves),
    ``omega_b`` = the attitude EKF's ω̂_b (or the raw gyro until the EKF is
    ready: its bias, 5e-7 rad/s, is far below anything this filter resolves),
    then :meth:`update` with a camera sample of the same stamp. Until the
    first valid camera sample the filter is not :attr:`ready` and its outputs
    are None. ``numerics_choice``: native | python (:mod:`sim_bridge.numerics`);
    :attr:`kf`, the engine holding x and P, is filterpy's ``KalmanFilter`` or
    the compiled core.
    """

    # State beside kf's x and P: the instance's own with the reference numerics, else the core's
    ready = CoreState()
    _since_sample = CoreState()          # [s] since the last processed camera epoch
    rejected = CoreState()               # counts by reason (the node's diagnostics)
    reinitialised = CoreState()
    consecutive_rejections = CoreState()
    last_nis = CoreState()

    def __init__(self, cfg: VelocityKFConfig, sensors: SensorsConfig,
                 numerics_choice: str | None = None):
        a, g, cam = sensors.accelerometer, sensors.gyro, sensors.camera
        # Inputs (Table 3 via config/sensors.yaml) --------------------------
        s = cfg.process_noise_scale
        self.q_a = (s * a["sigma_noise"]) ** 2            # [m²/s³] accelerometer white-noise PSD
        self.q_ba = (s * a["sigma_bias"]) ** 2            # [m²/s⁵] bias random-walk PSD
        self.q_omega = (s * g["sigma_noise"]) ** 2        # [rad²/s] gyro white-noise PSD
        self.sigma_cam = cam["sigma"]                     # [m] Eq. 77 σ
        self.cam_rate = cam["rate"]                       # [Hz] f_a
        self.K_cam = markov_factor(cam["correlation_time"], cam["rate"])   # Eq. 77 K
        self.b_a0 = np.array(cfg.accel_bias_prior, dtype=float)   # [m/s²] prior b̂_a
        self.sigma_ba0 = cfg.accel_bias_prior_sigma                # [m/s²] and its σ
        self.cfg = cfg
        self.with_bias = cfg.estimate_accel_bias
        self.augmented = cfg.camera_noise == "augment"
        # state layout
        self.i_p, self.i_v = slice(0, 3), slice(3, 6)
        n = 6
        self.i_b = slice(n, n + 3) if self.with_bias else None
        n += 3 if self.with_bias else 0
        self.i_e = slice(n, n + 3) if self.augmented else None
        n += 3 if self.augmented else 0
        self.n = n
        floor2 = cfg.measurement_noise_floor ** 2
        var = self.sigma_cam ** 2
        if cfg.camera_noise == "augment":
            R = floor2
        elif cfg.camera_noise == "inflate":
            R = var * (1.0 + self.K_cam) / (1.0 - self.K_cam) + floor2
        else:
            R = var + floor2
        self.R = R * np.eye(3)
        self.H = np.zeros((3, n))
        self.H[:, self.i_p] = np.eye(3)
        if self.augmented:
            self.H[:, self.i_e] = np.eye(3)
        self.gate = chi2_quantile(cfg.gate_probability, 3)
        self._F = np.eye(n)                      # the reference's workspace (transition)
        self._B = np.zeros((n, 3))
        self._Q = np.zeros((n, n))
        self._q_cache: tuple[float, np.ndarray] | None = None
        # The engine and the state (and the class attributes) --------------------
        self._core = None
        if numerics.use_native(numerics_choice):        # compiled: its x and P written in place
            self.kf = self._core = numerics.native_module("flight._native").VelocityKF(
                x=np.zeros((n, 1)), P=np.zeros((n, n)), q_a=self.q_a, q_ba=self.q_ba,
                q_omega=self.q_omega, sigma_cam=self.sigma_cam, cam_rate=self.cam_rate,
                K_cam=self.K_cam, b_a0=self.b_a0, sigma_ba0=self.sigma_ba0,
                with_bias=self.with_bias,
                augmented=self.augmented, r=R, floor=cfg.measurement_noise_floor,
                initial_velocity_sigma=cfg.initial_velocity_sigma, gate=self.gate,
                max_consecutive_rejections=cfg.max_consecutive_rejections,
                max_angular_rate=cfg.max_angular_rate,
                max_specific_force=cfg.max_specific_force, series_below=SERIES_BELOW)
        else:
            # filterpy only here: it imports scipy.stats (0.6 s), which the compiled filter
            # does without
            from filterpy.kalman import KalmanFilter
            self.kf = KalmanFilter(dim_x=n, dim_z=3, dim_u=3)
            self.kf.H, self.kf.R = self.H, self.R
            self.ready = False
            self._prev: tuple[np.ndarray, np.ndarray] | None = None   # last valid (ω_b, a_m)
            self._since_sample = 0.0
            self.rejected = {"nonfinite": 0, "bad_shape": 0, "gate": 0, "predict_nonfinite": 0,
                             "predict_out_of_range": 0, "predict_bad_dt": 0}
            self.reinitialised = 0
            self.consecutive_rejections = 0
            self.last_nis = None

    # ----------------------------------------------------------- outputs
    @property
    def x(self) -> np.ndarray | None:
        return self.kf.x[:, 0].copy() if self.ready else None

    @property
    def p_bt(self) -> np.ndarray | None:
        """p̂_bt_b [m]: the target relative to the base, in base; None until ready."""
        return self.kf.x[0:3, 0].copy() if self.ready else None

    @property
    def v_b(self) -> np.ndarray | None:
        """v̂_b [m/s]: base CoM velocity in base; None until ready."""
        return self.kf.x[3:6, 0].copy() if self.ready else None

    @property
    def accel_bias(self) -> np.ndarray | None:
        """b̂_a [m/s²] (zeros when the bias is not estimated); None until ready."""
        if not self.ready:
            return None
        return self.kf.x[self.i_b, 0].copy() if self.with_bias else np.zeros(3)

    @property
    def P(self) -> np.ndarray | None:
        """(6, 6) covariance of [p_bt_b, v_b]; None until ready."""
        return self.kf.P[0:6, 0:6].copy() if self.ready else None

    @property
    def P_full(self) -> np.ndarray | None:
        return self.kf.P.copy() if self.ready else None

    # ------------------------------------------------------------- model
    def transition(self, omega_b: np.ndarray, dt: float,
                   p_bt_b: np.ndarray | None = None,
                   v_b: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """F, B, Q of one step with ω_b held over dt (module docstring); Q's gyro terms use p, v.

        Returns arrays owned by the filter (overwritten by the next call).
        """
        R, G1, G2 = rotation_integrals(omega_b, dt)
        F, B = self._F, self._B
        # F = [[R, -dt R, Γ2], [0, R, -Γ1], [0, 0, I]]
        F[0:3, 0:3] = R
        F[0:3, 3:6] = -dt * R
        F[3:6, 3:6] = R
        if self.with_bias:
            F[0:3, 6:9] = G2
            F[3:6, 6:9] = -G1
        # B = [-Γ2; Γ1; 0]
        B[0:3, :] = -G2
        B[3:6, :] = G1
        Q = self._Q
        Q[:] = self._q_white(dt)
        if p_bt_b is not None and v_b is not None:
            # gyro noise through -[ω]^ p and -[ω]^ v:  q_ω dt [[p]^; [v]^] [[p]^; [v]^]'
            S = np.vstack([skew(p_bt_b), skew(v_b)])
            Q[0:6, 0:6] += (self.q_omega * dt) * (S @ S.T)
        return F, B, Q

    def _q_white(self, dt: float) -> np.ndarray:
        """The accelerometer part of Q (noise and bias random walk): depends on dt only, cached."""
        if self._q_cache is not None and self._q_cache[0] == dt:
            return self._q_cache[1]
        n, i3 = self.n, np.eye(3)
        qa, qb = self.q_a, self.q_ba
        Q = np.zeros((n, n))
        Q[0:3, 0:3] = qa * dt ** 3 / 3.0 * i3
        Q[0:3, 3:6] = Q[3:6, 0:3] = -qa * dt ** 2 / 2.0 * i3
        Q[3:6, 3:6] = qa * dt * i3
        if self.with_bias:
            Q[0:3, 0:3] += qb * dt ** 5 / 20.0 * i3
            Q[0:3, 3:6] += -qb * dt ** 4 / 8.0 * i3
            Q[3:6, 0:3] += -qb * dt ** 4 / 8.0 * i3
            Q[3:6, 3:6] += qb * dt ** 3 / 3.0 * i3
            Q[0:3, 6:9] = Q[6:9, 0:3] = qb * dt ** 3 / 6.0 * i3
            Q[3:6, 6:9] = Q[6:9, 3:6] = -qb * dt ** 2 / 2.0 * i3
            Q[6:9, 6:9] = qb * dt * i3
        self._q_cache = (dt, Q)
        return Q

    # -------------------------------------------------------------- steps
    def predict(self, omega_b: np.ndarray, accel_b: np.ndarray, dt: float) -> None:
        """Propagate over dt with the rate ``omega_b`` [rad/s] and specific force ``accel_b`` [m/s²]."""
        if self._core is not None:
            self._core.predict(omega_b, accel_b, dt)
            return
        if not (np.isfinite(omega_b).all() and np.isfinite(accel_b).all()):
            self.rejected["predict_nonfinite"] += 1
            return
        omega_b = np.array(omega_b, dtype=float)
        accel_b = np.array(accel_b, dtype=float)
        if (np.abs(omega_b).max() > self.cfg.max_angular_rate
                or np.abs(accel_b).max() > self.cfg.max_specific_force):
            self.rejected["predict_out_of_range"] += 1
            return
        if not (math.isfinite(dt) and dt >= 0.0):
            self.rejected["predict_bad_dt"] += 1
            return
        prev = self._prev if self._prev is not None else (omega_b, accel_b)
        self._prev = (omega_b, accel_b)
        if not self.ready or dt == 0.0:
            return
        self._since_sample += dt
        # ω̄ = ½ (ω_{k-1} + ω_k),  ā = ½ (a_{k-1} + a_k)
        omega_bar = 0.5 * (prev[0] + omega_b)
        accel_bar = 0.5 * (prev[1] + accel_b)
        x = self.kf.x[:, 0]
        F, B, Q = self.transition(omega_bar, dt, x[0:3], x[3:6])
        x_prev, P_prev = self.kf.x, self.kf.P
        # x = F x + B u;  P = F P F' + Q
        self.kf.predict(u=accel_bar.reshape(3, 1), B=B, F=F, Q=Q)
        if not (np.isfinite(self.kf.x).all() and np.isfinite(self.kf.P).all()):
            self.kf.x, self.kf.P = x_prev, P_prev            # last line of defence
            self.rejected["predict_nonfinite"] += 1

    def update(self, p_bt_meas: np.ndarray) -> bool:
        """Camera update with the measured p_bt_b [m] (Eq. 76); True if the sample was used."""
        if self._core is not None:
            return self._core.update(p_bt_meas)
        if np.size(p_bt_meas) != 3:
            self.rejected["bad_shape"] += 1
            return False
        if not all_finite(p_bt_meas):
            self.rejected["nonfinite"] += 1
            return False
        z = np.array(p_bt_meas, dtype=float).reshape(3, 1)
        if not self.ready:
            self._initialise(z[:, 0], keep=False)
            return True
        x, P = self.kf.x, self.kf.P
        if self.augmented:
            x, P = self._markov_step(x, P)
        H = self.H
        # y = z - H x;  S = H P H' + R
        y = z - H @ x
        S = H @ P @ H.T + self.R
        nis = float(y[:, 0] @ np.linalg.solve(S, y[:, 0]))
        self.last_nis = nis
        if not nis <= self.gate:
            if self.consecutive_rejections >= self.cfg.max_consecutive_rejections:
                self.reinitialised += 1
                self._initialise(z[:, 0], keep=True)
                return True
            self.rejected["gate"] += 1
            self.consecutive_rejections += 1
            return False
        x_prev, P_prev = self.kf.x, self.kf.P
        self.kf.x, self.kf.P = x, P
        # x = x + K y;  P = (I - KH) P (I - KH)' + K R K'   (filterpy, Joseph form)
        self.kf.update(z, R=self.R, H=H)
        if not (np.isfinite(self.kf.x).all() and np.isfinite(self.kf.P).all()):
            self.kf.x, self.kf.P = x_prev, P_prev            # last line of defence
            self.rejected["nonfinite"] += 1
            return False
        self.kf.P = 0.5 * (self.kf.P + self.kf.P.T)
        self._since_sample = 0.0
        self.consecutive_rejections = 0
        return True

    # ------------------------------------------------------------ helpers
    def _markov_step(self, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 77 over the n camera epochs since the last processed sample (new arrays)."""
        n_epochs = max(1, round(self._since_sample * self.cam_rate))
        k = self.K_cam ** n_epochs
        ie = self.i_e
        x, P = x.copy(), P.copy()
        x[ie] *= k
        P[ie, :] *= k
        P[:, ie] *= k
        P[ie, ie] += (1.0 - k * k) * self.sigma_cam ** 2 * np.eye(3)
        return x, P

    def _initialise(self, z: np.ndarray, keep: bool) -> None:
        """p̂_bt = z, v̂_b = 0, b̂_a = its prior, ε̂ = 0 (``keep``: v̂_b and b̂_a kept,
        covariances reset).

        With augmentation the sample's error is p_bt - z = -(ε + w), hence
        P_pp = σ² + floor², P_pε = -σ², P_εε = σ².
        """
        x = np.zeros((self.n, 1)) if not keep else self.kf.x.copy()
        x[0:3, 0] = z
        if self.augmented:
            x[self.i_e, 0] = 0.0
        if not keep:
            x[3:6, 0] = 0.0
            if self.with_bias:
                x[self.i_b, 0] = self.b_a0
        P = np.zeros((self.n, self.n))
        var, floor2 = self.sigma_cam ** 2, self.cfg.measurement_noise_floor ** 2
        i3 = np.eye(3)
        P[0:3, 0:3] = (var + floor2) * i3
        if self.augmented:
            P[self.i_e, self.i_e] = var * i3
            P[0:3, self.i_e] = P[self.i_e, 0:3] = -var * i3
        P[3:6, 3:6] = self.cfg.initial_velocity_sigma ** 2 * i3
        if self.with_bias:
            P[self.i_b, self.i_b] = self.sigma_ba0 ** 2 * i3
        self.kf.x, self.kf.P = x, P
        self._since_sample = 0.0
        self.consecutive_rejections = 0
        self.ready = True


class RateCorrector:
    """ω_b at tick k without waiting for the attitude EKF's tick k (frames: base).

    The EKF's published rate is ω̂(k) = ω_m(k) - b̂_ω(k), so its bias estimate
    as of tick k-1 is b̂_ω(k-1) = ω_m(k-1) - ω̂(k-1), and ω_b(k) = ω_m(k) - b̂_ω(k-1).
    b̂_ω moves only at the star tracker's 3 Hz updates, by steps bounded by its
    prior (Table 3: b_ω,0 = 0.0017 rad/h = 4.7e-7 rad/s) against a gyro noise of
    σ_ω/√dt = 4.5e-6 rad/s per sample: a tick's lag on those ticks costs nothing
    measurable, and the two estimators no longer wait for each other (one serial
    hop less per tick through the graph).
    Before the first pair of samples, and across an invalid sample, the last
    bias estimate is kept (zero at first: the EKF's own initial estimate).
    """

    def __init__(self) -> None:
        self.bias = np.zeros(3)                   # b̂_ω [rad/s] as of the previous tick
        self._previous_gyro: np.ndarray | None = None

    def file_ekf_rate(self, omega_hat_previous: np.ndarray | None) -> None:
        """The EKF's ω̂ of the previous tick (None: missing or invalid)."""
        if omega_hat_previous is not None and self._previous_gyro is not None:
            self.bias = self._previous_gyro - omega_hat_previous

    def correct(self, omega_m: np.ndarray | None) -> np.ndarray | None:
        """ω_b = ω_m - b̂_ω for this tick's gyro sample (None: invalid sample)."""
        self._previous_gyro = omega_m
        return None if omega_m is None else omega_m - self.bias
