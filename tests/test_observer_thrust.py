"""The observer's thrust model (flight.observer.ThrustModel, ours): the thrusters' PWM pulses
leave the residuals, which the allocated f_b (the paper's input) reads as an external force.

The reference plant runs 1 s, contact-free, the thrusters fired with seeded random on-times
(a new set each PWM period), the arm held under random torques. Two observer stages see the
same exact inputs (the truth as measurements and estimates, no noise): one with the model of
the valve on-times, one with the period's mean force as the allocated f_b. What is left in
f_ext_t_hat (Eq. 20a) and m_ext_c_hat (Eq. 72) is then the thrust each misses.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flight.observer import ThrustModel
from flight.stages.observer import ObserverStage, ObserverStageInputs
from native_compare import require
from sim_bridge.signals import Joints, TwistEstimate, Wrench
from test_observer import ACT, CFG, K_Q, D_Q, ROBOT
from test_plant_physics import PLANT, make_sim

#: [N] f_ext_t_hat left with the model: it integrates the thrust exactly over each tick, the
#: plant's RK4 at its substeps' stage times (a valve event inside a substep is smoothed).
#: Measured 4.5e-4 N at most here, the allocated f_b 0.39 N (and m_ext_c_hat 4e-4 against
#: 1.8 N m): 10x the measured margin.
MODEL_FORCE_TOL = 5e-3


def _inputs(tr, on_times: np.ndarray | None, f_b: np.ndarray | None) -> ObserverStageInputs:
    return ObserverStageInputs(
        joints=Joints(position=tr.q[7:14], velocity=tr.v[6:13], effort=tr.joint_torques),
        vscmg=Joints(position=np.concatenate([tr.gimbal_angles, tr.wheel_angles]),
                     velocity=np.concatenate([tr.gimbal_rates, tr.wheel_speeds])),
        attitude=tr.q[3:7],
        twist=TwistEstimate(v_b=tr.v[0:3], omega_b=tr.v[3:6], covariance=np.eye(6) * 1e-8),
        base_wrench=None if f_b is None else Wrench("base", f_b, np.zeros(3)),
        thrusters=None if on_times is None else Joints(effort=on_times))


@pytest.fixture(scope="module")
def residuals() -> dict[str, np.ndarray]:
    """|f_ext_t_hat|, |m_ext_c_hat| per tick (after the first 0.1 s), per stage."""
    sim = make_sim(duration=1.0, joint_velocities=np.zeros(7))
    thrust = ThrustModel(ACT.thrusters, PLANT.control_rate)
    stages = {"model": ObserverStage(replace(CFG, thrust="pwm_model"), ROBOT, ACT.vscmg,
                                     thrust=thrust),
              "allocated": ObserverStage(replace(CFG, thrust="allocated"), ROBOT, ACT.vscmg)}
    rng = np.random.default_rng(5)
    th, period = ACT.thrusters, ACT.thrusters.pwm_period
    directions = th.directions.T                          # (3, n)
    q_hold = sim.truth().q[7:14].copy()
    on, f_b, out = None, None, {k: [] for k in stages}
    tr = sim.truth()
    while True:
        for key, stage in stages.items():
            o = stage.step(sim.stamp_ns, _inputs(tr, on, f_b))
            if sim.t > 0.1:
                out[key].append((np.linalg.norm(o.residual_force),
                                 np.linalg.norm(o.residual_momentum)))
        if sim.finished:
            return {k: np.array(v) for k, v in out.items()}
        if sim.tick % thrust.pwm_ticks == 0:
            on = rng.uniform(0.0, period, len(th.names)) * (rng.uniform(size=len(th.names)) < 0.3)
        f_b = directions @ (th.f_max * on / period)      # the period's mean force, allocated
        sim.commands.thruster_on_times = on
        sim.commands.joint_torques = (-K_Q * (tr.q[7:14] - q_hold) - D_Q * tr.v[6:13]
                                      + rng.normal(0.0, 0.5, 7))
        sim.step()
        tr = sim.truth()


def test_the_modelled_thrust_leaves_no_force_in_the_residuals(residuals):
    assert residuals["model"][:, 0].max() < MODEL_FORCE_TOL


def test_the_allocated_force_leaves_the_pulses_in_them(residuals):
    # The check that the fixture fires the thrusters hard enough for the first test to mean
    # something: the PWM pulses against their period's mean.
    assert residuals["allocated"][:, 0].max() > 10 * MODEL_FORCE_TOL
    assert residuals["allocated"][:, 1].max() > 10 * residuals["model"][:, 1].max()


def test_the_model_is_expected_instead_of_the_allocated_force():
    stage = ObserverStage(CFG, ROBOT, ACT.vscmg,
                          thrust=ThrustModel(ACT.thrusters, PLANT.control_rate))
    assert "base_wrench" in stage.absent_inputs and "thrusters" not in stage.absent_inputs
    assert "thrusters" in ObserverStage(CFG, ROBOT, ACT.vscmg).absent_inputs



def test_the_compiled_model_is_the_reference():
    """ThrustModel on native/thrusters.hpp (the plant's cluster) against the Python one over
    2000 ticks of random pulses, a restart (the clock going back) included: 1e-12 of f_max
    (both integrate the same closed forms in the same order; measured 1.3e-15 N)."""
    require("flight._native")
    rng = np.random.default_rng(9)
    models = [ThrustModel(ACT.thrusters, PLANT.control_rate, n) for n in ("python", "native")]
    on = np.zeros(len(ACT.thrusters.names))
    for k in list(range(1500)) + list(range(500)):          # then the clock goes back
        if k % models[0].pwm_ticks == 0:
            on = rng.uniform(0.0, ACT.thrusters.pwm_period, on.size) * (rng.uniform(size=on.size)
                                                                       < 0.4)
        ref, got = (np.concatenate(m.step(k * models[0].tick, on)) for m in models)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * ACT.thrusters.f_max)
