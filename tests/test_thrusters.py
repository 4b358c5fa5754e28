"""Thruster model (Table 2): valve delay, first-order rise and fall, dead-zone, pure forces."""
from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.schema import load_actuators
from sim_bridge.thrusters import ThrusterCluster

CFG = load_actuators().thrusters


def pulse(on_time: float, unit: int = 0) -> ThrusterCluster:
    th = ThrusterCluster(CFG)
    cmd = np.zeros(len(CFG.names))
    cmd[unit] = on_time
    th.latch(0.0, cmd)
    return th


def test_force_step_shows_delay_rise_and_fall():
    on = 0.02                       # [s] pulse
    th = pulse(on)
    d, f = CFG.valve_delay, CFG.f_max
    # Sampled at increasing times (the model is evaluated forward in time).
    assert th.forces(d - 1e-6)[0] == 0.0                                       # still delayed
    assert th.forces(d + CFG.tau_rise)[0] == pytest.approx(f * (1 - np.exp(-1)), rel=1e-9)
    assert th.forces(d + 5 * CFG.tau_rise)[0] == pytest.approx(f * (1 - np.exp(-5)), rel=1e-9)
    f_close = f * (1 - np.exp(-on / CFG.tau_rise))
    t_close = d + on
    assert th.forces(t_close + CFG.tau_fall)[0] == pytest.approx(f_close * np.exp(-1), rel=1e-9)
    assert th.forces(t_close + 10 * CFG.tau_fall)[0] == pytest.approx(
        f_close * np.exp(-10), rel=1e-6)
    assert np.all(th.forces(t_close + 10 * CFG.tau_fall)[1:] == 0.0)      # the others never fired


def test_pulse_below_the_dead_zone_gives_no_force():
    th = pulse(0.9 * CFG.min_on_time)
    samples = [th.forces(t)[0] for t in np.arange(0.0, CFG.pwm_period, 1e-4)]
    assert max(samples) == 0.0
    th = pulse(1.1 * CFG.min_on_time)
    assert max(th.forces(t)[0] for t in np.arange(0.0, CFG.pwm_period, 1e-4)) > 0.5


def test_impulse_of_a_long_pulse_matches_on_time_times_f_max():
    # Rise and fall shift the impulse by f_max (tau_fall - tau_rise) (closed form).
    on = 0.03
    th = pulse(on, unit=4)
    dt = 1e-6
    t = np.arange(0.0, 0.1, dt)
    impulse = sum(th.forces(tk)[4] for tk in t) * dt
    expected = CFG.f_max * (on - CFG.tau_rise * (1 - np.exp(-on / CFG.tau_rise))
                            + CFG.tau_fall * (1 - np.exp(-on / CFG.tau_rise)))
    assert impulse == pytest.approx(expected, rel=1e-3)   # rectangle rule at 1 us


def test_a_pair_gives_a_pure_force_through_the_base_origin():
    th = ThrusterCluster(CFG)
    cmd = np.zeros(12)
    cmd[[0, 1]] = 0.05
    th.latch(0.0, cmd)
    force, torque = th.wrench(0.03)
    assert force[0] == pytest.approx(2 * CFG.f_max, rel=1e-4) and np.allclose(force[1:], 0)
    assert np.allclose(torque, 0.0, atol=1e-12)


def _quadrature_mean(cmds: list[np.ndarray], t_a: float, t_b: float) -> np.ndarray:
    """Mean thrust of each unit over [t_a, t_b] by the midpoint rule at 0.1 us, on a second
    cluster latched alike (forces() is evaluated forward in time)."""
    th, period, n = ThrusterCluster(CFG), CFG.pwm_period, 50_000
    for j, cmd in enumerate(cmds):
        th.latch(j * period, cmd)
    h = (t_b - t_a) / n
    return sum(th.forces(t_a + (i + 0.5) * h) for i in range(n)) / n


def test_mean_wrench_is_the_integral_of_the_thrust_over_each_tick():
    # Two PWM periods of pulses: full duty (open across the period boundary), one ending in
    # the next period's valve delay, short ones; each 5 ms tick's mean against a quadrature
    # of forces() at 0.1 us (midpoint rule: error ~ h^2 f'' ~ 1e-8 of f_max, far below the
    # 1e-6 tolerance; the segments' kinks at valve events cost at most h f_max / tick).
    rng = np.random.default_rng(3)
    cmds = [rng.uniform(0.0, CFG.pwm_period, 12) for _ in range(2)]
    cmds[0][0] = cmds[1][0] = CFG.pwm_period            # open through both periods
    cmds[0][1] = CFG.pwm_period - 0.5 * CFG.valve_delay  # closes inside the next period
    th, tick, period = ThrusterCluster(CFG), 0.005, CFG.pwm_period
    checked = 0
    for k in range(2 * round(period / tick) + 4):        # past the last pulse's fall
        t_a = k * tick
        if abs(t_a / period - round(t_a / period)) < 1e-9 and round(t_a / period) < 2:
            th.latch(t_a, cmds[round(t_a / period)])
        force, torque = th.mean_wrench(t_a, t_a + tick)
        if k % 4 == 1:                                   # a quarter of the ticks (time)
            f = _quadrature_mean(cmds, t_a, t_a + tick)
            np.testing.assert_allclose(force, th.force_map @ f, atol=1e-6 * CFG.f_max)
            np.testing.assert_allclose(torque, th.torque_map @ f, atol=1e-6 * CFG.f_max)
            checked += 1
    assert checked >= 5
