"""The topic catalog: every topic of the graph, declared once.

Public topics are those of ``../shared/design/ICD.md`` (names, types, frames,
producers exactly as written there); the others are the project's internal
control path. No other module spells a topic name: nodes and tools take a
:class:`Topic` from here (``topics.TRUTH_BASE_ODOM.name``, ``.type``, ``.qos``).

Names are relative (``truth/base_odom``, :attr:`Topic.relative`): a node
creates its publishers and subscriptions with them, so they resolve in its
namespace (``freeflyer launch --namespace /robot2``: ``/robot2/truth/base_odom``);
:attr:`Topic.name` is the name in the default namespace, the ICD's.

QoS:
* ``/clock``: best effort, keep last 1 (ICD, as rosgraph's clock publishers).
* data (truth, sensors, estimation, observer, commands): reliable, keep last
  10, volatile. Lockstep needs every message of a tick to arrive.
* ``/control/mode``: reliable, transient local, depth 1 (a late subscriber
  gets the current mode).
* ``/actuators/base_wrench`` and ``/estimation/angular_velocity``: reliable,
  transient local, depth 10. The observer takes the first one tick later (the
  command held over the step), the velocity KF the second (the attitude EKF's
  gyro bias as of the previous tick). Both are off the tick-0
  chain that the plant's start-up re-send protects: its first message, sent
  the moment the allocator answers tick 0, is lost to an observer whose
  subscription is not matched yet, and tick 1 would then wait for it until
  the plant's lockstep time-outs (seen: two or three, then the controller's
  watchdog).
  Kept for late joiners, it always arrives; older copies are dropped by stamp.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import (AccelStamped, PointStamped, QuaternionStamped,
                               TwistWithCovarianceStamped, Vector3Stamped, WrenchStamped)
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from msgs_py import names

CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
#: Tick topics. The depth is also the writer's history: what a reliable reader that falls
#: behind (a recorder starved of CPU) can still receive. 100 ticks = 0.5 s of slack; the
#: graph's own readers take every tick at once, so it changes nothing for them.
DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: /actuators/base_wrench: delivered to late-matched subscribers (module docstring).
LATE_JOINER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: The Fast DDS profile every node process loads (nodes.process.ensure_dds_environment): what it
#: sets beyond the ROS QoS above, and why, is in the file.
DDS_PROFILE = Path(__file__).with_name("fastdds.xml")

TICK_RATE = 200.0   # [Hz] nominal; the plant's control_rate in config/plant.yaml sets the tick


def _offered(publisher_qos: list[QoSProfile]) -> tuple[bool, bool, str]:
    """(every publisher reliable, every one transient local, what a subscriber compatible
    with all of them gives up when they disagree: "" if nothing)."""
    reliable = [q.reliability == ReliabilityPolicy.RELIABLE for q in publisher_qos]
    latched = [q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in publisher_qos]
    warn = []
    if any(reliable) and not all(reliable):
        warn.append("some but not all publishers are reliable: best effort")
    if any(latched) and not all(latched):
        warn.append("some but not all publishers are transient local: volatile")
    return bool(reliable) and all(reliable), bool(latched) and all(latched), "; ".join(warn)


def qos_for_publishers(publisher_qos: list[QoSProfile], depth: int = 10) -> QoSProfile:
    """A subscriber QoS compatible with every publisher found (as ``ros2 bag record`` does).

    Reliable only if all publishers are reliable, transient local only if all
    are; otherwise best effort / volatile, which matches any publisher.
    """
    reliable, latched, _ = _offered(publisher_qos)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def qos_disagreement(publisher_qos: list[QoSProfile]) -> str:
    """What :func:`qos_for_publishers` gives up because the publishers disagree ("" if nothing)."""
    return _offered(publisher_qos)[2]


@dataclass(frozen=True)
class Topic:
    relative: str             # resolved in the node's namespace (msgs_py.names)
    type: type
    qos: QoSProfile
    rate_hz: float | None     # None: on change
    producer: str             # node (entry script without the 'freeflyer-' prefix)
    content: str              # frames, units, field use
    public: bool              # in the ICD
    only_with: str = ""       # published only in a scenario with this ("grasp"), else always

    @cached_property
    def name(self) -> str:
        """The name in the default namespace: the ICD's (``/truth/base_odom``), and the key
        a node's tables, the in-process bus and the bag readers use whatever the namespace
        (kept: the tick path looks it up for every message)."""
        return "/" + self.relative

    def resolved(self, namespace: str = names.DEFAULT) -> str:
        """The absolute name in ``namespace`` (``/robot2/truth/base_odom``)."""
        return names.resolve(self.relative, namespace)

    @property
    def type_name(self) -> str:
        """ROS type name, ``pkg/msg/Type``."""
        module = self.type.__module__.split(".")[0]
        return f"{module}/msg/{self.type.__name__}"


def _t(name, type_, producer, rate, content, public=True, qos=DATA_QOS, only_with="") -> Topic:
    return Topic(name, type_, qos, rate, producer, content, public, only_with)


# ------------------------------------------------------------------ ICD (public)
CLOCK = _t("clock", Clock, "plant", TICK_RATE, "simulation time, once per tick", qos=CLOCK_QOS)
TRUTH_BASE_ODOM = _t(
    "truth/base_odom", Odometry, "plant", TICK_RATE,
    "frame_id=world, child_frame_id=base; pose = base CoM position and R_tb in world; "
    "twist = v_b and omega_b in base")
TRUTH_JOINT_STATES = _t(
    "truth/joint_states", JointState, "plant", TICK_RATE,
    "joint_1..joint_7: position q, velocity qdot, effort = motor torque applied")
TRUTH_COM = _t("truth/com", PointStamped, "plant", TICK_RATE,
               "CoM of the whole robot in world")
TRUTH_CONTACT = _t(
    "truth/contact", WrenchStamped, "plant", TICK_RATE,
    "total unexpected contact force in world (torque 0 about the contact point); frame_id = "
    "link in contact (base, link_i) or none with zero force")
TRUTH_CONTACT_POINT = _t(
    "truth/contact_point", PointStamped, "plant", TICK_RATE,
    "contact point in the frame of the link in contact (frame_id), or frame_id=none")
SENSORS_IMU = _t(
    "sensors/imu", Imu, "sensors", TICK_RATE,
    "gyro in angular_velocity, accelerometer in linear_acceleration, both in base; "
    "orientation_covariance[0] = -1")
SENSORS_STAR_TRACKER = _t("sensors/star_tracker", QuaternionStamped, "sensors", 3.0,
                          "measured attitude R_tb")
SENSORS_CAMERA = _t("sensors/camera", PointStamped, "sensors", 3.0,
                    "measured p_bt, target position relative to the base, in base")
SENSORS_JOINT_STATES = _t(
    "sensors/joint_states", JointState, "sensors", TICK_RATE,
    "encoders (position), joint velocity (velocity), joint torque sensors (effort)")
ESTIMATION_ATTITUDE = _t("estimation/attitude", QuaternionStamped, "attitude-ekf", TICK_RATE,
                         "estimated R_tb")
ESTIMATION_BASE_TWIST = _t(
    "estimation/base_twist", TwistWithCovarianceStamped, "velocity-kf", TICK_RATE,
    "estimated v_b (linear) and bias-corrected omega_b (angular) in base")
ESTIMATION_TARGET_POSITION = _t(
    "estimation/target_position", PointStamped, "velocity-kf", TICK_RATE,
    "estimated p_bt in base (the filter's position state)")
OBSERVER_RESIDUAL_MOMENTUM = _t("observer/residual_momentum", Vector3Stamped, "observer",
                                TICK_RATE, "m_ext_c_hat (Eq. 20b / 72)")
OBSERVER_RESIDUAL_JOINTS = _t("observer/residual_joints", JointState, "observer", TICK_RATE,
                              "effort = tau_ext_star_hat (Eq. 20c) for joint_1..joint_7")
OBSERVER_RESIDUAL_FORCE = _t("observer/residual_force", Vector3Stamped, "observer", TICK_RATE,
                             "f_ext_t_hat (Eq. 20a), in world")
OBSERVER_STATUS = _t(
    "observer/status", DiagnosticArray, "observer", TICK_RATE,
    "one status 'collision_observer': OK = no contact, WARN = contact; message names the "
    "isolated link; key/values = residual components above threshold")
OBSERVER_CONTACT = _t("observer/contact", WrenchStamped, "observer", TICK_RATE,
                      "estimated contact force (Eq. 25/27) in world; frame_id = isolated link "
                      "or none")
OBSERVER_CONTACT_POINT = _t("observer/contact_point", PointStamped, "observer", TICK_RATE,
                            "isolated contact point (Eq. 29-30) in the link's frame, or none")
CONTROL_MODE = _t("control/mode", String, "controller", None,
                  "NOMINAL, REACTION, HOLD or SAFE; on change", qos=LATCHED_QOS)
ROBOT_DESCRIPTION = _t(
    "robot_description", String, "plant", None,
    "URDF of the robot generated from config/robot.yaml (links base, link_1..link_7, joints "
    "joint_1..joint_7, contact shapes as collision geometry); once, transient local",
    qos=LATCHED_QOS)
SCENE_MARKERS = _t(
    "scene/markers", MarkerArray, "scene", 25.0,
    "frame world: base box and link capsules at the true pose, obstacles, true and estimated "
    "contact point and force arrows, CoM and its set point; 20-50 Hz simulated "
    "(config/scene.yaml)")

# ------------------------------------------------------------- internal (ours)
TRUTH_VSCMG = _t(
    "truth/vscmg", JointState, "plant", TICK_RATE,
    "gimbal_i: position = gimbal angle [rad], velocity = gimbal rate [rad/s]; wheel_i: "
    "position = wheel angle [rad], velocity = wheel speed [rad/s], both relative to the gimbal", public=False)
TRUTH_BASE_ACCEL = _t(
    "truth/base_accel", AccelStamped, "plant", TICK_RATE,
    "frame base: linear = specific force of the base CoM, angular = angular acceleration",
    public=False)
TRUTH_THRUSTERS = _t("truth/thrusters", JointState, "plant", TICK_RATE,
                     "thruster_i: effort = actual thrust [N] (after PWM, delay, rise/fall)",
                     public=False)
TRUTH_WRIST_WRENCH = _t(
    "truth/wrist_wrench", WrenchStamped, "plant", TICK_RATE,
    "frame ee: the grasped target's force on the end effector and its torque about the ee "
    "origin, zero while the grasp is open (the planned contact; /truth/contact is the "
    "unexpected one only); published only in a scenario with a grasp", public=False,
    only_with="grasp")
SENSORS_WRIST_WRENCH = _t(
    "sensors/wrist_wrench", WrenchStamped, "sensors", TICK_RATE,
    "frame ee: the wrist force/torque sensor, /truth/wrist_wrench with noise and bias "
    "(config/sensors.yaml wrist_ft); published only in a scenario with a grasp", public=False,
    only_with="grasp")
SENSORS_VSCMG = _t(
    "sensors/vscmg", JointState, "sensors", TICK_RATE,
    "VSCMG encoders and tachometers, as /truth/vscmg: gimbal_i: angle, rate; wheel_i: angle, "
    "speed relative to the gimbal", public=False)
ACTUATORS_THRUSTERS = _t(
    "actuators/thrusters", JointState, "allocator", TICK_RATE,
    "thruster_i: effort = commanded valve on-time [s] in the PWM period starting at the "
    "stamp's period boundary (read by the plant at each period start, and by the observer's "
    "thrust model)", public=False)
ACTUATORS_VSCMG = _t(
    "actuators/vscmg", JointState, "allocator", TICK_RATE,
    "vscmg_i: velocity = commanded gimbal rate [rad/s], effort = commanded wheel "
    "acceleration [rad/s^2]", public=False)
ACTUATORS_JOINT_TORQUES = _t("actuators/joint_torques", JointState, "allocator", TICK_RATE,
                             "joint_1..joint_7: effort = commanded motor torque [Nm]",
                             public=False)

CONTROL_GENERALIZED_FORCES = _t(
    "control/generalized_forces", JointState, "controller", TICK_RATE,
    "the decoupled control inputs (Eq. 11), effort: f_t_x/y/z [N] in world, m_c_x/y/z [N m] "
    "in base axes, tau_star_1..7 [N m]", public=False)
CONTROL_SETPOINT = _t(
    "control/setpoint", JointState, "controller", TICK_RATE,
    "the controller's set points, position: p_tc_d_x/y/z [m] CoM in world, q_d_1..7 [rad]",
    public=False)
CONTROL_GRIPPER = _t(
    "control/gripper", JointState, "controller", TICK_RATE,
    "gripper: position = 1 closed (holding), 0 commanded open (the release reaction); "
    "published only in a scenario with a grasp (read by the plant with the actuators)",
    public=False, only_with="grasp")
CONTROL_MODE_REQUEST = _t(
    "control/mode_request", String, "user", None,
    "request a mode: NOMINAL (start or resume the manoeuvre), HOLD, SAFE; holding a target, "
    "the reaction: RELEASE or HOLD_EE", public=False)
ESTIMATION_ANGULAR_VELOCITY = _t(
    "estimation/angular_velocity", Vector3Stamped, "attitude-ekf", TICK_RATE,
    "bias-corrected omega_b in base (the velocity KF takes the bias of the previous tick "
    "from it)", public=False, qos=LATE_JOINER_QOS)
ACTUATORS_BASE_WRENCH = _t(
    "actuators/base_wrench", WrenchStamped, "allocator", TICK_RATE,
    "frame base: force = base force f_b allocated to the thrusters, torque = m_b asked of the "
    "VSCMGs, for the tick of the stamp (the observer's f_b with observer.thrust: allocated)",
    public=False,
    qos=LATE_JOINER_QOS)
DIAGNOSTICS = _t(
    "diagnostics", DiagnosticArray, "every node", 1.0,
    "one status per message, named after the node (ROS convention): level OK/WARN/ERROR, "
    "message, key/values = counters (rejected inputs by topic and reason, stale/dropped "
    "ticks, lockstep time-outs, estimator rejections, observer sensor faults, injected "
    "faults); once per simulated second and at once on a level change (nodes/health.py)",
    public=False)

#: Every topic, by name.
CATALOG: dict[str, Topic] = {t.name: t for t in globals().values() if isinstance(t, Topic)}
#: The scenario features some topics are published only with (``Topic.only_with``).
FEATURES: frozenset[str] = frozenset(t.only_with for t in CATALOG.values()) - {""}
