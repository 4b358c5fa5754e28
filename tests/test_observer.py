"""The momentum observer against the exact plant (PlantSim, VSCMG joints included).

Measurements are ideal: the plant's true state at each 200 Hz tick, the joint
torques it held over the tick, and the thrusters' force and torque averaged
over the tick with the plant's own RK4 nodes. What remains is the observer's
discretisation: the trapezoid on the state-dependent integrand (error
O(dt^2), measured to scale as dt^2 between 200 Hz and 1 kHz), and the plant's
RK4 error (~1e-9). Tolerances below are stated with the measured figures.
"""
from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
import yaml

from flight.dynamics import FlightDynamics
from flight.observer import MomentumObserver, ObserverInputs, load_observer
from sim_bridge.config import CONFIG_DIR, ConfigError
from sim_bridge.model import build_model
from sim_bridge.plant import PlantSim, Truth
from sim_bridge.rotations import quat_to_matrix
from sim_bridge.schema import ScriptedForce
from test_plant_physics import ACT, BASE_SCENARIO, ROBOT, drive, make_sim

CFG = load_observer()
T_ON = 0.1                                   # [s] step force start (tick 20)
#: Paper's joint gains (Sect. VI.A) holding the arm at its initial angles during a step test.
K_Q = np.array([70.0, 70.0, 70.0, 70.0, 1.0, 1.0, 0.2])    # [N m/rad]
D_Q = np.array([10.5, 10.5, 10.5, 10.5, 0.7, 0.7, 0.04])   # [N m s/rad]


# ------------------------------------------------------------------ harness
def thruster_average(sim: PlantSim) -> tuple[np.ndarray, np.ndarray]:
    """Force and torque about B (in B) of the thrusters, averaged over the coming tick.

    Averages over the plant's RK4 nodes (Simpson per substep) on a copy of its
    thruster state, so the impulse is the one the plant integrates.
    """
    cluster = copy.deepcopy(sim.thrusters)
    if sim.tick % sim.pwm_ticks == 0:
        cluster.latch(sim.t, sim.commands.thruster_on_times)
    h = sim.dt / sim.substeps
    f, m = np.zeros(3), np.zeros(3)
    for k in range(sim.substeps):
        for t, w in ((sim.t + k * h, 1.0), (sim.t + (k + 0.5) * h, 4.0), (sim.t + (k + 1) * h, 1.0)):
            fk, mk = cluster.wrench(t)
            f, m = f + w * fk, m + w * mk
    return f / (6 * sim.substeps), m / (6 * sim.substeps)


def ideal_inputs(tr: Truth, f_b: np.ndarray, m_b: np.ndarray) -> ObserverInputs:
    q, v = tr.q, tr.v
    return ObserverInputs(q_arm=q[7:14], qd_arm=v[6:13], omega_b=v[3:6], R_tb=quat_to_matrix(q[3:7]),
                          v_b=v[0:3], tau=tr.joint_torques, f_b=f_b, gamma=tr.gimbal_angles,
                          gamma_dot=tr.gimbal_rates, omega_w=tr.wheel_speeds, m_b=m_b)


class PlantRun:
    """A PlantSim whose true state feeds a MomentumObserver every tick (the reference plant:
    :func:`thrust_average` reads its Python thruster state)."""

    def __init__(self, sim: PlantSim):
        assert sim._core is None, "PlantRun needs the reference plant (make_sim(numerics='python'))"
        self.sim = sim
        self.dyn = FlightDynamics(ROBOT, ACT.vscmg)
        self.obs = MomentumObserver(self.dyn, CFG)
        self.truth = sim.truth()
        self.obs.update(sim.t, ideal_inputs(self.truth, np.zeros(3), np.zeros(3)))

    def hold_arm(self, q_arm: np.ndarray) -> None:
        """Joint PD to q_arm, from the current true state (applied over the next tick)."""
        q, v = self.truth.q, self.truth.v
        self.sim.commands.joint_torques = -K_Q * (q[7:14] - q_arm) - D_Q * v[6:13]

    def step(self) -> Truth:
        f_b, m_b = thruster_average(self.sim)
        self.sim.step()
        self.truth = self.sim.truth()
        self.obs.update(self.sim.t, ideal_inputs(self.truth, f_b, m_b))
        return self.truth


class ExternalReference:
    """True (f_ext_t, m_ext_c, tau_ext_star) of a point force, from an independent Jacobian.

    J^T F with a probe frame at the point (Eq. 3), then Gamma^-T (Eq. 12) with
    a FlightDynamics of its own.
    """

    def __init__(self, body: str, point_i: np.ndarray, f_t: np.ndarray):
        rm = build_model(ROBOT)
        self.model = rm.model
        self.frame = self.model.addFrame(pin.Frame("probe", rm.body_joints[body], 0,
                                                   pin.SE3(np.eye(3), point_i),
                                                   pin.FrameType.OP_FRAME))
        self.data = self.model.createData()
        self.dyn = FlightDynamics(ROBOT, ACT.vscmg)
        self.f_t = f_t

    def at(self, q: np.ndarray) -> np.ndarray:
        """[f_ext_t, m_ext_c, tau_ext_star] (13) at q = [p_tb, quat R_tb, q_arm] (flight model)."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.frame, pin.LOCAL_WORLD_ALIGNED)
        Q = J[0:3].T @ self.f_t
        self.dyn.update(q[7:14], np.zeros(4))           # gimbal angles do not enter Eq. 12
        return np.concatenate(self.dyn.forces_to_decoupled(quat_to_matrix(q[3:7]), Q[0:3], Q[3:6],
                                                           Q[6:]))

    def __call__(self, tr: Truth) -> np.ndarray:
        return self.at(tr.q[0:14])


def step_run(body: str, point_i: np.ndarray, f_t: np.ndarray, t_end: float):
    """PD-held arm, idle VSCMGs and thrusters, a step force from T_ON; residual and filtered truth.

    Returns (t, r, s, ref, detected) per tick after the first: residuals (with the
    isolation's f_ext_t_iso_hat as rows 13-15), true external forces (rows 13-15:
    f_ext_t again), Eq. 21 applied to the truth exactly (the same exp(-K dt)
    pole, the trapezoid of the true signal over each tick) and Eq. 22. The
    plant holds a scripted force over whole substeps from T_ON, so the step
    starts exactly on the tick boundary.
    """
    sf = ScriptedForce("step", body, point_i, f_t, T_ON, 10.0)
    run = PlantRun(make_sim(duration=t_end, forces=[sf], joint_velocities=np.zeros(7),
                            numerics="python"))
    truth_of = ExternalReference(body, point_i, f_t)
    q_hold = BASE_SCENARIO.initial.joint_positions
    K = np.concatenate([run.obs._K, np.full(3, CFG.K_f_isolation)])
    a = np.exp(-K * run.sim.dt)
    s_prev = np.zeros(16)
    ref, out = np.zeros(16), []
    while not run.sim.finished:
        on = run.sim.t + 0.5 * run.sim.dt >= T_ON       # force active over this tick
        if on and not s_prev.any():
            s_prev = np.tile(truth_of(run.truth), 2)[:16]
        run.hold_arm(q_hold)
        tr = run.step()
        s = np.tile(truth_of(tr), 2)[:16] if on else np.zeros(16)
        ref = a * ref + (1 - a) * 0.5 * (s_prev + s)
        s_prev = s
        out.append((tr.t, np.concatenate([run.obs.r, run.obs.f_ext_t_iso_hat]), s, ref.copy(),
                    run.obs.detect().collision))
    return run, out


# -------------------------------------------------------------------- tests
PAPER_FORCE = np.array([-4.0, -10.0, -6.0])   # [N] world, Sect. VI.C.1


def link5_pushing_point() -> np.ndarray:
    """Midsection of link 5 on its surface where the paper's force pushes in (frame link_5)."""
    dyn = FlightDynamics(ROBOT, ACT.vscmg)
    dyn.update(BASE_SCENARIO.initial.joint_positions, np.zeros(4))
    R = dyn.body_kinematics()[0][5]
    f_i = R.T @ PAPER_FORCE
    radial = np.array([f_i[0], f_i[1], 0.0])
    link = ROBOT.links[4]
    return np.array([0.0, 0.0, 0.5 * link.length]) - link.shape.radius * radial / np.linalg.norm(radial)


@pytest.fixture(scope="module")
def paper_step():
    """The paper's force on link 5 for 1.05 s from T_ON (5 time constants of K_f = 5 s^-1)."""
    return step_run("link_5", link5_pushing_point(), PAPER_FORCE, T_ON + 5.0 / CFG.K_f + 0.05)


def at(out, t):
    return next(row for row in out if row[0] >= t - 1e-9)


@pytest.mark.parametrize("name,block,K", [("f_ext_t", slice(0, 3), CFG.K_f),
                                          ("m_ext_c", slice(3, 6), CFG.K_m),
                                          ("tau_ext_star", slice(6, 13), CFG.K_tau),
                                          ("f_ext_t_iso", slice(13, 16), CFG.K_f_isolation)])
def test_step_wrench_gives_the_first_order_response(paper_step, name, block, K):
    """(a) Eq. 21: each residual is the first-order filter of the true external force.

    Over [T_ON, T_ON + 5/K]: |r - ref| <= 2e-5 max|s| (ref: Eq. 21 applied to
    the truth with the observer's pole; what differs is the trapezoid on the
    state terms with the arm nearly still; measured 2.5e-10 (f), 1.5e-6 (m),
    4.5e-6 (tau); f_ext_t_iso_hat, Eq. 20a at K_f_isolation for the isolation, like
    f). At T_ON + 5/K: |r - s| <= 2.5e-2 |s|: e^-5 = 0.67 % of the
    step still to come plus the filter's lag behind s, which drifts as the
    PD-held arm gives under the force and the base turns (measured 0.67 % (f,
    constant in world), 1.05 % (m), 1.62 % (tau)).
    """
    run, out = paper_step
    window = [row for row in out if T_ON <= row[0] <= T_ON + 5.0 / K + 1e-9]
    scale = max(np.linalg.norm(row[2][block]) for row in window)
    follow = max(np.linalg.norm(row[1][block] - row[3][block]) for row in window)
    t5, r5, s5, _, _ = at(out, T_ON + 5.0 / K)
    final = np.linalg.norm(r5[block] - s5[block]) / np.linalg.norm(s5[block])
    print(f"{name}: |s| = {scale:.3f}, max |r - ref| / |s| = {follow / scale:.2e}, "
          f"|r - s| / |s| at 5 tau = {final:.2e}")
    assert follow <= 2e-5 * scale
    assert final <= 2.5e-2
    # largest component at the first sample from one time constant on, against 1 - e^-K(t - T_ON)
    # (the discretisation is exact; the drift of s as the arm gives adds up to ~1e-3)
    k = int(np.argmax(np.abs(s5[block])))
    t1, r1, s1, _, _ = at(out, T_ON + 1.0 / K)
    assert r1[block][k] / s1[block][k] == pytest.approx(1.0 - np.exp(-K * (t1 - T_ON)), abs=2e-3)


def test_detection_rises_with_the_step_only(paper_step):
    """Eq. 22: nothing above threshold before the force, a collision in its first tick (measured)."""
    run, out = paper_step
    assert not any(row[4] for row in out if row[0] < T_ON)
    first = next(row[0] for row in out if row[4])
    assert T_ON < first <= T_ON + run.sim.dt + 1e-9
    comps = run.obs.detect().components()
    assert comps and all(c.startswith(("m_ext_c.", "tau_ext_star.joint_")) for c in comps)


def test_zero_residual_while_arm_vscmgs_and_thrusters_move():
    """(b) No contact, everything moving: |f| < 1e-4 N, |m| < 1e-4 N m, |tau| < 0.05 N m.

    The arm is driven hard (test_plant_physics.drive: joint speeds up to 25
    rad/s), gimbals slew, wheels accelerate, unbalanced thrusters fire (a
    torque m_b about B). Measured max: 2.1e-5 N, 6.6e-5 N m, 0.028 N m (joint
    4, the trapezoid error, quartered at 400 Hz); never a detection.
    """
    run = PlantRun(make_sim(duration=2.0, numerics="python"))
    on_times = np.array([0.02, 0.02, 0.0, 0.0, 0.01, 0.03, 0.0, 0.0, 0.0, 0.0, 0.015, 0.015])
    peak, joint_speed, detected = np.zeros(13), 0.0, False
    while not run.sim.finished:
        drive(run.sim)
        run.sim.commands.thruster_on_times = on_times
        tr = run.step()
        peak = np.maximum(peak, np.abs(run.obs.r))
        joint_speed = max(joint_speed, np.abs(tr.v[6:13]).max())
        detected |= run.obs.detect().collision
    print(f"max |r|: f {peak[0:3].max():.2e} N, m {peak[3:6].max():.2e} N m, "
          f"tau {peak[6:].max():.2e} N m; max joint speed {joint_speed:.1f} rad/s")
    assert joint_speed > 5.0 and np.abs(tr.gimbal_rates).max() > 0.1
    assert peak[0:3].max() < 1e-4 and peak[3:6].max() < 1e-4 and peak[6:].max() < 0.05
    assert not detected


JUMP_TICK = 20                        # the sample where the velocity estimate is corrected
DV_T = np.array([2.0e-3, -4.0e-3, 3.0e-3])   # [m/s] the correction, world (a camera update's
                                             # size while the KF converges)


def velocity_jump_run(covariance_drops: bool, dv_t: np.ndarray = DV_T,
                      forces=()) -> tuple[np.ndarray, float]:
    """The plant with the arm held (and ``forces``), the v_b estimate offset by ``dv_t``
    (world: a constant offset of h_t_t) from JUMP_TICK on; P_v_b constant, or dropping at
    JUMP_TICK (a measurement update).
    Returns [f_ext_t_hat, f_ext_t_iso_hat] per sample, and the tick [s]."""
    run = PlantRun(make_sim(duration=0.2, joint_velocities=np.zeros(7), forces=forces,
                            numerics="python"))
    q_hold, out = BASE_SCENARIO.initial.joint_positions, []
    while not run.sim.finished:
        run.hold_arm(q_hold)
        f_b, m_b = thruster_average(run.sim)
        run.sim.step()
        run.truth = tr = run.sim.truth()
        jumped = run.sim.tick >= JUMP_TICK
        P_v_b = np.eye(3) * (1e-6 if jumped and covariance_drops else 1e-4)
        dv_b = quat_to_matrix(tr.q[3:7]).T @ dv_t if jumped else np.zeros(3)
        run.obs.update(tr.t, replace(ideal_inputs(tr, f_b, m_b), P_v_b=P_v_b,
                                     v_b=tr.v[0:3] + dv_b))
        out.append(np.concatenate([run.obs.f_ext_t_hat, run.obs.f_ext_t_iso_hat]))
    return np.array(out), run.sim.dt


def test_a_velocity_estimate_correction_is_not_a_force():
    """The velocity KF's update moves v_b by DV_T in one sample: m v_c jumps by m DV_T,
    which Eq. 20a's e_k would read as a force m DV_T / dt for that sample (ours, module
    docstring). Where P_v_b drops, the observer holds e's force part: both force residuals
    stay at the quiet plant's level, < 1e-3 N (test_zero_residual: < 1e-4 N). Where the
    covariance does not drop, the jump goes through: the first sample's residual is
    (1 - a) m |DV_T| / dt, to 1 % (the quiet plant's residual beside it, 1e-4 N against
    ~5-20 N)."""
    (held, dt), (passed, _) = velocity_jump_run(True), velocity_jump_run(False)
    print(f"max |f|: held {np.abs(held).max():.2e} N, passed {np.abs(passed).max():.2f} N")
    assert np.abs(held).max() < 1e-3
    m = FlightDynamics(ROBOT, ACT.vscmg).m
    k = JUMP_TICK - 1                                 # the sample at JUMP_TICK
    for rows, K in ((slice(0, 3), CFG.K_f), (slice(3, 6), CFG.K_f_isolation)):
        expected = (1.0 - np.exp(-K * dt)) * m * np.linalg.norm(DV_T) / dt
        assert np.linalg.norm(passed[k, rows]) == pytest.approx(expected, rel=1e-2)


def test_a_held_sample_keeps_the_force_of_the_sample_before():
    """Under the paper's force on link 5 from t = 0 (the residuals rising), a correction held
    at JUMP_TICK leaves both force residuals where a run without any correction has them,
    to 1e-4 of the force: the held sample repeats the one before, and the force's momentum
    rate changes over one tick only as the PD-held arm gives (measured 1e-13)."""
    push = [ScriptedForce("push", "link_5", link5_pushing_point(), PAPER_FORCE, 0.0, 10.0)]
    (held, _), (plain, _) = (velocity_jump_run(True, forces=push),
                             velocity_jump_run(False, np.zeros(3), forces=push))
    worst = np.abs(held - plain).max() / np.linalg.norm(PAPER_FORCE)
    print(f"largest difference {worst:.1e} of |f|, residual at the jump "
          f"{np.linalg.norm(plain[JUMP_TICK - 1, 3:6]):.2f} N")
    assert worst < 1e-4


def test_momenta_are_the_plants_true_momenta():
    """(c) h_t_t, h_c_Omega_r, h_j against the plant (with its VSCMG joints), to 1e-12 relative.

    Linear momentum and angular momentum about the CoM (world) from Pinocchio's
    centroidal momentum; h_j = Gamma^-T of Pinocchio's generalized momentum M v
    (its arm rows minus J_v_bar^T times its base-linear rows).
    """
    run = PlantRun(make_sim(duration=0.5, base_angular_velocity=np.array([0.02, -0.03, 0.01]),
                            numerics="python"))
    while not run.sim.finished:
        drive(run.sim)
        tr = run.step()
        L, H, _ = run.sim.momentum()
        R_tb = quat_to_matrix(tr.q[3:7])
        Mv = pin.crba(run.sim.model, run.sim.data, tr.q) @ tr.v     # crba fills M entirely
        h_j = Mv[6:13] - run.dyn.J_v_bar.T @ Mv[0:3]
        for got, want in ((run.obs.h_t_t, L), (run.obs.h_c_Omega_r, R_tb.T @ H), (run.obs.h_j, h_j)):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(1.0, np.abs(want).max()))


def test_samples_must_advance():
    run = PlantRun(make_sim(duration=0.1, numerics="python"))
    with pytest.raises(ValueError, match="advance in time"):
        run.obs.update(run.sim.t, ideal_inputs(run.truth, np.zeros(3), np.zeros(3)))


# ------------------------------------------------------------------- config
def _edited(tmp_path, edit):
    doc = yaml.safe_load((CONFIG_DIR / "observer.yaml").read_text())
    edit(doc["/**/observer"]["ros__parameters"]["observer"])
    path = tmp_path / "observer.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize("edit,message", [
    (lambda o: o["gains"].update(k_m=-20.0), r"observer\.gains\.k_m: must be > 0"),
    (lambda o: o["thresholds"].update(tau_ext_star=[0.5] * 6),
     r"observer\.thresholds\.tau_ext_star: must have 7 elements"),
    (lambda o: o["isolation"].update(surface_margn=0.01),
     r"observer\.isolation\.surface_margn: unknown field \(did you mean 'surface_margin'\?\)"),
    (lambda o: o["isolation"].pop("min_force"), r"observer\.isolation\.min_force: missing"),
])
def test_bad_config_names_file_and_field(tmp_path, edit, message):
    path = _edited(tmp_path, edit)
    with pytest.raises(ConfigError, match=f"{path}: {message}"):
        load_observer(path)
