"""A node process: loopback discovery, signals, the one ``main()`` of every node, the spin loop.

* :func:`ensure_dds_environment` sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
  when it is unset, and the project's Fast DDS profile (``msgs_py/fastdds.xml``:
  heartbeats every 100 ms) when no profile is set. Every entry point calls it
  (through :func:`main`) before ``rclpy.init``: DDS discovery must never leave
  the machine.
* :func:`init_process` handles SIGINT / SIGTERM itself (:func:`stop_requested`,
  :mod:`nodes.signals`: the one module-level state, since a signal is
  process-wide); a tool's :func:`ros_session` turns them into
  :class:`nodes.signals.Interrupted`.
  Started by ``freeflyer launch`` (:data:`LAUNCHER_VAR`), a process also gets
  SIGTERM when the launcher dies, however it dies: no node outlives its run.
* :func:`main` is the one ``main()`` of every node (ros2/demos pattern):
  init, build, spin until the node says it is finished, clean shutdown;
  :func:`run_nodes` the same for the nodes of a container.
* :func:`spin_all` is the shared spin loop, on a
  :class:`nodes.executor.LeanExecutor`.
* :func:`flush` waits until what a process's nodes published has reached its
  readers: at a process's end, and before an injected crash, so the bag has
  the last ticks (a reliable message still in the writer's history dies with
  the process).
"""
from __future__ import annotations

import ctypes
import faulthandler
import gc
import os
import signal
import sys
import time
from contextlib import contextmanager
from typing import Callable, Iterator

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from msgs_py.topics import DDS_PROFILE
from nodes.executor import SHUTDOWN_ERRORS, LeanExecutor
from nodes.signals import (STOP_SIGNALS, interruptible, note_stop, stop_requested,
                           stop_with_launcher)
from sim_bridge.config import ConfigError

DISCOVERY_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"
#: Fast DDS 2.x's variable for its XML profiles (ours: msgs_py.topics.DDS_PROFILE).
PROFILES_VAR = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: Makes a node print the stacks of all its threads (:func:`main`; the launcher's last resort).
STACK_DUMP_SIGNAL = signal.SIGUSR1

#: [s wall] A tool waiting for a topic's publisher says so after this long (echo, hz, record).
WAIT_NOTICE = 2.0

#: Set by ``freeflyer launch`` to its pid: a node it starts stops when it dies.
LAUNCHER_VAR = "FREEFLYER_LAUNCHER_PID"
_PR_SET_PDEATHSIG = 1          # linux/prctl.h
#: [s wall] At most this long for a process's last messages to be acknowledged (:func:`flush`)
#: when it was stopped (a signal: a reader may have died, and is waited for to the bound).
FLUSH_TIMEOUT = 0.5
#: [s wall] The same after a normal end (its node finished: the scenario's end): a recorder
#: that lags the lockstep under load (seen: 0.2 s of ticks not yet taken in ``one``) still
#: gets the last messages before the process exits. Within the launcher's END_GRACE.
END_FLUSH_TIMEOUT = 5.0
#: [s wall] At most this long for a process's DDS teardown (:func:`destroy_nodes`), once its
#: outputs are closed: Fast DDS deleting a participant can hang with the GIL held (seen here:
#: ``destroy_node`` at 100 % CPU for minutes). Longer than a live launcher takes to stop a
#: hung node itself (tools/launch.py: END_GRACE, then SIGINT, SIGTERM and SIGKILL a STOP_GRACE
#: apart), so this ends only the processes nobody is left to stop (their launcher killed, a
#: node started alone).
TEARDOWN_TIMEOUT = 30.0
#: How the timekeeper's log line that the scenario is complete begins (nodes/plant.py); the
#: launcher reads it, so that a plant that hangs in its shutdown still ends the run.
SCENARIO_END = "scenario end at t="


def ensure_dds_environment(env: dict | None = None) -> None:
    """Keep DDS discovery on loopback, and take the project's Fast DDS profile, unless the
    user explicitly chose otherwise."""
    env = os.environ if env is None else env
    if not env.get(DISCOVERY_VAR):
        env[DISCOVERY_VAR] = "LOCALHOST"
    if not env.get(PROFILES_VAR):
        env[PROFILES_VAR] = str(DDS_PROFILE)


@contextmanager
def ros_session(args: list[str] | None = None) -> Iterator[None]:
    """rclpy initialised on loopback-only discovery for a tool, SIGINT and SIGTERM as
    :class:`nodes.signals.Interrupted` (rclpy's own handlers would shut the context
    down under a call, ``ExternalShutdownException``); shut down on exit."""
    ensure_dds_environment()
    with interruptible():
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        try:
            yield
        finally:
            rclpy.try_shutdown()


def init_process(args: list[str] | None = None) -> None:
    """rclpy for a node process: loopback discovery, and SIGINT / SIGTERM handled here.

    rclpy's own handlers shut the context down from their thread while the spin loop may be
    inside an rcl call on that context's handles (seen: a recorder segfault on Ctrl-C). Ours
    only set :func:`stop_requested`; the spin loops (:func:`spin_all`, the recorder's lean
    loop) see it within ``POLL_PERIOD`` and return, and the node shuts down from the main
    thread. SIGUSR1 prints every thread's stack (from C, without the GIL): the launcher
    sends it to a node that ignored SIGINT and SIGTERM before killing it.
    """
    ensure_dds_environment()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in STOP_SIGNALS:
        signal.signal(sig, lambda signum, _frame: note_stop(signum))
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)
    _stop_with_launcher()


def _stop_with_launcher() -> None:
    """SIGTERM from the kernel when the launcher that started this process dies (Linux's
    parent-death signal); stop at once if it is already gone."""
    launcher = os.environ.get(LAUNCHER_VAR)
    if not launcher or not sys.platform.startswith("linux"):
        return
    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != int(launcher):
        stop_with_launcher()


def main(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Run one node until it finishes, Ctrl-C, SIGTERM or an external shutdown; returns the
    exit code."""
    return run_nodes(lambda nodes: nodes.append(node_factory()), args)


def run_nodes(build: Callable[[list[Node]], None], args: list[str] | None = None, *,
              name: str | None = None, bus=None, finish: Callable[[], None] | None = None
              ) -> int:
    """A process's life: init, ``build(nodes)`` (appends the nodes to the list, so that those
    built before a failure are destroyed too), spin them (:func:`spin_all`, delivering
    ``bus``) until one finishes, Ctrl-C, SIGTERM or an external shutdown, ``finish()`` after
    a normal end, clean shutdown. Returns the exit code: 0, a node's own ``exit_code`` (the
    recorder's after a failed write), or 2 on a configuration error (printed with ``name``,
    default the last node built)."""
    init_process(args)
    nodes: list[Node] = []
    try:
        build(nodes)
        spin_all(nodes, bus=bus)
        if finish is not None:
            finish()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SHUTDOWN_ERRORS:
        # The context shut down by another party (a container host, a test): not an error.
        if rclpy.ok():
            raise
    except ConfigError as exc:
        label = name or (nodes[-1].get_name() if nodes else "node")
        for line in exc.lines:
            print(f"[{label}] configuration error: {line}", flush=True)
        return 2
    finally:
        if rclpy.ok():
            if bus is not None:
                bus.flush()       # its deferred DDS messages (nodes/transport.py)
            flush(nodes, FLUSH_TIMEOUT if stop_requested() else END_FLUSH_TIMEOUT)
        destroy_nodes(nodes)
    return max((getattr(node, "exit_code", 0) for node in nodes), default=0)


def destroy_nodes(nodes: list[Node], timeout: float = TEARDOWN_TIMEOUT) -> None:
    """Close the nodes' outputs (``close_outputs``: the recorder finalizes its bag), then
    destroy them and shut rclpy down within ``timeout`` [s wall]; past it faulthandler's
    watchdog thread (C, no GIL needed) prints every thread's stack and exits with 1."""
    for node in nodes:
        close = getattr(node, "close_outputs", None)
        if close is not None:
            close()
    faulthandler.dump_traceback_later(timeout, exit=True)
    try:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    finally:
        faulthandler.cancel_dump_traceback_later()


def flush(nodes, timeout: float = FLUSH_TIMEOUT) -> bool:
    """Wait until every reliable reader has acknowledged what ``nodes`` published, ``timeout``
    [s wall] at most for them all (a reader that died is never heard from); True if all were."""
    deadline = time.monotonic() + timeout
    acked = True
    for node in nodes:
        for pub in node.publishers:
            left = max(deadline - time.monotonic(), 0.0)
            try:
                acked = pub.wait_for_all_acked(Duration(seconds=left)) and acked
            except SHUTDOWN_ERRORS:      # the context shut down under us: nothing to wait for
                return False
    return acked


def spin_all(nodes: list[Node], executor=None, bus=None) -> None:
    """Spin several nodes on one executor until any of them is ``finished`` (a container).

    Default executor: a :class:`LeanExecutor` of the nodes' context that delivers ``bus``
    (the container's :class:`nodes.transport.LocalBus`, if any); shut down on return.

    Everything built so far (modules, models, the nodes) is frozen out of the cyclic
    garbage collector first: a full collection would otherwise scan those ~80 000
    objects, tens of milliseconds each time, a latency spike every few seconds of a run.
    """
    gc.collect()
    gc.freeze()
    own = executor is None
    executor = executor or LeanExecutor(context=nodes[0].context if nodes else None, bus=bus)
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok(context=executor.context) and not stop_requested() and not any(
                getattr(n, "finished", False) for n in nodes):
            executor.spin_once(timeout_sec=0.1)
    finally:
        for node in nodes:
            executor.remove_node(node)
        if own:
            executor.shutdown()
