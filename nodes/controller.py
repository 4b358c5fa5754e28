"""Controller node (``freeflyer-controller``): the mode-switching controller of Sect. V.

Each tick it takes the encoders, the attitude and velocity estimates and the
observer's outputs, and publishes the decoupled control inputs on
``/control/generalized_forces``, its set points on ``/control/setpoint`` and,
on every change, ``/control/mode`` (transient local)
(:class:`flight.stages.controller.ControllerStage`: NOMINAL, REACTION, HOLD,
and SAFE on any fault, left only on request once the inputs are healthy).
``/control/mode_request`` (std_msgs/String: NOMINAL, HOLD, SAFE) asks for a
mode. Once its inputs are stale (``stale_ticks``, nodes/health.py) the node
answers every clock tick itself, SAFE with zero commands, so that the
lockstep goes on.

Parameters: ``controller.*`` (config/controller.yaml), ``robot.*``,
``actuators.*``, ``plant.*`` (the tick), ``scenario.*`` (its ``controller``
section: initial mode, reaction on/off, manoeuvre), ``stale_ticks``.
"""
from __future__ import annotations

from std_msgs.msg import String

from msgs_py import topics as T
from nodes.process import main as run_main
from nodes.stage_node import AnsweringNode
from nodes.transport import LocalBus


class ControllerNode(AnsweringNode):
    def __init__(self, bus: LocalBus | None = None, **node_options):
        super().__init__("controller", bus, **node_options)
        self.pub_mode = self.create_publisher(T.CONTROL_MODE.type, T.CONTROL_MODE.relative,
                                              T.CONTROL_MODE.qos)
        self.create_subscription(T.CONTROL_MODE_REQUEST.type, T.CONTROL_MODE_REQUEST.relative,
                                 self._on_request, T.CONTROL_MODE_REQUEST.qos)
        self._publish_mode()

    def publish(self, ns: int, outputs, send: bool = True) -> None:
        super().publish(ns, outputs, send)
        if outputs.mode is not None:
            self._publish_mode()

    def answer_stale(self, ns: int):
        return self.stage.stale(ns)

    def _on_request(self, msg: String) -> None:
        wanted = msg.data if isinstance(msg.data, str) else ""
        if self.stage.request(wanted, inputs_stale=self.watchdog.stale):
            self._publish_mode()

    def _publish_mode(self) -> None:
        self.pub_mode.publish(String(data=self.stage.mode))


def main(args=None) -> int:
    return run_main(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
