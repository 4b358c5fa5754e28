"""Live inspection of the graph: ``freeflyer topics``, ``echo``, ``hz`` (as the ros2 CLI does).

Subscriptions adapt their QoS to the publishers found
(:func:`msgs_py.topics.qos_for_publishers`), so best-effort ``/clock`` and
transient-local ``/control/mode`` are received like the reliable data topics.
"""
from __future__ import annotations

import csv
import os
import sys
import time
from collections import deque

import numpy as np
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

from msgs_py.convert import stamp_ns
from msgs_py.introspect import flatten, get_field, message_class, to_data
from msgs_py.topics import qos_for_publishers
from nodes.process import WAIT_NOTICE, ros_session

DISCOVERY_WAIT = 2.0   # [s] graph discovery: at least this, and this long without a new topic
DISCOVERY_LIMIT = 10.0  # [s] longest discovery of `topics` (an empty graph)


class ToolError(RuntimeError):
    """A tool cannot do what was asked (message names the topic)."""


def _node(kind: str) -> tuple[Node, SingleThreadedExecutor]:
    node = Node(f"freeflyer_{kind}_{os.getpid()}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    return node, executor


def _spin_for(executor, seconds: float, until=lambda: False) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not until():
        executor.spin_once(timeout_sec=0.05)


def topic_list(wait: float = DISCOVERY_WAIT, hidden: bool = False) -> list[tuple[str, str]]:
    """(name, type) of every topic in the graph; the hidden ones (``/_...``: a container's
    record and tick bundles, msgs_py/bundle.py) only with ``hidden``, as ``ros2 topic list``.

    Discovery runs until another node's topics have been seen and the list has
    not grown for ``wait`` seconds (Fast DDS on loopback takes 1-3 s to announce
    a participant), at most ``DISCOVERY_LIMIT`` (an empty graph).
    """
    with ros_session():
        node, executor = _node("topics")
        start = last_change = time.monotonic()
        own = {name for name, _ in node.get_topic_names_and_types()}   # /rosout ...
        seen: set = set(own)
        while time.monotonic() - start < DISCOVERY_LIMIT:
            _spin_for(executor, 0.1)
            names = {name for name, _ in node.get_topic_names_and_types()}
            if names - seen:
                seen |= names
                last_change = time.monotonic()
            elif seen - own and time.monotonic() - last_change >= wait:
                break         # another node's topics seen, and nothing new for `wait` s
        found = [(name, ", ".join(types)) for name, types in node.get_topic_names_and_types()
                 if hidden or not topic_or_service_is_hidden(name)]
        node.destroy_node()
    return sorted(found)


def _subscribe(node: Node, executor, topic: str, callback, timeout: float):
    """Wait for a publisher of ``topic`` (saying so after ``WAIT_NOTICE`` s), then subscribe
    with a matching QoS."""
    infos: list = []

    def found() -> bool:
        infos[:] = node.get_publishers_info_by_topic(topic)
        return bool(infos)

    _spin_for(executor, min(timeout, WAIT_NOTICE), found)
    if not infos and timeout > WAIT_NOTICE:
        print(f"waiting for {topic} to be published", file=sys.stderr, flush=True)
        _spin_for(executor, timeout - WAIT_NOTICE, found)
    if not infos:
        raise ToolError(f"no publisher on {topic} after {timeout:g} s")
    msg_type = message_class(infos[0].topic_type)
    return node.create_subscription(msg_type, topic, callback,
                                    qos_for_publishers([i.qos_profile for i in infos]))


def echo(topic: str, once: bool = False, field: str | None = None, as_csv: bool = False,
         count: int | None = None, timeout: float = 10.0, out=sys.stdout) -> int:
    """Print messages as YAML documents (``---`` separated) or CSV rows; returns how many."""
    printed = 0
    writer = None
    limit = 1 if once else count

    def on_msg(msg) -> None:
        nonlocal printed, writer
        if limit is not None and printed >= limit:
            return
        value = get_field(msg, field) if field else msg
        data = to_data(value)
        if as_csv:
            row = flatten(data) if isinstance(data, (dict, list)) else {field or "value": data}
            if writer is None:
                writer = csv.DictWriter(out, fieldnames=list(row))
                writer.writeheader()
            writer.writerow(row)
        else:
            out.write(yaml.safe_dump(data, sort_keys=False, default_flow_style=False)
                      if isinstance(data, (dict, list)) else f"{data}\n")
            out.write("---\n")
        out.flush()
        printed += 1

    with ros_session():
        node, executor = _node("echo")
        try:
            _subscribe(node, executor, topic, on_msg, timeout)
            while limit is None or printed < limit:
                executor.spin_once(timeout_sec=0.1)
        except KeyboardInterrupt:
            pass
        finally:
            node.destroy_node()
    return printed


def hz(topic: str, window: int = 200, duration: float | None = None, timeout: float = 10.0,
       out=sys.stdout) -> dict[str, float]:
    """Rate of ``topic`` over the last ``window`` messages, by wall clock and by header stamps.

    In lockstep the two differ: the stamp rate is the simulated rate (200 Hz for
    the control path), the wall rate is how fast the emulation runs.
    """
    arrivals: deque = deque(maxlen=window)
    stamps: deque = deque(maxlen=window)

    def on_msg(msg) -> None:
        arrivals.append(time.monotonic())
        header = getattr(msg, "header", None)
        if header is not None:
            stamps.append(stamp_ns(header.stamp) * 1e-9)
        elif hasattr(msg, "clock"):
            stamps.append(stamp_ns(msg.clock) * 1e-9)

    result: dict[str, float] = {}
    with ros_session():
        node, executor = _node("hz")
        try:
            _subscribe(node, executor, topic, on_msg, timeout)
            start = last_print = time.monotonic()
            while duration is None or time.monotonic() - start < duration:
                executor.spin_once(timeout_sec=0.05)
                if time.monotonic() - last_print >= 1.0 and len(arrivals) > 1:
                    last_print = time.monotonic()
                    result = _rates(arrivals, stamps)
                    out.write(_format_rates(result) + "\n")
                    out.flush()
        except KeyboardInterrupt:
            pass
        finally:
            node.destroy_node()
    return result


def _rates(arrivals, stamps) -> dict[str, float]:
    gaps = np.diff(np.asarray(arrivals))
    res = {"wall_hz": 1.0 / gaps.mean(), "wall_min_s": gaps.min(), "wall_max_s": gaps.max(),
           "wall_std_s": gaps.std(), "window": float(len(arrivals))}
    steps = np.diff(np.asarray(stamps))
    if steps.size and np.median(steps) > 0:
        # The stamp period is the median step, so a message the subscriber lost (a slow
        # listener on a keep-last queue) counts as a gap, not as a lower simulated rate.
        period = np.median(steps)
        res["sim_hz"] = 1.0 / period
        res["gaps"] = float(np.count_nonzero(steps > 1.5 * period))
    return res


def _format_rates(r: dict[str, float]) -> str:
    sim = (f" | {r['sim_hz']:.2f} Hz in simulated time ({int(r['gaps'])} gaps)"
           if "sim_hz" in r else "")
    return (f"average rate: {r['wall_hz']:.2f} Hz wall{sim}\n"
            f"\tmin: {r['wall_min_s']:.4f}s max: {r['wall_max_s']:.4f}s "
            f"std dev: {r['wall_std_s']:.5f}s window: {int(r['window'])}")
