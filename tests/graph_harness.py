"""Helpers for the few tests that run real nodes over DDS.

Each test gets a private rclpy ``Context`` (STYLE.md 11) and nodes run as
subprocesses started exactly as the launcher starts them.
"""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from tools.graph import GRAPH
from tools.launch import LaunchOptions, command

BIN = Path(sys.executable).parent


def node_process(name: str, scenario: Path, *ros_args: str) -> subprocess.Popen:
    """Start graph node ``name`` on ``scenario`` as the launcher would, output captured."""
    spec = next(s for s in GRAPH if s.name == name)
    cmd = command(spec, LaunchOptions(scenario=scenario))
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
