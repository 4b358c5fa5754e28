"""Topic codecs (msgs_py.codecs): bytes straight from payloads and back, against rosidl.

For each kind of tick-path message: the codec's bytes equal msgs_py.cdr's for
the same message (itself equal to rosbags' serializer, tests/test_cdr.py);
decoding them, and decoding what rclpy serializes (uninitialised padding
included), gives the payload back exactly; a message laid out otherwise
(joints in another order, another frame) takes the general path to the same
payload; unusable content raises MessageError with the reason the nodes count.
"""
from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, QuaternionStamped, Vector3Stamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from msgs_py import cdr
from msgs_py.codecs import (AccelCodec, ClockCodec, ImuCodec, JointsCodec, LocatedCodec,
                            MarkersCodec, OdometryCodec, StatusCodec, TwistCodec, VectorCodec,
                            WrenchCodec)
from msgs_py.convert import (MessageError, accel_msg, clock_msg, joint_state_msg, odometry_msg,
                             point_msg, quaternion_msg, stamp, vector_msg, wrench_msg)
from sim_bridge.health import reason
from sim_bridge.schema import JOINT_NAMES
from sim_bridge.signals import (Accel, ImuSample, Joints, Located, Marker, ObserverStatus,
                                Odometry, TwistEstimate, Wrench)

NS = 4_235_000_001
RNG = np.random.default_rng(5)
V, W = RNG.normal(size=3), RNG.normal(size=3)
Q = RNG.normal(size=4)
Q /= np.linalg.norm(Q)
J = RNG.normal(size=(3, 7))


def _imu_msg(s: ImuSample) -> Imu:
    """The IMU message as the sensors node builds it."""
    msg = Imu()
    msg.header.stamp, msg.header.frame_id = stamp(NS), "base"
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = s.omega.tolist()
    (msg.linear_acceleration.x, msg.linear_acceleration.y,
     msg.linear_acceleration.z) = s.accel.tolist()
    for i in (0, 4, 8):
        msg.angular_velocity_covariance[i] = s.omega_var
        msg.linear_acceleration_covariance[i] = s.accel_var
    return msg


def _twist_msg(t: TwistEstimate):
    from geometry_msgs.msg import TwistWithCovarianceStamped
    msg = TwistWithCovarianceStamped()
    msg.header.stamp, msg.header.frame_id = stamp(NS), "base"
    tw = msg.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = t.v_b.tolist()
    tw.angular.x, tw.angular.y, tw.angular.z = t.omega_b.tolist()
    msg.twist.covariance = t.covariance.ravel()
    return msg


def _markers_msg(markers: tuple[Marker, ...]):
    """The scene as a rosidl MarkerArray: DELETEALL, then each marker added, all stamped."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker as MarkerMsg
    from visualization_msgs.msg import MarkerArray
    kinds = {"cube": MarkerMsg.CUBE, "sphere": MarkerMsg.SPHERE, "arrow": MarkerMsg.ARROW}
    out = [MarkerMsg(action=MarkerMsg.DELETEALL)]
    for k in markers:
        m = MarkerMsg(ns=k.ns, id=k.id, type=kinds[k.kind], action=MarkerMsg.ADD)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = k.position.tolist()
        o = m.pose.orientation
        o.x, o.y, o.z, o.w = k.orientation.tolist()
        m.scale.x, m.scale.y, m.scale.z = k.scale.tolist()
        m.color.r, m.color.g, m.color.b, m.color.a = k.color
        if k.points is not None:
            m.points = [Point(x=x, y=y, z=z) for x, y, z in k.points.tolist()]
        out.append(m)
    for m in out:
        m.header.stamp, m.header.frame_id = stamp(NS), "world"
    return MarkerArray(markers=out)


#: colours exact in float32 (the wire's), so that they decode back equal
MARKERS = (Marker("base", 0, "cube", V, Q, np.array([1.2, 1.2, 1.2]), (0.75, 0.5, 0.25, 1.0)),
           Marker("link_5", 2, "sphere", W, Q, np.full(3, 0.1), (0.5, 0.5, 0.5, 1.0)),
           Marker("contact_true", 1, "arrow", np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]),
                  np.array([0.01, 0.02, 0.03]), (1.0, 0.0, 0.0, 1.0), np.stack([V, W])))

#: (name, codec, payload, the same message as the nodes build it with rosidl)
CASES = [
    ("clock", ClockCodec(), NS, clock_msg(NS)),
    ("vector", VectorCodec(Vector3Stamped, "base"), V, vector_msg(NS, "base", V)),
    ("point", VectorCodec(PointStamped, "world"), V, point_msg(NS, "world", V)),
    ("quaternion", VectorCodec(QuaternionStamped, "world"), Q, quaternion_msg(NS, "world", Q)),
    ("located", LocatedCodec(), Located("link_5", V), point_msg(NS, "link_5", V)),
    ("located none", LocatedCodec(), Located("none", np.zeros(3)),
     point_msg(NS, "none", np.zeros(3))),
    ("wrench", WrenchCodec(), Wrench("link_3", V, W), wrench_msg(NS, "link_3", V, W)),
    ("wrench base", WrenchCodec("base"), Wrench("base", V, W), wrench_msg(NS, "base", V, W)),
    ("accel", AccelCodec(), Accel(V, W), accel_msg(NS, "base", V, W)),
    ("odometry", OdometryCodec(), Odometry(V, Q, W, -V), odometry_msg(NS, V, Q, W, -V)),
    ("imu", ImuCodec(), ImuSample(V, W, 1.5e-7, 2.5e-5),
     _imu_msg(ImuSample(V, W, 1.5e-7, 2.5e-5))),
    ("twist", TwistCodec(), TwistEstimate(V, W, np.diag(np.arange(1.0, 7.0))),
     _twist_msg(TwistEstimate(V, W, np.diag(np.arange(1.0, 7.0))))),
    ("joints 3", JointsCodec(JOINT_NAMES, "position", "velocity", "effort"), Joints(*J),
     joint_state_msg(NS, JOINT_NAMES, *J)),
    ("joints effort", JointsCodec(JOINT_NAMES, "effort"), Joints(effort=J[2]),
     joint_state_msg(NS, JOINT_NAMES, effort=J[2])),
    ("joints 2", JointsCodec(("a", "bb", "ccc"), "position", "velocity"),
     Joints(J[0, :3], J[1, :3]), joint_state_msg(NS, ("a", "bb", "ccc"), J[0, :3], J[1, :3])),
    ("markers", MarkersCodec(), MARKERS, _markers_msg(MARKERS)),
    ("markers none", MarkersCodec(), (), _markers_msg(())),
]


def _equal(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(a, b)
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if hasattr(a, "__slots__") and type(a) is type(b):
        return all(_equal(getattr(a, f), getattr(b, f)) for f in a.__slots__)
    return a == b


@pytest.mark.parametrize("name,codec,payload,msg", CASES, ids=[c[0] for c in CASES])
def test_codec_bytes_are_the_messages_and_decode_back(name, codec, payload, msg):
    data = codec.encode(NS, payload)
    assert data == cdr.encode(msg)
    for source in (data, serialize_message(msg)):
        ns, back = codec.decode(source, "/t")
        assert ns == NS and _equal(back, payload), name


EXACT = [c for c in CASES if c[1].exact]


@pytest.mark.parametrize("name,codec,payload,msg", EXACT, ids=[c[0] for c in EXACT])
def test_an_exact_codec_checks_a_payload_to_what_its_bytes_decode_to(name, codec, payload, msg):
    """``Codec.exact``: a container's bus hands such payloads over without their bytes parsed
    (nodes/transport.py), so the check must give exactly the decoded payload; the held
    twist's marked covariance included."""
    assert _equal(codec.check(payload, "/t"), codec.decode(codec.encode(NS, payload), "/t")[1])


def test_a_status_like_the_last_reuses_its_bytes_with_its_own_stamp():
    codec = StatusCodec()
    quiet = ObserverStatus(contact=False, message="no contact")
    hit = ObserverStatus(contact=True, message="link_5", components=(("m_ext_c.x", 1.25),))

    def built(ns, level, message, values=()):
        msg = DiagnosticArray(status=[DiagnosticStatus(
            level=level, name="collision_observer", hardware_id="freeflyer", message=message,
            values=[KeyValue(key=k, value=v) for k, v in values])])
        msg.header.stamp = stamp(ns)
        return cdr.encode(msg)
    for ns, status, want in ((NS, quiet, built(NS, DiagnosticStatus.OK, "no contact")),
                             (NS + 5_000_000, quiet, built(NS + 5_000_000, DiagnosticStatus.OK,
                                                           "no contact")),
                             (3 * NS + 7, hit, built(3 * NS + 7, DiagnosticStatus.WARN, "link_5",
                                                     (("m_ext_c.x", "1.25"),))),
                             (4 * NS, quiet, built(4 * NS, DiagnosticStatus.OK, "no contact"))):
        assert codec.encode(ns, status) == want, ns


def test_checks_give_what_the_bytes_carry_where_they_round():
    """The held twist's covariance is marked by the check as on the wire; a status's values
    are checked to the 4 significant digits its text carries; the markers' float32 colours
    are not (no node reads them): MarkersCodec is not exact."""
    held = TwistEstimate(V, W, np.eye(6) * 1e-6, v_b_held=True)
    c = TwistCodec()
    assert c.exact and _equal(c.check(held, "/t"), c.decode(c.encode(NS, held), "/t")[1])
    s = StatusCodec()
    status = ObserverStatus(contact=True, message="link_5",
                            components=(("tau_ext_star.joint_3", 0.615535542),
                                        ("m_ext_c.x", -12345.678)))
    assert s.exact
    assert s.check(status, "/t") == s.decode(s.encode(NS, status), "/t")[1]
    assert s.check(status, "/t").components == (("tau_ext_star.joint_3", 0.6155),
                                                ("m_ext_c.x", -1.235e4))
    assert not MarkersCodec.exact


def test_held_twist_parts_are_marked_on_the_covariance_and_read_back():
    t = TwistEstimate(V, W, np.eye(6) * 1e-6, v_b_held=True)
    _, back = TwistCodec().decode(TwistCodec().encode(NS, t), "/t")
    assert back.v_b_held and not back.omega_b_held
    assert back.covariance[0, 0] == -1.0 and back.covariance[3, 3] == 1e-6


def test_joints_in_another_order_take_the_general_path_to_the_same_payload():
    codec = JointsCodec(JOINT_NAMES, "position", "velocity")
    order = [3, 0, 6, 1, 5, 2, 4]
    msg = joint_state_msg(NS, [JOINT_NAMES[i] for i in order], J[0][order], J[1][order])
    _, back = codec.decode(cdr.encode(msg), "/t")
    assert np.array_equal(back.position, J[0]) and np.array_equal(back.velocity, J[1])


def test_a_frame_never_sent_before_decodes():
    _, back = LocatedCodec().decode(cdr.encode(point_msg(NS, "link_7_tool", V)), "/t")
    assert back.frame == "link_7_tool" and np.array_equal(back.v, V)


@pytest.mark.parametrize("msg,codec,why", [
    (vector_msg(NS, "base", np.array([0.0, np.nan, 1.0])), VectorCodec(Vector3Stamped, "base"),
     "nonfinite"),
    (quaternion_msg(NS, "world", np.zeros(4)), VectorCodec(QuaternionStamped, "world"),
     "not_unit"),
    (joint_state_msg(NS, JOINT_NAMES[:6], J[0, :6]), JointsCodec(JOINT_NAMES, "position"),
     "names"),
    (joint_state_msg(NS, JOINT_NAMES, J[0, :6]), JointsCodec(JOINT_NAMES, "position"), "size"),
    (joint_state_msg(NS, JOINT_NAMES, np.full(7, np.inf)), JointsCodec(JOINT_NAMES, "position"),
     "nonfinite"),
    (odometry_msg(NS, V, np.zeros(4), W, V), OdometryCodec(), "not_unit"),
    (DiagnosticArray(), StatusCodec(), "empty"),
])
def test_unusable_content_is_refused_with_the_reason_the_nodes_count(msg, codec, why):
    for data in (cdr.encode(msg), serialize_message(msg)):
        with pytest.raises(MessageError) as err:
            codec.decode(data, "/t")
        assert reason(err.value) == why


def test_observer_status_round_trip():
    s = ObserverStatus(contact=True, message="contact on link_5",
                       components=(("m_ext_c.x", 1.25), ("tau_ext_star.joint_3", -0.5)),
                       sensor_fault="encoder.joint_2", suppressed="m_ext_c,tau_ext_star")
    codec = StatusCodec()
    ns, back = codec.decode(codec.encode(NS, s), "/t")
    assert ns == NS and back == s
    msg = DiagnosticArray(status=[DiagnosticStatus(level=DiagnosticStatus.OK, message="no contact",
                                                   values=[KeyValue(key="sensor_fault",
                                                                    value="gyro")])])
    _, quiet = codec.decode(serialize_message(msg), "/t")
    assert not quiet.contact and quiet.sensor_fault == "gyro"
