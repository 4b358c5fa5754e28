"""3D scene node (``freeflyer-scene``): the markers of ``/scene/markers`` for a viewer.

Takes the plant's truth of each of its ticks (``scene.rate``, 20-50 Hz
simulated) and the flight software's contact estimate and CoM set point of the
tick before, and publishes the scene in ``world``
(:class:`sim_bridge.scene.SceneStage`: the robot's solids at the true pose,
the obstacles, the true and the estimated contact, the CoM and its set
point). Part of the simulated world, beside the plant; no node takes its
output, so the lockstep never waits for it.

Parameters: ``scene.*`` (config/scene.yaml), ``robot.*``, ``plant.*`` (the
tick) and ``scenario.*`` (the obstacles, mandatory).
"""
from __future__ import annotations

from nodes.process import main as run_main
from nodes.stage_node import StageNode
from nodes.transport import LocalBus


class SceneNode(StageNode):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("scene", bus, **node_options)


def main(args=None) -> int:
    return run_main(SceneNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
