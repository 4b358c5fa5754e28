"""The compiled controller and allocator (native/flight_controller.cpp, flight_allocation.cpp,
nnls.cpp) against the Python reference (flight/controller.py, flight/allocation.py).

Reference and compiled objects get the same inputs, tick by tick, over 1500 ticks of seeded
random inputs of the size a run produces, scheduled so that every branch is taken: the
nominal manoeuvre, a detection, the escape set points (Eq. 59-61, with and without a force),
REACTION -> HOLD, SAFE and the mode requests; for the allocator, saturated thrust, PWM period
starts with the dead-zone carry, zero thrust and near-singular gimbal angles. Every output must
agree to 1e-9 of its own scale over the run (the largest |value|) and every discrete result
(mode, fired thrusters) must be equal. Both sides compute the same equations in the same order
(and the same NNLS algorithm, scipy's): what differs is rounding, ~1e-15, in BLAS sums and the
SVD of the null-space projector (the pseudo-inverse is unique).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import nnls

from flight.allocation import Allocator, ThrusterAllocator, load_steering
from flight.controller import Controller, ControllerInputs, load_controller
from flight.dynamics import FlightDynamics
from flight.reaction import Mode
from sim_bridge.config import CONFIG_DIR
from native_compare import REL_TOL, close, require
from sim_bridge.rotations import quat_to_matrix, rotvec_to_quat
from sim_bridge.schema import Manoeuvre, load_actuators, load_robot, load_scenario

native = require("flight._native")
DT = 0.005
TICKS = 1500
ROBOT, ACT = load_robot(), load_actuators()
SCENARIO = load_scenario(CONFIG_DIR / "scenarios" / "collision_reaction.yaml")


def _close_fields(rows_ref: list, rows_nat: list, fields: tuple[str, ...]) -> None:
    """Each field of the outputs of every tick, on its scale over the run."""
    for field in fields:
        close([getattr(o, field) for o in rows_ref], [getattr(o, field) for o in rows_nat], field)


# ======================================================================== NNLS
def test_nnls_matches_scipy():
    """scipy 1.17.1's algorithm: the thrusters' wide wrench map (many solutions: the same ones
    must come out) and random tall and wide problems (columns leaving the active set).

    A base force with an exactly zero component is the exception: there scipy's answer carries
    thrusts of ~1e-16 N whose pattern is its BLAS kernels' rounding (SIMD sums), so only their
    values are compared (a run's f_b = R_tb^T f_t has no exact zero but the all-zero SAFE one)."""
    rng = np.random.default_rng(3)
    A = ThrusterAllocator(ACT.thrusters).A
    problems = [(A, np.concatenate([rng.normal(0.0, s, 3), np.zeros(3)]), True)
                for s in (0.05, 2.0, 20.0) for _ in range(700)]
    problems += [(A, np.concatenate([f_b * (np.arange(3) != k % 3), np.zeros(3)]), False)
                 for k, f_b in enumerate(rng.normal(0.0, 2.0, (300, 3)))]
    for _ in range(1500):
        m, n = rng.integers(2, 10), rng.integers(2, 16)
        problems.append((rng.normal(size=(m, n)), rng.normal(size=m), True))
    for k, (A_k, b, generic) in enumerate(problems):
        x_ref, r_ref = nnls(A_k, b)
        x, r = native.nnls(A_k, b, 3 * A_k.shape[1])
        scale = max(np.abs(x_ref).max(), np.abs(b).max())
        if generic:
            assert np.array_equal(x_ref > 0.0, x > 0.0), f"problem {k}: support {x_ref} vs {x}"
        assert np.abs(x - x_ref).max() <= REL_TOL * scale, f"problem {k}: {x_ref} vs {x}"
        assert abs(r - r_ref) <= REL_TOL * scale, f"problem {k}: rnorm {r_ref} vs {r}"


def test_nnls_rejects_non_finite_input_as_scipy_does():
    A = np.eye(3)
    with pytest.raises(ValueError, match="infs or NaNs"):
        native.nnls(A, np.array([1.0, np.nan, 0.0]), 9)
    with pytest.raises(ValueError):
        nnls(A, np.array([1.0, np.nan, 0.0]))


# ================================================================== controller
def _scenario():
    """The collision scenario's controller with a manoeuvre short enough to run in full."""
    man = Manoeuvre(axis=np.array([0.0, 0.6, 0.8]), distance=0.04, peak_speed=0.05,
                    acceleration=0.05, start=0.2)
    return dataclasses.replace(SCENARIO.controller, manoeuvre=man)


class _Inputs:
    """Estimates of a robot near its set points (the reference's), with noise: the CoM within
    `spread` [m] and moving at most at `speed` [m/s], joints within `joints` [rad]."""

    def __init__(self, ref: Controller, rng: np.random.Generator):
        self.ref, self.rng = ref, rng
        self.dyn = FlightDynamics(ROBOT, ACT.vscmg, "python")
        self.q_tb = rotvec_to_quat(rng.normal(0.0, 0.3, 3))
        self.q = SCENARIO.initial.joint_positions.copy()
        self.p_tc_t = rng.normal(0.0, 0.5, 3)

    def __call__(self, k: int, spread=0.01, speed=0.003, joints=0.005, **flags) -> ControllerInputs:
        rng, ref = self.rng, self.ref
        self.q_tb = _unit(self.q_tb + 3e-4 * rng.normal(size=4))
        if ref.initialised:
            q = ref.q_d + rng.normal(0.0, joints, 7)
            p_tc_t = ref.p_tc_d + rng.normal(0.0, spread, 3)
        else:
            q, p_tc_t = self.q + rng.normal(0.0, joints, 7), self.p_tc_t
        R_tb = quat_to_matrix(self.q_tb)
        omega_b, qd = rng.normal(0.0, 2e-3, 3), rng.normal(0.0, 0.02, 7)
        v_c_t = rng.normal(0.0, speed / 2.0, 3)
        self.dyn.update(q, np.zeros(4))
        p_bc_b, J_v_bar = self.dyn.p_bc_b, self.dyn.J_v_bar
        # p_tc = R_tb (p_bc - p_bt) and v_c = R_tb (v_b - [p_bc]^ omega_b + J_v_bar qd), Eq. 9
        v_b = R_tb.T @ v_c_t + np.cross(p_bc_b, omega_b) - J_v_bar @ qd
        fields = dict(contact=False, f_ext_t_hat=np.zeros(3), tau_ext_star_hat=np.zeros(7))
        fields.update(flags)
        return ControllerInputs(t=k * DT, q_tb=self.q_tb.copy(), p_bt_b=p_bc_b - R_tb.T @ p_tc_t,
                                v_b=v_b, omega_b=omega_b, q=q, qd=qd, **fields)


def _unit(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q)


def _controller_schedule(k: int, rng: np.random.Generator) -> tuple[dict, str | None]:
    """(input flags and noise, mode request) of tick k: NOMINAL with the manoeuvre, a contact
    at 400 isolated three ticks later, cleared at 550 (HOLD once settled), NOMINAL on request
    at 700, invalid inputs (SAFE) 900-999, HOLD on request, NOMINAL at 1100, a contact at 1200
    isolated at once with a zero force estimate (the escape keeps the detection pose)."""
    force = dict(f_ext_t_hat=rng.normal(0.0, 8.0, 3), tau_ext_star_hat=rng.normal(0.0, 1.0, 7))
    if k < 400 or 700 <= k < 900 or 1100 <= k < 1200:
        return dict(spread=0.02, speed=0.01, joints=0.05), ("NOMINAL" if k in (700, 1100) else None)
    if 400 <= k < 550:
        return dict(contact=True, contact_isolated=k >= 403, **force), None
    if 900 <= k < 1000:
        return dict(inputs_ok=False), None
    if 1200 <= k < 1300:
        return dict(contact=True, contact_isolated=True, f_ext_t_hat=np.zeros(3),
                    tau_ext_star_hat=np.zeros(7)), None
    return {}, "HOLD" if k == 1000 else None


def test_native_controller_matches_the_reference():
    ref, nat = (Controller(load_controller(_scenario()), FlightDynamics(ROBOT, ACT.vscmg, n),
                           _scenario()) for n in ("python", "native"))
    assert ref._core is None and nat._core is not None
    rng = np.random.default_rng(5)
    make = _Inputs(ref, rng)
    rows_ref, rows_nat = [], []
    for k in range(TICKS):
        flags, request = _controller_schedule(k, rng)
        if request:
            assert ref.request(request) == nat.request(request)
        u = make(k, **flags)
        rows_ref.append(ref.step(u))
        rows_nat.append(nat.step(u))
        assert ref.detection_time == nat.detection_time
        for name in ("q_tb_d", "p_te_0", "R_te_0"):
            close(getattr(ref, name), getattr(nat, name), f"tick {k}: {name}")
        for name in ("p_bc_b", "J_v_bar", "M_star"):    # views of the model the core updated
            close(getattr(ref.dyn, name), getattr(nat.dyn, name), f"tick {k}: dyn.{name}")
    modes = [(o.mode, o.mode_changed) for o in rows_ref]
    assert modes == [(o.mode, o.mode_changed) for o in rows_nat]
    assert {m for m, _ in modes} == set(Mode), f"modes visited: {set(m for m, _ in modes)}"
    assert sum(c for _, c in modes) == 5, "not the mode changes scheduled"
    _close_fields(rows_ref, rows_nat, ("f_t", "m_star", "p_tc_d", "q_d"))
    by_mode = {m: np.array([o.m_star for o in rows_ref if o.mode is m]) for m in Mode}
    for mode, m_star in by_mode.items():    # each law on its own scale (SAFE's is small)
        m_nat = np.array([o.m_star for o, r in zip(rows_nat, rows_ref) if r.mode is mode])
        close(m_star, m_nat, f"m_star in {mode.value}")
    escaped = rows_ref[403].q_d - rows_ref[402].q_d
    assert np.linalg.norm(escaped) == pytest.approx(0.26), "no escape set point at tick 403"


def test_native_nominal_control_at_arm_singularities():
    """Joints 2, 4 and 6 at zero align the arm's axes: J_y of Eq. 62 loses two ranks (singular
    values ~1e-17 of the largest), numpy's pinv cuts them off, and so must the compiled
    null-space projector (its SVD branch; the QR branch serves regular configurations)."""
    ref, nat = (Controller(load_controller(_scenario()), FlightDynamics(ROBOT, ACT.vscmg, n),
                           _scenario()) for n in ("python", "native"))
    rng = np.random.default_rng(6)
    rows_ref, rows_nat = [], []
    for k in range(200):
        q = rng.uniform(-np.pi, np.pi, 7)
        q[[1, 3, 5]] = 0.0
        u = ControllerInputs(t=0.2 + k * DT, q_tb=rotvec_to_quat(rng.normal(0.0, 0.1, 3)),
                             p_bt_b=rng.normal(0.0, 0.1, 3), v_b=rng.normal(0.0, 0.01, 3),
                             omega_b=rng.normal(0.0, 0.01, 3), q=q, qd=rng.normal(0.0, 0.05, 7),
                             contact=False, f_ext_t_hat=np.zeros(3), tau_ext_star_hat=np.zeros(7))
        rows_ref.append(ref.step(u))
        rows_nat.append(nat.step(u))
    assert all(o.mode is Mode.NOMINAL for o in rows_ref + rows_nat)
    _close_fields(rows_ref, rows_nat, ("f_t", "m_star"))


# =================================================================== allocator
def _singular_gimbals(steer) -> np.ndarray:
    """The most singular symmetric gimbal pattern (a, b, a, b) on a grid (det(G Wt G^T) ~ 0)."""
    omega_w, zero = np.full(4, 150.0), np.zeros(3)

    def det(gamma):
        G = steer.G(zero, gamma, omega_w)
        return np.linalg.det(G @ steer.Wt @ G.T)

    grid = np.linspace(-np.pi, np.pi, 73)
    return min((np.array([a, b, a, b]) for a in grid for b in grid), key=det)


def _allocator_inputs(k: int, rng: np.random.Generator, singular: np.ndarray) -> dict:
    """Tick k: 100-tick blocks cycling through moderate thrust, saturated thrust (beyond the
    8 N a thruster pair gives), dead-zone thrust (carried over periods) and none (SAFE); the
    gimbals near a singular pattern in every third block."""
    block = k // 100
    f_sigma = (2.0, 20.0, 0.15, 0.0)[block % 4]
    gamma = (singular + rng.normal(0.0, 0.02, 4) if block % 3 == 2
             else rng.uniform(-np.pi, np.pi, 4))
    return dict(R_tb=quat_to_matrix(rotvec_to_quat(rng.normal(0.0, 1.0, 3))),
                f_t=rng.normal(0.0, f_sigma, 3),
                m_star=np.concatenate([rng.normal(0.0, 0.5, 3), rng.normal(0.0, 1.0, 7)]),
                omega_b=rng.normal(0.0, 0.01, 3), gamma=gamma,
                omega_w=rng.uniform(140.0, 160.0, 4), period_start=k % 10 == 0,
                q=SCENARIO.initial.joint_positions + rng.normal(0.0, 0.5, 7))


def test_native_allocator_matches_the_reference():
    dyns = [FlightDynamics(ROBOT, ACT.vscmg, n) for n in ("python", "native")]
    ref, nat = (Allocator(ACT, load_steering(), dyn) for dyn in dyns)
    assert ref._core is None and nat._core is not None
    rng = np.random.default_rng(9)
    singular = _singular_gimbals(ref.steering)
    rows_ref, rows_nat, carry_ref, carry_nat = [], [], [], []
    for k in range(TICKS):
        u = _allocator_inputs(k, rng, singular)
        q = u.pop("q")
        for dyn in dyns:
            dyn.update(q, u["gamma"])
        rows_ref.append(ref.allocate(**u))
        rows_nat.append(nat.allocate(**u))
        carry_ref.append(ref.thrusters.carry.copy())
        carry_nat.append(nat.thrusters.carry.copy())
    fired = [o.thruster_on_times > 0.0 for o in rows_ref]
    assert all(np.array_equal(f, o.thruster_on_times > 0.0) for f, o in zip(fired, rows_nat))
    _close_fields(rows_ref, rows_nat, ("thruster_on_times", "gimbal_rates", "wheel_accelerations",
                                       "joint_torques", "f_b", "m_b"))
    close(carry_ref, carry_nat, "carry")
    # The branches were taken: saturation, a carried pulse that fired later, steering limits.
    peaks = np.array([o.thruster_on_times.max() for o in rows_ref])
    assert np.any(peaks == ACT.thrusters.pwm_period), "no saturated thrust"
    assert np.any(np.array(carry_ref) > 0.0), "no dead-zone carry"
    assert np.any(np.abs([o.gimbal_rates for o in rows_ref]) == ACT.vscmg.max_gimbal_rate)
