"""Topic payloads (:mod:`sim_bridge.signals`) to CDR bytes and back, for the tick path.

Each codec knows its message type and the strings a topic fixes (frame ids,
entry names). ``encode(ns, payload)`` builds the bytes straight from the
values (:mod:`msgs_py.wire`: the same bytes as :func:`msgs_py.cdr.encode` of
the message); ``decode(data, topic)`` gives ``(stamp ns, payload)``, reading
the values straight out of bytes laid out as this codec writes them and
going through the general decoder (:func:`msgs_py.cdr.decode`) and the
readers of :mod:`msgs_py.convert` for anything else (another publisher's
entry order, other frames). Both paths give the same payload, and the same
:class:`~msgs_py.convert.MessageError` for unusable content (``check``):
every value the payload carries must be finite, quaternions are normalised
(and refused far from unit norm), entry names must be the topic's.
Malformed bytes raise :class:`~msgs_py.cdr.DecodeError`. A payload handed
from stage to stage without bytes gets the same ``check``, so it is what the
receiving stage would have decoded.
"""
from __future__ import annotations

import math
from functools import cache
from struct import Struct
from typing import Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (AccelStamped, PointStamped, QuaternionStamped,
                               TwistWithCovarianceStamped, Vector3Stamped, WrenchStamped)
from nav_msgs.msg import Odometry as OdometryMsg
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from visualization_msgs.msg import Marker as MarkerMsg
from visualization_msgs.msg import MarkerArray

from msgs_py import cdr, wire
from msgs_py import topics as T
from msgs_py.convert import (GENERALIZED_FORCE_NAMES, SETPOINT_NAMES, MessageError,
                             joint_state_arrays, stamp, stamp_ns)
from sim_bridge.health import finite
from sim_bridge.schema import JOINT_NAMES, ActuatorsConfig
from sim_bridge.signals import (Accel, ImuSample, Joints, Located, Marker, ObserverStatus,
                                Odometry, TwistEstimate, Wrench)

_U32 = Struct("<I")
_FRAME_AT = 12        # offset of a Header's frame_id length (encapsulation 4, stamp 8)
#: Covariance diagonal entry meaning "no estimate" (ROS convention; /estimation/base_twist).
HELD = -1.0
#: /observer/status key naming a flagged sensor fault, and the one saying what it suppresses.
SENSOR_FAULT_KEY, SUPPRESSED_KEY = "sensor_fault", "suppressed"
#: Its keys naming residual components above threshold (a contact).
RESIDUAL_KEYS = ("m_ext_c.", "tau_ext_star.")


def _finite(values: np.ndarray, what: str) -> np.ndarray:
    """``values`` if all finite (:func:`sim_bridge.health.finite`), else MessageError."""
    if not finite(values):
        raise MessageError(f"{what}: non-finite value {values.tolist()}")
    return values


def _unit(q: np.ndarray, what: str) -> np.ndarray:
    """A quaternion (x, y, z, w) normalised; refused far from unit norm (a zero quaternion)."""
    norm = math.sqrt(sum(x * x for x in q.tolist()))
    if norm < 0.5 or norm > 2.0:
        raise MessageError(f"{what}: not a unit quaternion (norm {norm:.3g})")
    return q / norm


def _frame(data) -> str:
    """The header's frame_id of serialized bytes (first field after the stamp)."""
    (n,) = _U32.unpack_from(data, _FRAME_AT)
    return bytes(data[_FRAME_AT + 4:_FRAME_AT + 3 + n]).decode()


def _xyz(v) -> np.ndarray:
    return np.array((v.x, v.y, v.z), dtype=float)


class Codec:
    """``encode(ns, payload) -> bytes``; ``decode(data, topic) -> (ns, payload)``, which is
    ``parse`` (the bytes' structure: the fast path or the general one) then ``check`` (what a
    usable payload must be: finite, quaternions normalised). A payload handed over without
    bytes (a container's bus, the one-loop runner) gets the same ``check``."""

    type: type
    #: ``check(payload)`` is what ``decode(encode(ns, payload))`` gives (a container's bus then
    #: hands its own nodes' payloads over without parsing their bytes: nodes/transport.py)
    exact: bool = True

    def encode(self, ns: int, payload) -> bytes:
        raise NotImplementedError

    def parse(self, data, topic: str = "") -> tuple[int, object]:
        raise NotImplementedError

    def check(self, payload, topic: str):
        return payload

    def decode(self, data, topic: str) -> tuple[int, object]:
        ns, payload = self.parse(data, topic)
        return ns, self.check(payload, topic)


class _Stamped(Codec):
    """A *Stamped message that is a header and one float64 block (layouts cached per frame)."""

    def __init__(self, msg_type: type, layout_of, frame: str | None = None):
        self.type, self._layout_of, self.frame = msg_type, layout_of, frame
        self._layouts: dict[str, wire.Layout] = {}

    def _layout(self, frame: str) -> wire.Layout:
        layout = self._layouts.get(frame)
        if layout is None:
            layout = self._layouts[frame] = self._layout_of(frame)
        return layout

    def _block(self, data) -> tuple[int, str, np.ndarray] | None:
        """(stamp, frame, values) read straight from bytes of the known layout, else None."""
        frame = self.frame if self.frame is not None else _frame(data)
        layout = self._layout(frame)
        if not layout.matches(data):
            return None
        ns, (values,) = layout.decode(data)
        return ns, frame, values

    def _encode(self, ns: int, frame: str, values) -> bytes:
        return self._layout(frame).encode(ns, values)


class VectorCodec(_Stamped):
    """Vector3Stamped, PointStamped or QuaternionStamped in a fixed frame: payload the array."""

    _FIELDS = {Vector3Stamped: ("vector", 3), PointStamped: ("point", 3),
               QuaternionStamped: ("quaternion", 4)}

    def __init__(self, msg_type: type, frame: str):
        self.field, self.n = self._FIELDS[msg_type]
        super().__init__(msg_type, wire.quaternion_stamped if self.n == 4
                         else wire.vector3_stamped, frame)

    def encode(self, ns: int, v: np.ndarray) -> bytes:
        return self._encode(ns, self.frame, v)

    def parse(self, data, topic: str = "") -> tuple[int, np.ndarray]:
        got = self._block(data)
        if got is not None:
            return got[0], got[2]
        msg = cdr.decode(data, self.type)
        f = getattr(msg, self.field)
        return stamp_ns(msg.header.stamp), np.array(
            (f.x, f.y, f.z, f.w) if self.n == 4 else (f.x, f.y, f.z), dtype=float)

    def check(self, v: np.ndarray, topic: str) -> np.ndarray:
        v = _finite(v, topic)
        return _unit(v, topic) if self.n == 4 else v


class LocatedCodec(_Stamped):
    """PointStamped in a frame that varies (the body in contact): payload :class:`Located`."""

    def __init__(self):
        super().__init__(PointStamped, wire.vector3_stamped)

    def encode(self, ns: int, p: Located) -> bytes:
        return self._encode(ns, p.frame, p.v)

    def parse(self, data, topic: str = "") -> tuple[int, Located]:
        got = self._block(data)
        if got is None:
            msg = cdr.decode(data, PointStamped)
            got = stamp_ns(msg.header.stamp), msg.header.frame_id, _xyz(msg.point)
        ns, frame, values = got
        return ns, Located(frame, values)

    def check(self, p: Located, topic: str) -> Located:
        _finite(p.v, topic)
        return p


class WrenchCodec(_Stamped):
    """WrenchStamped (``frame=None``: the frame varies): payload :class:`Wrench`."""

    def __init__(self, frame: str | None = None):
        super().__init__(WrenchStamped, wire.pair_stamped, frame)

    def encode(self, ns: int, w: Wrench) -> bytes:
        return self._encode(ns, w.frame, np.concatenate([w.force, w.torque]))

    def parse(self, data, topic: str = "") -> tuple[int, Wrench]:
        got = self._block(data)
        if got is None:
            msg = cdr.decode(data, WrenchStamped)
            w = msg.wrench
            got = (stamp_ns(msg.header.stamp), msg.header.frame_id,
                   np.concatenate([_xyz(w.force), _xyz(w.torque)]))
        ns, frame, values = got
        return ns, Wrench(frame, values[0:3], values[3:6])

    def check(self, w: Wrench, topic: str) -> Wrench:
        _finite(np.concatenate([w.force, w.torque]), topic)
        return w


class AccelCodec(_Stamped):
    """AccelStamped in base: payload :class:`Accel`."""

    def __init__(self, frame: str = "base"):
        super().__init__(AccelStamped, wire.pair_stamped, frame)

    def encode(self, ns: int, a: Accel) -> bytes:
        return self._encode(ns, self.frame, np.concatenate([a.linear, a.angular]))

    def parse(self, data, topic: str = "") -> tuple[int, Accel]:
        got = self._block(data)
        if got is None:
            msg = cdr.decode(data, AccelStamped)
            got = (stamp_ns(msg.header.stamp), self.frame,
                   np.concatenate([_xyz(msg.accel.linear), _xyz(msg.accel.angular)]))
        ns, _, values = got
        return ns, Accel(values[0:3], values[3:6])

    def check(self, a: Accel, topic: str) -> Accel:
        _finite(np.concatenate([a.linear, a.angular]), topic)
        return a


class ImuCodec(_Stamped):
    """sensor_msgs/Imu without orientation (covariance[0] = -1, ICD): payload
    :class:`ImuSample` (the variances are the covariance diagonals' first entries)."""

    def __init__(self, frame: str = "base"):
        super().__init__(Imu, wire.imu, frame)

    def encode(self, ns: int, s: ImuSample) -> bytes:
        x = np.zeros(37)
        x[3] = 1.0                                  # orientation w, as rosidl's default
        x[4] = HELD                                 # orientation_covariance[0]: no orientation
        x[13:16], x[25:28] = s.omega, s.accel
        x[16:25:4], x[28:37:4] = s.omega_var, s.accel_var
        return self._encode(ns, self.frame, x)

    def parse(self, data, topic: str = "") -> tuple[int, ImuSample]:
        got = self._block(data)
        if got is not None:
            ns, _, x = got
            return ns, ImuSample(x[13:16], x[25:28], float(x[16]), float(x[28]))
        msg = cdr.decode(data, Imu)
        return stamp_ns(msg.header.stamp), ImuSample(
            _xyz(msg.angular_velocity), _xyz(msg.linear_acceleration),
            float(msg.angular_velocity_covariance[0]),
            float(msg.linear_acceleration_covariance[0]))

    def check(self, s: ImuSample, topic: str) -> ImuSample:
        _finite(s.omega, f"{topic}.angular_velocity")
        _finite(s.accel, f"{topic}.linear_acceleration")
        return s


class TwistCodec(_Stamped):
    """TwistWithCovarianceStamped in base: payload :class:`TwistEstimate` (held parts marked
    by -1 on their covariance diagonal, [0, 7, 14] for v_b and [21, 28, 35] for omega_b)."""

    def __init__(self, frame: str = "base"):
        super().__init__(TwistWithCovarianceStamped, wire.twist_with_covariance_stamped, frame)

    def encode(self, ns: int, t: TwistEstimate) -> bytes:
        return self._encode(ns, self.frame,
                            np.concatenate([t.v_b, t.omega_b, self._marked(t).ravel()]))

    @staticmethod
    def _marked(t: TwistEstimate) -> np.ndarray:
        """The covariance with the held parts' diagonals -1."""
        cov = np.array(t.covariance, dtype=float).reshape(6, 6)
        if t.v_b_held:
            cov[0:3, 0:3] = np.diag([HELD] * 3)
        if t.omega_b_held:
            cov[3:6, 3:6] = np.diag([HELD] * 3)
        return cov

    def parse(self, data, topic: str = "") -> tuple[int, TwistEstimate]:
        got = self._block(data)
        if got is not None:
            ns, _, x = got
        else:
            msg = cdr.decode(data, TwistWithCovarianceStamped)
            tw = msg.twist.twist
            ns = stamp_ns(msg.header.stamp)
            x = np.concatenate([_xyz(tw.linear), _xyz(tw.angular),
                                np.asarray(msg.twist.covariance, dtype=float)])
        cov = x[6:42].reshape(6, 6)
        return ns, TwistEstimate(x[0:3], x[3:6], cov, v_b_held=bool(cov[0, 0] < 0.0),
                                 omega_b_held=bool(cov[3, 3] < 0.0))

    def check(self, t: TwistEstimate, topic: str) -> TwistEstimate:
        _finite(t.v_b, f"{topic}.twist.linear")
        _finite(t.omega_b, f"{topic}.twist.angular")
        cov = self._marked(t)
        return t if np.array_equal(cov, t.covariance) else TwistEstimate(
            t.v_b, t.omega_b, cov, t.v_b_held, t.omega_b_held)


class OdometryCodec(Codec):
    """nav_msgs/Odometry, world to base: payload :class:`Odometry` (covariances zero)."""

    type = OdometryMsg

    def __init__(self, frame: str = "world", child: str = "base"):
        self._layout = wire.odometry(frame, child)

    def encode(self, ns: int, o: Odometry) -> bytes:
        x = np.zeros(85)
        x[0:3], x[3:7], x[43:46], x[46:49] = o.p_tb_t, o.q_tb, o.v_b, o.omega_b
        return self._layout.encode(ns, x)

    def parse(self, data, topic: str = "") -> tuple[int, Odometry]:
        if self._layout.matches(data):
            ns, (x,) = self._layout.decode(data)
            return ns, Odometry(x[0:3], x[3:7], x[43:46], x[46:49])
        msg = cdr.decode(data, OdometryMsg)
        pose, tw = msg.pose.pose, msg.twist.twist
        o = pose.orientation
        return stamp_ns(msg.header.stamp), Odometry(
            _xyz(pose.position), np.array((o.x, o.y, o.z, o.w), dtype=float), _xyz(tw.linear),
            _xyz(tw.angular))

    def check(self, o: Odometry, topic: str) -> Odometry:
        what = f"{topic}.pose.orientation"
        return Odometry(_finite(o.p_tb_t, f"{topic}.pose.position"),
                        _unit(_finite(o.q_tb, what), what),
                        _finite(o.v_b, f"{topic}.twist.linear"),
                        _finite(o.omega_b, f"{topic}.twist.angular"))


class JointsCodec(Codec):
    """sensor_msgs/JointState over fixed entry names with the given fields: payload
    :class:`Joints` in ``names`` order (a message in another order is reordered; other names
    or sizes are refused)."""

    type = JointState
    FIELDS = ("position", "velocity", "effort")

    def __init__(self, names: Sequence[str], *fields: str):
        unknown = set(fields) - set(self.FIELDS)
        if unknown:
            raise ValueError(f"JointState has no field {sorted(unknown)}")
        self.names, self.fields = tuple(names), tuple(f for f in self.FIELDS if f in fields)
        self._layout = wire.joint_state(self.names, *(f in fields for f in self.FIELDS))

    def encode(self, ns: int, j: Joints) -> bytes:
        return self._layout.encode(ns, *((getattr(j, f) if f in self.fields else ())
                                         for f in self.FIELDS))

    def parse(self, data, topic: str = "") -> tuple[int, Joints]:
        if self._layout.matches(data):
            ns, blocks = self._layout.decode(data)
            return ns, Joints(**{f: v for f, v in zip(self.FIELDS, blocks) if f in self.fields})
        msg = cdr.decode(data, JointState)
        return stamp_ns(msg.header.stamp), Joints(**dict(zip(
            self.fields, joint_state_arrays(msg, self.names, self.fields, topic))))

    def check(self, j: Joints, topic: str) -> Joints:
        n = len(self.names)
        for f in self.fields:
            v = getattr(j, f)
            if v is None or len(v) != n:
                raise MessageError(f"{topic}: {f} has {0 if v is None else len(v)} values for "
                                   f"{n} names")
            _finite(v, f"{topic}.{f}")
        return j


class ClockCodec(Codec):
    """rosgraph_msgs/Clock: payload the time [ns]."""

    type = Clock
    _layout = wire.clock()

    def encode(self, ns: int, _payload=None) -> bytes:
        return self._layout.encode(ns)

    def parse(self, data, topic: str = "") -> tuple[int, int]:
        if self._layout.matches(data):
            ns, _ = self._layout.decode(data)
        else:
            ns = stamp_ns(cdr.decode(data, Clock).clock)
        return ns, ns


def _as_text(value: float) -> str:
    """A residual component's value as /observer/status carries it: 4 significant digits."""
    return f"{value:.4g}"


class StatusCodec(Codec):
    """/observer/status (diagnostic_msgs/DiagnosticArray, one status): payload
    :class:`ObserverStatus`. Level WARN exactly when a contact is detected (ICD); key/values:
    the residual components above threshold, then ``sensor_fault`` and ``suppressed``."""

    type = DiagnosticArray

    def __init__(self, name: str = "collision_observer", hardware_id: str = "freeflyer"):
        self.name, self.hardware_id = name, hardware_id
        self._last: tuple | None = None     # (content, bytes) of the last status encoded

    def encode(self, ns: int, s: ObserverStatus) -> bytes:
        """The status's bytes; a status with the last one's content (most ticks: no contact)
        reuses its bytes with the stamp written over (CDR: the header's stamp first)."""
        content = (s.contact, s.message, tuple((k, _as_text(v)) for k, v in s.components),
                   s.sensor_fault, s.suppressed)
        if self._last is None or self._last[0] != content:
            self._last = (content, self._message_bytes(ns, s))
        data = bytearray(self._last[1])
        wire.write_stamp(data, ns)
        return bytes(data)

    def _message_bytes(self, ns: int, s: ObserverStatus) -> bytes:
        values = [KeyValue(key=k, value=_as_text(v)) for k, v in s.components]
        if s.sensor_fault is not None:
            values.append(KeyValue(key=SENSOR_FAULT_KEY, value=s.sensor_fault))
        if s.suppressed is not None:
            values.append(KeyValue(key=SUPPRESSED_KEY, value=s.suppressed))
        status = DiagnosticStatus(level=DiagnosticStatus.WARN if s.contact else DiagnosticStatus.OK,
                                  name=self.name, hardware_id=self.hardware_id,
                                  message=s.message, values=values)
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = stamp(ns)
        return cdr.encode(msg)

    def parse(self, data, topic: str = "") -> tuple[int, ObserverStatus | None]:
        msg = cdr.decode(data, DiagnosticArray)
        if not msg.status:
            return stamp_ns(msg.header.stamp), None
        st = msg.status[0]
        kv = {v.key: v.value for v in st.values}
        components = tuple((v.key, v.value) for v in st.values if v.key.startswith(RESIDUAL_KEYS))
        return stamp_ns(msg.header.stamp), ObserverStatus(
            contact=bool(components), message=st.message, components=components,
            sensor_fault=kv.get(SENSOR_FAULT_KEY), suppressed=kv.get(SUPPRESSED_KEY))

    def check(self, s: ObserverStatus | None, topic: str) -> ObserverStatus:
        if s is None:
            raise MessageError(f"{topic}: empty status array")
        try:        # the values as the message carries them (exact: the same from bytes)
            return ObserverStatus(s.contact, s.message,
                                  tuple((k, float(_as_text(float(v)))) for k, v in s.components),
                                  s.sensor_fault, s.suppressed)
        except ValueError:
            raise MessageError(f"{topic}: a residual component is not a number: "
                               f"{s.components}") from None


class MarkersCodec(Codec):
    """/scene/markers (visualization_msgs/MarkerArray in one frame): payload a tuple of
    :class:`~sim_bridge.signals.Marker`. Each message is the whole scene: a DELETEALL
    marker first (what the last message drew goes), then every marker added, each stamped
    with the tick. Encoded by a :func:`msgs_py.wire.marker_array` layout per set of markers
    (their names, kinds, colours and point counts: a scene has a few such sets, by which
    contacts it shows); decoded by the general decoder (no node takes the markers)."""

    type = MarkerArray
    exact = False           # colours and scales go as float32
    KINDS = {"arrow": MarkerMsg.ARROW, "cube": MarkerMsg.CUBE, "sphere": MarkerMsg.SPHERE,
             "cylinder": MarkerMsg.CYLINDER}
    _NAMES = {v: k for k, v in KINDS.items()}
    _DELETE_ALL: wire.MarkerSpec = ("", 0, MarkerMsg.ARROW, MarkerMsg.DELETEALL,
                                    (0.0, 0.0, 0.0, 0.0), 0)
    _NO_POSE = np.array([0.0] * 6 + [1.0] + [0.0] * 3)    # a Marker's defaults: identity

    def __init__(self, frame: str = "world"):
        self.frame = frame
        self._layouts: dict[tuple[wire.MarkerSpec, ...], wire.Layout] = {}

    def encode(self, ns: int, markers: tuple[Marker, ...]) -> bytes:
        specs = (self._DELETE_ALL,) + tuple(
            (k.ns, k.id, self.KINDS[k.kind], MarkerMsg.ADD, k.color,
             0 if k.points is None else len(k.points)) for k in markers)
        layout = self._layouts.get(specs)
        if layout is None:
            layout = self._layouts[specs] = wire.marker_array(self.frame, specs)
        values = [self._NO_POSE]
        for k in markers:
            values.append(np.concatenate((k.position, k.orientation, k.scale)))
            if k.points is not None:
                values.append(k.points.ravel())
        return layout.encode(ns, *values)

    def parse(self, data, topic: str = "") -> tuple[int, tuple[Marker, ...]]:
        msg = cdr.decode(data, MarkerArray)
        if not msg.markers:
            raise MessageError(f"{topic}: empty marker array")
        out = []
        for m in msg.markers:
            if m.action != MarkerMsg.ADD:
                continue
            if m.type not in self._NAMES:
                raise MessageError(f"{topic}: marker {m.ns}/{m.id}: type {m.type} is not one of "
                                   f"{sorted(self.KINDS)}")
            o, c = m.pose.orientation, m.color
            out.append(Marker(m.ns, m.id, self._NAMES[m.type], _xyz(m.pose.position),
                              np.array((o.x, o.y, o.z, o.w)), _xyz(m.scale),
                              (c.r, c.g, c.b, c.a),
                              np.array([_xyz(p) for p in m.points]) if m.points else None))
        return stamp_ns(msg.markers[0].header.stamp), tuple(out)

    def check(self, markers: tuple[Marker, ...], topic: str) -> tuple[Marker, ...]:
        for k in markers:
            what = f"{topic}: marker {k.ns}/{k.id}"
            _finite(np.concatenate([k.position, k.scale, k.color]), what)
            _unit(_finite(k.orientation, what), what)
            if k.points is not None:
                _finite(k.points.ravel(), what)
        return markers


#: The tick topics whose entry names come from the actuators' config.
NEEDS_ACTUATORS = frozenset({T.TRUTH_VSCMG.name, T.TRUTH_THRUSTERS.name, T.SENSORS_VSCMG.name,
                             T.ACTUATORS_THRUSTERS.name, T.ACTUATORS_VSCMG.name})


def topic_codecs(actuators: ActuatorsConfig | None) -> dict[str, Codec]:
    """The codec of every tick topic of the catalog (entry names from the actuators' config;
    without it, all but :data:`NEEDS_ACTUATORS`). The same entry names give the same codec
    objects (a container's nodes share them, and what each decodes: nodes/transport.py)."""
    codecs = dict(_fixed_codecs())
    if actuators is not None:
        th, vs = actuators.thrusters.names, actuators.vscmg
        codecs.update(_actuator_codecs(tuple(th), tuple(vs.names), tuple(vs.encoder_names)))
    return codecs


@cache
def _fixed_codecs() -> dict[str, Codec]:
    """The codecs of the tick topics whose entry names are fixed."""
    joints3 = JointsCodec(JOINT_NAMES, "position", "velocity", "effort")
    return {
        T.CLOCK.name: ClockCodec(),
        T.TRUTH_BASE_ODOM.name: OdometryCodec(),
        T.TRUTH_JOINT_STATES.name: joints3,
        T.TRUTH_COM.name: VectorCodec(PointStamped, "world"),
        T.TRUTH_CONTACT.name: WrenchCodec(),
        T.TRUTH_CONTACT_POINT.name: LocatedCodec(),
        T.TRUTH_BASE_ACCEL.name: AccelCodec(),
        T.SENSORS_IMU.name: ImuCodec(),
        T.SENSORS_STAR_TRACKER.name: VectorCodec(QuaternionStamped, "world"),
        T.SENSORS_CAMERA.name: VectorCodec(PointStamped, "base"),
        T.SENSORS_JOINT_STATES.name: joints3,
        T.ESTIMATION_ATTITUDE.name: VectorCodec(QuaternionStamped, "world"),
        T.ESTIMATION_ANGULAR_VELOCITY.name: VectorCodec(Vector3Stamped, "base"),
        T.ESTIMATION_BASE_TWIST.name: TwistCodec(),
        T.ESTIMATION_TARGET_POSITION.name: VectorCodec(PointStamped, "base"),
        T.OBSERVER_STATUS.name: StatusCodec(),
        T.OBSERVER_CONTACT.name: WrenchCodec(),
        T.OBSERVER_CONTACT_POINT.name: LocatedCodec(),
        T.OBSERVER_RESIDUAL_JOINTS.name: JointsCodec(JOINT_NAMES, "effort"),
        T.OBSERVER_RESIDUAL_MOMENTUM.name: VectorCodec(Vector3Stamped, "base"),
        T.OBSERVER_RESIDUAL_FORCE.name: VectorCodec(Vector3Stamped, "world"),
        T.CONTROL_GENERALIZED_FORCES.name: JointsCodec(GENERALIZED_FORCE_NAMES, "effort"),
        T.CONTROL_SETPOINT.name: JointsCodec(SETPOINT_NAMES, "position"),
        T.ACTUATORS_JOINT_TORQUES.name: JointsCodec(JOINT_NAMES, "effort"),
        T.ACTUATORS_BASE_WRENCH.name: WrenchCodec("base"),
        T.TRUTH_WRIST_WRENCH.name: WrenchCodec("ee"),
        T.SENSORS_WRIST_WRENCH.name: WrenchCodec("ee"),
        T.CONTROL_GRIPPER.name: JointsCodec(("gripper",), "position"),
        T.SCENE_MARKERS.name: MarkersCodec(),
    }


@cache
def _actuator_codecs(thrusters: tuple[str, ...], vscmg: tuple[str, ...],
                     encoders: tuple[str, ...]) -> dict[str, Codec]:
    """The codecs of :data:`NEEDS_ACTUATORS`, by the thrusters', VSCMGs' and encoders' names."""
    vscmg2 = JointsCodec(encoders, "position", "velocity")
    return {T.TRUTH_VSCMG.name: vscmg2, T.SENSORS_VSCMG.name: vscmg2,
            T.TRUTH_THRUSTERS.name: JointsCodec(thrusters, "effort"),
            T.ACTUATORS_THRUSTERS.name: JointsCodec(thrusters, "effort"),
            T.ACTUATORS_VSCMG.name: JointsCodec(vscmg, "velocity", "effort")}
