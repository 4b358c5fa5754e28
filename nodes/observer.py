"""Collision observer and isolator node (``freeflyer-observer``), Sect. IV.

Each tick it takes the encoders, joint velocities and torque sensors, the
VSCMG tachometers, the attitude and velocity estimates, and the thruster valve
on-times the allocator commanded for the previous tick (their thrust over the
step just ended, modelled; with ``observer.thrust: allocated`` the base force
it asked for instead), and publishes the ICD's ``/observer/*`` topics
(:class:`flight.stages.observer.ObserverStage`: the residuals of Eq. 20a, 72,
20c, detection by Eq. 22, isolation by Eq. 26-30, and the sensor checks that
suppress detection while a sensor fault is flagged). Inputs are measurements
and estimates only, never ``/truth/*``. A sensor fault is WARN on
``/diagnostics`` and told in ``/observer/status`` (whose level stays the
ICD's: WARN = contact).

Parameters: ``observer.*`` (config/observer.yaml), ``robot.*``, ``actuators.*``,
``plant.*`` (the tick), ``stale_ticks``.
"""
from __future__ import annotations

from nodes.process import main as run_main
from nodes.stage_node import StageNode
from nodes.transport import LocalBus


class ObserverNode(StageNode):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("observer", bus, **node_options)


def main(args=None) -> int:
    return run_main(ObserverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
