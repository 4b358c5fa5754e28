"""The graph's stages in one loop: no DDS, no messages, the same code as the nodes.

Each stage is built from the same parameter files its node gets
(``tools/graph.py``) and called in the graph's order; the payloads pass from
stage to stage by topic, as ``nodes/wiring.py`` says (an input marked
``previous`` gets the tick before's). Tick by tick, as the lockstep graph
computes: the plant's truth at tick k, the sensors, both estimators, the
observer, the controller and the allocator at k, then the plant steps to k+1
under the allocator's commands. What the nodes add (DDS, watchdogs, the
real-time clock) is not here.

This is the benchmark's compute floor (``bench/graph.py``), the campaigns' run
and the scenario tests' (``tests/test_scenarios_loop.py``).
"""
from __future__ import annotations

import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import yaml

from msgs_py.codecs import topic_codecs
from nodes.wiring import WIRING, checked
from sim_bridge.config import CONFIG_DIR, ConfigError, Fields, MissingSection
from sim_bridge.health import HealthLog
from sim_bridge.schema import ActuatorsConfig
from tools.graph import GRAPH

#: The order a lockstep tick runs the stages in (the plant apart: it steps the tick).
ORDER = ("sensors", "attitude_ekf", "velocity_kf", "observer", "controller", "allocator",
         "scene")


def ros_parameters(path: Path) -> list[tuple[str, dict]]:
    """(node key, ros__parameters) of a ROS parameter file."""
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read file ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: expected a ROS parameter file")
    return [(key, body["ros__parameters"]) for key, body in doc.items()
            if isinstance(body, dict) and isinstance(body.get("ros__parameters"), dict)]


def scenario_section(doc: dict) -> dict:
    """The ``scenario`` mapping of a scenario file's document (under any node key)."""
    return next(body["ros__parameters"]["scenario"] for body in doc.values()
                if isinstance(body, dict) and "scenario" in body.get("ros__parameters", {}))


def applies_to(key: str, node: str) -> bool:
    """Does a parameter file's node key give its parameters to graph node ``node`` (in any
    namespace: ``/**``, ``/**/node``; in the default one: ``node``, ``/node``)?"""
    return key in ("/**", f"/**/{node}", node, f"/{node}")


def node_sections(node: str, files: list[Path]) -> Callable[[str], Fields]:
    """The config sections node ``node`` gets from these parameter files, as ROS gives them
    (:func:`applies_to`); a section in a later file replaces an earlier one."""
    found: dict[str, Fields] = {}
    for path in files:
        for key, params in ros_parameters(path):
            if applies_to(key, node):
                for name, value in params.items():
                    found[name] = Fields(value, str(path), name)

    def section(name: str) -> Fields:
        if name not in found:
            raise MissingSection(f"node '{node}': no '{name}' section in "
                              f"{', '.join(str(f) for f in files)}")
        return found[name]
    return section


@dataclass
class LoopRun:
    """What a run gives: the stages (their state at the end), their health logs, timing."""

    stages: dict[str, Any]
    health: dict[str, HealthLog]
    ticks: int = 0
    wall_s: float = 0.0
    cost_s: dict[str, float] = field(default_factory=dict)   # by stage, summed over the run


class Loop:
    """Builds the stages of a scenario; :meth:`run` runs it to its end."""

    def __init__(self, scenario: str | Path, config_dir: Path = CONFIG_DIR,
                 numerics: str | None = None):
        specs = {s.name: s for s in GRAPH}
        self.stages: dict[str, Any] = {}
        self.health: dict[str, HealthLog] = {}
        for name, wiring in WIRING.items():
            files = [config_dir / f for f in specs[name].params] + [Path(scenario)]
            self.health[name] = HealthLog(names=wiring.input_names())
            self.stages[name] = wiring.stage.from_config(node_sections(name, files),
                                                         self.health[name], numerics)
        self.plant = self.stages["plant"]
        #: the stages that run on some ticks only (the scene), by their ``runs_at``
        self.runs_at = {name: stage.runs_at for name, stage in self.stages.items()
                      if hasattr(stage, "runs_at")}
        self.codecs = topic_codecs(ActuatorsConfig.from_fields(
            node_sections("plant", [config_dir / f for f in specs["plant"].params])("actuators")))

    def run(self, on_tick: Callable[[int, dict[str, Any]], None] | None = None,
            timed: bool = False) -> LoopRun:
        """Run to the scenario's end. ``on_tick(ns, payloads)`` sees every tick's payloads by
        topic; ``timed`` sums each stage's wall time (perf_counter)."""
        plant, sim = self.plant, self.plant.sim
        clock = time.perf_counter
        cost = dict.fromkeys(("plant",) + ORDER, 0.0)
        commands = WIRING["plant"].inputs
        previous: dict[str, Any] = {}
        # (name, wiring, stage, health, runs_at or None) in ORDER, looked up once
        order = [(name, WIRING[name], self.stages[name], self.health[name],
                  self.runs_at.get(name)) for name in ORDER]
        t_start = clock()
        current = WIRING["plant"].by_topic(plant.outputs())
        while True:
            ns = sim.stamp_ns
            checks: dict = {}          # this tick's payload checks, for every reader
            for name, wiring, stage, health, runs_at in order:
                if runs_at is not None and not runs_at(ns):
                    continue                  # not one of its ticks: its node takes nothing
                t0 = clock() if timed else 0.0
                inputs = wiring.make_inputs(current, previous, self.codecs, health, checks)
                current.update(wiring.by_topic(stage.step(ns, inputs)))
                if timed:
                    cost[name] += clock() - t0
            if on_tick is not None:
                on_tick(ns, current)
            if sim.finished:
                break
            t0 = clock() if timed else 0.0
            for port in commands:
                plant.command(port.field, checked(port, current, self.codecs, self.health["plant"],
                                                  checks))
            plant.step()
            plant.report(sim.stamp_ns)
            previous, current = current, WIRING["plant"].by_topic(plant.outputs())
            if timed:
                cost["plant"] += clock() - t0
        return LoopRun(self.stages, self.health, sim.tick, clock() - t_start, cost)


@contextmanager
def document_loop(doc: dict, config_dir: Path = CONFIG_DIR,
                  numerics: str | None = None) -> Iterator[Loop]:
    """A :class:`Loop` of ``doc``, a scenario file's document as edited in memory (the seed, the
    duration, a node's section added under its key), written to a temporary file for it."""
    with tempfile.TemporaryDirectory(prefix="freeflyer-loop-") as tmp:
        path = Path(tmp) / "scenario.yaml"
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        yield Loop(path, config_dir, numerics)
