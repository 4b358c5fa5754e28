"""The plant node through DDS: lockstep determinism, time-outs, open loop (few, short)."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from rclpy.node import Node

from graph_harness import FakeAllocator, Harness, finish, node_process
from msgs_py import topics as T
from nodes.recorder import GATE, NODE_NAME as RECORDER_NODE
from sim_bridge.config import CONFIG_DIR

pytestmark = pytest.mark.graph
LOCKSTEP = Path(__file__).parent / "scenarios" / "lockstep_short.yaml"


def run_lockstep(*ros_args: str, skip_ns=frozenset()) -> tuple[FakeAllocator, int, str]:
    h = Harness()
    try:
        alloc = FakeAllocator(h, skip_ns=skip_ns)
        proc = node_process("plant", LOCKSTEP, *ros_args)
        h.spin_until(lambda: proc.poll() is not None, timeout=60.0)
        code, out = finish(proc, timeout=5.0)
        return alloc, code, out
    finally:
        h.close()


def test_two_lockstep_runs_give_identical_truth():
    a, code_a, out_a = run_lockstep()
    b, code_b, out_b = run_lockstep()
    assert code_a == 0 and code_b == 0, out_a + out_b
    n_ticks = round(0.5 * 200) + 1
    assert sorted(a.odom) == [k * 5_000_000 for k in range(n_ticks)]
    assert a.odom == b.odom                  # bit-identical, tick by tick
    assert "lockstep timeouts 0" in out_a and "lockstep timeouts 0" in out_b
    # The thrusters fired (+x pair) and the scripted push is reported on link 5.
    assert a.odom[max(a.odom)][0] > a.odom[0][0]
    pushed = [v for k, v in a.contact.items() if 0.1e9 <= k < 0.3e9]
    assert pushed and all(c[0] == "link_5" and np.allclose(c[1:], [-4, -10, -6]) for c in pushed)
    assert all(c[0] == "none" for k, c in a.contact.items() if k >= 0.3e9)


def test_a_missing_command_times_out_with_a_clear_log_line():
    alloc, code, out = run_lockstep("-p", "plant.lockstep_timeout:=0.3",
                                    skip_ns={20 * 5_000_000})
    assert code == 0, out
    assert "lockstep timeout at t=0.100 s: no /actuators/thrusters, /actuators/vscmg, " \
           "/actuators/joint_torques after 0.3 s" in out
    assert "lockstep timeouts 1" in out
    assert len(alloc.odom) == 101            # the run went on to the end


def test_a_graph_that_stops_answering_ends_the_run_with_the_missing_topics():
    """From tick 20 on no command comes: ``stall_limit`` (here 3) time-outs in a row end the
    run with exit code 1 instead of crawling on at ``lockstep_timeout`` per tick."""
    alloc, code, out = run_lockstep("-p", "plant.lockstep_timeout:=0.3", "-p",
                                    "plant.stall_limit:=3",
                                    skip_ns={k * 5_000_000 for k in range(20, 200)})
    assert code == 1, out
    assert "graph stalled at t=0.110 s: no /actuators/thrusters, /actuators/vscmg, " \
           "/actuators/joint_torques for 3 ticks in a row (0.3 s each, stall_limit 3)" in out
    assert len(alloc.odom) == 23             # ticks 0..22: the two stepped after a time-out


def test_open_loop_plant_runs_to_the_end_alone():
    proc = node_process("plant", CONFIG_DIR / "scenarios" / "plant_free_drift.yaml")
    code, out = finish(proc, timeout=60.0)
    assert code == 0, out
    assert "scenario end at t=3.000 s: 600 ticks" in out


def test_the_plant_waits_for_the_recorder_not_for_any_reader_of_the_gate_topic():
    """With ``plant.wait_for_recorder`` tick 0 repeats while only other nodes read the gate
    topic (here the stand-in allocator's /truth/contact reader, as the scene in its own
    process or a live view's client would); the recorder's subscription starts the run."""
    h = Harness()
    try:
        alloc = FakeAllocator(h)
        proc = node_process("plant", LOCKSTEP, "-p", "plant.wait_for_recorder:=true")
        assert h.spin_until(lambda: 0 in alloc.odom and 0 in alloc.contact, 30.0)
        h.spin_until(lambda: False, 1.5)          # tick 0 answered, re-sent: no recorder yet
        assert sorted(alloc.odom) == [0]
        recorder = Node(RECORDER_NODE, context=h.context)
        recorder.create_subscription(GATE.type, GATE.name, lambda msg: None, GATE.qos)
        h.executor.add_node(recorder)
        h.spin_until(lambda: proc.poll() is not None, timeout=60.0)
        code, out = finish(proc, timeout=5.0)
        assert code == 0, out
        assert sorted(alloc.odom) == [k * 5_000_000 for k in range(round(0.5 * 200) + 1)]
    finally:
        h.close()


def test_a_second_clock_publisher_ends_the_run_with_the_domain_named():
    """Another graph's plant in this ROS domain and namespace (here the test's own /clock
    publisher, there first; no allocator, so the plant waits at tick 0 and cannot end by
    itself first): the plant ends at once with exit code 1 and says why, instead of taking
    the other graph's messages (seen so: a stall at lockstep_timeout per tick)."""
    h = Harness()
    try:
        h.node.create_publisher(T.CLOCK.type, T.CLOCK.name, T.CLOCK.qos)
        proc = node_process("plant", LOCKSTEP)
        h.spin_until(lambda: proc.poll() is not None, timeout=20.0)
        code, out = finish(proc, timeout=5.0)
    finally:
        h.close()
    assert code == 1, out
    # the other node's name comes with discovery, which a loaded host may not have finished
    assert re.search(r"/clock has 2 publishers \(/plant, (/test_harness|a node not yet named)\) "
                     r"in ROS_DOMAIN_ID=", out), out
    assert "another graph (or a replay with --clock) shares this domain and namespace" in out
