"""Attitude EKF node (``freeflyer-attitude-ekf``): multiplicative quaternion EKF (Sect. VI.B).

Each tick it takes ``/sensors/imu`` and, on the star tracker's 3 Hz ticks,
``/sensors/star_tracker``, and publishes ``/estimation/attitude`` (R_tb, once
initialised from the first star-tracker sample) and the bias-corrected angular
velocity on ``/estimation/angular_velocity``
(:class:`flight.stages.estimators.AttitudeEKFStage`: what it does with an
unusable sample). Rejections, the filter's own counters and stale inputs
(``stale_ticks``, nodes/health.py) are reported on ``/diagnostics``.

Parameters: ``attitude_ekf.*`` (config/estimators.yaml), ``sensors.*``
(the noise model and the star tracker's rate), ``plant.*`` (the tick),
``stale_ticks``.
"""
from __future__ import annotations

from nodes.process import main as run_main
from nodes.stage_node import StageNode
from nodes.transport import LocalBus


class AttitudeEKFNode(StageNode):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("attitude_ekf", bus, **node_options)


def main(args=None) -> int:
    return run_main(AttitudeEKFNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
