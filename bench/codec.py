"""Benchmark: a tick-path message to bytes and back, three ways, side by side.

For one payload of each kind the tick path carries, the CPU time per call of

* the topic codecs the nodes use (``msgs_py.codecs``: bytes built straight from
  the payload and read straight out of them, ``encode`` / ``decode``);
* building the rosidl message (``msgs_py.convert``) and ``msgs_py.cdr``'s
  generated (de)serialiser, then reading the arrays back: what the nodes did
  before the codecs;
* rclpy's ``serialize_message`` / ``deserialize_message`` of the message: what
  ``publish(msg)`` and a non-raw take cost inside rclpy.

    python bench/codec.py [--calls 20000]
"""
from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from rclpy.serialization import deserialize_message, serialize_message

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from common import per_call_us, write_results  # noqa: E402
from msgs_py import cdr  # noqa: E402
from msgs_py.codecs import (ClockCodec, JointsCodec, LocatedCodec, OdometryCodec,  # noqa: E402
                            VectorCodec, WrenchCodec)
from msgs_py.convert import (clock_msg, joint_state_arrays, joint_state_msg,  # noqa: E402
                             odometry_arrays, odometry_msg, point_msg, quaternion_array,
                             quaternion_msg, vector3_array, vector_msg, wrench_msg)
from sim_bridge.schema import JOINT_NAMES  # noqa: E402
from sim_bridge.signals import Joints, Located, Odometry, Wrench  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--calls", type=int, default=20000)
    args = parser.parse_args()
    v, q, ns = np.array([0.1, -0.2, 0.3]), np.array([0.0, 0.0, 0.0, 1.0]), 4_235_000_000
    j = np.ones(7)
    fields = ("position", "velocity", "effort")
    # name: (codec, payload, build the rosidl message, read it back as the node did)
    cases = {
        "Clock": (ClockCodec(), ns, lambda: clock_msg(ns), lambda m: m.clock),
        "Odometry": (OdometryCodec(), Odometry(v, q, v, v),
                     lambda: odometry_msg(ns, v, q, v, v), lambda m: odometry_arrays(m, "/t")),
        "JointState (7 joints, 3 fields)": (
            JointsCodec(JOINT_NAMES, *fields), Joints(j, j, j),
            lambda: joint_state_msg(ns, JOINT_NAMES, j, j, j),
            lambda m: joint_state_arrays(m, JOINT_NAMES, fields, "/t")),
        "QuaternionStamped": (VectorCodec(QuaternionStamped, "world"), q,
                              lambda: quaternion_msg(ns, "world", q),
                              lambda m: quaternion_array(m.quaternion, "/t")),
        "Vector3Stamped": (VectorCodec(Vector3Stamped, "base"), v,
                           lambda: vector_msg(ns, "base", v),
                           lambda m: vector3_array(m.vector, "/t")),
        "PointStamped (frame varies)": (LocatedCodec(), Located("link_5", v),
                                        lambda: point_msg(ns, "link_5", v),
                                        lambda m: vector3_array(m.point, "/t")),
        "WrenchStamped": (WrenchCodec(), Wrench("link_5", v, v),
                          lambda: wrench_msg(ns, "link_5", v, v),
                          lambda m: vector3_array(m.wrench.force, "/t")),
    }

    def cpu_us(fn) -> float:
        return per_call_us(fn, args.calls, clock=time.process_time)

    results = {}
    print(f"message <-> bytes, us per call (CPU), {platform.processor() or platform.machine()}")
    print(f"{'payload':<34}{'codec enc':>10}{'msg+cdr':>9}{'rclpy':>7}"
          f"{'codec dec':>11}{'cdr+read':>10}{'rclpy':>7}")
    for name, (codec, payload, build, read) in cases.items():
        msg = build()
        cls, data = type(msg), cdr.encode(msg)
        r = {"codec_encode_us": cpu_us(lambda: codec.encode(ns, payload)),
             "build_cdr_encode_us": cpu_us(lambda: cdr.encode(build())),
             "rclpy_serialize_us": cpu_us(lambda: serialize_message(msg)),
             "codec_decode_us": cpu_us(lambda: codec.decode(data, "/t")),
             "cdr_decode_read_us": cpu_us(lambda: read(cdr.decode(data, cls))),
             "rclpy_deserialize_us": cpu_us(lambda: deserialize_message(data, cls))}
        results[name] = r
        print(f"{name:<34}{r['codec_encode_us']:10.1f}{r['build_cdr_encode_us']:9.1f}"
              f"{r['rclpy_serialize_us']:7.1f}{r['codec_decode_us']:11.1f}"
              f"{r['cdr_decode_read_us']:10.1f}{r['rclpy_deserialize_us']:7.1f}")
    write_results("codec", results)


if __name__ == "__main__":
    main()
