"""The compiled observer, isolation and encoder check (native/flight_observer.cpp,
flight_isolation.cpp, flight_fdir.cpp) against the Python reference (flight/observer.py,
isolation.py, fdir.py).

The stateful run: the reference plant runs 6 s (1200 ticks) with the arm, the gimbals, the
wheels and the thrusters driven by seeded random commands and scripted forces on link 5, the
base and link 3, then link 5 again straight after link 3 (the tracker's hand-over). Its
truth with Table 3's sensor noise (SensorSuite) and noisy estimates feeds two observer stacks,
reference and compiled, called as nodes/observer.py calls them: the encoder check, the
observer, its detection and the tracker, with a joint sample invalid for a few ticks (the
observer suspended and reset), a VSCMG sample invalid (m_ext_c masked, no isolation), a stuck
encoder that the check flags, and a restart (the node's reset on a non-finite output).

Both run free over the whole run: the residual filter is stable (|exp(-K dt)| < 1), so
rounding does not grow. Every output must agree to 1e-9 of its own scale over the run (the
largest |value| of that output); both compute the same equations in the same order, so what
differs is rounding (Eigen's products and SVD against numpy's and LAPACK's), measured below
1e-12. The discrete decisions (detected components, isolated body, flagged joints) must be
equal tick by tick.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flight.dynamics import FlightDynamics
from flight.fdir import EncoderCheck
from flight.isolation import ContactTracker, Isolator
from flight.observer import Detection, MomentumObserver, ObserverInputs
from sim_bridge.numerics import NumericsError, native_module
from sim_bridge.rotations import quat_to_matrix, rotvec_to_quat
from sim_bridge.schema import BODY_NAMES, JOINT_NAMES, ScriptedForce, load_sensors
from sim_bridge.sensors import SensorSuite, TrueSignals
from test_isolation import Q_NOMINAL, residuals, state, surface_contact
from test_observer import ACT, CFG, PAPER_FORCE, ROBOT, K_Q, D_Q, link5_pushing_point, thruster_average
from test_plant_physics import make_sim

try:
    native_module("flight._native")
except NumericsError as exc:            # the suite must not pass silently without it
    pytest.fail(str(exc), pytrace=False)

REL_TOL = 1e-9
DURATION = 6.0                  # [s] 1200 ticks
JOINTS_INVALID = range(180, 186)    # ticks of an invalid joint sample (during the link-5 contact)
VSCMG_INVALID = range(260, 290)     # ticks of an invalid VSCMG sample (the same contact)
RESTART = 900                       # tick of a restart (after a non-finite output, in the node)
STUCK = (1040, 2)                   # encoder of joint 3 stuck from this tick (arm moving)
RESIDUALS = ("f_ext_t_hat", "m_ext_c_hat", "tau_ext_star_hat")
MOMENTA = ("h_t_t", "h_c_Omega_r", "h_j")
TERMS = ("p_bc_b", "J_v_bar", "M_star", "I_c_Omega")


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


class Stack:
    """FlightDynamics, MomentumObserver, ContactTracker and EncoderCheck of one numerics, called
    each tick as the observer node calls them (nodes/observer.py ``_on_tick``)."""

    def __init__(self, numerics: str):
        self.dyn = FlightDynamics(ROBOT, ACT.vscmg, numerics)
        self.obs = MomentumObserver(self.dyn, CFG)
        self.tracker = ContactTracker(Isolator(ROBOT, CFG.isolation, numerics))
        self.encoders = EncoderCheck(CFG.sensor_faults, len(JOINT_NAMES), numerics)
        self.suspended = self.m_masked = False

    def tick(self, t: float, u: ObserverInputs, joints_valid: bool, masked: bool) -> dict:
        obs, enc, out = self.obs, self.encoders, {}
        fault = not joints_valid
        if joints_valid:
            out["flagged"] = enc.update(t, u.q_arm, u.qd_arm)
            for name in ("misfit", "peak", "last_bad"):      # (the reference's change in place)
                out[name] = getattr(enc, name).copy()
            fault = bool(out["flagged"].any())
        else:
            enc.reset()
        detection = None
        if fault:
            if not self.suspended:
                obs.reset()
                self.tracker.reset()
            self.suspended = True
        else:
            if self.m_masked and not masked:
                obs.reset()
                self.tracker.reset()
            self.suspended, self.m_masked = False, masked
            obs.update(t, u)
            detection = obs.detect()
            for name in MOMENTA:
                out[name] = getattr(obs, name).copy()
            if masked:
                detection = Detection(np.zeros(3, dtype=bool), detection.tau_ext_star)
            out["detected"] = np.concatenate([detection.m_ext_c, detection.tau_ext_star])
        if detection is not None and detection.collision:
            if not masked:
                self._track(out, u.R_tb, True)
        elif detection is not None:
            self._track(out, u.R_tb, False)
        for name in RESIDUALS:
            out[name] = getattr(obs, name).copy()
        for name in TERMS:                  # what the isolator reads of the observer's sample
            out[name] = getattr(self.dyn, name).copy()
        return out

    def _track(self, out: dict, R_tb: np.ndarray, detected: bool) -> None:
        obs = self.obs
        iso = self.tracker.update(self.dyn, R_tb, obs.m_ext_c_hat, obs.tau_ext_star_hat, detected)
        out["body"], out["point"], out["force"] = iso.body, iso.point_i, iso.f_ext_t
        out["delta"] = np.array([iso.delta.get(b, -1.0) for b in BODY_NAMES])

    def restart(self) -> None:
        self.obs.reset()
        self.tracker.reset()


def _inputs(tr, m, f_b, m_b, rng) -> ObserverInputs:
    """The node's inputs: sensor readings, and estimates as noisy as the graph's."""
    k = ACT.vscmg.count
    R_tb = quat_to_matrix(tr.q[3:7]) @ quat_to_matrix(rotvec_to_quat(rng.normal(0.0, 1e-4, 3)))
    return ObserverInputs(q_arm=m.q_m, qd_arm=m.qd_m, omega_b=tr.v[3:6] + rng.normal(0.0, 1e-4, 3),
                          R_tb=R_tb, v_b=tr.v[0:3] + rng.normal(0.0, 1e-3, 3), tau=m.tau_m,
                          f_b=f_b, gamma=m.gimbal_angles_m[:k], gamma_dot=m.gimbal_rates_m,
                          omega_w=m.wheel_speeds_m, m_b=m_b)


@pytest.fixture(scope="module")
def run() -> list[tuple[dict, dict]]:
    """(reference, compiled) outputs of every tick of the run of the module docstring."""
    sim = make_sim(duration=DURATION, forces=_forces(), joint_velocities=np.zeros(7),
                   numerics="python")
    suite = SensorSuite(load_sensors(), 17, 1.0 / sim.dt)
    rng = np.random.default_rng(23)
    ref, nat = Stack("python"), Stack("native")
    q_hold = Q_NOMINAL.copy()
    rows, f_b, m_b, q_stuck = [], np.zeros(3), np.zeros(3), None
    tr = sim.truth()
    while True:
        tick = sim.tick
        m = suite.sample(sim.stamp_ns, TrueSignals(
            q_tb=tr.q[3:7], p_tb_t=tr.q[0:3], omega_b=tr.v[3:6],
            specific_force_b=tr.specific_force_b, q=tr.q[7:14], qd=tr.v[6:13],
            tau=tr.joint_torques, gimbal_angles=tr.gimbal_angles, gimbal_rates=tr.gimbal_rates,
            wheel_angles=tr.wheel_angles, wheel_speeds=tr.wheel_speeds))
        if tick >= STUCK[0]:
            q_stuck = m.q_m[STUCK[1]] if q_stuck is None else q_stuck
            m.q_m[STUCK[1]] = q_stuck
        u = _inputs(tr, m, f_b, m_b, rng)
        if tick == RESTART:
            ref.restart()
            nat.restart()
        args = (sim.t, u, tick not in JOINTS_INVALID, tick in VSCMG_INVALID)
        rows.append((ref.tick(*args), nat.tick(*args)))
        if sim.finished:
            return rows
        # the arm held near its pose under random torques, slewing gimbals, random thrusters
        q_hold += rng.normal(0.0, 0.01, 7)
        c = sim.commands
        c.joint_torques = (-K_Q * (tr.q[7:14] - q_hold) - D_Q * tr.v[6:13]
                           + rng.normal(0.0, 0.5, 7))
        c.gimbal_rates = rng.uniform(-0.5, 0.5, 4)
        c.wheel_accelerations = rng.normal(0.0, 2.0, 4)
        c.thruster_on_times = np.where(rng.uniform(size=12) < 0.3, rng.uniform(0.0, 0.02, 12), 0.0)
        f_b, m_b = thruster_average(sim)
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
    """Detection, isolation of the three bodies, the hand-over, masking, suspension, the check."""
    ref = [a for a, _ in run]
    bodies = [a.get("body") for a in ref]
    assert {"link_5", "base", "link_3"} <= set(bodies)
    tracked = [b for b in bodies if b not in (None, "none")]
    assert any(a != b for a, b in zip(tracked, tracked[1:]))         # a body replaced in an episode
    assert sum("detected" not in a for a in ref) > 100               # suspended ticks
    assert any(a["flagged"].any() for a in ref if "flagged" in a)
    masked = [a for k, a in enumerate(ref) if k in VSCMG_INVALID]
    assert any(a["detected"].any() and "body" not in a for a in masked)   # detected, not isolated


@pytest.mark.parametrize("key", RESIDUALS + MOMENTA + TERMS + (
    "point", "force", "delta", "misfit", "peak", "last_bad"))
def test_outputs_match_the_reference(run, key):
    worst = _close(run, key)
    print(f"{key}: largest difference {worst:.2e} of its scale")


def test_decisions_match_the_reference(run):
    """Detected components, isolated body, flagged joints: equal at every tick."""
    for k, (a, b) in enumerate(run):
        assert a.keys() == b.keys(), f"tick {k}: different paths {a.keys() ^ b.keys()}"
        for key in ("detected", "flagged"):
            if key in a:
                assert np.array_equal(a[key], b[key]), f"tick {k}: {key} {a[key]} != {b[key]}"
        assert a.get("body") == b.get("body"), f"tick {k}: isolated {a.get('body')} != {b.get('body')}"


def test_isolation_matches_the_reference_at_random_configurations():
    """Isolator.isolate alone, 200 seeded cases: a normal push on a random body's surface at
    a random configuration, with residual noise from none to larger than the contact's (so
    misses, grazes, ties and rejections occur); body and every output as above."""
    rng = np.random.default_rng(31)
    ref_iso, nat_iso = Isolator(ROBOT, CFG.isolation, "python"), Isolator(ROBOT, CFG.isolation, "native")
    outcomes = set()
    for case in range(200):
        q_arm = Q_NOMINAL + rng.normal(0.0, 0.5, 7)
        _, q, R_tb = state(q_arm, rng.normal(0.0, 1.0, 3))
        ref_dyn, nat_dyn = (FlightDynamics(ROBOT, ACT.vscmg, n) for n in ("python", "native"))
        ref_dyn.update(q_arm, np.zeros(4))
        nat_dyn.update(q_arm, np.zeros(4))
        body = BODY_NAMES[rng.integers(len(BODY_NAMES))]
        point, n = surface_contact(body, rng)
        R_bi = ref_dyn.body_kinematics()[0][BODY_NAMES.index(body)]
        m_hat, tau_hat = residuals(q, body, point, R_tb @ R_bi @ (-rng.uniform(1.0, 20.0) * n))
        noise = rng.choice([0.0, 0.05, 1.0, 20.0])
        m_hat, tau_hat = m_hat + rng.normal(0.0, noise, 3), tau_hat + rng.normal(0.0, noise, 7)
        a = ref_iso.isolate(ref_dyn, R_tb, m_hat, tau_hat)
        b = nat_iso.isolate(nat_dyn, R_tb, m_hat, tau_hat)
        outcomes.add((a.body == body, a.body == "none"))
        assert a.body == b.body, f"case {case}: {a.body} != {b.body}"
        scale = max(np.abs(m_hat).max(), np.abs(tau_hat).max())
        for x, y, what in ((a.point_i, b.point_i, "point"), (a.f_ext_t, b.f_ext_t, "force")):
            assert np.abs(x - y).max() <= REL_TOL * max(np.abs(x).max(), 1e-300), f"case {case}: {what}"
        da, db = (np.array([d[k] for k in BODY_NAMES]) for d in (a.delta, b.delta))
        assert np.array_equal(np.isnan(da), np.isnan(db)), f"case {case}: delta NaN pattern"
        assert np.nanmax(np.abs(da - db), initial=0.0) <= REL_TOL * scale, f"case {case}: delta"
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
