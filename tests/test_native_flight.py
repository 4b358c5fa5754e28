"""The compiled flight kernels (native/flight_*.cpp) against the Python reference (flight/*.py).

Each kernel gets the same inputs as the reference, at random configurations
and states (seeded), and must give the same outputs to 1e-9 of each output's
own scale (the largest |value|): both compute the same equations in the
same order, so what differs is rounding, about 1e-15.
"""
from __future__ import annotations

import numpy as np

from flight.dynamics import FlightDynamics
from native_compare import close, require
from sim_bridge.schema import load_actuators, load_robot

require("flight._native")
ROBOT, ACT = load_robot(), load_actuators()
DYNAMICS_TERMS = ("M", "m", "p_bc_b", "J_v_bar", "M_star", "I_c", "I_c_J_w_bar", "J_w_bar",
                  "M_m_tilde", "U_s", "U_t", "I_c_Omega")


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
            close(getattr(ref, name), getattr(nat, name), f"config {k}: {name}")
        close(ref.dT_dq(omega_b, qd), nat.dT_dq(omega_b, qd), f"config {k}: dT_dq")
        for name, x, y in zip(("R_bi", "p_bi_b", "J_i"), ref.body_kinematics(),
                              nat.body_kinematics()):
            close(x, y, f"config {k}: {name}")
