"""The node graph: which nodes a run starts, with which parameter files.

One place for the wiring (Drake's DiagramBuilder plays this role there): the
launcher starts every entry here as its own process, with
``--ros-args --params-file`` for each file (config-relative) plus the
scenario's file. Topic wiring needs nothing here: names come from the
catalog in ``msgs_py.topics``.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class NodeSpec:
    name: str                   # ROS node name, also the log prefix
    script: str                 # console entry point
    node_class: str             # "module:Class", for the composed (one-process) mode
    params: tuple[str, ...]     # parameter files in config/
    sim_time: bool = True       # runs on /clock (all but the plant, which publishes it)


#: Records every topic (rosbag2-compatible MCAP); started first, not on sim time: it takes
#: each message's time from its header (nodes/recorder.py).
RECORDER = NodeSpec("recorder", "freeflyer-recorder", "nodes.recorder:RecorderNode", (),
                    sim_time=False)

GRAPH: tuple[NodeSpec, ...] = (
    NodeSpec("plant", "freeflyer-plant", "nodes.plant:PlantNode",
             ("plant.yaml", "robot.yaml", "actuators.yaml"), sim_time=False),
    NodeSpec("sensors", "freeflyer-sensors", "nodes.sensors:SensorsNode",
             ("sensors.yaml", "plant.yaml", "actuators.yaml")),
    NodeSpec("attitude_ekf", "freeflyer-attitude-ekf", "nodes.attitude_ekf:AttitudeEKFNode",
             ("estimators.yaml", "sensors.yaml")),
    NodeSpec("velocity_kf", "freeflyer-velocity-kf", "nodes.velocity_kf:VelocityKFNode",
             ("estimators.yaml", "sensors.yaml")),
    NodeSpec("observer", "freeflyer-observer", "nodes.observer:ObserverNode",
             ("observer.yaml", "robot.yaml", "actuators.yaml", "plant.yaml")),
    NodeSpec("controller", "freeflyer-controller", "nodes.controller:ControllerNode",
             ("controller.yaml", "robot.yaml", "actuators.yaml", "plant.yaml")),
    NodeSpec("allocator", "freeflyer-allocator", "nodes.allocator:AllocatorNode",
             ("allocator.yaml", "robot.yaml", "actuators.yaml", "plant.yaml")),
)

#: The node whose clean exit ends a run (it stops at the scenario's end time).
TIMEKEEPER = "plant"
