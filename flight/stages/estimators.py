"""The two estimator stages (Sect. VI.B), side by side on the sensors' samples.

* :class:`AttitudeEKFStage`: the quaternion EKF, predicted with the gyro over
  the time since the previous valid IMU sample and updated with the star
  tracker on its 3 Hz ticks; outputs R_tb (once initialised from the first
  star-tracker sample) and the bias-corrected angular velocity (the raw gyro
  until initialised).
* :class:`VelocityKFStage`: the kinematic KF of p_bt and v_b (Eq. 75-76),
  predicted with the IMU and the rate ω_b = ω_m - b̂_ω, the bias as of the
  previous tick from the attitude EKF's rate (:class:`RateCorrector`, so the
  two stages never wait for each other), updated with the camera.

Fault policy: an unusable IMU sample (missing, non-finite, beyond the filter's
limits) is skipped: no propagation, the next valid sample propagates over the
whole gap, and the stage still answers with its held estimate (the velocity
KF marks the held parts of the twist, ``TwistEstimate.v_b_held`` /
``omega_b_held``); a WARN condition ``imu`` counts the samples in a row. An
unusable star-tracker or camera sample is skipped (the filter coasts); an
unusable EKF rate keeps the last bias estimate.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from flight.attitude_ekf import AttitudeEKF, AttitudeEKFConfig
from flight.velocity_kf import RateCorrector, VelocityKF, VelocityKFConfig
from sim_bridge.config import Fields
from sim_bridge.health import WARN, HealthLog, InputError, bounded, finite
from sim_bridge.schema import SensorsConfig
from sim_bridge.signals import ImuSample, TwistEstimate


@dataclass(frozen=True, slots=True)
class AttitudeEKFInputs:
    imu: ImuSample | None
    star_tracker: np.ndarray | None = None   # R_tb as (x, y, z, w), on its 3 Hz ticks


@dataclass(frozen=True, slots=True)
class AttitudeEKFOutputs:
    """In publishing order (the velocity KF takes the rate, one tick later)."""

    angular_velocity: np.ndarray           # [rad/s] bias-corrected omega_b in base
    attitude: np.ndarray | None = None     # R_tb as (x, y, z, w), once initialised


class _ImuGaps:
    """Consecutive ticks without a usable IMU sample, as the WARN condition ``imu``."""

    def __init__(self, health: HealthLog, text: str):
        self.health, self.text, self.count = health, text, 0

    def tick(self, ok: bool) -> None:
        if not ok:
            self.count += 1
            self.health.set("imu", WARN, self.text.format(n=self.count))
        elif self.count:
            self.count = 0
            self.health.clear("imu")


class AttitudeEKFStage:
    def __init__(self, cfg: AttitudeEKFConfig, sensors: SensorsConfig,
                 health: HealthLog | None = None, numerics: str | None = None):
        self.ekf = AttitudeEKF(cfg, sensors, numerics)
        self.slow_inputs = {"star_tracker": sensors.star_tracker["rate"]}   # [Hz]
        self.max_rate = cfg.max_angular_rate
        self.health = health or HealthLog()
        self.health.add_source(lambda: {f"ekf.{k}": v for k, v in self.ekf.rejected.items()}
                               | {"ekf.reinitialised": self.ekf.reinitialised})
        self._gaps = _ImuGaps(self.health, "IMU invalid for {n} samples: attitude and rate held")
        self._prev_ns: int | None = None
        self._last_omega_m: np.ndarray | None = None

    @classmethod
    def from_config(cls, section: Callable[[str], Fields], health: HealthLog | None = None,
                    numerics: str | None = None) -> "AttitudeEKFStage":
        """Built from the config sections ``attitude_ekf`` and ``sensors`` (noise, rates)."""
        return cls(AttitudeEKFConfig.from_fields(section("attitude_ekf")),
                   SensorsConfig.from_fields(section("sensors")), health, numerics)

    def step(self, ns: int, u: AttitudeEKFInputs) -> AttitudeEKFOutputs:
        health, ekf = self.health, self.ekf
        omega_m = None if u.imu is None else health.read(
            "imu", lambda: bounded(u.imu.omega, health.topic("imu"), self.max_rate))
        if omega_m is not None:
            dt = 0.0 if self._prev_ns is None else (ns - self._prev_ns) * 1e-9
            self._prev_ns = ns          # a skipped sample: the next one propagates over the gap
            ekf.predict(omega_m, dt)
            self._last_omega_m = omega_m
        self._gaps.tick(omega_m is not None)
        if u.star_tracker is not None:
            ekf.update(u.star_tracker)
        omega = ekf.omega if ekf.ready else self._last_omega_m
        if omega is None or not finite(omega):
            omega = np.zeros(3)         # no valid gyro sample yet: nothing better to say
        return AttitudeEKFOutputs(omega, ekf.q if ekf.ready and finite(ekf.q) else None)


@dataclass(frozen=True, slots=True)
class VelocityKFInputs:
    imu: ImuSample | None
    angular_velocity: np.ndarray | None = None   # the attitude EKF's rate of the previous tick
    camera: np.ndarray | None = None             # [m] p_bt in base, on its 3 Hz ticks


@dataclass(frozen=True, slots=True)
class VelocityKFOutputs:
    base_twist: TwistEstimate | None = None       # once initialised (first camera sample)
    target_position: np.ndarray | None = None     # [m] p_bt in base


class VelocityKFStage:
    def __init__(self, cfg: VelocityKFConfig, sensors: SensorsConfig,
                 health: HealthLog | None = None, numerics: str | None = None):
        self.kf = VelocityKF(cfg, sensors, numerics)
        self.slow_inputs = {"camera": sensors.camera["rate"]}               # [Hz]
        self.max_rate, self.max_accel = cfg.max_angular_rate, cfg.max_specific_force
        gyro_var = sensors.gyro["sigma_noise"] ** 2 * sensors.rate        # per-sample variance
        self._cov = np.zeros((6, 6))          # the twist's covariance but the v_b block
        self._cov[3:6, 3:6] = np.eye(3) * gyro_var
        self.rates = RateCorrector()
        self.health = health or HealthLog()
        self.health.add_source(lambda: {f"kf.{k}": v for k, v in self.kf.rejected.items()}
                               | {"kf.reinitialised": self.kf.reinitialised})
        self._gaps = _ImuGaps(self.health, "IMU or rate invalid for {n} samples: estimate "
                                           "held, covariance marked -1")
        self._prev_ns: int | None = None
        self.omega = np.zeros(3)       # last valid angular velocity (held over invalid samples)

    @classmethod
    def from_config(cls, section: Callable[[str], Fields], health: HealthLog | None = None,
                    numerics: str | None = None) -> "VelocityKFStage":
        """Built from the config sections ``velocity_kf`` and ``sensors`` (noise, rates)."""
        return cls(VelocityKFConfig.from_fields(section("velocity_kf")),
                   SensorsConfig.from_fields(section("sensors")), health, numerics)

    def _checked(self, key: str, *reads: tuple[np.ndarray | None, float]) -> list:
        """Each value bounded by its limit (None where not); one rejection per input."""
        out, first = [], None
        for value, limit in reads:
            try:
                out.append(None if value is None else bounded(value, self.health.topic(key), limit))
            except InputError as exc:
                out.append(None)
                first = first or exc
        if first is not None:
            self.health.reject(key, first)
        return out

    def step(self, ns: int, u: VelocityKFInputs) -> VelocityKFOutputs:
        kf = self.kf
        accel, gyro = ((None, None) if u.imu is None else self._checked(
            "imu", (u.imu.accel, self.max_accel), (u.imu.omega, self.max_rate)))
        if u.angular_velocity is not None:
            (omega_hat,) = self._checked("angular_velocity", (u.angular_velocity, self.max_rate))
            self.rates.file_ekf_rate(omega_hat)
        omega = self.rates.correct(gyro)
        if accel is not None and omega is not None:
            dt = 0.0 if self._prev_ns is None else (ns - self._prev_ns) * 1e-9
            self._prev_ns = ns          # a skipped sample: the next one predicts over the gap
            kf.predict(omega, accel, dt)
        if omega is not None:
            self.omega = omega
        self._gaps.tick(accel is not None and omega is not None)
        if u.camera is not None:
            kf.update(u.camera)
        if not (kf.ready and finite(kf.v_b, kf.p_bt, kf.P[3:6, 3:6])):
            return VelocityKFOutputs()
        cov = self._cov.copy()                      # gyro white noise per sample (omega_b)
        cov[0:3, 0:3] = kf.P[3:6, 3:6]              # v_b block of the filter
        twist = TwistEstimate(kf.v_b, self.omega, cov, v_b_held=accel is None,
                              omega_b_held=omega is None)
        return VelocityKFOutputs(twist, kf.p_bt)
