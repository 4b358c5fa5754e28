"""The compiled flight kernels (native/flight_*.cpp) against the Python reference (flight/*.py).

Each kernel gets the same inputs as the reference, at random configurations
and states (seeded), and must give the same outputs to 1e-9 of each output's
own scale (the largest |value|): both compute the same equations in the
same order, so what differs is rounding, about 1e-15.
"""
from __future__ import annotations

import numpy as np
import pytest

from flight.dynamics import FlightDynamics
from sim_bridge.numerics import NumericsError, native_module
from sim_bridge.schema import load_actuators, load_robot

try:
    native_module("flight._native")
except NumericsError as exc:            # the suite must not pass silently without it
    pytest.fail(str(exc), pytrace=False)

REL_TOL = 1e-9
ROBOT, ACT = load_robot(), load_actuators()
DYNAMICS_TERMS = ("M", "m", "p_bc_b", "J_v_bar", "M_star", "I_c", "I_c_J_w_bar", "J_w_bar",
                  "M_m_tilde", "U_s", "U_t", "I_c_Omega")


def _close(x, y, what: str) -> None:
    x, y = np.asarray(x, float), np.asarray(y, float)
    scale = np.abs(x).max()
    assert x.shape == y.shape, f"{what}: shapes {x.shape} and {y.shape}"
    assert np.abs(x - y).max() <= REL_TOL * scale + 1e-300, (
        f"{what}: differs by {np.abs(x - y).max():.3g} (scale {scale:.3g})")


def test_flight_dynamics_terms_match_the_reference():
    """Sect. III terms, dT/dq (Eq. A.8) and the body kinematics at 300 random configurations."""
    ref, nat = (FlightDynamics(ROBOT, ACT.vscmg, n) for n in ("python", "native"))
    rng = np.random.default_rng(11)
    for k in range(300):
        q_arm, gamma = rng.uniform(-np.pi, np.pi, 7), rng.uniform(-np.pi, np.pi, 4)
        omega_b, qd = rng.normal(0.0, 0.2, 3), rng.normal(0.0, 0.5, 7)
        ref.update(q_arm, gamma)
        nat.update(q_arm, gamma)
        for name in DYNAMICS_TERMS:
            _close(getattr(ref, name), getattr(nat, name), f"config {k}: {name}")
        _close(ref.dT_dq(omega_b, qd), nat.dT_dq(omega_b, qd), f"config {k}: dT_dq")
        for name, x, y in zip(("R_bi", "p_bi_b", "J_i"), ref.body_kinematics(),
                              nat.body_kinematics()):
            _close(x, y, f"config {k}: {name}")
