"""Allocator node (``freeflyer-allocator``): control inputs to actuator commands.

Each tick it takes ``/control/generalized_forces``, the encoders, the attitude
and rate estimates and the VSCMG tachometers, and publishes, stamped with the
tick they answer (lockstep): thruster on-times (PWM, latched by the plant at
each 50 ms period start), VSCMG gimbal-rate and wheel-acceleration commands
(Eq. 67-71), joint torques, and the base wrench asked for (for the observer)
(:class:`flight.stages.allocator.AllocatorStage`).

Never leaves the plant waiting, never sends NaN: a tick with an unusable input
or allocation is answered with every actuator off, and so is every clock tick
once its inputs are stale (watchdog, nodes/health.py: ``stale_ticks``, default
4, one more than the controller's, so that a controller answering a stale tick
on its own in SAFE is always heard first and the outcome does not depend on
message timing).

Parameters: ``allocator.*`` (config/allocator.yaml), ``robot.*``, ``actuators.*``,
``plant.*`` (the tick, for the PWM period boundaries), ``stale_ticks``.
"""
from __future__ import annotations

from nodes.process import main as run_main
from nodes.stage_node import AnsweringNode
from nodes.transport import LocalBus


class AllocatorNode(AnsweringNode):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("allocator", bus, stale_ticks=4, **node_options)

    def answer_stale(self, ns: int):
        return self.stage.zero()


def main(args=None) -> int:
    return run_main(AllocatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
