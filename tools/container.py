"""A container: several nodes of the graph in one process, on one in-process bus.

``freeflyer launch --processes sim-flight`` starts two (``sim``, ``flight``),
``--processes one`` one (``graph``); which nodes each holds is
:data:`tools.graph.DEPLOYMENTS`. The nodes are the same classes the entry
scripts run; they share one rclpy context and the shared spin loop
(:func:`nodes.process.spin_all`), and each is handed the container's
:class:`nodes.transport.LocalBus`: the topics produced inside the container
pass between its nodes on the bus, the others (produced by the other
container, or by a user: ``/control/mode_request``) come over DDS, which also
carries the container's own topics to every reader outside it (the other
container, the recorder, ``freeflyer echo``). The ROS arguments are the
launcher's (:func:`tools.launch.ros_args`): files keyed ``/**`` reach every
node, node-keyed files (``/**/observer:`` ..., in any namespace) only their node, as in the
per-node graph; ``use_sim_time`` is set per node (all but the plant), and those nodes' clocks
are set from the container's one /clock subscription
(:func:`nodes.transport.share_sim_clock`).

With ``--record BAG`` the process hosts the recorder node too (``freeflyer
launch --processes one --record-in-process``): Fast DDS hands it the container's
record bundles (``msgs_py/bundle.py``) within the process, no transport. Faster
than a recorder process, but a crash
of this process then also loses the bag's open chunk (``freeflyer bag
recover`` repairs the rest), where a separate recorder loses nothing.

Started by ``freeflyer launch``, the two containers of ``sim-flight`` send each other their
topics in tick bundles (``--tick-bundles``, :class:`nodes.transport.LocalBus`); a container
started without it takes them as topics, from a simulator of the user's too.

    python -m tools.container NAME [--record BAG] [--tick-bundles] --ros-args ...
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys


def _stopped_while_importing(signum: int, _frame) -> None:
    sys.exit(128 + signum)


if __name__ == "__main__":
    # Stopped while still importing (a launch stopped as it starts: its processes get SIGINT
    # before the second's imports are done): exit 130 / 143 as a stopped node, not with the
    # traceback of an interrupted import. The nodes' own handling replaces this when rclpy
    # is initialised (nodes.process.init_process, before the nodes are built).
    for _signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(_signum, _stopped_while_importing)

from rclpy.node import Node  # noqa: E402 (after the handlers above)
from rclpy.parameter import Parameter  # noqa: E402

from nodes.process import run_nodes  # noqa: E402
from nodes.transport import LocalBus, share_sim_clock  # noqa: E402
from tools.graph import Process, find_process, record_bundles  # noqa: E402


def make_bus(process: Process, tick_bundles: bool = False) -> LocalBus:
    """The container's bus; with ``tick_bundles``, sending the topics the other containers of
    its deployment take in its tick bundle and taking theirs from their bundles
    (:meth:`LocalBus.tick_on`, made by :func:`build`)."""
    peers = process.peers() if tick_bundles else ()
    return LocalBus(process.local_topics(), process.urgent_topics(),
                    process.exported_topics() if peers else (),
                    frozenset().union(*(p.exported_topics() for p in peers)))


def build(process: Process, bus: LocalBus, context=None) -> list[Node]:
    """The container's nodes, in graph order, each handed ``bus`` (checked once built:
    :meth:`LocalBus.check`), those on simulation time sharing the container's /clock, the
    first publishing the recorder's bundle (:meth:`LocalBus.record_on`) and the tick bundles
    if the bus sends them; the nodes are destroyed again if one fails to build."""
    nodes: list[Node] = []
    try:
        for spec in process.nodes:
            module, cls = spec.node_class.split(":")
            overrides = [Parameter("use_sim_time", Parameter.Type.BOOL, True)] * spec.sim_time
            nodes.append(getattr(importlib.import_module(module), cls)(
                bus=bus, context=context, parameter_overrides=overrides))
            if spec.sim_time:
                share_sim_clock(nodes[-1], bus)
        bus.check()
        bus.record_on(nodes[0], process.name)
        if bus.exported:
            bus.tick_on(nodes[0], process.name, [p.name for p in process.peers()])
    except BaseException:
        for node in nodes:
            node.destroy_node()
        raise
    return nodes


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    cut = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    parser = argparse.ArgumentParser(prog="python -m tools.container")
    parser.add_argument("name", help="a container of tools/graph.py (sim, flight, graph)")
    parser.add_argument("--record", metavar="BAG", help="record every topic here, in this process")
    parser.add_argument("--tick-bundles", action="store_true",
                        help="send the other container of the deployment its topics in one "
                             "message per tick, and take its own so (both containers need it)")
    a = parser.parse_args(argv[:cut])
    try:
        process = find_process(a.name)
    except KeyError as exc:
        print(f"[container] {exc.args[0]}", file=sys.stderr, flush=True)
        return 2
    bus = make_bus(process, a.tick_bundles)
    recorder: list[Node] = []

    def build_all(nodes: list[Node]) -> None:
        if a.record:       # first, so that it has subscribed before anything is published
            from nodes.recorder import RecorderNode   # (its bag writer: only when recording)
            recorder.append(RecorderNode(parameter_overrides=[
                Parameter("recorder.bag", Parameter.Type.STRING, a.record),
                Parameter("recorder.catalog", Parameter.Type.BOOL, True)] + [
                Parameter(f"recorder.{name}", Parameter.Type.STRING_ARRAY, values)
                for name, values in record_bundles((process,)).items()]))
            nodes += recorder
        nodes += build(process, bus)

    def finish() -> None:
        if recorder:                  # what the last ticks sent, before the bag is closed
            bus.deliver(len(bus.queue))
        bus.flush()                   # the deferred DDS messages, before the process ends
        for r in recorder:
            r.drain()

    return run_nodes(build_all, [process.name] + argv[cut:], name=process.name, bus=bus,
                     finish=finish)


if __name__ == "__main__":
    from nodes.signals import exit_now
    exit_now(main())
