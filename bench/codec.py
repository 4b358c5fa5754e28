"""Benchmark: message conversion per tick-path message, msgs_py.cdr against rclpy's.

For one message of each type the tick path carries (as the nodes build them),
the CPU time per call of

* ``cdr.encode`` / ``cdr.decode`` (what the nodes use: ``publish(bytes)``, raw
  subscriptions), and
* rclpy's ``serialize_message`` / ``deserialize_message``: the conversion
  ``publish(msg)`` and a non-raw take do inside rclpy, which is what the nodes
  paid before (the publish adds its DDS write either way).

    python bench/codec.py [--calls 20000]
"""
from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from common import per_call_us, write_results  # noqa: E402
from msgs_py import cdr  # noqa: E402
from msgs_py.convert import (clock_msg, joint_state_msg, odometry_msg, point_msg,  # noqa: E402
                             quaternion_msg, vector_msg, wrench_msg)
from sim_bridge.schema import JOINT_NAMES  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--calls", type=int, default=20000)
    args = parser.parse_args()
    v, ns = np.array([0.1, -0.2, 0.3]), 4_235_000_000
    samples = {
        "Clock": clock_msg(ns),
        "Odometry": odometry_msg(ns, v, np.array([0.0, 0.0, 0.0, 1.0]), v, v),
        "JointState (7 joints, 3 fields)": joint_state_msg(ns, JOINT_NAMES, np.ones(7),
                                                           np.ones(7), np.ones(7)),
        "Imu": Imu(),
        "QuaternionStamped": quaternion_msg(ns, "world", np.array([0.0, 0.0, 0.0, 1.0])),
        "Vector3Stamped": vector_msg(ns, "base", v),
        "PointStamped": point_msg(ns, "link_5", v),
        "WrenchStamped": wrench_msg(ns, "link_5", v),
    }

    def cpu_us(fn) -> float:
        return per_call_us(fn, args.calls, clock=time.process_time)

    results = {}
    print(f"message conversion, us per call (CPU), {platform.processor() or platform.machine()}")
    print(f"{'type':<34}{'encode':>8}{'rclpy ser':>11}{'decode':>8}{'rclpy deser':>13}")
    for name, msg in samples.items():
        cls, data = type(msg), serialize_message(msg)
        r = {"encode_us": cpu_us(lambda: cdr.encode(msg)),
             "rclpy_serialize_us": cpu_us(lambda: serialize_message(msg)),
             "decode_us": cpu_us(lambda: cdr.decode(data, cls)),
             "rclpy_deserialize_us": cpu_us(lambda: deserialize_message(data, cls))}
        results[name] = r
        print(f"{name:<34}{r['encode_us']:8.1f}{r['rclpy_serialize_us']:11.1f}"
              f"{r['decode_us']:8.1f}{r['rclpy_deserialize_us']:13.1f}")
    write_results("codec", results)


if __name__ == "__main__":
    main()
