"""All nodes of the graph in one process (``freeflyer launch --composed``).

The nodes are the same classes the entry scripts run; they share one rclpy
context and the shared spin loop (``nodes.runtime.spin_all``), and their tick
topics pass between them on the process's ``nodes.runtime.LocalBus`` (DDS
carries them only to subscribers outside the process: recorder, echo). Every
parameter file of the graph is passed once as a global ``--params-file``:
files keyed ``/**`` reach every node, node-keyed files (``observer:`` ...)
only their node, exactly as in the multi-process graph.

With ``--bag PATH`` the process hosts the recorder node too (``freeflyer
launch --composed --record-in-process``): Fast DDS hands it the messages
within the process, no transport. Faster than a recorder process, but a
crash of this process then also loses the bag's open chunk (``freeflyer bag
recover`` repairs the rest), where a separate recorder loses nothing.

    python -m tools.composed SCENARIO.yaml [--realtime --rate R] [--bag PATH]
"""
from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter

from nodes.recorder import RecorderNode
from nodes.runtime import init_process, spin_all, use_local_bus
from sim_bridge.config import ConfigError
from tools.graph import GRAPH
from tools.launch import REALTIME_STALE_TICKS, LaunchOptions


def ros_args(opts: LaunchOptions) -> list[str]:
    files = []
    for spec in GRAPH:
        files += [f for f in spec.params if f not in files]
    args = ["--ros-args"]
    for name in files:
        args += ["--params-file", str(opts.config_dir / name)]
    args += ["--params-file", str(opts.scenario)]
    if opts.realtime:   # only the plant acts on plant.mode; others read plant.* for the tick
        args += ["-p", "plant.mode:=realtime", "-p", f"plant.realtime_factor:={opts.rate}",
                 "-p", f"stale_ticks:={REALTIME_STALE_TICKS}"]
    return args


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.composed")
    parser.add_argument("scenario")
    parser.add_argument("--realtime", action="store_true")
    parser.add_argument("--rate", type=float, default=1.0)
    parser.add_argument("--bag", help="record here, in this process")
    a = parser.parse_args(argv)
    opts = LaunchOptions(scenario=Path(a.scenario), realtime=a.realtime, rate=a.rate)
    init_process(["composed"] + ros_args(opts))
    bus = use_local_bus()
    nodes, recorder = [], None
    try:
        if a.bag:          # first, so that it has subscribed before anything is published
            recorder = RecorderNode(parameter_overrides=[
                Parameter("recorder.bag", Parameter.Type.STRING, a.bag),
                Parameter("recorder.catalog", Parameter.Type.BOOL, True)])
            nodes.append(recorder)
        for spec in GRAPH:
            module, cls = spec.node_class.split(":")
            node = getattr(importlib.import_module(module), cls)()
            if spec.sim_time:
                node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
            nodes.append(node)
        spin_all(nodes)
        if recorder is not None:      # what the last ticks sent, before the bag is closed
            bus.deliver(len(bus.queue))
            recorder.drain()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as exc:
        print(f"[composed] configuration error: {exc}", file=sys.stderr, flush=True)
        return 2
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
