"""The node graph: which nodes a run starts, with which parameter files, in which processes.

One place for the wiring (Drake's DiagramBuilder plays this role there):

* :data:`GRAPH`: the nodes, each with its entry script, class and parameter
  files (config-relative; the launcher adds the scenario's file).
* :data:`DEPLOYMENTS`: how the nodes are grouped into processes
  (``freeflyer launch --processes``). A container process hosts several nodes
  on one in-process bus (``tools/container.py``); the bus carries the topics
  that a node of the container produces (:meth:`Process.local_topics`, from
  the catalog's ``Topic.producer``), DDS everything else.

Topic wiring needs nothing here: names come from the catalog in ``msgs_py.topics``.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class NodeSpec:
    name: str                   # ROS node name, also the log prefix
    script: str                 # console entry point
    node_class: str             # "module:Class", for the containers
    params: tuple[str, ...]     # parameter files in config/
    sim_time: bool = True       # runs on /clock (all but the plant, which publishes it)

    @property
    def producer(self) -> str:
        """The node as the catalog's ``Topic.producer`` names it (the entry script without
        ``freeflyer-``)."""
        return self.script.removeprefix("freeflyer-")


#: Records every topic (rosbag2-compatible MCAP); started first, not on sim time: it takes
#: each message's time from its header (nodes/recorder.py).
RECORDER = NodeSpec("recorder", "freeflyer-recorder", "nodes.recorder:RecorderNode", (),
                    sim_time=False)

#: The live view: a Foxglove WebSocket server of every topic (nodes/foxglove_bridge.py), a
#: process of its own with ``freeflyer launch --foxglove``; wall time, as the recorder.
FOXGLOVE = NodeSpec("foxglove", "freeflyer-foxglove", "nodes.foxglove_bridge:FoxgloveBridge",
                    ("foxglove.yaml",), sim_time=False)

PLANT = NodeSpec("plant", "freeflyer-plant", "nodes.plant:PlantNode",
                 ("plant.yaml", "robot.yaml", "actuators.yaml"), sim_time=False)
SENSORS = NodeSpec("sensors", "freeflyer-sensors", "nodes.sensors:SensorsNode",
                   ("sensors.yaml", "plant.yaml", "actuators.yaml"))
ATTITUDE_EKF = NodeSpec("attitude_ekf", "freeflyer-attitude-ekf",
                        "nodes.attitude_ekf:AttitudeEKFNode",
                        ("estimators.yaml", "sensors.yaml", "plant.yaml"))
VELOCITY_KF = NodeSpec("velocity_kf", "freeflyer-velocity-kf", "nodes.velocity_kf:VelocityKFNode",
                       ("estimators.yaml", "sensors.yaml", "plant.yaml"))
OBSERVER = NodeSpec("observer", "freeflyer-observer", "nodes.observer:ObserverNode",
                    ("observer.yaml", "robot.yaml", "actuators.yaml", "plant.yaml"))
CONTROLLER = NodeSpec("controller", "freeflyer-controller", "nodes.controller:ControllerNode",
                      ("controller.yaml", "robot.yaml", "actuators.yaml", "plant.yaml"))
ALLOCATOR = NodeSpec("allocator", "freeflyer-allocator", "nodes.allocator:AllocatorNode",
                     ("allocator.yaml", "robot.yaml", "actuators.yaml", "plant.yaml"))
#: The 3D scene for a viewer (/scene/markers): part of the simulator, read by no other node.
SCENE = NodeSpec("scene", "freeflyer-scene", "nodes.scene:SceneNode",
                 ("scene.yaml", "robot.yaml", "plant.yaml"))

GRAPH: tuple[NodeSpec, ...] = (PLANT, SENSORS, ATTITUDE_EKF, VELOCITY_KF, OBSERVER, CONTROLLER,
                               ALLOCATOR, SCENE)

#: The node whose clean exit ends a run (it stops at the scenario's end time).
TIMEKEEPER = "plant"


@dataclass(frozen=True)
class Process:
    """One process of a deployment: a node's own entry script (``container=False``, one node)
    or a container of several nodes on one in-process bus (``tools/container.py``)."""
    name: str                     # log prefix; a container's nodes log as [name/node]
    nodes: tuple[NodeSpec, ...]
    container: bool = True

    def producers(self) -> list[str]:
        """The process's nodes as the catalog's ``Topic.producer`` names them."""
        return [spec.producer for spec in self.nodes]

    def local_topics(self) -> frozenset[str]:
        """The catalog topics produced by a node of this process (its bus carries them)."""
        from msgs_py.topics import CATALOG   # here: the CLI reads this module at every start
        producers = set(self.producers())
        return frozenset(t.name for t in CATALOG.values() if t.producer in producers)

    def urgent_topics(self) -> frozenset[str]:
        """Of :meth:`local_topics`, those the lockstep waits for in another process: the tick
        inputs of its nodes there (:func:`lockstep_nodes`), and /clock if a node there is on
        simulation time. Only readers off the lockstep's path take the others (the recorder,
        a live view, the scene: it draws the flight software's outputs of the tick before)."""
        return self._taken_elsewhere(lockstep_nodes())

    def exported_topics(self) -> frozenset[str]:
        """Of :meth:`local_topics`, those a node of another process takes: its tick inputs
        there, and /clock if a node there is on simulation time (what a container sends the
        other in its tick bundle, msgs_py/bundle.py)."""
        return self._taken_elsewhere(None)

    def _taken_elsewhere(self, among: frozenset[str] | None) -> frozenset[str]:
        from msgs_py import topics as T
        from nodes.wiring import WIRING
        others = [spec for spec in GRAPH if spec not in self.nodes]
        taken = {port.topic.name for spec in others if among is None or spec.name in among
                 for port in WIRING[spec.name].inputs}
        if any(spec.sim_time for spec in others):
            taken.add(T.CLOCK.name)
        return self.local_topics() & taken

    def peers(self) -> tuple["Process", ...]:
        """The other containers of this container's deployment (the simulator's is the
        flight computer, and back; none for a container of the whole graph)."""
        group = next(g for g in DEPLOYMENTS.values() if self in g)
        return tuple(p for p in group if p is not self and p.container)


def record_bundles(processes: tuple[Process, ...]) -> dict[str, list[str]]:
    """The recorder's ``recorder.bundles`` and ``recorder.bundled`` for a run of ``processes``:
    the containers among them, whose tick topics come in their record bundles
    (msgs_py/bundle.py), and their nodes as producers (both empty: no container)."""
    containers = [p for p in processes if p.container]
    return {"bundles": [p.name for p in containers],
            "bundled": [name for p in containers for name in p.producers()]}


def lockstep_nodes() -> frozenset[str]:
    """The nodes the lockstep waits for: the timekeeper (the plant, which steps once its
    commands are in) and, again and again, the producers of the inputs of those found."""
    from nodes.wiring import WIRING
    producer = {port.topic.name: spec.name for spec in GRAPH if spec.name in WIRING
                for port in WIRING[spec.name].outputs}
    found, todo = set(), [TIMEKEEPER]
    while todo:
        name = todo.pop()
        if name not in found:
            found.add(name)
            todo += [producer[p.topic.name] for p in WIRING[name].inputs
                     if p.topic.name in producer]
    return frozenset(found)


#: ``freeflyer launch --processes NAME``: the graph's nodes grouped into processes.
#: * ``per-node``: every node its own process (its entry script).
#: * ``sim-flight``: a simulator (plant, sensors, scene) and a flight computer (the
#:   estimators, observer, controller, allocator), DDS between them as between hardware in
#:   the loop.
#: * ``one``: every node in one process.
DEPLOYMENTS: dict[str, tuple[Process, ...]] = {
    "per-node": tuple(Process(spec.name, (spec,), container=False) for spec in GRAPH),
    "sim-flight": (Process("sim", (PLANT, SENSORS, SCENE)),
                   Process("flight", (ATTITUDE_EKF, VELOCITY_KF, OBSERVER, CONTROLLER,
                                      ALLOCATOR))),
    "one": (Process("graph", GRAPH),),
}
DEFAULT_DEPLOYMENT = "sim-flight"


def find_process(name: str) -> Process:
    """The container process ``name`` of any deployment (KeyError naming the choices)."""
    found = {p.name: p for group in DEPLOYMENTS.values() for p in group if p.container}
    if name not in found:
        raise KeyError(f"unknown container {name!r} (containers: {', '.join(found)})")
    return found[name]
