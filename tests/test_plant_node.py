"""The plant node through DDS: lockstep determinism, time-outs, open loop (few, short)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graph_harness import Harness, finish, node_process
from msgs_py import topics as T
from msgs_py.convert import joint_state_msg, stamp_ns
from sim_bridge.config import CONFIG_DIR
from sim_bridge.schema import JOINT_NAMES, load_actuators

pytestmark = pytest.mark.graph
LOCKSTEP = Path(__file__).parent / "scenarios" / "lockstep_short.yaml"
ACT = load_actuators()


class FakeAllocator:
    """Answers each tick with commands that depend on the tick's time only."""

    def __init__(self, h: Harness, skip_ns: set[int] = frozenset()):
        self.h, self.skip_ns = h, skip_ns
        self.pubs = {t.name: h.node.create_publisher(t.type, t.name, t.qos)
                     for t in T.COMMAND_TOPICS}
        self.odom: dict[int, tuple] = {}
        self.contact: dict[int, tuple] = {}
        h.node.create_subscription(T.TRUTH_JOINT_STATES.type, T.TRUTH_JOINT_STATES.name,
                                   self.on_tick, T.TRUTH_JOINT_STATES.qos)
        h.node.create_subscription(T.TRUTH_BASE_ODOM.type, T.TRUTH_BASE_ODOM.name,
                                   self.on_odom, T.TRUTH_BASE_ODOM.qos)
        h.node.create_subscription(T.TRUTH_CONTACT.type, T.TRUTH_CONTACT.name,
                                   self.on_contact, T.TRUTH_CONTACT.qos)

    def on_tick(self, msg):
        ns = stamp_ns(msg.header.stamp)
        if ns in self.skip_ns:
            return
        t = ns * 1e-9
        self.pubs[T.ACTUATORS_JOINT_TORQUES.name].publish(
            joint_state_msg(ns, JOINT_NAMES, effort=np.sin(10 * t + np.arange(7))))
        self.pubs[T.ACTUATORS_VSCMG.name].publish(joint_state_msg(
            ns, ACT.vscmg.names, velocity=0.2 * np.cos(5 * t + np.arange(4)), effort=np.ones(4)))
        self.pubs[T.ACTUATORS_THRUSTERS.name].publish(joint_state_msg(
            ns, ACT.thrusters.names, effort=[0.02 if i in (0, 1) else 0.0 for i in range(12)]))

    def on_odom(self, msg):
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        w = msg.twist.twist.angular
        self.odom[stamp_ns(msg.header.stamp)] = (p.x, p.y, p.z, o.x, o.y, o.z, o.w, w.x, w.y, w.z)

    def on_contact(self, msg):
        f = msg.wrench.force
        self.contact[stamp_ns(msg.header.stamp)] = (msg.header.frame_id, f.x, f.y, f.z)


def run_lockstep(*ros_args: str, skip_ns=frozenset()) -> tuple[FakeAllocator, int, str]:
    h = Harness()
    try:
        alloc = FakeAllocator(h, skip_ns)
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


def test_open_loop_plant_runs_to_the_end_alone():
    proc = node_process("plant", CONFIG_DIR / "scenarios" / "plant_free_drift.yaml")
    code, out = finish(proc, timeout=60.0)
    assert code == 0, out
    assert "scenario end at t=3.000 s: 600 ticks" in out
