"""Every node's input handlers against random and malformed messages, in-process (issue 8).

Each node is built in this process with a private rclpy ``Context`` (STYLE.md
11) and its parameter files as the launcher passes them; what it publishes is
captured by wrapping its publishers, and messages are fed straight into its
subscription callbacks (no DDS traffic, no spinning: deterministic). The
fuzz feeds ticks of consistent messages (the robot at rest) of which a
quarter are damaged: NaN, Inf, huge values, wrong sizes and names, empty
messages, old and duplicate stamps, missing messages. No handler may raise,
and no flight-software node may publish a non-finite value (the sensors node
may publish its all-NaN "invalid measurement" marker, nothing else).

Then one test per reaction: the controller's SAFE on an invalid input and on
stale inputs (answering the clock itself) and its refusal to leave SAFE while
unhealthy, the allocator's zero commands, the observer's sensor-fault report,
the estimators' held estimates, the /diagnostics cadence.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, QuaternionStamped, TwistWithCovarianceStamped
from rclpy.context import Context
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from msgs_py import topics as T
from msgs_py.convert import (GENERALIZED_FORCE_NAMES, accel_msg, clock_msg, joint_state_msg,
                             odometry_msg, point_msg, quaternion_msg, stamp, stamp_ns,
                             vector_msg, wrench_msg)
from msgs_py.codecs import SENSOR_FAULT_KEY
from nodes.health import ERROR, OK, WARN, level_of
from sim_bridge.clock import due
from sim_bridge.config import CONFIG_DIR
from sim_bridge.schema import JOINT_NAMES, load_actuators
from tools.graph import GRAPH
from nodes.wiring import WIRING

COMMAND_TOPICS = tuple(p.topic for p in WIRING["plant"].inputs   # what the plant waits for
                       if p.topic.producer == "allocator")      # (and the gripper, with a grasp)

SCENARIO = Path(__file__).parent / "scenarios" / "lockstep_short.yaml"
TICK = 5_000_000
ACT = load_actuators()
Q0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0])
CLASSES = {s.name: s.node_class for s in GRAPH}
FLIGHT = ("attitude_ekf", "velocity_kf", "observer", "controller", "allocator")


# ------------------------------------------------------------------ harness
class InProcess:
    """One graph node in a private context; ``feed`` calls its subscription callbacks."""

    def __init__(self, name: str, *ros_args: str):
        spec = next(s for s in GRAPH if s.name == name)
        args = ["--ros-args"]
        for f in spec.params:
            args += ["--params-file", str(CONFIG_DIR / f)]
        args += ["--params-file", str(SCENARIO), *ros_args]
        self.context = Context()
        rclpy.init(context=self.context)
        module, cls = CLASSES[name].split(":")
        node_class = getattr(__import__(module, fromlist=[cls]), cls)
        self.node = node_class(context=self.context, cli_args=args)
        self.sent: list[tuple[str, object]] = []
        for pub in self.node.publishers:
            pub.publish = self._capture(pub, pub.publish)
        self.subs = {s.topic_name: s for s in self.node.subscriptions}

    def _capture(self, pub, publish):
        def wrapped(msg):      # the tick path publishes bytes (msgs_py.cdr): read with rclpy's
            self.sent.append((pub.topic_name, deserialize_message(msg, pub.msg_type)
                              if isinstance(msg, bytes) else msg))
            publish(msg)
        return wrapped

    def feed(self, topic: str, msg) -> None:
        sub = self.subs[topic]       # a raw subscription gets what DDS would hand it: bytes
        sub.callback(serialize_message(msg) if sub.raw else msg)

    def take(self, topic: str | None = None) -> list:
        out = [(t, m) for t, m in self.sent if topic is None or t == topic]
        self.sent = [(t, m) for t, m in self.sent if not (topic is None or t == topic)]
        return out if topic is None else [m for _, m in out]

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def make():
    made = []

    def build(name: str, *ros_args: str) -> InProcess:
        made.append(InProcess(name, *ros_args))
        return made[-1]
    yield build
    for n in made:
        n.close()


# ------------------------------------------------------------------ messages
def _imu(ns: int, omega=(0.0, 0.0, 0.0), accel=(0.0, 0.0, 0.0)) -> Imu:
    msg = Imu()
    msg.header.stamp, msg.header.frame_id = stamp(ns), "base"
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = map(float, omega)
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = map(
        float, accel)
    return msg


def _twist(ns: int) -> TwistWithCovarianceStamped:
    msg = TwistWithCovarianceStamped()
    msg.header.stamp, msg.header.frame_id = stamp(ns), "base"
    msg.twist.covariance = (np.eye(6) * 1e-8).ravel()
    return msg


def _status(ns: int) -> DiagnosticArray:
    msg = DiagnosticArray(status=[DiagnosticStatus(level=DiagnosticStatus.OK,
                                                   name="collision_observer", message="no contact")])
    msg.header.stamp = stamp(ns)
    return msg


def valid(topic: str, ns: int):
    """A consistent message of ``topic`` for the tick ``ns``: the robot at rest, or None
    when the topic has no sample at that tick (3 Hz sensors)."""
    t = ns * 1e-9
    vs_names, k = ACT.vscmg.encoder_names, ACT.vscmg.count
    vscmg = (np.r_[np.zeros(k), np.full(k, 150.0 * t)],          # gimbal, wheel angles
             np.r_[np.zeros(k), np.full(k, 150.0)])
    p_bt = np.array([0.5, -0.1, -0.2])
    if topic in (T.SENSORS_STAR_TRACKER.name, T.SENSORS_CAMERA.name) and not due(ns, 3.0, TICK):
        return None
    return {
        T.CLOCK.name: lambda: clock_msg(ns),
        T.TRUTH_BASE_ODOM.name: lambda: odometry_msg(ns, -p_bt, np.array([0.0, 0, 0, 1]),
                                                     np.zeros(3), np.zeros(3)),
        T.TRUTH_BASE_ACCEL.name: lambda: accel_msg(ns, "base", np.zeros(3), np.zeros(3)),
        T.TRUTH_JOINT_STATES.name: lambda: joint_state_msg(ns, JOINT_NAMES, Q0, np.zeros(7),
                                                           np.zeros(7)),
        T.TRUTH_VSCMG.name: lambda: joint_state_msg(ns, vs_names, *vscmg),
        T.SENSORS_IMU.name: lambda: _imu(ns),
        T.SENSORS_STAR_TRACKER.name: lambda: quaternion_msg(ns, "world", np.array([0.0, 0, 0, 1])),
        T.SENSORS_CAMERA.name: lambda: point_msg(ns, "base", p_bt),
        T.SENSORS_JOINT_STATES.name: lambda: joint_state_msg(ns, JOINT_NAMES, Q0, np.zeros(7),
                                                             np.zeros(7)),
        T.SENSORS_VSCMG.name: lambda: joint_state_msg(ns, vs_names, *vscmg),
        T.ESTIMATION_ATTITUDE.name: lambda: quaternion_msg(ns, "world", np.array([0.0, 0, 0, 1])),
        T.ESTIMATION_ANGULAR_VELOCITY.name: lambda: vector_msg(ns, "base", np.zeros(3)),
        T.ESTIMATION_BASE_TWIST.name: lambda: _twist(ns),
        T.ESTIMATION_TARGET_POSITION.name: lambda: point_msg(ns, "base", p_bt),
        T.OBSERVER_STATUS.name: lambda: _status(ns),
        T.OBSERVER_CONTACT.name: lambda: wrench_msg(ns, "none", np.zeros(3)),
        T.OBSERVER_RESIDUAL_JOINTS.name: lambda: joint_state_msg(ns, JOINT_NAMES,
                                                                 effort=np.zeros(7)),
        T.CONTROL_GENERALIZED_FORCES.name: lambda: joint_state_msg(
            ns, GENERALIZED_FORCE_NAMES, effort=np.zeros(len(GENERALIZED_FORCE_NAMES))),
        T.ACTUATORS_BASE_WRENCH.name: lambda: wrench_msg(ns, "base", np.zeros(3), np.zeros(3)),
        T.TRUTH_WRIST_WRENCH.name: lambda: wrench_msg(ns, "ee", np.zeros(3), np.zeros(3)),
        T.SENSORS_WRIST_WRENCH.name: lambda: wrench_msg(ns, "ee", np.zeros(3), np.zeros(3)),
        T.CONTROL_GRIPPER.name: lambda: joint_state_msg(ns, ("gripper",), [1.0]),
        T.ACTUATORS_THRUSTERS.name: lambda: joint_state_msg(ns, ACT.thrusters.names,
                                                            effort=np.zeros(12)),
        T.ACTUATORS_VSCMG.name: lambda: joint_state_msg(ns, ACT.vscmg.names, velocity=np.zeros(4),
                                                        effort=np.zeros(4)),
        T.ACTUATORS_JOINT_TORQUES.name: lambda: joint_state_msg(ns, JOINT_NAMES,
                                                                effort=np.zeros(7)),
    }[topic]()


def float_slots(msg) -> list[tuple[object, str, int | None]]:
    """Every float of a message: (owner, field, index or None), nested messages included."""
    out = []
    for name, typ in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        if typ in ("double", "float"):
            out.append((msg, name, None))
        elif typ.startswith(("sequence<double", "double[", "sequence<float", "float[")):
            out += [(msg, name, i) for i in range(len(value))]
        elif hasattr(value, "get_fields_and_field_types"):
            out += float_slots(value)
        elif typ.startswith("sequence<") and "/" in typ:
            for item in value:
                out += float_slots(item)
    return out


def floats(msg) -> list[float]:
    return [float(getattr(o, n) if i is None else getattr(o, n)[i]) for o, n, i in float_slots(msg)]


BAD_VALUES = (float("nan"), float("inf"), -float("inf"), 1e300, -1e12, 3e7)


def damage(msg, rng: np.random.Generator):
    """The message with one random defect (a new message when it is replaced)."""
    kind = rng.integers(6)
    slots = float_slots(msg)
    if kind <= 2 and slots:                                  # bad values
        for _ in range(int(rng.integers(1, 4))):
            owner, name, i = slots[rng.integers(len(slots))]
            value = float(BAD_VALUES[rng.integers(len(BAD_VALUES))])
            if i is None:
                setattr(owner, name, value)
            else:
                getattr(owner, name)[i] = value
        return msg
    if kind == 3:                                            # wrong sizes / names / empty arrays
        for name, typ in msg.get_fields_and_field_types().items():
            value = getattr(msg, name)
            if typ.startswith("sequence<") and len(value):
                setattr(msg, name, value[:int(rng.integers(len(value)))])
            elif name == "name" and typ.startswith("sequence<string"):
                setattr(msg, name, ["joint_x"] * len(value))
        return msg
    if kind == 4:                                            # empty message, same stamp
        empty = type(msg)()
        if hasattr(msg, "header"):
            empty.header.stamp = msg.header.stamp
        return empty
    if hasattr(msg, "header"):                               # an old stamp
        msg.header.stamp = stamp(max(0, stamp_ns(msg.header.stamp) - TICK * int(rng.integers(1, 5))))
    return msg


def check_outputs(node: InProcess, name: str) -> None:
    for topic, msg in node.take():
        values = floats(msg)
        if all(math.isfinite(v) for v in values):
            continue
        assert name == "sensors", f"{name} published a non-finite value on {topic}: {msg}"
        # The sensors' invalid-measurement marker: NaN only, every measured value NaN.
        measured = {Imu: lambda m: floats(m.angular_velocity) + floats(m.linear_acceleration),
                    JointState: lambda m: list(m.position) + list(m.velocity) + list(m.effort),
                    QuaternionStamped: lambda m: floats(m.quaternion),
                    PointStamped: lambda m: floats(m.point)}[type(msg)](msg)
        assert all(math.isnan(v) for v in measured), f"partial or Inf marker on {topic}: {msg}"
        assert sum(not math.isfinite(v) for v in values) == len(measured), \
            f"non-finite beside the marker: {msg}"


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")   # 1e300 inputs
@pytest.mark.parametrize("name", ("sensors",) + FLIGHT + ("plant",))
def test_random_and_malformed_inputs_never_crash_a_node_or_leave_a_nan(make, name):
    node = make(name)
    rng = np.random.default_rng(sum(map(ord, name)))
    topics = [t for t in node.subs if t not in (T.CLOCK.name, T.CONTROL_MODE_REQUEST.name)]
    published = 0
    for k in range(90):
        ns = k * TICK
        if name == "plant":                 # the plant answers its own current tick
            ns = node.node.sim.stamp_ns
        for topic in rng.permutation(topics):
            msg = valid(str(topic), ns)
            if msg is None or rng.random() < 0.05:           # missing
                continue
            if rng.random() < 0.25:
                msg = damage(msg, rng)
            node.feed(str(topic), msg)
        if T.CLOCK.name in node.subs:
            node.feed(T.CLOCK.name, clock_msg(ns))
        if T.CONTROL_MODE_REQUEST.name in node.subs and rng.random() < 0.1:
            node.feed(T.CONTROL_MODE_REQUEST.name,
                      String(data=str(rng.choice(["NOMINAL", "HOLD", "SAFE", "", "nominal ",
                                                  "REACTION", "\x00" * 3, "x" * 300]))))
        published += len(node.sent)
        check_outputs(node, name)
    assert published > 0


# ----------------------------------------------------------------- reactions
def _tick(node: InProcess, k: int, skip=(), bad: dict | None = None) -> None:
    ns = k * TICK
    for topic in node.subs:
        if topic in (T.CLOCK.name, T.CONTROL_MODE_REQUEST.name) or topic in skip:
            continue
        msg = (bad or {}).get(topic) or valid(topic, ns)
        if msg is not None:
            node.feed(topic, msg)


def _diag(node: InProcess) -> list[DiagnosticStatus]:
    return [m.status[0] for m in node.take(T.DIAGNOSTICS.name)]


def _modes(node: InProcess) -> list[str]:
    return [m.data for m in node.take(T.CONTROL_MODE.name)]


def test_controller_goes_safe_on_an_invalid_input_and_leaves_only_on_request(make):
    c = make("controller")
    assert c.node.stage.mode == "HOLD"                        # published before the capture
    for k in range(5):
        c.feed(T.CLOCK.name, clock_msg(k * TICK))
        _tick(c, k)
    assert len(c.take(T.CONTROL_GENERALIZED_FORCES.name)) == 5
    nan_joints = joint_state_msg(5 * TICK, JOINT_NAMES, Q0, np.full(7, np.nan), np.zeros(7))
    _tick(c, 5, bad={T.SENSORS_JOINT_STATES.name: nan_joints})
    (gf,) = c.take(T.CONTROL_GENERALIZED_FORCES.name)
    effort = np.array(gf.effort)
    assert np.all(np.isfinite(effort)) and np.all(effort[6:] == 0.0)   # no rate: no joint brake
    assert _modes(c) == ["SAFE"]
    status = _diag(c)[-1]
    assert level_of(status) == WARN and "SAFE since t=0.025 s (invalid input " \
        "/sensors/joint_states)" in status.message
    assert {kv.key: kv.value for kv in status.values}[
        "rejected./sensors/joint_states.nonfinite"] == "1"
    c.feed(T.CONTROL_MODE_REQUEST.name, String(data="HOLD"))      # last tick unhealthy: refused
    assert _modes(c) == []
    _tick(c, 6)
    c.feed(T.CONTROL_MODE_REQUEST.name, String(data="hold"))
    assert _modes(c) == ["HOLD"]


def test_controller_answers_stale_ticks_itself_in_safe(make):
    c = make("controller")
    for k in range(4):
        c.feed(T.CLOCK.name, clock_msg(k * TICK))
        _tick(c, k)
        assert not c.subs[T.CLOCK.name].wake_when()  # in step: the next clock waits (executor)
    c.take()
    # Tick 4 onwards: the observer is silent. Clock 4 and 5: waiting; clock 6 = 3 ticks past 3.
    for k in (4, 5):
        _tick(c, k, skip=(T.OBSERVER_STATUS.name,))
        c.feed(T.CLOCK.name, clock_msg(k * TICK))
        assert c.take(T.CONTROL_GENERALIZED_FORCES.name) == []
        assert c.subs[T.CLOCK.name].wake_when()      # behind the clock: it wakes the loop
    c.feed(T.CLOCK.name, clock_msg(6 * TICK))
    (gf,) = c.take(T.CONTROL_GENERALIZED_FORCES.name)
    assert stamp_ns(gf.header.stamp) == 6 * TICK and not any(gf.effort)   # zero commands
    assert _modes(c) == ["SAFE"]
    status = _diag(c)[-1]
    assert level_of(status) == ERROR
    assert "inputs stale since t=0.030 s: no /observer/status for t=0.020 s" in status.message
    c.feed(T.CLOCK.name, clock_msg(7 * TICK))                     # answered at once from now on
    assert len(c.take(T.CONTROL_GENERALIZED_FORCES.name)) == 1
    c.feed(T.CONTROL_MODE_REQUEST.name, String(data="HOLD"))      # stale: refused
    assert _modes(c) == []
    _tick(c, 6)                                                   # late inputs: ignored
    assert c.take(T.CONTROL_GENERALIZED_FORCES.name) == []
    _tick(c, 8)                                                   # the observer is back
    assert len(c.take(T.CONTROL_GENERALIZED_FORCES.name)) == 1
    assert level_of(_diag(c)[-1]) == WARN                         # SAFE, inputs fine
    c.feed(T.CONTROL_MODE_REQUEST.name, String(data="HOLD"))
    assert _modes(c) == ["HOLD"]


def test_allocator_answers_invalid_and_stale_ticks_with_zero_commands(make):
    a = make("allocator")
    gf = joint_state_msg(0, GENERALIZED_FORCE_NAMES, effort=np.r_[[3.0, 0, 0], np.zeros(10)])
    _tick(a, 0, bad={T.CONTROL_GENERALIZED_FORCES.name: gf})
    (on,) = a.take(T.ACTUATORS_THRUSTERS.name)
    assert max(on.effort) > 0.0                                   # 3 N along x: thrusters on
    a.take()
    bad_q = joint_state_msg(TICK, JOINT_NAMES, Q0[:6], np.zeros(6), np.zeros(6))
    _tick(a, 1, bad={T.SENSORS_JOINT_STATES.name: bad_q})
    cmds = a.take()
    assert {t for t, _ in cmds} >= {c.name for c in COMMAND_TOPICS}
    assert all(not any(np.concatenate([m.effort, m.velocity])) for t, m in cmds
               if t in {c.name for c in COMMAND_TOPICS})
    # Silent controller from tick 2 (tick 1 was complete, if invalid): the allocator waits
    # 4 ticks (one more than the controller), then answers every clock tick with zeros.
    for k in range(2, 5):
        _tick(a, k, skip=(T.CONTROL_GENERALIZED_FORCES.name,))
        a.feed(T.CLOCK.name, clock_msg(k * TICK))
        assert a.take(T.ACTUATORS_THRUSTERS.name) == [], k
    a.feed(T.CLOCK.name, clock_msg(5 * TICK))
    (on,) = a.take(T.ACTUATORS_THRUSTERS.name)
    assert stamp_ns(on.header.stamp) == 5 * TICK and not any(on.effort)
    assert level_of(_diag(a)[-1]) == ERROR


def test_observer_reports_a_sensor_fault_never_a_contact(make):
    o = make("observer")
    for k in range(3):
        _tick(o, k)
    o.take()
    nan = joint_state_msg(3 * TICK, JOINT_NAMES, np.full(7, np.nan), np.zeros(7), np.zeros(7))
    _tick(o, 3, bad={T.SENSORS_JOINT_STATES.name: nan})
    (st,) = [m.status[0] for m in o.take(T.OBSERVER_STATUS.name)]
    values = {kv.key: kv.value for kv in st.values}
    # ICD: WARN means a contact; the fault is in the message and keys (WARN on /diagnostics).
    assert level_of(st) == OK and st.message.startswith("no contact; sensor fault: joint sensors")
    assert values == {SENSOR_FAULT_KEY: "joint_states", "suppressed": "m_ext_c,tau_ext_star"}
    held = _twist(4 * TICK)
    held.twist.covariance[21] = held.twist.covariance[28] = held.twist.covariance[35] = -1.0
    _tick(o, 4, bad={T.ESTIMATION_BASE_TWIST.name: held})
    (st,) = [m.status[0] for m in o.take(T.OBSERVER_STATUS.name)]
    assert {kv.key: kv.value for kv in st.values}[SENSOR_FAULT_KEY] == "gyro"
    # A huge torque-sensor reading is out of range (a joint-sensor fault), not a contact.
    huge = joint_state_msg(5 * TICK, JOINT_NAMES, Q0, np.zeros(7), np.full(7, 1e7))
    _tick(o, 5, bad={T.SENSORS_JOINT_STATES.name: huge})
    (st,) = [m.status[0] for m in o.take(T.OBSERVER_STATUS.name)]
    assert not any(kv.key.startswith(("m_ext_c.", "tau_ext_star.")) for kv in st.values)
    for k in range(6, 9):                                          # fault gone: OK again
        _tick(o, k)
    statuses = [m.status[0] for m in o.take(T.OBSERVER_STATUS.name)]
    assert [level_of(s) for s in statuses] == [OK] * 3
    assert o.node.health.counts == {"rejected./sensors/joint_states.nonfinite": 1,
                                    "rejected./sensors/joint_states.out_of_range": 1,
                                    "sensor_fault.joint_states": 2, "sensor_fault.gyro": 1,
                                    "suspended_ticks": 3}


def test_estimators_hold_their_estimate_over_an_invalid_imu_sample(make):
    ekf, kf = make("attitude_ekf"), make("velocity_kf")
    nan_imu = _imu(2 * TICK, omega=(np.nan,) * 3, accel=(np.nan,) * 3)
    for k in range(4):
        bad = {T.SENSORS_IMU.name: nan_imu} if k == 2 else {}
        _tick(ekf, k, bad=bad)
        rate = ekf.take(T.ESTIMATION_ANGULAR_VELOCITY.name)
        assert len(rate) == 1 and np.all(np.isfinite(floats(rate[0])))
        kf_bad = dict(bad, **{T.ESTIMATION_ANGULAR_VELOCITY.name: rate[0]})
        _tick(kf, k, bad=kf_bad)
        (twist,) = kf.take(T.ESTIMATION_BASE_TWIST.name)
        cov = np.array(twist.twist.covariance).reshape(6, 6)
        marked = np.diag(cov) == -1.0
        assert marked.tolist() == ([True] * 6 if k == 2 else [False] * 6), k
        assert np.all(np.isfinite(floats(twist)))
    assert ekf.node.stage.ekf.rejected["predict_nonfinite"] == 0  # never reached the filter
    assert ekf.node.health.counts["rejected./sensors/imu.nonfinite"] == 1


def test_diagnostics_once_per_second_and_at_once_on_a_level_change(make):
    kf = make("velocity_kf")
    nan_cam = point_msg(67 * TICK, "base", np.full(3, np.nan))
    reports = []
    for k in range(420):                                          # 2.1 s
        ekf_rate = vector_msg(k * TICK, "base", np.zeros(3))
        bad = {T.ESTIMATION_ANGULAR_VELOCITY.name: ekf_rate}
        if k == 67:
            bad[T.SENSORS_CAMERA.name] = nan_cam
        _tick(kf, k, bad=bad)
        reports += [(k, level_of(s)) for s in _diag(kf)]
    # t = 0 (first report), 0.335 s (WARN: camera rejected), 1 s (periodic, WARN: that
    # period's rejection), 1.005 s (OK at once: the rejection has expired), 2 s (periodic).
    assert reports == [(0, OK), (67, WARN), (200, WARN), (201, OK), (400, OK)]


def test_only_the_command_that_completes_the_plants_ticks_wakes_its_spin_loop(make):
    """nodes/executor.py takes the other commands at that wake-up, before it."""
    plant = make("plant")
    wakes = {t.name: plant.subs[t.name].wake_when for t in COMMAND_TOPICS}
    last = COMMAND_TOPICS[-1].name
    for _ in range(2):                       # nothing learnt yet: every command wakes
        assert all(w() for w in wakes.values())
        _answer(plant, plant.node.sim.stamp_ns)
    assert wakes[last]() and not any(w() for name, w in wakes.items() if name != last)
    ns = plant.node.sim.stamp_ns             # the trigger first: the others must wake now
    plant.feed(last, valid(last, ns))
    assert all(w() for w in wakes.values())
    for topic in COMMAND_TOPICS[:-1]:
        plant.feed(topic.name, valid(topic.name, ns))
    assert plant.node.sim.stamp_ns > ns                  # stepped; the trigger follows the
    now_last = COMMAND_TOPICS[-2].name                   # command that completed the tick
    assert wakes[now_last]() and not any(w() for name, w in wakes.items() if name != now_last)


def test_the_plant_times_each_answer_from_its_tick_sent_to_its_last_command(make, monkeypatch):
    """The graph's end-to-end latency as the plant sees it (its end line; bench/graph.py)."""
    now = [100.0]
    monkeypatch.setattr("nodes.plant.time.monotonic", lambda: now[0])
    plant = make("plant")
    node = plant.node
    _answer(plant, 0)                       # tick 0: re-sent at start-up, not counted
    for delay in (0.002, 0.004, 0.001):
        now[0] += delay
        _answer(plant, node.sim.stamp_ns)
    assert node.answer_latencies == pytest.approx([0.002, 0.004, 0.001], abs=1e-12)
    assert node._latency_text() == ", answer latency median 2.000 ms, p99 4.000 ms over 3 ticks"


@pytest.fixture
def realtime_plant(make, monkeypatch):
    """The plant in real-time mode on a made-up wall clock (``now[0]``, seconds): its pacing
    timer is not spun, the tests call it at chosen times. Returns (plant, now)."""
    now = [1000.0]
    monkeypatch.setattr("nodes.plant.time.monotonic", lambda: now[0])
    return make("plant", "-p", "plant.mode:=realtime"), now


def _answer(plant: InProcess, ns: int) -> None:
    """The allocator's three commands for tick ``ns``."""
    for topic in COMMAND_TOPICS:
        plant.feed(topic.name, valid(topic.name, ns))


def test_plant_realtime_counts_late_answers_and_skipped_frames(realtime_plant):
    """The plant's real-time books (sim_bridge.clock.Deadlines)."""
    plant, now = realtime_plant
    node = plant.node
    period = node.sim.dt / node.cfg.realtime_factor

    def at(periods: float) -> None:
        now[0] = 1000.0 + periods * period

    def answer() -> None:
        _answer(plant, node.sim.stamp_ns)

    answer()                        # tick 0 answered at 1000 s: the pacing starts there
    assert node.deadlines is not None
    at(1.0)
    node._realtime_tick()           # steps to tick 1 on time (tick 0's answer was in)
    at(1.5)
    answer()
    at(2.0)
    node._realtime_tick()           # tick 1 answered in time
    at(3.0)
    node._realtime_tick()           # tick 2 never answered: missed
    at(3.5)
    answer()                        # tick 3 answered in time, but the plant steps
    at(5.5)
    node._realtime_tick()           # 1.5 periods late: the timer dropped one period
    assert node.sim.tick == 4
    assert (node.missed_deadlines, node.skipped_frames) == (2, 1)


def test_plant_realtime_integrates_an_answered_tick_at_once_and_sends_it_when_due(
        realtime_plant):
    """Real time: a tick answered before its due time is integrated on the answer, its nine
    outputs held until the pacing timer fires; an unanswered one is integrated and sent by
    the timer."""
    plant, now = realtime_plant
    node = plant.node
    plant_topics = set(node.out.pub)        # /clock and the eight /truth topics

    def stamps() -> set[int]:
        return {stamp_ns(m.clock if t == T.CLOCK.name else m.header.stamp)
                for t, m in plant.take() if t in plant_topics}

    _answer(plant, 0)              # tick 0: starts the pacing
    now[0] = node.deadlines.due
    node._realtime_tick()          # first due time: tick 1 integrated and sent now
    assert node.sim.tick == 1 and stamps() == {TICK}
    now[0] += 0.5 * node.deadlines.period
    _answer(plant, TICK)           # tick 1 answered early: tick 2 integrated, held
    assert node.sim.tick == 2 and stamps() == set()
    _answer(plant, TICK)           # a repeat of the answer integrates nothing more
    assert node.sim.tick == 2
    now[0] = node.deadlines.due
    node._realtime_tick()          # due: the held tick 2 goes out, nothing integrated
    assert node.sim.tick == 2 and stamps() == {2 * TICK}
    assert node.missed_deadlines == 0
