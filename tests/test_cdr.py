"""msgs_py.cdr against two independent CDR implementations, for every catalog type.

Random messages (seeded) with strings of every length mod 4 and sequences of
every length, empty ones included, so that each alignment case occurs:

* our bytes equal rosbags' serializer's byte for byte (zero padding, like ours);
* rclpy's deserializer reads our bytes back to an equal message;
* we read rclpy's own bytes (``serialize_message``) to an equal message. rclpy's
  bytes cannot be compared directly: its padding bytes are uninitialised memory
  and its buffer can end with a few such bytes more than the message needs.
"""
from __future__ import annotations

from array import array

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore

from msgs_py import cdr, convert, topics as T
from msgs_py.introspect import message_class

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
TYPES = sorted({t.type for t in T.CATALOG.values()}, key=lambda c: c.__name__)


def _ros_name(cls) -> str:
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


def random_message(cls, rng: np.random.Generator):
    """A message of ``cls`` with every field random (strings 0-6 chars, sequences 0-4 long)."""
    msg = cls()
    for name, typ in cls.get_fields_and_field_types().items():
        if typ == "double":
            value = float(rng.normal())
        elif typ in ("int32", "uint32"):
            value = int(rng.integers(0 if typ == "uint32" else -2**31, 2**31))
        elif typ == "octet":
            value = bytes([int(rng.integers(0, 256))])
        elif typ == "string":
            value = "".join(rng.choice(list("abcxyz_019"), int(rng.integers(0, 7))))
        elif typ.startswith("double["):
            value = rng.normal(size=int(typ[7:-1]))
        elif typ == "sequence<double>":
            value = array("d", rng.normal(size=int(rng.integers(0, 5))).tolist())
        elif typ == "sequence<string>":
            value = ["".join(rng.choice(list("jointab"), int(rng.integers(0, 7))))
                     for _ in range(int(rng.integers(0, 5)))]
        elif typ.startswith("sequence<"):
            value = [random_message(message_class(typ[9:-1]), rng)
                     for _ in range(int(rng.integers(0, 4)))]
        else:
            value = random_message(message_class(typ), rng)
        setattr(msg, name, value)
    return msg


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_round_trips_against_rosbags_and_rclpy(cls):
    rng = np.random.default_rng(7)
    for _ in range(40):
        msg = random_message(cls, rng)
        ours = cdr.encode(msg)
        assert ours == bytes(TYPESTORE.serialize_cdr(
            TYPESTORE.deserialize_cdr(ours, _ros_name(cls)), _ros_name(cls)))
        assert deserialize_message(ours, cls) == msg
        assert cdr.decode(serialize_message(msg), cls) == msg
        assert cdr.decode(ours, cls) == msg


def test_decoded_fields_have_rosidl_types_and_can_be_set():
    """A decoded message is an ordinary rosidl message: its arrays can be changed and it
    can be published again."""
    from sensor_msgs.msg import Imu, JointState
    js = JointState(name=["a", "b"], position=[1.0, 2.0])
    back = cdr.decode(cdr.encode(js), JointState)
    assert isinstance(back.position, array) and back.position.typecode == "d"
    back.position[0] = 5.0
    back.velocity = [3.0, 4.0]
    assert list(deserialize_message(cdr.encode(back), JointState).velocity) == [3.0, 4.0]
    imu = cdr.decode(cdr.encode(Imu()), Imu)
    assert imu.orientation_covariance.dtype == np.float64
    imu.orientation_covariance[0] = -1.0          # writable (a copy, not a view of the bytes)
    assert cdr.decode(cdr.encode(imu), Imu).orientation_covariance[0] == -1.0


def test_malformed_bytes_raise_decode_error_naming_the_type():
    from sensor_msgs.msg import JointState
    data = cdr.encode(JointState(name=["joint_1"], effort=[1.0, 2.0]))   # effort last
    for bad, what in ((data[:-8], "truncated"), (data[:-3], "malformed"), (data[:10], "malformed"),
                      (b"\x01\x00" + data[2:], "not little-endian")):
        with pytest.raises(cdr.DecodeError, match=f"JointState: {what}"):
            cdr.decode(bad, JointState)


def test_an_unsupported_field_type_is_named():
    class Odd:
        @staticmethod
        def get_fields_and_field_types():
            return {"label": "wstring"}
    with pytest.raises(TypeError, match=r"Odd\.label: field type 'wstring'"):
        cdr.encode(Odd())


def test_the_leading_stamp_is_read_from_the_bytes_without_decoding():
    """What the recorder takes as log time, from either byte order (big-endian: rosbags'
    serializer); a node's own leading clock (Log) does not count."""
    from rcl_interfaces.msg import Log
    from std_msgs.msg import String
    odom = convert.odometry_msg(3_123_456_789, np.zeros(3), np.array([0, 0, 0, 1.0]),
                                np.zeros(3), np.zeros(3))
    assert cdr.leading_stamp_ns(serialize_message(odom)) == 3_123_456_789
    assert cdr.leading_stamp_ns(serialize_message(convert.clock_msg(42))) == 42
    big = TYPESTORE.serialize_cdr(TYPESTORE.deserialize_cdr(cdr.encode(odom), _ros_name(
        type(odom))), _ros_name(type(odom)), little_endian=False)
    assert big[1] == 0 and cdr.leading_stamp_ns(big) == 3_123_456_789
    assert cdr.leading_stamp(type(odom)) == "header"
    assert cdr.leading_stamp(T.CLOCK.type) == "clock"
    assert cdr.leading_stamp(String) is None
    assert cdr.leading_stamp(Log) is None
