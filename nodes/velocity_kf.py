"""Velocity KF node (``freeflyer-velocity-kf``): p_bt and v_b from IMU and camera (Eq. 75-76).

Each tick it takes the IMU, the attitude EKF's angular velocity of the
*previous* tick (its gyro-bias estimate: the two estimators run side by side)
and, on the camera's 3 Hz ticks, ``/sensors/camera``; it publishes, once
initialised from the first camera sample, ``/estimation/base_twist`` (v_b and
the bias-corrected ω_b in base, with covariance; a part that is not a fresh
estimate has -1 on its covariance diagonal: ``[0, 7, 14]`` for v_b,
``[21, 28, 35]`` for ω_b) and ``/estimation/target_position`` (p_bt in base)
(:class:`flight.stages.estimators.VelocityKFStage`). Rejections and stale
inputs (``stale_ticks``) are reported on ``/diagnostics``.

Parameters: ``velocity_kf.*`` (config/estimators.yaml), ``sensors.*``,
``plant.*`` (the tick), ``stale_ticks``.
"""
from __future__ import annotations

from nodes.process import main as run_main
from nodes.stage_node import StageNode
from nodes.transport import LocalBus


class VelocityKFNode(StageNode):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("velocity_kf", bus, **node_options)


def main(args=None) -> int:
    return run_main(VelocityKFNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
