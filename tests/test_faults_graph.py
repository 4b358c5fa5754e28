"""Injected faults through the real graph, asserted on the bags (issue 8).

* ``faults_sensors.yaml`` and ``faults_actuators.yaml`` run with
  ``freeflyer launch SCENARIO --bag PATH``: each sensor fault is flagged by
  the observer and never read as a contact, the controller reaches SAFE (sensor
  faults) or keeps a bounded state (actuator faults), no flight-software node
  publishes a non-finite value, the lockstep never waits, and the bag holds
  the fault (NaN-marked samples, the truth against the commands, the plant's
  and sensors' /diagnostics) and the reaction (/control/mode, /diagnostics).
* ``fault_node_crash.yaml`` (the attitude EKF SIGKILLs itself at t = 1 s):
  through the launcher, which exits 1 within seconds naming it, the bag
  finalized and holding every tick up to the crash; and with the nodes started
  alone, where the rest of the graph degrades: stale inputs reported, the
  controller SAFE answering the clock itself, the allocator commanding zero,
  the plant running to the end after three lockstep time-outs, and a mode
  request refused while the inputs are stale.
"""
from __future__ import annotations

import math
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from std_msgs.msg import String

from graph_harness import BIN, Harness, launch as run_launch
from msgs_py import topics as T
from msgs_py.convert import stamp_ns
from msgs_py.codecs import SENSOR_FAULT_KEY
from nodes.health import ERROR, OK, WARN, level_of
from sim_bridge.config import CONFIG_DIR
from sim_bridge.rotations import attitude_error, quat_to_rotvec
from sim_bridge.schema import load_actuators
from test_node_inputs import floats
from msgs_py.bag import read_info, read_topics
from tools.graph import GRAPH, RECORDER
from tools.launch import LaunchOptions, node_command
from nodes.wiring import WIRING

COMMAND_TOPICS = tuple(p.topic for p in WIRING["plant"].inputs   # what the plant waits for
                       if p.topic.producer == "allocator")      # (and the gripper, with a grasp)

pytestmark = pytest.mark.graph
SCENARIOS = CONFIG_DIR / "scenarios"
TICK = 5_000_000
ACT = load_actuators()
FLIGHT_TOPICS = [t.name for t in T.CATALOG.values()
                 if t.producer in ("attitude-ekf", "velocity-kf", "observer", "controller",
                                   "allocator")]


class Run:
    def __init__(self, bag: Path, code: int, log: str):
        self.bag, self.code, self.log = bag, code, log
        self.d = read_topics(bag, list(T.CATALOG))

    def by_stamp(self, topic: str) -> dict[int, object]:
        """One message per header stamp (the plant re-sends tick 0 at start-up)."""
        return {stamp_ns(m.msg.header.stamp): m.msg for m in self.d[topic]}

    def diagnostics(self, node: str) -> list[tuple[int, DiagnosticStatus]]:
        return [(stamp_ns(m.msg.header.stamp), m.msg.status[0]) for m in self.d[T.DIAGNOSTICS.name]
                if m.msg.status[0].name == node]

    def nonfinite(self) -> dict[str, int]:
        bad = {t: sum(not all(math.isfinite(v) for v in floats(m.msg)) for m in self.d[t])
               for t in FLIGHT_TOPICS}
        return {t: n for t, n in bad.items() if n}


def launch(scenario: str, tmp: Path) -> Run:
    bag = tmp / scenario
    code, out = run_launch(str(SCENARIOS / f"{scenario}.yaml"), "--bag", str(bag))
    (tmp / f"{scenario}.log").write_text(out)     # for a post-mortem
    return Run(bag, code, out)


@pytest.fixture(scope="module")
def sensors_run(tmp_path_factory) -> Run:
    return launch("faults_sensors", tmp_path_factory.mktemp("faults"))


@pytest.fixture(scope="module")
def actuators_run(tmp_path_factory) -> Run:
    return launch("faults_actuators", tmp_path_factory.mktemp("faults"))


def _flagged(run: Run) -> dict[str, list[int]]:
    """The observer's flagged sensor faults: value of 'sensor_fault' -> stamps."""
    out: dict[str, list[int]] = {}
    for ns, msg in sorted(run.by_stamp(T.OBSERVER_STATUS.name).items()):
        for kv in msg.status[0].values:
            if kv.key == SENSOR_FAULT_KEY:
                for key in kv.value.split(","):
                    out.setdefault(key, []).append(ns)
    return out


def _contacts(run: Run) -> list[int]:
    return [ns for ns, msg in run.by_stamp(T.OBSERVER_STATUS.name).items()
            if any(kv.key.startswith(("m_ext_c.", "tau_ext_star.")) for kv in msg.status[0].values)]


def _bounded(run: Run) -> tuple[float, float, float, float]:
    """Max |omega_b| [rad/s], max |qd| [rad/s], CoM drift [m], attitude error [rad]: truth."""
    odom = [m.msg for m in run.d[T.TRUTH_BASE_ODOM.name]]
    w = np.array([[o.twist.twist.angular.x, o.twist.twist.angular.y, o.twist.twist.angular.z]
                  for o in odom])
    q = np.array([[o.pose.pose.orientation.x, o.pose.pose.orientation.y,
                   o.pose.pose.orientation.z, o.pose.pose.orientation.w] for o in odom])
    qd = np.array([m.msg.velocity for m in run.d[T.TRUTH_JOINT_STATES.name]])
    com = np.array([[m.msg.point.x, m.msg.point.y, m.msg.point.z] for m in run.d[T.TRUTH_COM.name]])
    att = max(np.linalg.norm(quat_to_rotvec(attitude_error(q[0], x))) for x in q)
    return (float(np.abs(w).max()), float(np.abs(qd).max()),
            float(np.linalg.norm(com - com[0], axis=1).max()), float(att))


# ------------------------------------------------------------- sensor faults
def test_sensor_faults_run_to_the_end_in_lockstep_without_nan(sensors_run):
    r = sensors_run
    assert r.code == 0, r.log[-3000:]
    assert "scenario end at t=4.200 s: 840 ticks" in r.log and "lockstep timeouts 0" in r.log
    assert r.nonfinite() == {}
    assert read_info(r.bag).problem is None


def test_the_bag_holds_the_invalid_samples_of_each_dropout(sensors_run):
    r = sensors_run
    for topic, read, start, end in (
            (T.SENSORS_IMU.name, lambda m: [m.angular_velocity.x, m.linear_acceleration.z], 2.0, 2.2),
            (T.SENSORS_STAR_TRACKER.name, lambda m: [m.quaternion.w], 2.0, 3.1),
            (T.SENSORS_CAMERA.name, lambda m: [m.point.x], 2.0, 3.1),
            (T.SENSORS_VSCMG.name, lambda m: list(m.velocity), 2.5, 2.7),
            (T.SENSORS_JOINT_STATES.name, lambda m: list(m.position) + list(m.effort), 3.0, 3.1)):
        nan = {ns for ns, m in r.by_stamp(topic).items() if np.isnan(read(m)).all()}
        ticks = set(r.by_stamp(topic))
        expected = {ns for ns in ticks if round(start * 1e9) <= ns < round(end * 1e9)}
        assert nan == expected and expected, topic
    # The stuck encoder reads one value for 0.5 s; the biased one 0.05 rad more than the truth.
    enc = r.by_stamp(T.SENSORS_JOINT_STATES.name)
    truth = r.by_stamp(T.TRUTH_JOINT_STATES.name)
    stuck = {enc[ns].position[2] for ns in enc if 1.2e9 <= ns < 1.7e9}
    assert len(stuck) == 1
    bias = [enc[ns].position[4] - truth[ns].position[4] for ns in enc if ns >= 3.6e9]
    assert np.allclose(bias, 0.05, atol=3e-4)


def test_every_sensor_fault_is_flagged_and_none_is_read_as_a_contact(sensors_run):
    r = sensors_run
    assert _contacts(r) == []                           # no obstacle: any contact would be false
    flagged = _flagged(r)
    assert set(flagged) == {"encoder.joint_3", "gyro", "vscmg", "joint_states", "encoder.joint_5"}
    first = {k: v[0] * 1e-9 for k, v in flagged.items()}
    assert 1.2 < first["encoder.joint_3"] < 1.3           # joint 3 drifts 2 mrad from the stuck value
    assert first["gyro"] == pytest.approx(2.0) and first["vscmg"] == pytest.approx(2.5)
    assert first["joint_states"] == pytest.approx(3.0)
    assert first["encoder.joint_5"] == pytest.approx(3.6)   # the jump, at once
    status = r.by_stamp(T.OBSERVER_STATUS.name)
    msg = status[flagged["vscmg"][0]].status[0]
    # ICD: /observer/status is WARN only for a contact; the fault is told in its message.
    assert level_of(msg) == OK and "detection suppressed on m_ext_c" in msg.message
    msg = status[flagged["encoder.joint_3"][0]].status[0]
    assert msg.message.startswith("no contact; sensor fault: encoder joint_3 inconsistent with "
                                  "its joint velocity") and "suppressed on all components" in \
        msg.message


def test_the_controller_goes_safe_at_the_first_fault_and_stays_bounded(sensors_run):
    r = sensors_run
    assert [m.msg.data for m in r.d[T.CONTROL_MODE.name]] == ["NOMINAL", "SAFE"]
    safe = [(ns, s) for ns, s in r.diagnostics("controller") if "SAFE since" in s.message]
    assert safe and "SAFE since t=1.2" in safe[0][1].message
    assert "observer sensor fault encoder.joint_3" in safe[0][1].message
    w, qd, com, att = _bounded(r)
    print(f"max |omega_b| {w:.2e} rad/s, max |qd| {qd:.3f} rad/s, CoM drift {com:.4f} m, "
          f"attitude error {att:.4f} rad")
    assert w < 0.01 and qd < 0.3 and com < 0.05 and att < 0.02


def test_the_diagnostics_count_every_rejected_sample(sensors_run):
    r = sensors_run
    def last_values(node):
        return {kv.key: kv.value for kv in r.diagnostics(node)[-1][1].values}
    ekf, kf = last_values("attitude_ekf"), last_values("velocity_kf")
    assert ekf["rejected./sensors/imu.nonfinite"] == "40"          # 0.2 s at 200 Hz
    assert ekf["rejected./sensors/star_tracker.nonfinite"] == "4"  # 2.0, 2.335, 2.67, 3.0 s
    assert kf["rejected./sensors/imu.nonfinite"] == "40"
    assert kf["rejected./sensors/camera.nonfinite"] == "4"
    ctl, alloc = last_values("controller"), last_values("allocator")
    assert ctl["rejected./sensors/joint_states.nonfinite"] == "20"
    assert ctl["rejected./estimation/base_twist.invalid_marker"] == "40"
    assert alloc["rejected./sensors/vscmg.nonfinite"] == "40"
    assert last_values("observer")["sensor_fault.encoder"] == "2"  # stuck (and freed), jump
    sensors = r.diagnostics("sensors")
    assert any(level_of(s) == WARN and "injected: encoder_3_stuck" in s.message
               for ns, s in sensors if ns == 1_200_000_000)
    ekf_warn = [ns for ns, s in r.diagnostics("attitude_ekf") if "IMU invalid" in s.message]
    assert ekf_warn[0] == 2_000_000_000                           # at once, not a second later


# ----------------------------------------------------------- actuator faults
def test_actuator_faults_are_in_the_bag_and_the_pose_is_held(actuators_run):
    r = actuators_run
    assert r.code == 0, r.log[-3000:]
    assert "lockstep timeouts 0" in r.log and r.nonfinite() == {}
    assert [m.msg.data for m in r.d[T.CONTROL_MODE.name]] == ["HOLD"]
    names = ACT.thrusters.names
    i1, i3 = names.index("thruster_1"), names.index("thruster_3")
    force = r.by_stamp(T.TRUTH_THRUSTERS.name)
    cmd = r.by_stamp(T.ACTUATORS_THRUSTERS.name)
    # Failed on: full thrust over [1.0 + valve delay + rise, 1.5], whatever the command.
    on = [force[ns].effort[i1] for ns in force if 1.02e9 <= ns <= 1.5e9]
    assert min(on) > 0.99 * ACT.thrusters.f_max
    assert max(cmd[ns].effort[i1] for ns in cmd if 1.0e9 <= ns < 1.5e9) < ACT.thrusters.pwm_period
    # Failed off: commanded pulses after 0.5 s, never any thrust.
    assert max(cmd[ns].effort[i3] for ns in cmd if ns >= 0.5e9) > ACT.thrusters.min_on_time
    assert max(force[ns].effort[i3] for ns in force if ns >= 0.52e9) < 1e-3
    # Locked gimbal: commanded, held still (after the servo's 10 ms).
    gimbal = r.by_stamp(T.TRUTH_VSCMG.name)
    gcmd = r.by_stamp(T.ACTUATORS_VSCMG.name)
    assert max(abs(gimbal[ns].velocity[1]) for ns in gimbal if ns >= 1.85e9) < 1e-3
    assert max(abs(gcmd[ns].velocity[1]) for ns in gcmd if ns >= 1.85e9) > 0.05
    plant = [(ns * 1e-9, s.message) for ns, s in r.diagnostics("plant") if level_of(s) == WARN]
    for name, t in (("thruster_3_off", 0.5), ("thruster_1_on", 1.0), ("gimbal_2_locked", 1.8)):
        assert any(abs(ns - t) < 1e-9 and "injected: " in m and name in m for ns, m in plant), name
    w, qd, com, att = _bounded(r)
    print(f"max |omega_b| {w:.2e} rad/s, max |qd| {qd:.3f} rad/s, CoM drift {com:.4f} m, "
          f"attitude error {att:.4f} rad")
    assert w < 0.01 and qd < 0.05 and com < 0.05 and att < 0.01


def test_a_thruster_stuck_on_reads_as_a_force_on_the_base(actuators_run):
    """What the observer cannot tell apart (flight/fdir.py): a thruster that fires on its own
    is an unexpected force and torque on the base, i.e. a contact there."""
    contacts = _contacts(actuators_run)
    assert contacts and 1.0e9 < contacts[0] < 1.1e9
    status = actuators_run.by_stamp(T.OBSERVER_STATUS.name)
    assert any(status[ns].status[0].message == "contact on base" for ns in contacts
               if ns < 1.5e9)
    assert _flagged(actuators_run) == {}                 # not a sensor fault


# ---------------------------------------------------------------- node crash
@pytest.mark.parametrize("processes, died", [
    ("sim-flight", "flight (attitude_ekf: node_crash)"),     # the default
    ("one", "graph (attitude_ekf: node_crash)"),
    ("per-node", "attitude_ekf")])
def test_a_killed_node_ends_the_launch_within_seconds_and_the_bag_keeps_every_tick(
        tmp_path, processes, died):
    """Its process dies (a container with it: named with the node the fault kills)."""
    bag = tmp_path / "crash"
    proc = subprocess.Popen([str(BIN / "freeflyer"), "launch",
                             str(SCENARIOS / "fault_node_crash.yaml"), "--bag", str(bag),
                             "--processes", processes],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[tuple[float, str]] = []
    reader = threading.Thread(target=lambda: lines.extend(
        (time.monotonic(), line) for line in iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    code = proc.wait(timeout=300)
    t_end = time.monotonic()
    reader.join(timeout=5)
    log = "".join(line for _, line in lines)
    killed = [t for t, line in lines if "killing myself (SIGKILL) at t=1.000 s" in line]
    assert code == 1, log[-3000:]
    assert killed and t_end - killed[0] < 5.0, log[-3000:]
    print(f"launcher exit {t_end - killed[0]:.2f} s after the kill")
    assert f"{died.split()[0]:<14} DIED with exit code -9 before the scenario ended" in log
    assert f"[launch] FAILED: {died} died" in log
    info = read_info(bag)
    assert info.problem is None                           # finalized by the recorder on SIGINT
    d = read_topics(bag, [T.CLOCK.name, T.ESTIMATION_ATTITUDE.name, T.TRUTH_BASE_ODOM.name,
                          T.CONTROL_GENERALIZED_FORCES.name])
    ticks = lambda topic: sorted({m.log_time for m in d[topic]})   # noqa: E731
    assert ticks(T.TRUTH_BASE_ODOM.name) == [k * TICK for k in range(201)]
    clock = ticks(T.CLOCK.name)                  # best effort: a sample may be lost under load
    assert clock and set(clock) <= set(ticks(T.TRUTH_BASE_ODOM.name))
    for topic in (T.ESTIMATION_ATTITUDE.name, T.CONTROL_GENERALIZED_FORCES.name):
        stamps = ticks(topic)                                           # every tick up to the kill
        assert _hole_free(stamps, end=995_000_000), (
            f"{topic}: first {stamps[:1]}, missing "
            f"{sorted(set(_expected(stamps, 995_000_000)) - set(stamps))[:10]}")


def _hole_free(stamps: list[int], end: int, skip=()) -> bool:
    """Every tick from the first recorded one (early: the recorder's subscriptions match the
    publishers within DDS discovery, a few ticks on a loaded host) to ``end``, but ``skip``."""
    return bool(stamps) and stamps[0] <= 500_000_000 and stamps == _expected(stamps, end, skip)


def _expected(stamps: list[int], end: int, skip=()) -> list[int]:
    """Every tick from the first recorded one to ``end``, but ``skip``."""
    start = stamps[0] if stamps else 0
    return [ns for ns in range(start, end + 1, TICK) if ns not in skip]


def test_without_the_launcher_the_graph_degrades_safely_around_a_dead_node(tmp_path):
    """The EKF dies at t = 1 s: nothing more on /estimation/attitude. The plant times out
    three times (3 s each here: short for the test, yet long enough that no tick of the live
    nodes is taken for a time-out while nine processes share two cores with other work: a
    1 s limit expired on ticks the controller answered, on a host at load 8-10); the
    controller, 3 ticks past its last complete tick, goes
    SAFE and answers each clock tick with zero commands, also after 0.2 s stopped (its /clock
    queue holds the ticks it missed); the allocator, one tick later, commands zero; the run
    reaches its end. A mode request meanwhile is refused."""
    bag = tmp_path / "degraded"
    opts = LaunchOptions(scenario=SCENARIOS / "fault_node_crash.yaml", bag=bag,
                         processes="per-node")     # each node alone, as started below
    procs: dict[str, subprocess.Popen] = {}
    logs = {}
    h = Harness("fault_test")
    request = h.node.create_publisher(T.CONTROL_MODE_REQUEST.type, T.CONTROL_MODE_REQUEST.name,
                                      T.CONTROL_MODE_REQUEST.qos)
    clock = [0]
    h.node.create_subscription(T.CLOCK.type, T.CLOCK.name,
                               lambda m: clock.__setitem__(0, stamp_ns(m.clock)), T.CLOCK.qos)
    try:
        for spec in (RECORDER,) + GRAPH:
            cmd = node_command(spec, opts)
            cmd[0] = str(BIN / cmd[0])
            if spec.name == "plant":
                cmd += ["-p", "plant.lockstep_timeout:=3.0"]
            logs[spec.name] = tmp_path / f"{spec.name}.log"
            procs[spec.name] = subprocess.Popen(cmd, stdout=logs[spec.name].open("w"),
                                                stderr=subprocess.STDOUT)
        plant = procs["plant"]
        # Starved while it answers the clock in SAFE (the allocator answers the lockstep, which
        # goes on without it): 0.2 s stopped, 40 ticks, it still answers every one after.
        assert h.spin_until(lambda: clock[0] >= 1.2e9 or plant.poll() is not None, 120.0)
        procs["controller"].send_signal(signal.SIGSTOP)
        h.spin_until(lambda: False, 0.2)
        procs["controller"].send_signal(signal.SIGCONT)
        assert h.spin_until(lambda: clock[0] >= 1.5e9 or plant.poll() is not None, 120.0)
        request.publish(String(data="HOLD"))
        h.spin_until(lambda: plant.poll() is not None, 120.0)
        assert plant.wait(timeout=10) == 0
    finally:
        h.close()
        for name in [s.name for s in GRAPH] + [RECORDER.name]:
            p = procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    log = {name: path.read_text() for name, path in logs.items()}
    assert procs["attitude_ekf"].returncode == -signal.SIGKILL
    assert "scenario end at t=2.000 s: 400 ticks" in log["plant"]
    timeouts = re.findall(r"lockstep timeout at t=([0-9.]+) s", log["plant"])
    assert timeouts == ["1.000", "1.005", "1.010"], log["plant"][-2000:]
    assert "lockstep timeouts 3" in log["plant"], log["plant"][-2000:]
    assert "mode request 'HOLD' refused in mode SAFE (inputs not healthy)" in log["controller"]
    r = Run(bag, 0, "")
    assert r.nonfinite() == {}
    assert [m.msg.data for m in r.d[T.CONTROL_MODE.name]] == ["HOLD", "SAFE"]
    # Unanswered: the ticks the plant timed out on (1.000, 1.005 by the controller, and
    # 1.010 by the allocator); every other tick was answered.
    gf = r.by_stamp(T.CONTROL_GENERALIZED_FORCES.name)
    stamps, skip = sorted(gf), (1_000_000_000, 1_005_000_000)
    assert _hole_free(stamps, 2_000_000_000, skip=skip), (
        f"first {stamps[:1]}, missing "
        f"{sorted(set(_expected(stamps, 2_000_000_000, skip)) - set(stamps))[:10]}; "
        f"the recorder: {log[RECORDER.name][-1500:]}")
    assert all(not any(gf[ns].effort) for ns in gf if ns >= 1_010_000_000)
    for topic in COMMAND_TOPICS:
        cmds = r.by_stamp(topic.name)
        assert _hole_free(sorted(cmds), 2_000_000_000,
                          skip=(1_000_000_000, 1_005_000_000, 1_010_000_000)), topic.name
        assert all(not any(list(cmds[ns].effort) + list(cmds[ns].velocity))
                   for ns in cmds if ns >= 1_015_000_000), topic.name
    for node, since, missing in (("controller", "1.010", "/estimation/attitude"),
                                 ("allocator", "1.015", "/estimation/attitude"),
                                 ("velocity_kf", "", "/estimation/angular_velocity"),
                                 ("observer", "", "/estimation/attitude")):
        stale = [s for _, s in r.diagnostics(node) if level_of(s) == ERROR]
        assert stale, node
        assert f"inputs stale since t={since}" in stale[0].message and missing in stale[0].message
