"""The compiled observer, isolation and encoder check (native/flight_observer.cpp,
flight_isolation.cpp, flight_fdir.cpp) against the Python reference (flight/observer.py,
isolation.py, fdir.py).

The stateful run: the reference plant runs 6 s (1200 ticks) with the arm, the gimbals and the
wheels driven by seeded random commands and scripted forces on link 5, the base and link 3,
then link 5 again straight after link 3. Its truth with Table 3's sensor noise (SensorSuite),
noisy estimates (the velocity's corrected at 3 Hz) and a commanded base force feed two
observer stages
(flight/stages/observer.py, what the observer node runs), reference and compiled: encoder
check, observer, detection, tracker. Faults as the stage meets them: a joint sample with a NaN
for a few ticks (every residual suspended, then restarted), a VSCMG sample with a NaN
(m_ext_c masked, no isolation), a stuck encoder that the check flags; and a restart (the
stage's answer to a non-finite output).

Both run free over the whole run: the residual filter is stable (|exp(-K dt)| < 1), so
rounding does not grow. Every output must agree to 1e-9 of its own scale over the run (the
largest |value| of that output); both compute the same equations in the same order, so what
differs is rounding (Eigen's products and SVD against numpy's and LAPACK's), measured at
most 1e-13. The discrete decisions (detected components, isolated body, flagged joints, the
status) must be equal tick by tick.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flight.dynamics import FlightDynamics
from flight.isolation import ContactTracker, Isolator
from flight.observer import MomentumObserver, ObserverInputs
from flight.stages.observer import ObserverStage, ObserverStageInputs
from native_compare import REL_TOL, require
from sim_bridge.rotations import quat_multiply, rotvec_to_quat
from sim_bridge.config import CONFIG_DIR
from sim_bridge.plant import PlantSim
from sim_bridge.schema import (BODY_NAMES, ScriptedForce, load_plant, load_scenario,
                               load_sensors)
from sim_bridge.sensors import SensorSuite, TrueSignals
from sim_bridge.signals import Joints, TwistEstimate, Wrench
from test_isolation import Q_NOMINAL, residuals, state, surface_contact
from test_observer import ACT, CFG, D_Q, K_Q, PAPER_FORCE, ROBOT, link5_pushing_point
from test_plant_physics import make_sim

require("flight._native")

DURATION = 6.0                      # [s] 1200 ticks
JOINTS_INVALID = range(180, 186)    # ticks of a joint sample with a NaN (the link-5 contact)
VSCMG_INVALID = range(260, 290)     # ticks of a VSCMG sample with a NaN (the same contact)
RESTART = 900                       # tick of a restart (the stage's, after a non-finite output)
STUCK = (1040, 2)                   # encoder of joint 3 stuck from this tick (arm moving)
WRIST_INVALID = range(300, 306)     # ticks of a wrist sample with a NaN (the grasp run)
CAMERA_TICKS = 67                   # the velocity estimate corrected every 67 ticks (3 Hz)
RESIDUALS = ("f_ext_t_hat", "m_ext_c_hat", "tau_ext_star_hat", "f_ext_t_iso_hat")
MOMENTA = ("h_t_t", "h_c_Omega_r", "h_j")
TERMS = ("p_bc_b", "J_v_bar", "M_star", "I_c_Omega")
ENCODER = ("misfit", "peak", "last_bad")
COMPONENTS = [f"m_ext_c.{a}" for a in "xyz"] + [f"tau_ext_star.joint_{i}" for i in range(1, 8)]
OUTPUTS = ("force", "point", "residual_joints", "residual_momentum", "residual_force",
           "components")


def _forces() -> list[ScriptedForce]:
    """Pushes on link 5 (the paper's), the base (a face) and link 3, then link 5 again at once."""
    rng = np.random.default_rng(3)
    dyn, _, _ = state(Q_NOMINAL)
    R = dyn.body_kinematics()[0]
    base_point, base_n = surface_contact("base", rng)
    link3_point, link3_n = surface_contact("link_3", rng)
    link5 = link5_pushing_point()
    return [ScriptedForce("link5", "link_5", link5, PAPER_FORCE, 0.5, 1.0),
            ScriptedForce("base", "base", base_point, R[0] @ (-12.0 * base_n), 2.0, 0.8),
            ScriptedForce("link3", "link_3", link3_point, R[3] @ (-15.0 * link3_n), 3.3, 1.0),
            ScriptedForce("link5_again", "link_5", link5, 1.5 * PAPER_FORCE, 4.3, 0.6)]


def _correction(tick: int) -> np.ndarray:
    """[m/s] the velocity estimate's offset, stepping where its covariance drops (a camera
    update every CAMERA_TICKS: the observer holds the force part of that sample)."""
    return 3e-3 * np.sin(np.array([1.0, 2.0, 3.0]) * (tick // CAMERA_TICKS))


def _stage_inputs(tick: int, tr, m, f_b: np.ndarray | None, rng) -> ObserverStageInputs:
    """The stage's inputs: sensor readings, estimates as noisy as the graph's, the command."""
    q = m.q_m.copy()
    if tick in JOINTS_INVALID:
        q[4] = np.nan
    gimbal = m.gimbal_angles_m.copy()
    if tick in VSCMG_INVALID:
        gimbal[1] = np.nan
    return ObserverStageInputs(
        joints=Joints(position=q, velocity=m.qd_m, effort=m.tau_m),
        vscmg=Joints(position=np.concatenate([gimbal, m.wheel_angles_m]),
                     velocity=np.concatenate([m.gimbal_rates_m, m.wheel_speeds_m])),
        attitude=quat_multiply(tr.q[3:7], rotvec_to_quat(rng.normal(0.0, 1e-4, 3))),
        twist=TwistEstimate(v_b=tr.v[0:3] + rng.normal(0.0, 1e-3, 3) + _correction(tick),
                            omega_b=tr.v[3:6] + rng.normal(0.0, 1e-4, 3),
                            covariance=np.eye(6) * 1e-8 * (1 + tick % CAMERA_TICKS)),
        base_wrench=None if f_b is None else Wrench("base", f_b, np.zeros(3)))


def _record(stage: ObserverStage, out) -> dict:
    """What the stage gives and what it holds: outputs, residuals, momenta, the model's terms
    the isolator reads, the encoder check (copies: the reference changes some in place)."""
    st = out.status
    row = {"decisions": (st.contact, st.message, tuple(k for k, _ in st.components),
                         st.sensor_fault, st.suppressed, out.contact.frame,
                         out.contact_point.frame),
           "force": out.contact.force, "point": out.contact_point.v,
           "residual_joints": out.residual_joints.effort,
           "residual_momentum": out.residual_momentum, "residual_force": out.residual_force,
           "components": np.array([dict(st.components).get(k, 0.0) for k in COMPONENTS])}
    obs = stage.observer
    row.update({name: getattr(obs, name).copy() for name in RESIDUALS})
    if not stage.suspended:
        row.update({name: getattr(obs, name).copy() for name in MOMENTA})
    row.update({name: getattr(stage.dyn, name).copy() for name in TERMS})
    row.update({name: getattr(stage.encoders, name).copy() for name in ENCODER})
    return row


def _measure(suite: SensorSuite, ns: int, tr):
    """The sensors' readings of the plant's truth ``tr`` (the wrist's with a grasp)."""
    return suite.sample(ns, TrueSignals(
        q_tb=tr.q[3:7], p_tb_t=tr.q[0:3], omega_b=tr.v[3:6],
        specific_force_b=tr.specific_force_b, q=tr.q[7:14], qd=tr.v[6:13],
        tau=tr.joint_torques, gimbal_angles=tr.gimbal_angles, gimbal_rates=tr.gimbal_rates,
        wheel_angles=tr.wheel_angles, wheel_speeds=tr.wheel_speeds,
        wrist_force_e=tr.wrist_force_e, wrist_torque_e=tr.wrist_torque_e))


def _held_torques(tr, q_hold: np.ndarray, rng) -> np.ndarray:
    """Joint torques that hold the arm near ``q_hold``, with a random part."""
    return -K_Q * (tr.q[7:14] - q_hold) - D_Q * tr.v[6:13] + rng.normal(0.0, 0.5, 7)


@pytest.fixture(scope="module")
def run() -> list[tuple[dict, dict]]:
    """(reference, compiled) records of every tick of the run of the module docstring."""
    sim = make_sim(duration=DURATION, forces=_forces(), joint_velocities=np.zeros(7),
                   numerics="python")
    suite = SensorSuite(load_sensors(), 17, 1.0 / sim.dt)
    rng = np.random.default_rng(23)
    stages = [ObserverStage(CFG, ROBOT, ACT.vscmg, numerics=n) for n in ("python", "native")]
    q_hold, f_b, q_stuck, rows = Q_NOMINAL.copy(), None, None, []
    tr = sim.truth()
    while True:
        m = _measure(suite, sim.stamp_ns, tr)
        if sim.tick >= STUCK[0]:
            q_stuck = m.q_m[STUCK[1]] if q_stuck is None else q_stuck
            m.q_m[STUCK[1]] = q_stuck
        u = _stage_inputs(sim.tick, tr, m, f_b, rng)
        row = []
        for stage in stages:
            if sim.tick == RESTART:
                stage.observer.reset()
                stage.tracker.reset()
            row.append(_record(stage, stage.step(sim.stamp_ns, u)))
        rows.append(tuple(row))
        if sim.finished:
            return rows
        # the arm held near a drifting pose under random torques, slewing gimbals; a base
        # force commanded below the thrusters' minimum impulse (none applied)
        q_hold += rng.normal(0.0, 0.01, 7)
        c = sim.commands
        c.joint_torques = _held_torques(tr, q_hold, rng)
        c.gimbal_rates = rng.uniform(-0.5, 0.5, 4)
        c.wheel_accelerations = rng.normal(0.0, 2.0, 4)
        f_b = rng.normal(0.0, 0.05, 3)
        sim.step()
        tr = sim.truth()


def _close(rows, key: str) -> float:
    """Every tick's output ``key`` within REL_TOL of its scale (its largest |value| over the
    run); the largest difference relative to that scale."""
    pairs = [(a[key], b[key]) for a, b in rows if key in a]
    assert all(key in b for a, b in rows if key in a) and pairs
    x = np.array([np.asarray(a, float) for a, _ in pairs])
    y = np.array([np.asarray(b, float) for _, b in pairs])
    assert np.array_equal(np.isnan(x), np.isnan(y)), f"{key}: NaN at different places"
    assert np.array_equal(x == -np.inf, y == -np.inf), f"{key}: -inf at different places"
    x, y = (np.where(np.isfinite(x), x, 0.0) for x in (x, y))
    scale = np.abs(x).max()
    worst = np.abs(x - y).max() / (scale if scale > 0.0 else 1.0)
    assert worst <= REL_TOL, f"{key}: differs by {worst:.3g} of its scale"
    return float(worst)


def test_the_run_exercises_every_branch(run):
    """Isolation of the three bodies, a body replaced within an episode, suspension, masking
    with a contact detected (not isolated), the encoder check flagging."""
    decisions = [a["decisions"] for a, _ in run]
    bodies = [d[5] for d in decisions]
    assert {"link_5", "base", "link_3"} <= set(bodies)
    assert any(a != b and "none" not in (a, b) for a, b in zip(bodies, bodies[1:]))
    assert sum(d[4] == "m_ext_c,tau_ext_star" for d in decisions) > 100
    assert any(d[0] and d[4] == "m_ext_c" and d[5] == "none" for d in decisions)
    assert any(d[3] and d[3].startswith("encoder.") for d in decisions)


@pytest.mark.parametrize("key", OUTPUTS + RESIDUALS + MOMENTA + TERMS + ENCODER)
def test_outputs_match_the_reference(run, key):
    worst = _close(run, key)
    print(f"{key}: largest difference {worst:.2e} of its scale")


def test_decisions_match_the_reference(run):
    """Contact and its components, isolated body, sensor faults and the status text: equal at
    every tick."""
    for k, (a, b) in enumerate(run):
        assert a.keys() == b.keys(), f"tick {k}: different paths {a.keys() ^ b.keys()}"
        assert a["decisions"] == b["decisions"], f"tick {k}: {a['decisions']} != {b['decisions']}"


@pytest.mark.parametrize("force_residual", [False, True])
def test_isolation_matches_the_reference_at_random_configurations(force_residual):
    """Isolator.isolate alone, 200 seeded cases: a normal push on a random body's surface at
    a random configuration (one in ten the arm stretched out, q = 0, where every body's
    Eq. 24 map loses rank and the pseudo-inverse's cutoff acts), with residual noise from
    none to larger than the contact's (so misses, grazes, ties and rejections occur); body
    and every output as above. Both fits: the paper's, and the weighted one with
    f_ext_t_hat (``force_residual``), then followed by a ContactTracker over the cases."""
    rng = np.random.default_rng(31)
    cfg = replace(CFG.isolation, force_residual=force_residual)
    ref_iso, nat_iso = Isolator(ROBOT, cfg, "python"), Isolator(ROBOT, cfg, "native")
    ref_track, nat_track = ContactTracker(ref_iso), ContactTracker(nat_iso)
    outcomes = set()
    for case in range(200):
        q_arm = np.zeros(7) if case % 10 == 0 else Q_NOMINAL + rng.normal(0.0, 0.5, 7)
        _, q, R_tb = state(q_arm, rng.normal(0.0, 1.0, 3))
        ref_dyn, nat_dyn = (FlightDynamics(ROBOT, ACT.vscmg, n) for n in ("python", "native"))
        ref_dyn.update(q_arm, np.zeros(4))
        nat_dyn.update(q_arm, np.zeros(4))
        body = BODY_NAMES[rng.integers(len(BODY_NAMES))]
        point, n = surface_contact(body, rng)
        R_bi = ref_dyn.body_kinematics()[0][BODY_NAMES.index(body)]
        f_t = R_tb @ R_bi @ (-rng.uniform(1.0, 20.0) * n)
        m_hat, tau_hat = residuals(q, body, point, f_t)
        noise = rng.choice([0.0, 0.05, 1.0, 20.0])
        m_hat, tau_hat = m_hat + rng.normal(0.0, noise, 3), tau_hat + rng.normal(0.0, noise, 7)
        f_hat = f_t + rng.normal(0.0, 30.0 * noise, 3)
        a = ref_iso.isolate(ref_dyn, R_tb, m_hat, tau_hat, f_hat)
        b = nat_iso.isolate(nat_dyn, R_tb, m_hat, tau_hat, f_hat)
        outcomes.add((a.body == body, a.body == "none"))
        assert a.body == b.body, f"case {case}: {a.body} != {b.body}"
        scale = max(np.abs(m_hat).max(), np.abs(tau_hat).max())
        if force_residual:      # delta is of the weighted residual
            scale = np.abs(ref_iso.weights).max() * max(scale, np.abs(f_hat).max())
        for x, y, what in ((a.point_i, b.point_i, "point"), (a.f_ext_t, b.f_ext_t, "force")):
            assert np.abs(x - y).max() <= REL_TOL * max(np.abs(x).max(), 1e-300), f"case {case}: {what}"
        da, db = (np.array([d[k] for k in BODY_NAMES]) for d in (a.delta, b.delta))
        assert np.array_equal(np.isnan(da), np.isnan(db)), f"case {case}: delta NaN pattern"
        assert np.nanmax(np.abs(da - db), initial=0.0) <= REL_TOL * scale, f"case {case}: delta"
        ta = ref_track.update(ref_dyn, R_tb, m_hat, tau_hat, True, f_hat)
        tb = nat_track.update(nat_dyn, R_tb, m_hat, tau_hat, True, f_hat)
        assert ta.body == tb.body, f"case {case}: tracked {ta.body} != {tb.body}"
        for x, y, what in ((ta.point_i, tb.point_i, "point"), (ta.f_ext_t, tb.f_ext_t, "force")):
            assert np.abs(x - y).max() <= REL_TOL * max(np.abs(x).max(), 1e-300), \
                f"case {case}: tracked {what}"
    assert outcomes == {(True, False), (False, False), (False, True)}   # right, wrong, none


def test_compiled_isolation_refuses_a_python_model():
    with pytest.raises(ValueError, match="compiled numerics"):
        Isolator(ROBOT, CFG.isolation, "native").isolate(
            FlightDynamics(ROBOT, ACT.vscmg, "python"), np.eye(3), np.zeros(3), np.zeros(7))


def test_model_terms_are_read_only_views_kept_current_by_the_observer():
    """The FlightDynamics contract with a compiled model: the isolator reads the terms of the
    observer's last sample; nobody can write them."""
    dyn = FlightDynamics(ROBOT, ACT.vscmg, "native")
    obs = MomentumObserver(dyn, CFG)
    q_arm = Q_NOMINAL + 0.3
    obs.update(0.0, ObserverInputs(q_arm=q_arm, qd_arm=np.zeros(7), omega_b=np.zeros(3),
                                   R_tb=np.eye(3), v_b=np.zeros(3), tau=np.zeros(7),
                                   f_b=np.zeros(3), gamma=np.zeros(4), gamma_dot=np.zeros(4),
                                   omega_w=np.zeros(4)))
    ref = FlightDynamics(ROBOT, ACT.vscmg, "python")
    ref.update(q_arm, np.zeros(4))
    for name in ("p_bc_b", "J_v_bar", "M_star", "I_c_Omega"):
        np.testing.assert_allclose(getattr(dyn, name), getattr(ref, name), rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="read-only"):
        dyn.M_star[0, 0] = 1.0


@pytest.fixture(scope="module")
def grasp_run() -> list[tuple[dict, dict]]:
    """(reference, compiled) records of a capture: the 20 kg target grasped at 0.5 s and
    carried by the arm under seeded random torques, with the wrist F/T sensor's readings
    (Table 3 noise and the wrist's) entering both observer stages; a wrist sample with a NaN
    for a few ticks (every residual suspended, then restarted); the grasp released at 3.5 s."""
    sc = load_scenario(CONFIG_DIR / "scenarios" / "capture_no_collision.yaml")
    sim = PlantSim(ROBOT, ACT, sc, load_plant(), "python")
    suite = SensorSuite(load_sensors(), 19, 1.0 / sim.dt)
    rng = np.random.default_rng(29)
    stages = [ObserverStage(CFG, ROBOT, ACT.vscmg, numerics=n, wrist=True)
              for n in ("python", "native")]
    q_hold, f_b, rows = sc.initial.joint_positions.copy(), None, []
    tr = sim.truth()
    while True:
        m = _measure(suite, sim.stamp_ns, tr)
        force = m.wrist_force_m.copy()
        if sim.tick in WRIST_INVALID:
            force[1] = np.nan
        u = replace(_stage_inputs(sim.tick, tr, m, f_b, rng),
                    wrist_wrench=Wrench("ee", force, m.wrist_torque_m))
        rows.append(tuple(_record(stage, stage.step(sim.stamp_ns, u)) for stage in stages))
        if sim.finished:
            return rows
        q_hold += rng.normal(0.0, 0.01, 7)
        c = sim.commands
        c.joint_torques = _held_torques(tr, q_hold, rng)
        f_b = rng.normal(0.0, 0.05, 3)
        sim.step()
        tr = sim.truth()


def test_the_grasp_run_holds_and_flags_the_wrist_sensor(grasp_run):
    decisions = [a["decisions"] for a, _ in grasp_run]
    assert any(d[3] == "wrist_wrench" for d in decisions)
    assert any(a["decisions"][4] is None for a, _ in grasp_run[WRIST_INVALID.stop:])


@pytest.mark.parametrize("key", OUTPUTS + RESIDUALS + MOMENTA)
def test_grasp_outputs_match_the_reference(grasp_run, key):
    """With the wrist's wrench in the integrands (flight/observer.py), both agree as above."""
    print(f"{key}: largest difference {_close(grasp_run, key):.2e} of its scale")


def test_grasp_decisions_match_the_reference(grasp_run):
    for k, (a, b) in enumerate(grasp_run):
        assert a["decisions"] == b["decisions"], f"tick {k}: {a['decisions']} != {b['decisions']}"
