"""A realistic 20 s trajectory from the plant, for the estimator tests (no DDS).

:func:`plant_trajectory` runs :class:`sim_bridge.plant.PlantSim` once (cached
for the test session) with every source of base motion the flight software
will meet: the arm driven by joint torques, the VSCMGs gimballing and
spinning up, thruster pulses (pairs giving pure forces, single ones giving a
force and a torque) and a scripted 1 s push on link 5. The base starts 2.1 m
from the target (the world origin) with a slow drift and tumble, as the
camera and star tracker would see it during an approach.

:func:`measure` samples it with a :class:`sim_bridge.sensors.SensorSuite` of
a given seed and returns every measurement together with the sensors' true
biases at each tick (the truth the bias estimates are compared against).
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from sim_bridge.config import CONFIG_DIR
from sim_bridge.plant import PlantSim
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.schema import (ScriptedForce, load_actuators, load_plant, load_robot,
                               load_scenario, load_sensors)
from sim_bridge.sensors import SensorSuite, TrueSignals

SENSORS = load_sensors()
DURATION = 20.0   # [s]

#: (start [s], thruster indices (0-based), on-time [s]) of the scripted pulses
PULSES = ((2.0, (0, 1), 0.030),     # +x pair: pure force
          (4.5, (4, 5), 0.020),     # +y pair
          (7.0, (8,), 0.025),       # single +z thruster: force and torque
          (11.0, (2, 3), 0.040),    # -x pair
          (13.5, (10, 11), 0.015),  # -z pair
          (16.0, (6,), 0.030))      # single -y thruster


@dataclass(frozen=True)
class Trajectory:
    """True signals at every tick k (t = k dt), arrays with a leading tick axis."""

    dt: float
    tick_ns: int
    t: np.ndarray                 # (n,) [s]
    q_tb: np.ndarray              # (n, 4) (x, y, z, w)
    p_tb_t: np.ndarray            # (n, 3) [m] base CoM in world
    v_b: np.ndarray               # (n, 3) [m/s] in base
    omega_b: np.ndarray           # (n, 3) [rad/s] in base
    specific_force_b: np.ndarray  # (n, 3) [m/s^2] in base
    q: np.ndarray                 # (n, 7) joints
    qd: np.ndarray
    tau: np.ndarray
    gimbal_angles: np.ndarray     # (n, 4)
    gimbal_rates: np.ndarray
    wheel_angles: np.ndarray
    wheel_speeds: np.ndarray

    @property
    def p_bt_b(self) -> np.ndarray:
        """(n, 3) [m] target (world origin) relative to the base, in base (Eq. 76's truth)."""
        return np.einsum("nji,nj->ni", np.array([quat_to_matrix(q) for q in self.q_tb]),
                         -self.p_tb_t)

    def signals(self, k: int) -> TrueSignals:
        return TrueSignals(q_tb=self.q_tb[k], p_tb_t=self.p_tb_t[k], omega_b=self.omega_b[k],
                           specific_force_b=self.specific_force_b[k], q=self.q[k],
                           qd=self.qd[k], tau=self.tau[k], gimbal_angles=self.gimbal_angles[k],
                           gimbal_rates=self.gimbal_rates[k], wheel_angles=self.wheel_angles[k],
                           wheel_speeds=self.wheel_speeds[k])


#: joint PD gains [Nm/rad], [Nm s/rad]: soft enough to stay stable with 200 Hz held torques
KP = np.array([10.0, 10.0, 10.0, 10.0, 0.5, 0.5, 0.1])
KD = np.array([1.0, 1.0, 1.0, 1.0, 0.05, 0.05, 0.01])
SWING = np.array([0.25, -0.2, 0.3, 0.2, -0.3, 0.25, 0.2])        # [rad] half amplitude
SWING_PERIOD = np.array([9.0, 7.0, 11.0, 6.0, 5.0, 8.0, 4.0])    # [s]


def _drive(sim: PlantSim, q0: np.ndarray) -> None:
    """Commands for the current tick: joint PD on a slow swing, VSCMGs, thruster pulses."""
    t = sim.t
    q_ref = q0 + SWING * (1.0 - np.cos(2.0 * np.pi * t / SWING_PERIOD))   # starts at rest
    sim.commands.joint_torques = KP * (q_ref - sim.q[7:14]) - KD * sim.v[6:13]
    sim.commands.gimbal_rates = 0.01 * np.sin(0.3 * np.pi * t + np.arange(4))
    sim.commands.wheel_accelerations = np.full(4, 0.3)     # spin-up, zero net torque
    on = np.zeros(12)
    for start, units, on_time in PULSES:
        if abs(t - start) < 0.5 * sim.dt:       # latched at this tick's PWM boundary
            on[list(units)] = on_time
    sim.commands.thruster_on_times = on


@functools.lru_cache(maxsize=1)
def plant_trajectory(duration: float = DURATION) -> Trajectory:
    """Run the plant once (about 5 s of CPU for 20 s) and keep its truth at every tick."""
    base = load_scenario(CONFIG_DIR / "scenarios" / "plant_free_drift.yaml")
    ini = dataclasses.replace(
        base.initial, base_position=np.array([-1.8, 0.9, -0.6]),
        base_orientation=np.array([0.1, -0.2, 0.3, 0.927362]) / np.linalg.norm(
            [0.1, -0.2, 0.3, 0.927362]),
        base_linear_velocity=np.array([0.012, -0.006, 0.004]),
        base_angular_velocity=np.array([0.004, -0.008, 0.006]),
        joint_velocities=np.zeros(7))
    push = ScriptedForce("push", "link_5", np.array([0.05, 0.0, 0.095]),
                         np.array([-0.4, -1.0, -0.6]), 8.0, 1.0)
    sc = dataclasses.replace(base, duration=duration, obstacles=(), forces=(push,), initial=ini)
    plant = load_plant()
    sim = PlantSim(load_robot(), load_actuators(), sc, plant)
    rows: dict[str, list] = {k: [] for k in ("t", "q_tb", "p_tb_t", "v_b", "omega_b", "sf", "q",
                                             "qd", "tau", "ga", "gr", "wa", "ws")}
    while True:
        tr = sim.truth()                         # as the plant node: truth, then step
        for key, val in (("t", tr.t), ("q_tb", tr.q[3:7]), ("p_tb_t", tr.q[0:3]),
                         ("v_b", tr.v[0:3]), ("omega_b", tr.v[3:6]),
                         ("sf", tr.specific_force_b), ("q", tr.q[7:14]), ("qd", tr.v[6:13]),
                         ("tau", tr.joint_torques), ("ga", tr.gimbal_angles),
                         ("gr", tr.gimbal_rates), ("wa", tr.wheel_angles),
                         ("ws", tr.wheel_speeds)):
            rows[key].append(np.copy(val))
        if sim.finished:
            break
        _drive(sim, ini.joint_positions)
        sim.step()
    a = {k: np.array(v) for k, v in rows.items()}
    return Trajectory(sim.dt, sim.tick_ns, a["t"], a["q_tb"], a["p_tb_t"], a["v_b"],
                      a["omega_b"], a["sf"], a["q"], a["qd"], a["tau"], a["ga"], a["gr"],
                      a["wa"], a["ws"])


@dataclass(frozen=True)
class Run:
    """One seeded sampling of a trajectory; None rows where a 3 Hz sensor did not sample."""

    omega_m: np.ndarray                 # (n, 3)
    accel_m: np.ndarray                 # (n, 3)
    star_tracker: list                  # n entries: (4,) or None
    camera: list                        # n entries: (3,) or None
    gyro_bias: np.ndarray               # (n, 3) true bias inside omega_m[k]
    accel_bias: np.ndarray              # (n, 3) true bias inside accel_m[k]


def measure(traj: Trajectory, seed: int, sensors=SENSORS) -> Run:
    suite = SensorSuite(sensors, seed=seed, control_rate=1.0 / traj.dt)
    om, ac, st, cam, bg, ba = [], [], [], [], [], []
    for k in range(traj.t.size):
        bg.append(suite.gyro_bias.copy())
        ba.append(suite.accel_bias.copy())
        m = suite.sample(k * traj.tick_ns, traj.signals(k))
        om.append(m.omega_m)
        ac.append(m.accel_m)
        st.append(m.star_tracker)
        cam.append(m.camera)
    return Run(np.array(om), np.array(ac), st, cam, np.array(bg), np.array(ba))


# ------------------------------------------------------------ Monte Carlo
@dataclass(frozen=True)
class MonteCarlo:
    """Both filters run together (the KF on the EKF's ω̂) over N seeded samplings of one trajectory.

    Arrays have shape (runs, ticks) or (runs, ticks, 3); NEES use the filters'
    own covariances: ``nees_att`` over [δθ, b_ω] (n = 6), ``nees_vel`` over
    [p_bt, v_b] (n = 6), ``nees_vel9`` over [p_bt, v_b, b_a] (n = 9).
    """

    t: np.ndarray
    nees_att: np.ndarray
    nees_vel: np.ndarray
    nees_vel9: np.ndarray
    err_v_b: np.ndarray           # v_b - v̂_b [m/s]
    err_b_omega: np.ndarray       # b_ω - b̂_ω [rad/s]
    err_b_a: np.ndarray           # b_a - b̂_a [m/s^2]
    diff_t: np.ndarray            # (m,) end time of each camera interval
    err_v_diff: np.ndarray        # (runs, m, 3) camera differencing minus the interval's mean v_b
    rejected: list                # per run: (ekf.rejected, kf.rejected)


def _camera_differencing(traj: Trajectory, run: Run) -> tuple[np.ndarray, np.ndarray]:
    """v_b from successive camera samples (Eq. 75 solved for v_b), against the interval mean.

    v_b ≈ -(z_k - z_j) / Δt - ω̄ x (z_k + z_j) / 2 with ω̄ the mean gyro rate over
    [t_j, t_k]; the truth it is compared with is the mean of v_b over the same
    interval (the quantity a difference measures: the fairest baseline).
    """
    ks = [k for k, z in enumerate(run.camera) if z is not None]
    ends, errs = [], []
    for j, k in zip(ks[:-1], ks[1:]):
        zj, zk = run.camera[j], run.camera[k]
        span = traj.t[k] - traj.t[j]
        w_bar = run.omega_m[j:k + 1].mean(axis=0)
        v_diff = -(zk - zj) / span - np.cross(w_bar, 0.5 * (zk + zj))
        v_true = np.trapezoid(traj.v_b[j:k + 1], traj.t[j:k + 1], axis=0) / span
        ends.append(traj.t[k])
        errs.append(v_diff - v_true)
    return np.array(ends), np.array(errs)


def run_filters(traj: Trajectory, run: Run, ekf, kf) -> dict:
    """Drive one EKF and one KF through a sampled run as the nodes would; errors and NEES."""
    from sim_bridge.rotations import quat_conjugate, quat_multiply, quat_to_rotvec
    p_bt = traj.p_bt_b
    n = traj.t.size
    e_att, e_vel = np.zeros((n, 6)), np.zeros((n, 9))
    P_att, P_vel = np.zeros((n, 6, 6)), np.zeros((n, 9, 9))
    nb = 9 if kf.with_bias else 6
    for k in range(n):
        dt = 0.0 if k == 0 else traj.dt
        ekf.predict(run.omega_m[k], dt)
        if run.star_tracker[k] is not None:
            ekf.update(run.star_tracker[k])
        omega = ekf.omega if ekf.omega is not None else run.omega_m[k]
        kf.predict(omega, run.accel_m[k], dt)
        if run.camera[k] is not None:
            kf.update(run.camera[k])
        e_att[k, 0:3] = quat_to_rotvec(quat_multiply(quat_conjugate(ekf.q), traj.q_tb[k]))
        e_att[k, 3:6] = run.gyro_bias[k] - ekf.bias
        P_att[k] = ekf.P
        x = kf.kf.x[:, 0]
        e_vel[k, 0:3] = p_bt[k] - x[0:3]
        e_vel[k, 3:6] = traj.v_b[k] - x[3:6]
        e_vel[k, 6:9] = run.accel_bias[k] - kf.accel_bias
        P_vel[k, :nb, :nb] = kf.kf.P[:nb, :nb]
    def nees(e, P):
        return np.einsum("ki,ki->k", e, np.linalg.solve(P, e[..., None])[..., 0])
    out = {"nees_att": nees(e_att, P_att), "nees_vel": nees(e_vel[:, :6], P_vel[:, :6, :6]),
           "nees_vel9": nees(e_vel, P_vel) if kf.with_bias else np.zeros(n),
           "err_v_b": e_vel[:, 3:6], "err_b_omega": e_att[:, 3:6], "err_b_a": e_vel[:, 6:9]}
    return out


def draw_biases(seed: int, sensors=SENSORS):
    """Sensors whose initial biases are drawn from the filters' priors N(0, rms(b_0)^2) per axis."""
    rng = np.random.default_rng([seed, 77])
    out = {}
    for name in ("gyro", "accelerometer"):
        imu = dict(getattr(sensors, name))
        sigma = float(np.sqrt(np.mean(np.asarray(imu["bias_initial"]) ** 2)))
        imu["bias_initial"] = rng.normal(0.0, sigma, 3)
        out[name] = imu
    return dataclasses.replace(sensors, **out)


@functools.lru_cache(maxsize=4)
def monte_carlo(runs: int = 20, first_seed: int = 1000, noise: str | None = None,
                random_biases: bool = True) -> MonteCarlo:
    """config/estimators.yaml's filters over ``runs`` sensor seeds (cached per arguments).

    ``noise`` overrides both filters' Eq. 77 treatment (augment | inflate |
    white). With ``random_biases`` each run's initial IMU biases are drawn
    from the filters' priors (:func:`draw_biases`): a NEES test is a test of
    the filter's Bayesian claim, and with Table 3's biases (the same in every
    run) the bias error would be one fixed 1-sigma vector that the average
    over runs cannot average out.
    """
    from flight.attitude_ekf import AttitudeEKF, load_attitude_ekf
    from flight.velocity_kf import VelocityKF, cold_prior, load_velocity_kf
    traj = plant_trajectory()
    # the biases are drawn from the data-sheet spread (draw_biases): the KF's prior is that
    ekf_cfg, kf_cfg = load_attitude_ekf(), cold_prior(load_velocity_kf(), SENSORS)
    if noise is not None:
        ekf_cfg = dataclasses.replace(ekf_cfg, star_tracker_noise=noise)
        kf_cfg = dataclasses.replace(kf_cfg, camera_noise=noise)
    rows: dict[str, list] = {}
    diff_t, diffs, rejected = None, [], []
    for seed in range(first_seed, first_seed + runs):
        run = measure(traj, seed, draw_biases(seed) if random_biases else SENSORS)
        ekf, kf = AttitudeEKF(ekf_cfg, SENSORS), VelocityKF(kf_cfg, SENSORS)
        for key, val in run_filters(traj, run, ekf, kf).items():
            rows.setdefault(key, []).append(val)
        diff_t, d = _camera_differencing(traj, run)
        diffs.append(d)
        rejected.append((dict(ekf.rejected), dict(kf.rejected)))
    a = {k: np.array(v) for k, v in rows.items()}
    return MonteCarlo(traj.t, a["nees_att"], a["nees_vel"], a["nees_vel9"], a["err_v_b"],
                      a["err_b_omega"], a["err_b_a"], diff_t, np.array(diffs), rejected)


def constant_rate_samples(seed: int, duration: float, omega_b: np.ndarray,
                          q0_tb: np.ndarray = np.array([0.0, 0.0, 0.0, 1.0]),
                          sensors=SENSORS, rate: float = 200.0):
    """Gyro and star-tracker samples of a spin at constant ``omega_b`` (exact: q = q0 ⊗ exp(ω t)).

    Yields (k, omega_m, q_meas or None, true gyro bias inside omega_m, true q_tb)
    per tick, from the SensorSuite's own gyro and star-tracker models (the
    other sensors are not sampled: this keeps a 600 s run to a few seconds; the reference
    suite, whose models can be sampled one by one).
    """
    from sim_bridge.clock import due, tick_ns
    from sim_bridge.rotations import euler_xyz_to_quat, quat_multiply, rotvec_to_quat
    suite = SensorSuite(sensors, seed=seed, control_rate=rate, numerics_choice="python")
    tick = tick_ns(rate)
    st_rate = sensors.star_tracker["rate"]
    dq = rotvec_to_quat(np.asarray(omega_b) / rate)
    q = np.asarray(q0_tb, dtype=float) / np.linalg.norm(q0_tb)
    for k in range(int(round(duration * rate)) + 1):
        bias = suite.gyro_bias.copy()
        omega_m = suite.gyro.measure(omega_b)
        q_meas = None
        if due(k * tick, st_rate, tick):
            q_meas = quat_multiply(q, euler_xyz_to_quat(suite.star_tracker.sample()))
        yield k, omega_m, q_meas, bias, q
        q = quat_multiply(q, dq)
        q = q / np.linalg.norm(q)
