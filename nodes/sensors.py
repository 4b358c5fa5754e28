"""Sensors node (``freeflyer-sensors``): the plant's truth through the sensor models.

Takes the tick's ``/truth/base_odom``, ``/truth/base_accel``,
``/truth/joint_states`` and ``/truth/vscmg`` and publishes ``/sensors/*``
stamped with the tick: IMU, encoders/joint velocity/torque sensors and VSCMG
tachometers at 200 Hz, star tracker and camera at 3 Hz
(:class:`sim_bridge.stages.SensorsStage`: Table 3's noise, the scenario's
sensor faults, the NaN markers when the truth is unusable). Part of the
simulated world: the only consumer of ``/truth/*`` besides the recorder.

Parameters: ``sensors.*`` (config/sensors.yaml), ``plant.*`` (the tick rate),
``actuators.*`` (the VSCMG count) and ``scenario.*`` (the seed, mandatory).
"""
from __future__ import annotations

from nodes.process import main as run_main
from nodes.stage_node import StageNode
from nodes.transport import LocalBus


class SensorsNode(StageNode):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("sensors", bus, **node_options)


def main(args=None) -> int:
    return run_main(SensorsNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
