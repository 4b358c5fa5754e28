"""Wrench reconstruction and isolation (Eq. 24-30) from ideal and from plant residuals.

Ideal residuals are the true (m_ext_c, tau_ext_star) of a known force at a
known point, from an independent Pinocchio frame Jacobian (Eq. 3) and Eq. 12
(test_observer.ExternalReference). With them isolation is exact up to
rounding: tolerances 1e-9 m and 1e-9 relative on the force (a 10 x 6 least
squares on O(1) entries and a quadratic; measured <= 5e-15 m, <= 7e-15).

Contacts are frictionless (the plant's contact model, Sect. VI.A): a force
along the inward surface normal at a point of the body's outer surface, except
the paper's scripted force (at the midsection of link 5 where it pushes in) and
the cases that need a tangential part.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from flight.dynamics import FlightDynamics
from flight.isolation import Isolator, box_entry, capsule_entry, reconstruct_wrench
from sim_bridge.rotations import quat_to_matrix, rotvec_to_quat
from sim_bridge.schema import BODY_NAMES
from test_observer import (ACT, BASE_SCENARIO, CFG, PAPER_FORCE, ROBOT, T_ON, ExternalReference,
                           link5_pushing_point, step_run)

Q_NOMINAL = BASE_SCENARIO.initial.joint_positions
#: The paper's fit (Eq. 24-30 on m_ext_c_hat and tau_ext_star_hat), and ours with f_ext_t_hat
#: of Eq. 20a as well (``force_residual``, the default of config/observer.yaml).
ISO = Isolator(ROBOT, replace(CFG.isolation, force_residual=False))
ISO_F = Isolator(ROBOT, replace(CFG.isolation, force_residual=True))


def state(q_arm: np.ndarray, rotvec=(0.0, 0.0, 0.0)):
    """FlightDynamics at q_arm and the flight-model q with base attitude exp(rotvec)."""
    dyn = FlightDynamics(ROBOT, ACT.vscmg)
    dyn.update(q_arm, np.zeros(4))
    q = pin.neutral(dyn.model)
    q[3:7], q[7:] = rotvec_to_quat(np.asarray(rotvec)), q_arm
    return dyn, q, quat_to_matrix(q[3:7])


def residuals(q, body, point_i, f_t):
    s = ExternalReference(body, point_i, f_t).at(q)
    return s[3:6], s[6:]


def surface_contact(body: str, rng) -> tuple[np.ndarray, np.ndarray]:
    """A point of the body's outer surface and the outward normal there, in its frame.

    Capsules: mid-length, random azimuth. The base: a random point of a face
    other than +z (the arm's face).
    """
    s = ROBOT.shapes[body]
    if s.type == "capsule":
        a = (s.p1 - s.p0) / np.linalg.norm(s.p1 - s.p0)
        n = np.cross(a, rng.normal(size=3))
        n /= np.linalg.norm(n)
        return 0.5 * (s.p0 + s.p1) + s.radius * n, n
    k, sign = [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, -1.0)][rng.integers(5)]
    n = np.zeros(3)
    n[k] = sign
    others = [j for j in range(3) if j != k]
    p = s.center + s.half_extents * n
    p[others] += rng.uniform(-0.8, 0.8, 2) * s.half_extents[others]
    return p, n


def check(dyn, q, R_tb, body, point_i, f_t, expect=None, iso=ISO):
    m_hat, tau_hat = residuals(q, body, point_i, f_t)
    res = iso.isolate(dyn, R_tb, m_hat, tau_hat, f_t)
    err_p = np.linalg.norm(res.point_i - point_i)
    err_f = np.linalg.norm(res.f_ext_t - f_t) / np.linalg.norm(f_t)
    print(f"{body}: isolated {res.body}, point error {err_p * 100:.1e} cm, force error {err_f:.1e}")
    assert res.body == (expect or body)
    assert err_p < 1e-9 and err_f < 1e-9
    return res


# ------------------------------------------------------------- ideal residuals
def test_paper_case_link5_midsection():
    """Sect. VI.C.1: [-4, -10, -6] N at the midsection of link 5, where it pushes in."""
    dyn, q, R_tb = state(Q_NOMINAL)
    res = check(dyn, q, R_tb, "link_5", link5_pushing_point(), PAPER_FORCE)
    others = {b: d for b, d in res.delta.items() if b != "link_5" and np.isfinite(d)}
    print("other candidates' delta [N m]:", others)


@pytest.mark.parametrize("iso", [ISO, ISO_F], ids=["paper", "force_residual"])
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("body", ["base", "link_1", "link_2", "link_3", "link_4", "link_5",
                                  "link_6"])
def test_every_body_normal_contact(body, seed, iso):
    """Base and links 1-6, nominal (seed 0) and perturbed configurations, random base attitude;
    the paper's fit and ours with f_ext_t_hat (exact here as well).

    On links 1, 3, 5 (joint axis = link axis) a normal force crosses the joint
    axis, so it fits the parent as well (tie in delta); incidence decides.
    """
    rng = np.random.default_rng(seed)
    q_arm = Q_NOMINAL if seed == 0 else Q_NOMINAL + rng.uniform(-0.5, 0.5, 7)
    dyn, q, R_tb = state(q_arm, rng.normal(0, 0.5, 3))
    point, n = surface_contact(body, rng)
    R_bi = dyn.body_kinematics()[0][BODY_NAMES.index(body)]
    check(dyn, q, R_tb, body, point, R_tb @ R_bi @ (-rng.uniform(5.0, 15.0) * n), iso=iso)


def test_force_residual_sees_the_weak_directions_near_the_base():
    """Residuals with their contact-free noise (config residual_sigma: 1.5 N on f_ext_t,
    0.025 N m on m_ext_c, 0.045 N m on tau*; seeded, 100 draws per body) of 10 N normal
    pushes on the base and links 1-3, where Eq. 24 sees one or two wrench directions with
    a gain near 0.007 (ISOLATION.md): fitting f_ext_t_hat too cuts the median force error
    at least in half on every one of these bodies, and the median point error on the base
    and link 3. Measured: the paper's fit isolates nothing in most draws on the base and
    links 1-2 (counted as a 100 % force error, an infinite point error); with f_ext_t_hat
    the median force errors are 24, 20, 18 and 8 % (link 3: 30 % before), the point errors
    on the base and link 3 12.9 and 1.7 cm (link 3: 5.8 cm before)."""
    rng = np.random.default_rng(5)
    dyn, q, R_tb = state(Q_NOMINAL)
    s_f, s_m, s_tau = CFG.isolation.residual_sigma
    for body in ("base", "link_1", "link_2", "link_3"):
        point, n = surface_contact(body, rng)
        f_t = R_tb @ dyn.body_kinematics()[0][BODY_NAMES.index(body)] @ (-10.0 * n)
        m_true, tau_true = residuals(q, body, point, f_t)
        errors = {"paper": ([], []), "force": ([], [])}
        for _ in range(100):
            m_hat, tau_hat = m_true + rng.normal(0, s_m, 3), tau_true + rng.normal(0, s_tau, 7)
            f_hat = f_t + rng.normal(0, s_f, 3)
            for key, iso in (("paper", ISO), ("force", ISO_F)):
                res = iso.isolate(dyn, R_tb, m_hat, tau_hat, f_hat)
                errors[key][0].append(np.linalg.norm(res.f_ext_t - f_t) / 10.0
                                      if res.body != "none" else 1.0)
                errors[key][1].append(np.linalg.norm(res.point_i - point)
                                      if res.body == body else np.inf)
        (f_paper, p_paper), (f_force, p_force) = (
            (np.median(e[0]), np.median(e[1])) for e in errors.values())
        print(f"{body}: median force error {f_paper:.2f} -> {f_force:.2f}, "
              f"point {p_paper * 100:.1f} -> {p_force * 100:.1f} cm")
        assert f_force <= 0.5 * f_paper, body
        if body in ("base", "link_3"):
            assert p_force < p_paper, body


def test_a_candidate_buried_in_the_parent_loses_to_the_outer_surface():
    """A radial 10 N push on link 2's upper half (z = 0.17 m, below joint 3 at 0.2 m), with
    residuals carrying their contact-free noise (config residual_sigma; seeded, 100 draws):
    the line also enters link 3's end cap, which lies inside link 2 (radius 0.06 in 0.07),
    and link 3's fit has joint 3's row to absorb noise in, so its misfit is often the lower.
    With ``outer_surface`` (the default) a buried candidate loses to one on the outer
    surface: link 2 named in 67 of the draws, against 4 with the rule among ties only
    (link 3 then wins 92-94 % at z = 0.15-0.21 m). The rest go to link 3 where the noisy line
    enters its capsule on the outer surface. Bounds 50 and a 40-point gain: about three
    binomial standard deviations (5 points at p = 0.6) inside the measured figures."""
    rng = np.random.default_rng(11)
    dyn, q, R_tb = state(Q_NOMINAL)
    s_f, s_m, s_tau = CFG.isolation.residual_sigma
    r2 = ROBOT.shapes["link_2"].radius
    n = np.array([np.cos(0.7), np.sin(0.7), 0.0])
    point = np.array([0.0, 0.0, 0.17]) + r2 * n
    f_t = R_tb @ dyn.body_kinematics()[0][2] @ (-10.0 * n)
    m_true, tau_true = residuals(q, "link_2", point, f_t)
    isolators = {rule: Isolator(ROBOT, replace(CFG.isolation, force_residual=True,
                                               outer_surface=rule)) for rule in (True, False)}
    reference = Isolator(ROBOT, isolators[True].cfg, "python")    # the compiled one's oracle
    right = dict.fromkeys(isolators, 0)
    for _ in range(100):
        noisy = (m_true + rng.normal(0, s_m, 3), tau_true + rng.normal(0, s_tau, 7),
                 f_t + rng.normal(0, s_f, 3))
        for rule, iso in isolators.items():
            right[rule] += iso.isolate(dyn, R_tb, *noisy).body == "link_2"
        assert reference.isolate(dyn, R_tb, *noisy).body == isolators[True].isolate(
            dyn, R_tb, *noisy).body
    print("link 2 named in", right, "of 100 draws")
    assert right[True] >= 50 and right[True] >= right[False] + 40


def test_link7_the_tool_is_touched_on_its_side():
    """Link 7 (length 0) carries the tool: its capsule runs from joint 7 to the end effector.

    A normal force on its side passes through joint 7's axis (tau_7 = 0), so link 6
    fits as well; link 6's entry point on that line is buried in the tool and is
    dropped, so link 7 is the answer. An oblique force (30 deg) isolates it too.
    """
    dyn, q, R_tb = state(Q_NOMINAL)
    R_b7 = dyn.body_kinematics()[0][7]
    shape = ROBOT.shapes["link_7"]
    assert shape.type == "capsule" and np.allclose(shape.p1, ROBOT.ee_offset)
    n, t = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    point = shape.radius * n + np.array([0.0, 0.0, 0.75 * shape.p1[2]])   # beyond link 6's cap
    check(dyn, q, R_tb, "link_7", point, R_tb @ R_b7 @ (-10.0 * n))
    oblique = -10.0 * (np.cos(np.pi / 6) * n + np.sin(np.pi / 6) * t)
    check(dyn, q, R_tb, "link_7", point, R_tb @ R_b7 @ oblique)


def test_force_along_a_link_axis_enters_through_the_end_cap():
    """A force parallel to the tool's axis, 2 cm off it, on its tip cap.

    The line is parallel to the capsule (no side entry: the cap branch) and to
    joint 7's axis (tau_7 = 0): link 6 fits as well, but its entry lies inside
    the tool.
    """
    dyn, q, R_tb = state(Q_NOMINAL)
    R_b7 = dyn.body_kinematics()[0][7]
    shape = ROBOT.shapes["link_7"]
    point = np.array([0.02, 0.0, shape.p1[2] + np.sqrt(shape.radius ** 2 - 0.02 ** 2)])
    res = check(dyn, q, R_tb, "link_7", point, R_tb @ R_b7 @ np.array([0.0, 0.0, -12.0]))
    assert res.delta["link_6"] <= res.delta["link_7"] + 1e-12      # the tie


def test_force_nearly_along_a_link_axis():
    """5 deg from link 2's axis, on its side at mid-length (a nearly degenerate side entry)."""
    dyn, q, R_tb = state(Q_NOMINAL)
    R_b2 = dyn.body_kinematics()[0][2]
    r = ROBOT.shapes["link_2"].radius
    tilt = np.deg2rad(5.0)
    d = -np.array([np.sin(tilt) * np.cos(0.5), np.sin(tilt) * np.sin(0.5), np.cos(tilt)])
    check(dyn, q, R_tb, "link_2", np.array([r, 0.0, 0.1]), R_tb @ R_b2 @ (10.0 * d))


def test_no_intersection_gives_none():
    """A force on link 5 whose line runs 0.4 m off every body (a point off the shapes)."""
    dyn, q, R_tb = state(Q_NOMINAL)
    R_b5 = dyn.body_kinematics()[0][5]
    m_hat, tau_hat = residuals(q, "link_5", np.array([0.0, 0.4, 0.1]),
                               R_b5 @ np.array([3.0, 0.0, -8.0]))
    res = ISO.isolate(dyn, R_tb, m_hat, tau_hat)
    print("deltas:", res.delta)
    assert res.body == "none" and not res.f_ext_t.any()


def test_tiny_force_is_not_isolated():
    """Below min_force (1 N) there is no line of action to trust; zero residuals likewise."""
    dyn, q, R_tb = state(Q_NOMINAL)
    f_t = PAPER_FORCE / np.linalg.norm(PAPER_FORCE) * 0.5 * CFG.isolation.min_force
    m_hat, tau_hat = residuals(q, "link_5", link5_pushing_point(), f_t)
    assert ISO.isolate(dyn, R_tb, m_hat, tau_hat).body == "none"
    assert ISO.isolate(dyn, R_tb, np.zeros(3), np.zeros(7)).body == "none"


def test_reconstruct_wrench_at_the_known_point():
    """Eq. 25 at the true point: the force (in B) and no moment about the point."""
    dyn, q, R_tb = state(Q_NOMINAL, (0.2, -0.1, 0.3))
    point = link5_pushing_point()
    m_hat, tau_hat = residuals(q, "link_5", point, PAPER_FORCE)
    f_b, m_p = reconstruct_wrench(dyn, "link_5", point, m_hat, tau_hat)
    np.testing.assert_allclose(f_b, R_tb.T @ PAPER_FORCE, atol=1e-10)
    np.testing.assert_allclose(m_p, 0.0, atol=1e-10)


# ---------------------------------------------------------------- geometry
def test_capsule_and_box_entries():
    """Hand-checked entries: side, cap when parallel, miss; box face, parallel inside/outside slab."""
    p0, p1, r = np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.array([0.1])
    t = capsule_entry(np.array([[-1.0, 0.0, 0.5]]), np.array([[1.0, 0.0, 0.0]]), p0, p1, r)
    assert t[0] == pytest.approx(0.9)
    t = capsule_entry(np.array([[0.05, 0.0, 3.0]]), np.array([[0.0, 0.0, -1.0]]), p0, p1, r)
    assert t[0] == pytest.approx(2.0 - np.sqrt(0.1 ** 2 - 0.05 ** 2))
    t = capsule_entry(np.array([[0.2, 0.0, 3.0]]), np.array([[0.0, 0.0, -1.0]]), p0, p1, r)
    assert np.isnan(t[0])
    c, h = np.zeros((1, 3)), np.full((1, 3), 0.6)
    assert box_entry(np.array([[2.0, 0.1, 0.2]]), np.array([[-1.0, 0.0, 0.0]]), c, h)[0] == \
        pytest.approx(1.4)
    assert np.isnan(box_entry(np.array([[2.0, 0.7, 0.2]]), np.array([[-1.0, 0.0, 0.0]]), c, h)[0])


# ------------------------------------------------------------ plant residuals
def test_isolation_from_the_plant_run_after_five_time_constants():
    """The observer's residuals (PlantSim, ideal measurements) at T_ON + 5/K_m.

    The residuals lag the slowly changing truth (the PD-held arm gives, the base
    turns), so the line of action is that of a slightly earlier state: point
    error <= 1 cm, force error <= 3 % (measured 0.18 cm, 1.9 %: the 0.67 %
    still to converge plus the lag).
    """
    run, out = step_run("link_5", link5_pushing_point(), PAPER_FORCE, T_ON + 5.0 / CFG.K_m)
    obs, dyn = run.obs, run.dyn
    res = ISO.isolate(dyn, quat_to_matrix(run.truth.q[3:7]), obs.m_ext_c_hat, obs.tau_ext_star_hat)
    err_p = np.linalg.norm(res.point_i - link5_pushing_point())
    err_f = np.linalg.norm(res.f_ext_t - PAPER_FORCE) / np.linalg.norm(PAPER_FORCE)
    print(f"plant run: {res.body}, point error {err_p * 100:.2f} cm, force error {err_f * 100:.2f} %,"
          f" delta {res.delta}")
    assert res.body == "link_5" and err_p < 0.01 and err_f < 0.03


@pytest.mark.parametrize("body", ["base", "link_2"])
def test_the_isolations_force_residual_keeps_pace_with_the_others(body):
    """``force_residual`` fits f_ext_t_hat with m_ext_c_hat and tau_ext_star_hat; at
    K_f (5 s^-1) it lags them (20 s^-1) after an onset, so T_ON + 5/K_m into a 12 N
    push its rows ask for ~28 % less force than theirs (e^-1.25 - e^-5) and the fit is
    pulled off. At K_f_isolation (15 s^-1, near K_m) the rows' transients nearly agree: point
    error <= 1 cm, force error <= 3 % as for the paper's fit above (measured 0.04 / 0.02 cm,
    2.3 / 1.5 %), against a force error >= 10 % with the K_f residual (measured 27.2 / 15.7 %,
    the point 0.8 / 0.4 cm off).
    """
    rng = np.random.default_rng(11)
    dyn0, _, _ = state(Q_NOMINAL)
    point, n = surface_contact(body, rng)
    f_t = dyn0.body_kinematics()[0][BODY_NAMES.index(body)] @ (-12.0 * n)
    run, _ = step_run(body, point, f_t, T_ON + 5.0 / CFG.K_m)
    R_tb = quat_to_matrix(run.truth.q[3:7])
    obs = run.obs
    err = {}
    for name, f_hat in (("iso", obs.f_ext_t_iso_hat), ("K_f", obs.f_ext_t_hat)):
        res = ISO_F.isolate(run.dyn, R_tb, obs.m_ext_c_hat, obs.tau_ext_star_hat, f_hat)
        err[name] = (res.body, np.linalg.norm(res.point_i - point),
                     np.linalg.norm(res.f_ext_t - f_t) / 12.0)
    print(body, {k: (b, f"{p * 100:.2f} cm", f"{e * 100:.1f} %") for k, (b, p, e) in err.items()})
    assert err["iso"][0] == body and err["iso"][1] < 0.01 and err["iso"][2] < 0.03
    assert err["K_f"][0] != body or err["K_f"][2] >= 0.1


def test_tracker_averages_the_fixed_point_over_the_episode_and_resists_one_off_switches():
    """Residual noise of the size seen in the graph (~0.05 N m per component, seeded):
    the episode mean of the points beats a single tick's isolation; a body that wins
    fewer than ``switch_ticks`` ticks does not replace the tracked one; clearing resets."""
    from flight.isolation import ContactTracker
    rng = np.random.default_rng(5)
    dyn, q, R_tb = state(Q_NOMINAL)
    point = link5_pushing_point()
    m_hat, tau_hat = residuals(q, "link_5", point, PAPER_FORCE)
    tracker = ContactTracker(ISO)
    single, tracked = [], []
    for _ in range(100):
        noisy_m = m_hat + rng.normal(0.0, 0.05, 3)
        noisy_tau = tau_hat + rng.normal(0.0, 0.05, 7)
        single.append(np.linalg.norm(ISO.isolate(dyn, R_tb, noisy_m, noisy_tau).point_i - point))
        res = tracker.update(dyn, R_tb, noisy_m, noisy_tau, detected=True)
        tracked.append(np.linalg.norm(res.point_i - point))
        assert res.body == "link_5"
    print(f"single-tick error rms {np.sqrt(np.mean(np.square(single))) * 100:.2f} cm, "
          f"tracked after 100 ticks {tracked[-1] * 100:.2f} cm")
    assert tracked[-1] < 0.3 * np.sqrt(np.mean(np.square(single)))   # ~1/sqrt(100) ideally
    # A different body for fewer than switch_ticks ticks leaves the track alone ...
    base_m, base_tau = residuals(q, "base", np.array([0.6, 0.1, 0.2]), np.array([-10.0, 0, 0]))
    for _ in range(ISO.cfg.switch_ticks - 1):
        assert tracker.update(dyn, R_tb, base_m, base_tau, detected=True).body == "link_5"
    # ... and replaces it once it wins switch_ticks in a row.
    assert tracker.update(dyn, R_tb, base_m, base_tau, detected=True).body == "base"
    assert tracker.update(dyn, R_tb, m_hat, tau_hat, detected=False).body == "none"


@pytest.mark.parametrize("body", ["base", "link_2", "link_3", "link_4", "link_6"])
def test_isolation_from_the_plant_on_other_bodies(body):
    """As above for a normal push (12 N) at a seeded point of the base and four other links.

    Same bounds and reason as the link-5 case: point error <= 1 cm, force error <= 3 %.
    """
    rng = np.random.default_rng(11)
    dyn0, _, _ = state(Q_NOMINAL)
    point, n = surface_contact(body, rng)
    R_bi = dyn0.body_kinematics()[0][BODY_NAMES.index(body)]
    f_t = R_bi @ (-12.0 * n)                           # world = base axes at the start
    run, _ = step_run(body, point, f_t, T_ON + 5.0 / CFG.K_m)
    res = ISO.isolate(run.dyn, quat_to_matrix(run.truth.q[3:7]), run.obs.m_ext_c_hat,
                      run.obs.tau_ext_star_hat)
    err_p = np.linalg.norm(res.point_i - point)
    err_f = np.linalg.norm(res.f_ext_t - f_t) / 12.0
    print(f"plant run on {body}: isolated {res.body}, point error {err_p * 100:.2f} cm, "
          f"force error {err_f * 100:.2f} %")
    assert res.body == body and err_p < 0.01 and err_f < 0.03
