"""Fault injection and sensor-fault detection without DDS (issue 8).

* the scenario ``faults`` section: the shipped fault scenarios load, and each
  kind of bad fault declaration fails with a message naming file and field;
* the world's fault models (sim_bridge/faults.py) against independent answers:
  the fault-free run with the same seed, hand-built thruster schedules;
* the observer's encoder consistency check (flight/fdir.py) on Table 3 noise:
  no false alarm on a moving arm, a stuck encoder and a jump seen in time;
* the SAFE joint brake is stable in discrete time (it was not: spectral
  radius 17 with the former scalar 10 N m s/rad);
* the /diagnostics helper's report cadence and reasons.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from flight.controller import load_controller
from flight.dynamics import FlightDynamics
from flight.fdir import EncoderCheck, SensorFaultConfig
from msgs_py.convert import MessageError
from sim_bridge.health import bounded, finite, reason
from sim_bridge.config import CONFIG_DIR, ConfigError
from sim_bridge.faults import ActuatorFaults, SensorFaults
from sim_bridge.schema import (GRAPH_NODES, HOLD_POSE, JOINT_NAMES, load_actuators, load_robot,
                               load_scenario, load_sensors)
from sim_bridge.sensors import SensorSuite, TrueSignals
from sim_bridge.thrusters import ThrusterCluster
from tools.graph import GRAPH
from tools.launch import LaunchOptions, validate_files

SCENARIOS = CONFIG_DIR / "scenarios"
FAULT_SCENARIOS = ("faults_sensors", "faults_actuators", "fault_node_crash")
TICK = 5_000_000
ACT = load_actuators()


@pytest.mark.parametrize("name", FAULT_SCENARIOS)
def test_fault_scenarios_load_and_name_existing_targets(name):
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    assert sc.faults and all(f.start < sc.duration for f in sc.faults)
    ActuatorFaults(sc, ACT)                                   # cross-check of the targets
    validate_files(LaunchOptions(scenario=SCENARIOS / f"{name}.yaml"))


def test_node_crash_targets_are_the_graphs_nodes():
    assert set(GRAPH_NODES) == {s.name for s in GRAPH}


# ------------------------------------------------------------------ bad files
def _write(tmp_path: Path, edit, source: str = "faults_sensors") -> Path:
    doc = yaml.safe_load((SCENARIOS / f"{source}.yaml").read_text())
    edit(doc["/**"]["ros__parameters"]["scenario"])
    out = tmp_path / f"{source}.yaml"
    out.write_text(yaml.safe_dump(doc))
    return out


def _fault(name: str, **changes):
    def edit(s):
        s["faults"][name].update(changes)
    return edit


def _drop(name: str, key: str):
    def edit(s):
        s["faults"][name].pop(key)
    return edit


BAD_FAULTS = [
    ("unknown type", _fault("imu_out", type="sensor_freeze"),
     "scenario.faults.imu_out.type: must be one of ['encoder_bias', 'encoder_stuck'"),
    ("unknown sensor", _fault("imu_out", sensor="lidar"),
     "scenario.faults.imu_out.sensor: must be one of ['camera', 'imu', 'joint_states', "
     "'star_tracker', 'vscmg', 'wrist_wrench'], got 'lidar'"),
    ("unknown joint", _fault("encoder_3_stuck", joint="joint_8"),
     "scenario.faults.encoder_3_stuck.joint: must be one of ['joint_1'"),
    ("missing start", _drop("imu_out", "start"), "scenario.faults.imu_out.start: missing"),
    ("negative start", _fault("imu_out", start=-1.0),
     "scenario.faults.imu_out.start: must be >= 0, got -1"),
    ("start after the end", _fault("imu_out", start=9.0),
     "scenario.faults.imu_out.start: must be < the scenario duration (4.2 s), got 9"),
    ("zero duration", _fault("imu_out", duration=0.0),
     "scenario.faults.imu_out.duration: must be > 0, got 0"),
    ("misspelt field", lambda s: s["faults"]["imu_out"].update(duraton=0.2),
     "scenario.faults.imu_out.duraton: unknown field (did you mean 'duration'?)"),
    ("zero bias", _fault("encoder_5_bias", bias=0.0),
     "scenario.faults.encoder_5_bias.bias: must be non-zero"),
    ("bias as text", _fault("encoder_5_bias", bias="0.05"),
     "scenario.faults.encoder_5_bias.bias: must be a number, got str"),
    ("bias on a dropout", _fault("imu_out", bias=0.1),
     "scenario.faults.imu_out.bias: unknown field"),
    ("not a mapping", lambda s: s["faults"].update(imu_out=3),
     "scenario.faults.imu_out: expected a mapping, got int 3"),
]


@pytest.mark.parametrize("case,edit,expected", BAD_FAULTS, ids=[c[0] for c in BAD_FAULTS])
def test_bad_sensor_fault_names_file_and_field(tmp_path, case, edit, expected):
    path = _write(tmp_path, edit)
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert str(path) in str(err.value) and expected in str(err.value), str(err.value)


BAD_OTHER_FAULTS = [
    ("fault_node_crash", "crash of an unknown node", _fault("ekf_crash", node="estimator"),
     "scenario.faults.ekf_crash.node: must be one of ['allocator', 'attitude_ekf'"),
    ("fault_node_crash", "crash with a duration", _fault("ekf_crash", duration=1.0),
     "scenario.faults.ekf_crash.duration: unknown field"),
    ("faults_actuators", "gimbal index 0", _fault("gimbal_2_locked", vscmg=0),
     "scenario.faults.gimbal_2_locked.vscmg: must be >= 1, got 0"),
    ("faults_actuators", "gimbal index as a name", _fault("gimbal_2_locked", vscmg="vscmg_2"),
     "scenario.faults.gimbal_2_locked.vscmg: must be an integer, got str"),
    ("faults_actuators", "missing thruster", _drop("thruster_1_on", "thruster"),
     "scenario.faults.thruster_1_on.thruster: missing"),
]


@pytest.mark.parametrize("source,case,edit,expected", BAD_OTHER_FAULTS,
                         ids=[c[1] for c in BAD_OTHER_FAULTS])
def test_bad_actuator_or_crash_fault_names_file_and_field(tmp_path, source, case, edit, expected):
    path = _write(tmp_path, edit, source)
    with pytest.raises(ConfigError) as err:
        load_scenario(path)
    assert str(path) in str(err.value) and expected in str(err.value), str(err.value)


@pytest.mark.parametrize("case,edit,expected", [
    ("unknown thruster", _fault("thruster_1_on", thruster="thruster_13"),
     "scenario.faults.thruster_1_on.thruster: no thruster 'thruster_13' in the actuators "
     "(names thruster_1 .. thruster_12)"),
    ("gimbal index beyond the count", _fault("gimbal_2_locked", vscmg=5),
     "scenario.faults.gimbal_2_locked.vscmg: must be 1 .. 4 (the VSCMG count), got 5"),
], ids=["unknown thruster", "gimbal index beyond the count"])
def test_fault_targets_are_checked_against_the_actuators(tmp_path, case, edit, expected):
    path = _write(tmp_path, edit, "faults_actuators")
    sc = load_scenario(path)                    # the scenario alone cannot know the actuators
    for check in (lambda: validate_files(LaunchOptions(scenario=path)),   # freeflyer launch
                  lambda: ActuatorFaults(sc, ACT)):                       # the plant node
        with pytest.raises(ConfigError) as err:
            check()
        assert str(path) in str(err.value) and expected in str(err.value), str(err.value)


def test_check_config_checks_the_fault_targets(tmp_path, capsys):
    from tools import cli
    path = _write(tmp_path, _fault("thruster_1_on", thruster="thruster_0"), "faults_actuators")
    assert cli.main(["check-config", str(path)]) == 1
    assert "scenario.faults.thruster_1_on.thruster: no thruster 'thruster_0'" in \
        capsys.readouterr().out
    assert cli.main(["check-config"] + [str(SCENARIOS / f"{n}.yaml") for n in FAULT_SCENARIOS]) == 0


def test_realtime_runs_give_the_watchdogs_a_wall_clock_margin():
    from tools.launch import REALTIME_STALE_TICKS, node_command
    scenario = SCENARIOS / "fault_node_crash.yaml"
    for spec in GRAPH:
        lockstep = node_command(spec, LaunchOptions(scenario=scenario))
        realtime = node_command(spec, LaunchOptions(scenario=scenario, realtime=True))
        assert not any(a.startswith("stale_ticks") for a in lockstep)
        assert (f"stale_ticks:={REALTIME_STALE_TICKS}" in realtime) == spec.sim_time
    assert REALTIME_STALE_TICKS * TICK >= 1_000_000_000


# ------------------------------------------------------------ world's faults
def _truth(k: int) -> TrueSignals:
    t = k * TICK * 1e-9
    q = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]) + 0.05 * np.sin(t + np.arange(7))
    return TrueSignals(q_tb=np.array([0.0, 0.0, 0.0, 1.0]), p_tb_t=np.array([-0.5, 0.1, 0.2]),
                       omega_b=np.zeros(3), specific_force_b=np.zeros(3), q=q,
                       qd=0.05 * np.cos(t + np.arange(7)), tau=np.zeros(7),
                       gimbal_angles=np.zeros(4), gimbal_rates=np.zeros(4),
                       wheel_angles=np.full(4, 150.0 * t), wheel_speeds=np.full(4, 150.0))


def test_sensor_faults_change_only_their_windows_and_sensors():
    sc = load_scenario(SCENARIOS / "faults_sensors.yaml")
    sensors = load_sensors()
    clean, faulty = SensorSuite(sensors, sc.seed, 200.0), SensorSuite(sensors, sc.seed, 200.0)
    faults = SensorFaults(sc)
    j3, j5 = JOINT_NAMES.index("joint_3"), JOINT_NAMES.index("joint_5")
    stuck_value = None
    for k in range(int(sc.duration * 200)):
        ns, t = k * TICK, k * 0.005
        ref = clean.sample(ns, _truth(k))
        m = faults.apply(ns, faulty.sample(ns, _truth(k)))
        imu_out = 2.0 - 1e-9 <= t < 2.2 - 1e-9
        assert np.isnan(m.omega_m).all() == imu_out and np.isnan(m.accel_m).all() == imu_out
        if not imu_out:
            assert np.array_equal(m.omega_m, ref.omega_m)     # same noise draws as without faults
        for name in ("star_tracker", "camera"):
            r, v = getattr(ref, name), getattr(m, name)
            assert (v is None) == (r is None)                 # 3 Hz: only on its own ticks
            if v is not None:
                assert np.isnan(v).all() == (2.0 - 1e-9 <= t < 3.1 - 1e-9)
        assert np.isnan(m.gimbal_rates_m).all() == (2.5 - 1e-9 <= t < 2.7 - 1e-9)
        js_out = 3.0 - 1e-9 <= t < 3.1 - 1e-9
        assert np.isnan(m.q_m).all() == js_out and np.isnan(m.tau_m).all() == js_out
        if js_out:
            continue
        if 1.2 - 1e-9 <= t < 1.7 - 1e-9:                     # stuck at the value read at 1.2 s
            stuck_value = ref.q_m[j3] if stuck_value is None else stuck_value
            assert m.q_m[j3] == stuck_value
        else:
            assert m.q_m[j3] == ref.q_m[j3]
        assert m.q_m[j5] == pytest.approx(ref.q_m[j5] + (0.05 if t >= 3.6 - 1e-9 else 0.0))
        others = [i for i in range(7) if i not in (j3, j5)]
        assert np.array_equal(m.q_m[others], ref.q_m[others])
    assert stuck_value is not None


def test_actuator_faults_replace_the_commands_in_their_windows():
    sc = load_scenario(SCENARIOS / "faults_actuators.yaml")
    f = ActuatorFaults(sc, ACT)
    cmd = np.full(12, 0.02)
    i1, i3 = ACT.thrusters.names.index("thruster_1"), ACT.thrusters.names.index("thruster_3")
    for t, on1, on3 in ((0.45, 0.02, 0.02), (0.5, 0.02, 0.0), (1.0, 0.05, 0.0),
                        (1.45, 0.05, 0.0), (1.5, 0.02, 0.0), (2.9, 0.02, 0.0)):
        out = f.on_times(round(t * 1e9), cmd)
        assert (out[i1], out[i3]) == (on1, on3), t
        assert np.array_equal(np.delete(out, [i1, i3]), np.full(10, 0.02))
    rates = np.array([0.1, -0.2, 0.3, 0.4])
    assert np.array_equal(f.gimbal_rates(round(1.79 * 1e9), rates), rates)
    assert np.array_equal(f.gimbal_rates(round(1.8 * 1e9), rates), [0.1, 0.0, 0.3, 0.4])


def test_a_valve_held_open_over_period_boundaries_never_closes():
    """Full-duty pulses: each period's close and the next one's open are the same instant
    (as sums of different floats they used to differ by 1 ulp and close the valve for a
    whole period, e.g. at 1.25 s)."""
    th = ThrusterCluster(ACT.thrusters)
    on = np.zeros(12)
    on[0] = ACT.thrusters.pwm_period
    forces = []
    for k in range(40):
        th.latch(k * 0.05, on)
        forces += [th.forces(k * 0.05 + j * 0.005)[0] for j in range(10)]
    steady = np.array(forces[3:])            # after the valve delay and rise
    assert steady.min() > 0.99 * ACT.thrusters.f_max


# ------------------------------------------------------------ encoder check
def _arm_motion(n: int, rng, rate: float = 0.06):
    """True q, qd of a moving arm (smooth, independent per joint) and Table 3 measurements."""
    t = np.arange(n) * 0.005
    w = rng.uniform(0.5, 2.0, 7)
    phase = rng.uniform(0, 6, 7)
    q = rate / w * np.sin(w * t[:, None] + phase)
    qd = rate * np.cos(w * t[:, None] + phase)
    sens = load_sensors()
    q_m = q + rng.normal(0, sens.encoders["sigma"], q.shape)
    qd_m = qd + rng.normal(0, sens.joint_velocity["sigma"], qd.shape)
    return t, q, qd, q_m, qd_m


def test_encoder_check_has_no_false_alarm_on_a_moving_arm_with_table3_noise():
    rng = np.random.default_rng(5)
    t, _, _, q_m, qd_m = _arm_motion(4000, rng)          # 20 s
    check = EncoderCheck(SensorFaultConfig(), 7)
    flagged = np.array([check.update(t[k], q_m[k], qd_m[k]) for k in range(len(t))])
    assert not flagged.any()
    assert check.misfit.max() < SensorFaultConfig().encoder_threshold / 5


def test_encoder_check_sees_a_stuck_encoder_and_a_jump_and_lets_them_go():
    cfg = SensorFaultConfig()
    rng = np.random.default_rng(6)
    t, _, qd, q_m, qd_m = _arm_motion(1200, rng)
    stuck = q_m.copy()
    stuck[400:, 2] = stuck[400, 2]                        # joint 3 stuck at t = 2 s
    check = EncoderCheck(cfg, 7)
    first = None
    for k in range(len(t)):
        flagged = check.update(t[k], stuck[k], qd_m[k])
        if flagged.any() and first is None:
            first = k
            assert flagged.tolist() == [False, False, True, False, False, False, False]
    speed = np.abs(qd[400:420, 2]).mean()
    expected = 400 + cfg.encoder_threshold / speed / 0.005   # ticks to drift the threshold
    assert first is not None and 400 <= first <= expected + 4
    # A 0.05 rad jump at 2 s: flagged at once, for the window and the hold time, then not.
    jump = q_m.copy()
    jump[400:, 4] += 0.05
    check = EncoderCheck(cfg, 7)
    flags = np.array([check.update(t[k], jump[k], qd_m[k])[4] for k in range(len(t))])
    on = np.flatnonzero(flags)
    assert on[0] == 400
    assert (on[-1] - 400) * 0.005 == pytest.approx(cfg.encoder_window + cfg.hold_time, abs=0.011)
    assert len(on) == on[-1] - on[0] + 1                  # one episode


# ------------------------------------------------------------------ SAFE gains
def test_safe_damping_is_stable_in_discrete_time():
    """One tick of SAFE's explicit damping on the decoupled dynamics (Eq. 33):
    w+ = (I - dt M*^-1 D) w must contract at 200 Hz, at the scenarios' pose."""
    cfg = load_controller(HOLD_POSE)
    dyn = FlightDynamics(load_robot(), ACT.vscmg)
    dyn.update(np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]), np.zeros(4))
    D = np.diag(np.concatenate([np.full(3, cfg.safe_d_omega), cfg.safe_d_q]))
    A = np.eye(10) - 0.005 * np.linalg.solve(dyn.M_star, D)
    assert np.abs(np.linalg.eigvals(A)).max() < 1.0
    D_old = np.diag(np.concatenate([np.full(3, cfg.safe_d_omega), np.full(7, 10.0)]))
    A_old = np.eye(10) - 0.005 * np.linalg.solve(dyn.M_star, D_old)
    assert np.abs(np.linalg.eigvals(A_old)).max() > 10.0  # the former scalar brake diverged


# ------------------------------------------------------------------ guards
@pytest.mark.parametrize("values,why", [
    ([1.0, float("nan")], "nonfinite"), ([float("inf")], "nonfinite"), ([1e300], "out_of_range"),
    ([-2e6, 0.0], "out_of_range"),
    # NaN between numbers (max() of a list skips it), infinities that sum to NaN, finite
    # values whose sum overflows: the fast path must send each to the slow one.
    ([1.0, float("nan"), 2.0], "nonfinite"), ([float("inf"), float("-inf")], "nonfinite"),
    ([1e308, 1e308], "out_of_range")])
def test_bounded_rejects_with_a_reason(values, why):
    with pytest.raises(MessageError) as err:
        bounded(values, "/t")
    assert reason(err.value) == why and str(err.value).startswith("/t: ")
    assert bounded([1.0, -1e5], "/t").tolist() == [1.0, -1e5]


def test_finite_sees_every_non_finite_value_and_no_false_one():
    """The output check before publishing: its fast path (a finite sum) has the same traps."""
    assert finite(np.ones(3), np.zeros((3, 3)), 1.0, [1e308, 1e308])   # overflowing sum: finite
    for bad in ([1.0, float("nan"), 2.0], [float("inf"), float("-inf")], [[0.0], [float("inf")]]):
        assert not finite(np.ones(3), bad)
