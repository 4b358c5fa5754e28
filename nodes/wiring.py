"""The data flow of the graph, once: which stage field each topic feeds and fills.

Each node of the graph runs one stage (:mod:`sim_bridge.stages`,
:mod:`flight.stages`): its inputs are the fields of the stage's input
dataclass, each fed by one catalog topic (``previous``: the value of the tick
before, the command held over the step), its outputs the fields of the
stage's output dataclass, each published on one topic, in field order. The
nodes subscribe and publish from this table, the one-loop runner
(``tools/loop.py``: compute floor, campaigns, scenario tests) hands the
payloads from stage to stage by it, and the containers' buses carry what it
says each container produces.

The stages are named by ``module:class`` and imported when first used, so a
process imports only the stages it runs (the simulator container never loads
the flight stages' filterpy and scipy, about a second of start-up).
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, fields
from functools import cache, cached_property
from typing import Any

from msgs_py import topics as T
from sim_bridge.health import HealthLog, InputError


@dataclass(frozen=True)
class Port:
    field: str              # the stage's input or output field
    topic: T.Topic
    previous: bool = False  # an input taken one tick later (the value held over the step)

    @cached_property
    def key(self) -> tuple[str, bool]:
        """(topic name, previous): what a tick's checks are kept by (:func:`checked`)."""
        return self.topic.name, self.previous


@cache
def _resolve(path: str) -> type:
    """The class a ``module:class`` path names (imported on first use)."""
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class Wiring:
    stage_path: str         # module:class with from_config(section, health, numerics), step(ns, inputs)
    inputs_path: str | None     # module:class of the stage's input dataclass (None: the plant)
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]

    @property
    def stage(self) -> type:
        return _resolve(self.stage_path)

    @cached_property
    def inputs_type(self) -> type | None:
        """The stage's input dataclass, resolved once (the one-loop runner builds one for
        every stage and tick)."""
        return None if self.inputs_path is None else _resolve(self.inputs_path)

    def input_names(self) -> dict[str, str]:
        """Field -> topic name: what the stage's health log calls its inputs."""
        return {p.field: p.topic.name for p in self.inputs}

    def make_inputs(self, current: dict[str, Any], previous: dict[str, Any],
                    codecs: dict[str, Any], health: HealthLog, cache: dict | None = None):
        """The stage's inputs from this tick's and the last tick's payloads, by topic name,
        each checked as its node would decode it (``Codec.check``: an unusable one is
        rejected and counted, and None; None too where a topic has none). ``cache``: the
        checks of this tick so far, shared by the stages that read a topic."""
        return self.inputs_type(**{p.field: checked(p, previous if p.previous else current,
                                                     codecs, health, cache)
                                   for p in self.inputs})

    def by_topic(self, outputs) -> dict[str, Any]:
        """A stage's outputs by topic name (the ones it gives this tick: not None)."""
        out = {}
        for field, name in self._output_names:
            value = getattr(outputs, field)
            if value is not None:
                out[name] = value
        return out

    @cached_property
    def _output_names(self) -> tuple[tuple[str, str], ...]:
        """(field, topic name) of the outputs, made once (by_topic runs every stage and tick)."""
        return tuple((p.field, p.topic.name) for p in self.outputs)


def checked(port: Port, payloads: dict[str, Any], codecs: dict[str, Any], health: HealthLog,
            cache: dict | None = None):
    """``port``'s payload as its node would decode it (``Codec.check``: an unusable one is
    rejected, counted and None; None too where the topic has none). ``cache`` keeps each
    check's result (the payload or the InputError) for the other readers of the tick:
    the check is pure, each reader still counts its own rejection."""
    key = port.key
    name = key[0]
    payload = payloads.get(name)
    if payload is None:
        return None
    result = cache.get(key) if cache is not None else None
    if result is None:
        try:
            result = codecs[name].check(payload, name)
        except InputError as exc:
            result = exc
        if cache is not None:
            cache[key] = result
    if isinstance(result, InputError):
        health.reject(port.field, result)
        return None
    return result


def _ports(*pairs, previous: tuple[str, ...] = ()) -> tuple[Port, ...]:
    return tuple(Port(f, t, f in previous) for f, t in pairs)


WIRING: dict[str, Wiring] = {
    "plant": Wiring("sim_bridge.stages:PlantStage", None, _ports(
        ("thrusters", T.ACTUATORS_THRUSTERS), ("vscmg", T.ACTUATORS_VSCMG),
        ("joint_torques", T.ACTUATORS_JOINT_TORQUES), ("gripper", T.CONTROL_GRIPPER)), _ports(
        ("base_odom", T.TRUTH_BASE_ODOM), ("base_accel", T.TRUTH_BASE_ACCEL),
        ("joint_states", T.TRUTH_JOINT_STATES), ("vscmg", T.TRUTH_VSCMG),
        ("wrist_wrench", T.TRUTH_WRIST_WRENCH), ("clock", T.CLOCK),
        ("com", T.TRUTH_COM), ("contact", T.TRUTH_CONTACT),
        ("contact_point", T.TRUTH_CONTACT_POINT), ("thrusters", T.TRUTH_THRUSTERS))),
    "sensors": Wiring("sim_bridge.stages:SensorsStage", "sim_bridge.stages:SensorsInputs", _ports(
        ("base_odom", T.TRUTH_BASE_ODOM), ("base_accel", T.TRUTH_BASE_ACCEL),
        ("joint_states", T.TRUTH_JOINT_STATES), ("vscmg", T.TRUTH_VSCMG),
        ("wrist_wrench", T.TRUTH_WRIST_WRENCH)), _ports(
        ("star_tracker", T.SENSORS_STAR_TRACKER), ("imu", T.SENSORS_IMU),
        ("camera", T.SENSORS_CAMERA), ("joint_states", T.SENSORS_JOINT_STATES),
        ("vscmg", T.SENSORS_VSCMG), ("wrist_wrench", T.SENSORS_WRIST_WRENCH))),
    "attitude_ekf": Wiring("flight.stages.estimators:AttitudeEKFStage",
                           "flight.stages.estimators:AttitudeEKFInputs", _ports(
        ("imu", T.SENSORS_IMU), ("star_tracker", T.SENSORS_STAR_TRACKER)), _ports(
        ("angular_velocity", T.ESTIMATION_ANGULAR_VELOCITY),
        ("attitude", T.ESTIMATION_ATTITUDE))),
    "velocity_kf": Wiring("flight.stages.estimators:VelocityKFStage",
                          "flight.stages.estimators:VelocityKFInputs", _ports(
        ("imu", T.SENSORS_IMU), ("angular_velocity", T.ESTIMATION_ANGULAR_VELOCITY),
        ("camera", T.SENSORS_CAMERA), previous=("angular_velocity",)), _ports(
        ("base_twist", T.ESTIMATION_BASE_TWIST),
        ("target_position", T.ESTIMATION_TARGET_POSITION))),
    "observer": Wiring("flight.stages.observer:ObserverStage",
                       "flight.stages.observer:ObserverStageInputs", _ports(
        ("joints", T.SENSORS_JOINT_STATES), ("vscmg", T.SENSORS_VSCMG),
        ("attitude", T.ESTIMATION_ATTITUDE), ("twist", T.ESTIMATION_BASE_TWIST),
        ("base_wrench", T.ACTUATORS_BASE_WRENCH), ("thrusters", T.ACTUATORS_THRUSTERS),
        ("wrist_wrench", T.SENSORS_WRIST_WRENCH), previous=("base_wrench", "thrusters")), _ports(
        ("status", T.OBSERVER_STATUS), ("contact", T.OBSERVER_CONTACT),
        ("residual_joints", T.OBSERVER_RESIDUAL_JOINTS),
        ("residual_momentum", T.OBSERVER_RESIDUAL_MOMENTUM),
        ("residual_force", T.OBSERVER_RESIDUAL_FORCE),
        ("contact_point", T.OBSERVER_CONTACT_POINT))),
    "controller": Wiring("flight.stages.controller:ControllerStage",
                         "flight.stages.controller:ControllerStageInputs", _ports(
        ("joints", T.SENSORS_JOINT_STATES), ("attitude", T.ESTIMATION_ATTITUDE),
        ("twist", T.ESTIMATION_BASE_TWIST), ("target_position", T.ESTIMATION_TARGET_POSITION),
        ("status", T.OBSERVER_STATUS), ("contact", T.OBSERVER_CONTACT),
        ("residual_joints", T.OBSERVER_RESIDUAL_JOINTS)), _ports(
        ("generalized_forces", T.CONTROL_GENERALIZED_FORCES),
        ("setpoint", T.CONTROL_SETPOINT), ("mode", T.CONTROL_MODE),
        ("gripper", T.CONTROL_GRIPPER))),
    "allocator": Wiring("flight.stages.allocator:AllocatorStage",
                        "flight.stages.allocator:AllocatorInputs", _ports(
        ("generalized_forces", T.CONTROL_GENERALIZED_FORCES),
        ("joints", T.SENSORS_JOINT_STATES), ("attitude", T.ESTIMATION_ATTITUDE),
        ("twist", T.ESTIMATION_BASE_TWIST), ("vscmg", T.SENSORS_VSCMG)), _ports(
        ("thrusters", T.ACTUATORS_THRUSTERS), ("vscmg", T.ACTUATORS_VSCMG),
        ("joint_torques", T.ACTUATORS_JOINT_TORQUES), ("base_wrench", T.ACTUATORS_BASE_WRENCH))),
    # The flight software's outputs as of the tick before: the scene of tick k is drawn
    # once the plant's truth of k is in, while the flight software computes k (never waited
    # for: no stage takes the markers).
    "scene": Wiring("sim_bridge.scene:SceneStage", "sim_bridge.scene:SceneInputs", _ports(
        ("base_odom", T.TRUTH_BASE_ODOM), ("joint_states", T.TRUTH_JOINT_STATES),
        ("com", T.TRUTH_COM), ("contact", T.TRUTH_CONTACT),
        ("contact_point", T.TRUTH_CONTACT_POINT), ("estimated_contact", T.OBSERVER_CONTACT),
        ("estimated_point", T.OBSERVER_CONTACT_POINT), ("setpoint", T.CONTROL_SETPOINT),
        previous=("estimated_contact", "estimated_point", "setpoint")), _ports(
        ("markers", T.SCENE_MARKERS))),
}


def check_wiring() -> None:
    """Every port names a field of its stage's dataclass, and every input field has a port."""
    for name, w in WIRING.items():
        if w.inputs_type is not None:
            declared = {f.name for f in fields(w.inputs_type)}
            wired = {p.field for p in w.inputs}
            if declared != wired:
                raise AssertionError(f"{name}: inputs {sorted(declared ^ wired)} not wired")
