"""What every node shares: the loopback default, the spin loop, config from parameters.

* :func:`ensure_localhost_discovery` sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
  when it is unset. Every entry point calls it (through :func:`main`) before
  ``rclpy.init``: DDS discovery must never leave the machine.
* :func:`main` is the one ``main()`` of every node (ros2/demos pattern):
  init, build, spin until the node says it is finished, clean shutdown.
* :func:`config_section` reads a config section (``robot``, ``plant`` ...) from the
  node's parameters (``--ros-args --params-file config/robot.yaml``) and
  validates it with the same code as the file loader; without such parameters
  it falls back to the repository's default file and says so.
"""
from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, TypeVar

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from msgs_py.convert import stamp_ns
from sim_bridge.config import CONFIG_DIR, ConfigError, Fields, load_section, section_from_parameters

DISCOVERY_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"

T = TypeVar("T")


def ensure_localhost_discovery(env: dict | None = None) -> None:
    """Keep DDS discovery on loopback unless the user explicitly chose otherwise."""
    env = os.environ if env is None else env
    if not env.get(DISCOVERY_VAR):
        env[DISCOVERY_VAR] = "LOCALHOST"


@contextmanager
def ros_session(args: list[str] | None = None) -> Iterator[None]:
    """rclpy initialised on loopback-only discovery for a tool; shut down on exit."""
    ensure_localhost_discovery()
    rclpy.init(args=args)
    try:
        yield
    finally:
        rclpy.try_shutdown()


def main(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Run one node until it finishes, Ctrl-C or an external shutdown; returns the exit code."""
    ensure_localhost_discovery()
    rclpy.init(args=args)
    node = None
    try:
        node = node_factory()
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as exc:
        print(f"[{getattr(node, 'get_name', lambda: 'node')()}] configuration error: {exc}",
              flush=True)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def spin(node: Node, executor=None) -> None:
    """The shared spin loop: runs callbacks until ``node.finished`` becomes true."""
    spin_all([node], executor)


def spin_all(nodes: list[Node], executor=None) -> None:
    """Spin several nodes on one executor until any of them is ``finished`` (composed mode)."""
    executor = executor or SingleThreadedExecutor()
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok() and not any(getattr(n, "finished", False) for n in nodes):
            executor.spin_once(timeout_sec=0.1)
    finally:
        for node in nodes:
            executor.remove_node(node)


def config_section(node: Node, section: str, default_file: str | Path | None = None) -> Fields:
    """The ``section.*`` parameters of ``node`` as validated :class:`Fields`.

    Without any such parameter, reads ``default_file`` (default:
    ``config/<section>.yaml``) and logs that it did; ``default_file=""`` makes
    the section mandatory.
    """
    params = {name: p.value for name, p in node.get_parameters_by_prefix(section).items()}
    if params:
        return section_from_parameters({f"{section}.{k}": v for k, v in params.items()},
                                       section, f"node '{node.get_name()}' parameters")
    if default_file == "":
        raise ConfigError(f"node '{node.get_name()}': no '{section}.*' parameters; pass its "
                          f"file with --ros-args --params-file")
    path = Path(default_file) if default_file else CONFIG_DIR / f"{section}.yaml"
    node.get_logger().info(f"no '{section}.*' parameters: using {path}")
    return load_section(path, section)


class StampGuard:
    """Accepts a message only if its stamp is newer than the last accepted one (per input).

    Duplicates (the plant re-sends a tick at start-up) and out-of-order
    messages are dropped and counted.
    """

    def __init__(self):
        self.last_ns: dict[str, int] = {}
        self.rejected: dict[str, int] = {}

    def accept(self, key: str, header_stamp) -> bool:
        ns = stamp_ns(header_stamp)
        if ns <= self.last_ns.get(key, -1):
            self.rejected[key] = self.rejected.get(key, 0) + 1
            return False
        self.last_ns[key] = ns
        return True


class TickSync:
    """Gathers one tick's messages from several inputs and fires once the set is complete.

    ``required(stamp_ns)`` names the inputs expected at that stamp (a 3 Hz
    sensor is expected only on its ticks, :func:`sim_bridge.clock.due`), which
    keeps a lockstep run deterministic whatever order DDS delivers topics in.
    Incomplete older ticks are dropped (and counted) once a newer tick completes.

    A repeat of the tick already handled (the plant re-sends tick 0 until the
    graph answers it) calls ``on_repeat`` once per repeat of the first required
    input, so the node can send its outputs again and the repeat travels down
    the chain to whichever node missed it while starting.
    """

    def __init__(self, required: Callable[[int], tuple[str, ...]],
                 callback: Callable[[int, dict], None],
                 on_repeat: Callable[[int], None] | None = None):
        self.required, self.callback, self.on_repeat = required, callback, on_repeat
        self.pending: dict[int, dict] = {}
        self.last_fired = -1
        self.dropped_ticks = 0
        self.stale = 0

    def add(self, key: str, header_stamp, msg) -> None:
        ns = stamp_ns(header_stamp)
        if ns <= self.last_fired:
            self.stale += 1
            if ns == self.last_fired and self.on_repeat and key == self.required(ns)[0]:
                self.on_repeat(ns)
            return
        group = self.pending.setdefault(ns, {})
        group[key] = msg
        if all(k in group for k in self.required(ns)):
            self.dropped_ticks += sum(1 for s in self.pending if s < ns)
            self.pending = {s: g for s, g in self.pending.items() if s > ns}
            self.last_fired = ns
            self.callback(ns, group)


class TickOutputs:
    """Publishes a node's outputs for a tick and can send the same messages again."""

    def __init__(self, node: Node, topics) -> None:
        self.pub = {t.name: node.create_publisher(t.type, t.name, t.qos) for t in topics}
        self.sent: list[tuple[str, object]] = []
        self.sent_ns = -1

    def publish(self, ns: int, topic, msg) -> None:
        if ns != self.sent_ns:
            self.sent, self.sent_ns = [], ns
        self.sent.append((topic.name, msg))
        self.pub[topic.name].publish(msg)

    def repeat(self, ns: int) -> None:
        """Send the tick's outputs again (only if they are those of tick ``ns``)."""
        if ns == self.sent_ns:
            for name, msg in self.sent:
                self.pub[name].publish(msg)


def subscribe_inputs(node: Node, topics, sync: TickSync) -> None:
    """Feed each catalog topic's messages into ``sync`` under the topic's name."""
    for topic in topics:
        node.create_subscription(topic.type, topic.name,
                                 lambda msg, name=topic.name: sync.add(name, msg.header.stamp, msg),
                                 topic.qos)
