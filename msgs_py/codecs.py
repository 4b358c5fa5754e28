"""Topic payloads (:mod:`sim_bridge.signals`) to CDR bytes and back, for the tick path.

Each codec knows its message type and the strings a topic fixes (frame ids,
entry names). ``encode(ns, payload)`` builds the bytes straight from the
values (:mod:`msgs_py.wire`: the same bytes as :func:`msgs_py.cdr.encode` of
the message); ``decode(data, topic)`` gives ``(stamp ns, payload)``, reading
the values straight out of bytes laid out as this codec writes them and
going through the general decoder (:func:`msgs_py.cdr.decode`) and the
readers of :mod:`msgs_py.convert` for anything else (another publisher's
entry order, other frames). Both paths give the same payload, and the same
:class:`~msgs_py.convert.MessageError` for unusable content: every value
the payload carries must be finite, quaternions are normalised (and refused
far from unit norm), entry names must be the topic's. Malformed bytes raise
:class:`~msgs_py.cdr.DecodeError`.
"""
from __future__ import annotations

import math
from struct import Struct
from typing import Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (AccelStamped, PointStamped, QuaternionStamped,
                               TwistWithCovarianceStamped, Vector3Stamped, WrenchStamped)
from nav_msgs.msg import Odometry as OdometryMsg
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from msgs_py import cdr, wire
from msgs_py.convert import (MessageError, joint_state_arrays, stamp, stamp_ns)
from sim_bridge.signals import (Accel, ImuSample, Joints, Located, ObserverStatus, Odometry,
                                TwistEstimate, Wrench)

_U32 = Struct("<I")
_FRAME_AT = 12        # offset of a Header's frame_id length (encapsulation 4, stamp 8)
#: Covariance diagonal entry meaning "no estimate" (ROS convention; /estimation/base_twist).
HELD = -1.0
#: /observer/status key naming a flagged sensor fault, and the one saying what it suppresses.
SENSOR_FAULT_KEY, SUPPRESSED_KEY = "sensor_fault", "suppressed"
#: Its keys naming residual components above threshold (a contact).
RESIDUAL_KEYS = ("m_ext_c.", "tau_ext_star.")


def _finite(values: np.ndarray, what: str) -> np.ndarray:
    """``values`` if all finite, else MessageError (one sum on the good path)."""
    if not math.isfinite(sum(values.tolist())) and not np.isfinite(values).all():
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


class _Stamped:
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

    def decode(self, data, topic: str) -> tuple[int, np.ndarray]:
        got = self._block(data)
        if got is not None:
            ns, _, values = got
        else:
            msg = cdr.decode(data, self.type)
            f = getattr(msg, self.field)
            ns = stamp_ns(msg.header.stamp)
            values = np.array((f.x, f.y, f.z, f.w) if self.n == 4 else (f.x, f.y, f.z), float)
        values = _finite(values, topic)
        return ns, _unit(values, topic) if self.n == 4 else values


class LocatedCodec(_Stamped):
    """PointStamped in a frame that varies (the body in contact): payload :class:`Located`."""

    def __init__(self):
        super().__init__(PointStamped, wire.vector3_stamped)

    def encode(self, ns: int, p: Located) -> bytes:
        return self._encode(ns, p.frame, p.v)

    def decode(self, data, topic: str) -> tuple[int, Located]:
        got = self._block(data)
        if got is None:
            msg = cdr.decode(data, PointStamped)
            got = stamp_ns(msg.header.stamp), msg.header.frame_id, _xyz(msg.point)
        ns, frame, values = got
        return ns, Located(frame, _finite(values, topic))


class WrenchCodec(_Stamped):
    """WrenchStamped (``frame=None``: the frame varies): payload :class:`Wrench`."""

    def __init__(self, frame: str | None = None):
        super().__init__(WrenchStamped, wire.pair_stamped, frame)

    def encode(self, ns: int, w: Wrench) -> bytes:
        return self._encode(ns, w.frame, np.concatenate([w.force, w.torque]))

    def decode(self, data, topic: str) -> tuple[int, Wrench]:
        got = self._block(data)
        if got is None:
            msg = cdr.decode(data, WrenchStamped)
            w = msg.wrench
            got = (stamp_ns(msg.header.stamp), msg.header.frame_id,
                   np.concatenate([_xyz(w.force), _xyz(w.torque)]))
        ns, frame, values = got
        values = _finite(values, topic)
        return ns, Wrench(frame, values[0:3], values[3:6])


class AccelCodec(_Stamped):
    """AccelStamped in base: payload :class:`Accel`."""

    def __init__(self, frame: str = "base"):
        super().__init__(AccelStamped, wire.pair_stamped, frame)

    def encode(self, ns: int, a: Accel) -> bytes:
        return self._encode(ns, self.frame, np.concatenate([a.linear, a.angular]))

    def decode(self, data, topic: str) -> tuple[int, Accel]:
        got = self._block(data)
        if got is None:
            msg = cdr.decode(data, AccelStamped)
            got = (stamp_ns(msg.header.stamp), self.frame,
                   np.concatenate([_xyz(msg.accel.linear), _xyz(msg.accel.angular)]))
        ns, _, values = got
        values = _finite(values, topic)
        return ns, Accel(values[0:3], values[3:6])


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

    def decode(self, data, topic: str) -> tuple[int, ImuSample]:
        got = self._block(data)
        if got is not None:
            ns, _, x = got
            omega, accel, omega_var, accel_var = x[13:16], x[25:28], x[16], x[28]
        else:
            msg = cdr.decode(data, Imu)
            ns = stamp_ns(msg.header.stamp)
            omega, accel = _xyz(msg.angular_velocity), _xyz(msg.linear_acceleration)
            omega_var = msg.angular_velocity_covariance[0]
            accel_var = msg.linear_acceleration_covariance[0]
        return ns, ImuSample(_finite(omega, f"{topic}.angular_velocity"),
                             _finite(accel, f"{topic}.linear_acceleration"),
                             float(omega_var), float(accel_var))


class TwistCodec(_Stamped):
    """TwistWithCovarianceStamped in base: payload :class:`TwistEstimate` (held parts marked
    by -1 on their covariance diagonal, [0, 7, 14] for v_b and [21, 28, 35] for omega_b)."""

    def __init__(self, frame: str = "base"):
        super().__init__(TwistWithCovarianceStamped, wire.twist_with_covariance_stamped, frame)

    def encode(self, ns: int, t: TwistEstimate) -> bytes:
        cov = np.array(t.covariance, dtype=float).reshape(6, 6)
        if t.v_b_held:
            cov[0:3, 0:3] = np.diag([HELD] * 3)
        if t.omega_b_held:
            cov[3:6, 3:6] = np.diag([HELD] * 3)
        return self._encode(ns, self.frame, np.concatenate([t.v_b, t.omega_b, cov.ravel()]))

    def decode(self, data, topic: str) -> tuple[int, TwistEstimate]:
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
        return ns, TwistEstimate(_finite(x[0:3], f"{topic}.twist.linear"),
                                 _finite(x[3:6], f"{topic}.twist.angular"), cov,
                                 v_b_held=bool(cov[0, 0] < 0.0),
                                 omega_b_held=bool(cov[3, 3] < 0.0))


class OdometryCodec:
    """nav_msgs/Odometry, world to base: payload :class:`Odometry` (covariances zero)."""

    type = OdometryMsg

    def __init__(self, frame: str = "world", child: str = "base"):
        self._layout = wire.odometry(frame, child)

    def encode(self, ns: int, o: Odometry) -> bytes:
        x = np.zeros(85)
        x[0:3], x[3:7], x[43:46], x[46:49] = o.p_tb_t, o.q_tb, o.v_b, o.omega_b
        return self._layout.encode(ns, x)

    def decode(self, data, topic: str) -> tuple[int, Odometry]:
        if self._layout.matches(data):
            ns, (x,) = self._layout.decode(data)
            p, q, v, w = x[0:3], x[3:7], x[43:46], x[46:49]
        else:
            msg = cdr.decode(data, OdometryMsg)
            ns = stamp_ns(msg.header.stamp)
            pose, tw = msg.pose.pose, msg.twist.twist
            o = pose.orientation
            p, q = _xyz(pose.position), np.array((o.x, o.y, o.z, o.w), dtype=float)
            v, w = _xyz(tw.linear), _xyz(tw.angular)
        q = _unit(_finite(q, f"{topic}.pose.orientation"), f"{topic}.pose.orientation")
        return ns, Odometry(_finite(p, f"{topic}.pose.position"), q,
                            _finite(v, f"{topic}.twist.linear"),
                            _finite(w, f"{topic}.twist.angular"))


class JointsCodec:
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

    def decode(self, data, topic: str) -> tuple[int, Joints]:
        if self._layout.matches(data):
            ns, blocks = self._layout.decode(data)
            values = {f: _finite(v, f"{topic}.{f}")
                      for f, v in zip(self.FIELDS, blocks) if f in self.fields}
        else:
            msg = cdr.decode(data, JointState)
            ns = stamp_ns(msg.header.stamp)
            values = dict(zip(self.fields, joint_state_arrays(msg, self.names, self.fields,
                                                              topic)))
        return ns, Joints(**values)


class ClockCodec:
    """rosgraph_msgs/Clock: payload the time [ns]."""

    type = Clock
    _layout = wire.clock()

    def encode(self, ns: int, _payload=None) -> bytes:
        return self._layout.encode(ns)

    def decode(self, data, topic: str) -> tuple[int, int]:
        if self._layout.matches(data):
            ns, _ = self._layout.decode(data)
        else:
            ns = stamp_ns(cdr.decode(data, Clock).clock)
        return ns, ns


class StatusCodec:
    """/observer/status (diagnostic_msgs/DiagnosticArray, one status): payload
    :class:`ObserverStatus`. Level WARN exactly when a contact is detected (ICD); key/values:
    the residual components above threshold, then ``sensor_fault`` and ``suppressed``."""

    type = DiagnosticArray

    def __init__(self, name: str = "collision_observer", hardware_id: str = "freeflyer"):
        self.name, self.hardware_id = name, hardware_id

    def encode(self, ns: int, s: ObserverStatus) -> bytes:
        values = [KeyValue(key=k, value=f"{v:.4g}") for k, v in s.components]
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

    def decode(self, data, topic: str) -> tuple[int, ObserverStatus]:
        msg = cdr.decode(data, DiagnosticArray)
        if not msg.status:
            raise MessageError(f"{topic}: empty status array")
        st = msg.status[0]
        kv = {v.key: v.value for v in st.values}
        components = []
        for v in st.values:
            if v.key.startswith(RESIDUAL_KEYS):
                try:
                    components.append((v.key, float(v.value)))
                except ValueError:
                    raise MessageError(f"{topic}: {v.key} is not a number: {v.value!r}") from None
        return stamp_ns(msg.header.stamp), ObserverStatus(
            contact=bool(components), message=st.message, components=tuple(components),
            sensor_fault=kv.get(SENSOR_FAULT_KEY), suppressed=kv.get(SUPPRESSED_KEY))
