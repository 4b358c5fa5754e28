"""Helpers for the few tests that run real nodes over DDS.

Each test gets a private rclpy ``Context`` (STYLE.md 11) and nodes run as
subprocesses started exactly as the launcher starts them.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from msgs_py import topics as T
from msgs_py.convert import joint_state_msg, stamp_ns
from sim_bridge.schema import JOINT_NAMES, load_actuators
from tools.graph import GRAPH
from tools.launch import LaunchOptions, node_command
from nodes.wiring import WIRING

COMMAND_TOPICS = tuple(p.topic for p in WIRING["plant"].inputs   # what the plant waits for
                       if p.topic.producer == "allocator")      # (and the gripper, with a grasp)

ACT = load_actuators()

BIN = Path(sys.executable).parent


def spin_until(executor, done, limit: int = 200) -> bool:
    """Spin ``executor`` (50 ms waits, ``limit`` at most) until ``done()``; its last value."""
    for _ in range(limit):
        if done():
            return True
        executor.spin_once(timeout_sec=0.05)
    return done()


def wait_for(condition, timeout: float, what: str) -> None:
    """Poll ``condition()`` every 50 ms until true; AssertionError naming ``what`` after
    ``timeout`` [s wall]."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def node_process(name: str, scenario: Path, *ros_args: str) -> subprocess.Popen:
    """Start graph node ``name`` on ``scenario`` as the launcher would, output captured."""
    spec = next(s for s in GRAPH if s.name == name)
    cmd = node_command(spec, LaunchOptions(scenario=scenario))
    cmd[0] = str(BIN / cmd[0])
    return subprocess.Popen(cmd + list(ros_args), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


class Harness:
    """A private context with one test node and an executor."""

    def __init__(self, name: str = "test_harness"):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, done, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if done():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return done()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def finish(proc: subprocess.Popen, timeout: float = 30.0) -> tuple[int, str]:
    """Wait for a node process to end by itself; kill it if it hangs. Returns (code, output)."""
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        return -9, out
    return proc.returncode, out


#: [s wall] How long a test's launch may take before it is stopped (a stalled graph fails
#: within seconds by itself, plant ``stall_limit``; this is the last resort).
LAUNCH_TIMEOUT = 900.0


def launch(*args: str, timeout: float = LAUNCH_TIMEOUT) -> tuple[int, str]:
    """``freeflyer launch ARGS``: (exit code, output). Past ``timeout`` the launcher gets SIGINT
    (it stops the graph and prints its summary) and the test fails with the output's tail."""
    proc = subprocess.Popen([str(BIN / "freeflyer"), "launch", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        raise AssertionError(f"freeflyer launch {' '.join(args)} did not end within {timeout:g} "
                             f"s; the end of its output:\n{out[-6000:]}") from None
    return proc.returncode, out


class FakeAllocator:
    """Stands in for the allocator: answers each tick with commands that depend on its time only.

    It answers when ``trigger`` (a catalog topic) arrives, so a test chooses how
    much of the chain runs before it (the plant alone, or plant -> sensors ...).
    Tick 0 is answered only once the test's other subscriptions (``tick0_needs``: dicts
    keyed by stamp, plus this stand-in's own) hold it too: the plant re-sends tick 0
    until it is answered, so a subscription that DDS matches late still gets every tick.
    """

    def __init__(self, h: Harness, trigger=T.TRUTH_JOINT_STATES, skip_ns=frozenset(),
                 tick0_needs=()):
        self.h, self.skip_ns = h, skip_ns
        self.pubs = {t.name: h.node.create_publisher(t.type, t.name, t.qos)
                     for t in COMMAND_TOPICS}
        self.odom: dict[int, tuple] = {}
        self.contact: dict[int, tuple] = {}
        h.node.create_subscription(trigger.type, trigger.name, self.on_tick, trigger.qos)
        h.node.create_subscription(T.TRUTH_BASE_ODOM.type, T.TRUTH_BASE_ODOM.name,
                                   self.on_odom, T.TRUTH_BASE_ODOM.qos)
        h.node.create_subscription(T.TRUTH_CONTACT.type, T.TRUTH_CONTACT.name,
                                   self.on_contact, T.TRUTH_CONTACT.qos)
        self.tick0_needs = (self.odom, self.contact) + tuple(tick0_needs)

    def on_tick(self, msg):
        ns = stamp_ns(msg.header.stamp)
        if ns in self.skip_ns or (ns == 0 and not all(0 in d for d in self.tick0_needs)):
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
