"""Sensor models (Sect. VI.B, Table 3): what the flight software sees of the truth.

* Gyro and accelerometer, Eq. 74: ``y = x + b + eta``, ``b_dot = eta_b``.
  Continuous densities are discretised for the tick dt: white noise of density
  sigma [unit s^(1/2)] has per-sample standard deviation ``sigma / sqrt(dt)``;
  a bias random walk of density sigma_b grows by ``sigma_b sqrt(dt)`` per sample.
* Star tracker and camera, Eq. 77: exponentially correlated error
  ``eps_{k+1} = K eps_k + sqrt(1 - K^2) N(0, sigma)``, ``K = exp(-1 / (f_a T))``,
  started from its stationary distribution. The star tracker's error is on the
  roll-pitch-yaw angles, applied in the body frame: ``q_m = q (x) q(eps)``.
  The camera measures p_bt, the target (world origin) relative to the base, in base.
* Wrist force/torque sensor (ours, an ATI-class sensor, frame ee): the grasp
  wrench plus white noise per sample and a random-walk bias per axis (Eq. 74's
  form, with per-sample white noise as F/T datasheets give it).
* Encoders, joint velocities, VSCMG gimbal/wheel encoders and tachometers:
  white Gaussian per sample;
  joint torque sensors: uniform with the configured standard deviation
  (half-width sqrt(3) sigma).

Every noise process draws from its own stream, spawned from one seed
(``scenario seed``, ``sensors.seed_offset``), so a run is reproducible and a
change to one sensor leaves the others' samples unchanged.

With the compiled numerics (``sim_bridge.numerics``) the per-tick sensors run
in C++ (native/sensors.cpp) on the same streams' numbers, drawn
``BLOCK`` ticks at a time (the numbers drawn tick by tick, in the same order):
the same measurements. The star tracker and the camera (3 Hz) stay here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_bridge import numerics
from sim_bridge.clock import due, tick_ns, tick_s
from sim_bridge.rotations import euler_xyz_to_quat, quat_multiply, quat_to_matrix
from sim_bridge.schema import SensorsConfig

STREAMS = ("gyro_noise", "gyro_bias", "accel_noise", "accel_bias", "star_tracker", "camera",
           "encoders", "joint_velocity", "joint_torque", "tachometers", "wrist_noise",
           "wrist_bias")
#: The streams of the compiled sensors (native/sensors.cpp numbers them so): those of every
#: tick, then the wrist's (a scenario with a grasp).
NATIVE_STREAMS = ("gyro_noise", "gyro_bias", "accel_noise", "accel_bias", "encoders",
                  "joint_velocity", "joint_torque", "tachometers")
WRIST_STREAMS = ("wrist_noise", "wrist_bias")
#: [ticks] of random numbers the compiled sensors are handed at a time, per stream
BLOCK = 256


@dataclass
class TrueSignals:
    """The plant's truth a sensor suite samples (frames as in the ICD)."""

    q_tb: np.ndarray              # attitude R_tb, quaternion (x, y, z, w)
    p_tb_t: np.ndarray            # [m] base CoM in world
    omega_b: np.ndarray           # [rad/s] in base
    specific_force_b: np.ndarray  # [m/s^2] in base
    q: np.ndarray                 # [rad] joints
    qd: np.ndarray                # [rad/s]
    tau: np.ndarray               # [Nm] joint torques
    gimbal_angles: np.ndarray     # [rad]
    gimbal_rates: np.ndarray      # [rad/s]
    wheel_angles: np.ndarray      # [rad] relative to the gimbal
    wheel_speeds: np.ndarray      # [rad/s] relative to the gimbal
    wrist_force_e: np.ndarray | None = None    # [N] grasp force on the ee, in ee (no grasp: None)
    wrist_torque_e: np.ndarray | None = None   # [N m] about the ee origin, in ee


@dataclass
class Measurements:
    omega_m: np.ndarray           # gyro [rad/s]
    accel_m: np.ndarray           # accelerometer [m/s^2]
    star_tracker: np.ndarray | None   # quaternion (x, y, z, w), or None when not sampled
    camera: np.ndarray | None         # p_bt in base [m], or None
    q_m: np.ndarray
    qd_m: np.ndarray
    tau_m: np.ndarray
    gimbal_angles_m: np.ndarray
    gimbal_rates_m: np.ndarray
    wheel_angles_m: np.ndarray
    wheel_speeds_m: np.ndarray
    wrist_force_m: np.ndarray | None = None    # [N] wrist F/T sensor, in ee (no grasp: None)
    wrist_torque_m: np.ndarray | None = None   # [N m]


class CorrelatedNoise:
    """Eq. 77 exponentially correlated error at its own acquisition rate f_a."""

    def __init__(self, sigma: float, rate: float, correlation_time: float, size: int,
                 rng: np.random.Generator):
        self.sigma, self.rng = sigma, rng
        self.K = np.exp(-1.0 / (rate * correlation_time))
        self.eps = rng.normal(0.0, sigma, size)      # stationary start

    def sample(self) -> np.ndarray:
        """The current error, then one Eq. 77 step."""
        out = self.eps.copy()
        self.eps = self.K * self.eps + np.sqrt(1.0 - self.K ** 2) * self.rng.normal(
            0.0, self.sigma, self.eps.size)
        return out


class RandomWalkBias:
    """Eq. 74: white noise plus a random-walk bias, discretised for the sample time dt."""

    def __init__(self, sigma_noise: float, sigma_bias: float, bias_initial: np.ndarray,
                 dt: float, noise_rng: np.random.Generator, bias_rng: np.random.Generator):
        self.noise_std = sigma_noise / np.sqrt(dt)
        self.bias_step = sigma_bias * np.sqrt(dt)
        self.bias = np.array(bias_initial, dtype=float)
        self.noise_rng, self.bias_rng = noise_rng, bias_rng

    def measure(self, x: np.ndarray) -> np.ndarray:
        y = x + self.bias + self.noise_rng.normal(0.0, self.noise_std, 3)
        self.bias = self.bias + self.bias_rng.normal(0.0, self.bias_step, 3)
        return y


class SensorSuite:
    """All sensors of the robot; :meth:`sample` is called once per tick, in order
    (``numerics_choice``: compiled or the Python reference, see the module docstring)."""

    def __init__(self, cfg: SensorsConfig, seed: int, control_rate: float,
                 numerics_choice: str | None = None):
        self.cfg = cfg
        self.dt = tick_s(control_rate)
        self.tick = tick_ns(control_rate)
        seqs = np.random.SeedSequence([seed, cfg.seed_offset]).spawn(len(STREAMS))
        rng = {name: np.random.default_rng(s) for name, s in zip(STREAMS, seqs)}
        self.rng = rng
        g, a = cfg.gyro, cfg.accelerometer
        self.gyro = RandomWalkBias(g["sigma_noise"], g["sigma_bias"], g["bias_initial"], self.dt,
                                   rng["gyro_noise"], rng["gyro_bias"])
        self.accel = RandomWalkBias(a["sigma_noise"], a["sigma_bias"], a["bias_initial"],
                                    self.dt, rng["accel_noise"], rng["accel_bias"])
        st, cam = cfg.star_tracker, cfg.camera
        self.star_tracker = CorrelatedNoise(st["sigma"], st["rate"], st["correlation_time"], 3,
                                            rng["star_tracker"])
        self.camera = CorrelatedNoise(cam["sigma"], cam["rate"], cam["correlation_time"], 3,
                                      rng["camera"])
        self.torque_half_width = np.sqrt(3.0) * cfg.joint_torque["sigma"]
        w = cfg.wrist_ft
        self.wrist_bias = np.concatenate([w["bias_initial_force"], w["bias_initial_torque"]])
        self.wrist_noise_std = np.repeat([w["sigma_force"], w["sigma_torque"]], 3)
        self.wrist_bias_step = np.repeat([w["sigma_bias_force"], w["sigma_bias_torque"]],
                                         3) * np.sqrt(self.dt)
        self._core = _native_core(self) if numerics.use_native(numerics_choice) else None
        self._ticks_left = self._wrist_left = 0   # in the compiled sensors' blocks
        self._parts: list[slice] = []   # of the compiled sample's vector: omega_m ... wheels
        if self._core is not None:     # the state is the core's: none left here to go stale
            self.gyro.bias = self.accel.bias = self.wrist_bias = None

    @property
    def gyro_bias(self) -> np.ndarray:
        """b_omega now (Eq. 74)."""
        return self.gyro.bias if self._core is None else self._core.gyro_bias()

    @property
    def accel_bias(self) -> np.ndarray:
        """b_a now (Eq. 74)."""
        return self.accel.bias if self._core is None else self._core.accel_bias()

    def _refill(self, names: tuple[str, ...], widths: tuple[int, ...]) -> None:
        """The next BLOCK ticks of the streams ``names`` for the compiled sensors (the joint
        torque sensors' uniforms in [0, 1), standard normals for the others)."""
        for name, width in zip(names, widths):
            rng = self.rng[name]
            block = (rng.random((BLOCK, width)) if name == "joint_torque"
                     else rng.standard_normal((BLOCK, width)))
            self._core.refill((NATIVE_STREAMS + WRIST_STREAMS).index(name), block)

    def wrist(self, force_e: np.ndarray, torque_e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The wrist F/T sensor: y = x + b + eta (per sample), then one bias random-walk step."""
        if self._core is not None:
            if not self._wrist_left:
                self._refill(WRIST_STREAMS, (6, 6))
                self._wrist_left = BLOCK
            self._wrist_left -= 1
            y = self._core.wrist(force_e, torque_e)
            return y[:3], y[3:]
        y = (np.concatenate([force_e, torque_e]) + self.wrist_bias
             + self.rng["wrist_noise"].normal(0.0, self.wrist_noise_std))
        self.wrist_bias = self.wrist_bias + self.rng["wrist_bias"].normal(0.0,
                                                                          self.wrist_bias_step)
        return y[:3], y[3:]

    def sample(self, stamp_ns: int, x: TrueSignals) -> Measurements:
        cfg, rng = self.cfg, self.rng
        st = cam = None
        if due(stamp_ns, cfg.star_tracker["rate"], self.tick):
            st = quat_multiply(x.q_tb, euler_xyz_to_quat(self.star_tracker.sample()))
        if due(stamp_ns, cfg.camera["rate"], self.tick):
            p_bt_b = quat_to_matrix(x.q_tb).T @ (-x.p_tb_t)     # target at the world origin
            cam = p_bt_b + self.camera.sample()
        n, tach = x.q.size, cfg.tachometers
        k = x.gimbal_angles.size
        wrist = ((None, None) if x.wrist_force_e is None
                 else self.wrist(x.wrist_force_e, x.wrist_torque_e))
        if self._core is not None:
            if not self._ticks_left:
                self._refill(NATIVE_STREAMS, (3, 3, 3, 3, n, n, n, 4 * k))
                self._ticks_left = BLOCK
                ends = np.cumsum([0, 3, 3, n, n, n, k, k, k, k])
                self._parts = [slice(a, b) for a, b in zip(ends[:-1], ends[1:])]
            self._ticks_left -= 1
            y = self._core.sample(x.omega_b, x.specific_force_b, x.q, x.qd, x.tau,
                                  x.gimbal_angles, x.gimbal_rates, x.wheel_angles,
                                  x.wheel_speeds)
            omega, accel, q, qd, tau, ga, gr, wa, ws = [y[p] for p in self._parts]
            return Measurements(omega, accel, st, cam, q, qd, tau, ga, gr, wa, ws, *wrist)
        return Measurements(
            omega_m=self.gyro.measure(x.omega_b),
            accel_m=self.accel.measure(x.specific_force_b),
            star_tracker=st, camera=cam,
            q_m=x.q + rng["encoders"].normal(0.0, cfg.encoders["sigma"], n),
            qd_m=x.qd + rng["joint_velocity"].normal(0.0, cfg.joint_velocity["sigma"], n),
            tau_m=x.tau + rng["joint_torque"].uniform(-self.torque_half_width,
                                                      self.torque_half_width, n),
            gimbal_angles_m=x.gimbal_angles + rng["tachometers"].normal(
                0.0, tach["sigma_gimbal_angle"], k),
            gimbal_rates_m=x.gimbal_rates + rng["tachometers"].normal(
                0.0, tach["sigma_gimbal_rate"], k),
            wheel_angles_m=x.wheel_angles + rng["tachometers"].normal(
                0.0, tach["sigma_wheel_angle"], k),
            wheel_speeds_m=x.wheel_speeds + rng["tachometers"].normal(
                0.0, tach["sigma_wheel_speed"], k),
            wrist_force_m=wrist[0], wrist_torque_m=wrist[1])


def _native_core(suite: SensorSuite):
    """The compiled sensors (native/sensors.cpp) with ``suite``'s noise parameters and initial
    biases."""
    native = numerics.native_module("sim_bridge._native")
    cfg, tach = suite.cfg, suite.cfg.tachometers
    return native.SensorCore(
        gyro_noise_std=suite.gyro.noise_std, gyro_bias_step=suite.gyro.bias_step,
        gyro_bias=suite.gyro.bias, accel_noise_std=suite.accel.noise_std,
        accel_bias_step=suite.accel.bias_step, accel_bias=suite.accel.bias,
        encoder_sigma=cfg.encoders["sigma"], joint_velocity_sigma=cfg.joint_velocity["sigma"],
        torque_half_width=suite.torque_half_width,
        tachometer_sigmas=np.array([tach["sigma_gimbal_angle"], tach["sigma_gimbal_rate"],
                                    tach["sigma_wheel_angle"], tach["sigma_wheel_speed"]],
                                   dtype=float),
        wrist_noise_std=suite.wrist_noise_std.astype(float),
        wrist_bias_step=suite.wrist_bias_step.astype(float),
        wrist_bias=suite.wrist_bias.astype(float))
