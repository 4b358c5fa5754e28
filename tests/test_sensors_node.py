"""plant -> sensors over DDS in lockstep: every tick measured, 3 Hz sensors on their ticks."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graph_harness import FakeAllocator, Harness, finish, node_process
from msgs_py import topics as T
from msgs_py.convert import joint_state_arrays, stamp_ns
from sim_bridge.clock import due
from sim_bridge.schema import JOINT_NAMES

pytestmark = pytest.mark.graph
SCENARIO = Path(__file__).parent / "scenarios" / "lockstep_short.yaml"


def test_sensors_answer_every_tick_and_slow_sensors_follow_their_schedule():
    h = Harness()
    got: dict[str, dict[int, object]] = {t.name: {} for t in (
        T.SENSORS_IMU, T.SENSORS_STAR_TRACKER, T.SENSORS_CAMERA, T.SENSORS_VSCMG,
        T.SENSORS_JOINT_STATES, T.TRUTH_JOINT_STATES)}
    try:
        for name in got:
            topic = T.CATALOG[name]
            h.node.create_subscription(topic.type, name, lambda m, n=name: got[n].__setitem__(
                stamp_ns(m.header.stamp), m), topic.qos)
        # The allocator stand-in answers /sensors/joint_states: the plant only steps once the
        # sensors node has measured the tick, so lockstep runs through both nodes.
        alloc = FakeAllocator(h, trigger=T.SENSORS_JOINT_STATES, tick0_needs=got.values())
        procs = [node_process("sensors", SCENARIO), node_process("plant", SCENARIO)]
        h.spin_until(lambda: procs[1].poll() is not None, timeout=60.0)
        h.spin_until(lambda: len(got[T.SENSORS_IMU.name]) >= 101, timeout=5.0)
        procs[0].terminate()
        (code, out), (_, out_sensors) = finish(procs[1]), finish(procs[0])
    finally:
        h.close()
    assert code == 0, out + out_sensors
    assert "lockstep timeouts 0" in out
    ticks = [k * 5_000_000 for k in range(101)]
    assert sorted(got[T.SENSORS_IMU.name]) == ticks and sorted(got[T.SENSORS_VSCMG.name]) == ticks
    slow = [ns for ns in ticks if due(ns, 3.0, 5_000_000)]
    assert sorted(got[T.SENSORS_STAR_TRACKER.name]) == slow == [0, 335_000_000]
    assert sorted(got[T.SENSORS_CAMERA.name]) == slow
    assert len(alloc.odom) == 101
    # Encoders follow the truth within their noise: |error| < 6 sigma_q on every sample.
    for ns, truth in got[T.TRUTH_JOINT_STATES.name].items():
        (q_true,) = joint_state_arrays(truth, JOINT_NAMES, ("position",), "truth")
        (q_meas,) = joint_state_arrays(got[T.SENSORS_JOINT_STATES.name][ns], JOINT_NAMES,
                                       ("position",), "sensors")
        assert np.all(np.abs(q_meas - q_true) < 6 * 5e-5)
    assert got[T.SENSORS_IMU.name][0].orientation_covariance[0] == -1.0
