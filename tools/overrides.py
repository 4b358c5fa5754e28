"""Parameter overrides of ``freeflyer launch``: checked before anything starts, then given to
their nodes in every deployment.

* ``-p NODE:PARAM:=VALUE`` (as ``ros2 run ... -p``, with the node in front): one
  parameter of one graph node, e.g. ``-p observer:observer.gains.k_f:=8.0``; the
  value is YAML, as rcl reads it (``3`` an integer, ``3.0`` a float, ``true``,
  ``[0.5, 0.5, 0.5]``, text).
* ``--params-file NODE=FILE``: a ROS parameter file for one node: the
  parameters under its ``/**``, ``/**/NODE``, ``NODE`` or ``/NODE`` keys.
* ``--set SECTION.FIELD=VALUE``: a parameter of every node that reads the section,
  e.g. ``--set scenario.seed=3`` (the scenario file is every node's).

:func:`check` applies them, in the order given, to the parameters each node gets from
its files (``tools/graph.py``, as ROS merges them: parameter by parameter, the
later file winning) and builds the node's stage from the result, as the node will:
an unknown node, a parameter of a section the node does not read, a field the
section does not have (with a "did you mean") or a bad type or value stops the
launch with a one-line :class:`~sim_bridge.config.ConfigError` naming the
command-line argument (or the file) and the dotted field. A float parameter given
as an integer (``k_f:=8``) is taken as a float, as its file has it.

:func:`write` puts them into one parameter file that the launcher passes last to
each process, keyed by the node's fully qualified name (``/robot2/observer``;
``/**`` for ``--set``): a node alone in its process and a node in a container
(which reads the keys of its own name only) get exactly their own.
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterable, Sequence

import yaml

from msgs_py import names
from sim_bridge.config import ConfigError, section_from_parameters
from tools.graph import GRAPH, NodeSpec
from tools.loop import applies_to, ros_parameters

EVERY_NODE = "/**"
#: Node parameters outside a config section: the watchdog's (nodes/health.py), on the nodes
#: that have one (all on sim time, the plant apart).
NODE_PARAMETERS = ("stale_ticks",)


@dataclass(frozen=True)
class Override:
    node: str        # a graph node's name, or EVERY_NODE (--set)
    name: str        # dotted parameter name: observer.gains.k_f
    value: Any
    source: str      # the command-line argument, or the file it comes from


def _value(text: str, source: str) -> Any:
    try:
        return yaml.safe_load(text) if text.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: the value is not YAML ({exc.problem})") from None


def parse_param(arg: str) -> Override:
    """``-p NODE:PARAM:=VALUE``."""
    source = f"-p {arg}"
    node, colon, rest = arg.partition(":")
    name, assign, text = rest.partition(":=")
    if not (colon and assign and node and name):
        raise ConfigError(f"{source}: expected NODE:PARAM:=VALUE, e.g. "
                          "observer:observer.gains.k_f:=8.0")
    return Override(node, name, _value(text, source), source)


def parse_set(arg: str) -> Override:
    """``--set SECTION.FIELD=VALUE``."""
    source = f"--set {arg}"
    name, assign, text = arg.partition("=")
    if not assign or "." not in name.strip(".") or ":" in name:
        raise ConfigError(f"{source}: expected SECTION.FIELD=VALUE, e.g. scenario.seed=3")
    return Override(EVERY_NODE, name, _value(text, source), source)


def read_params_file(arg: str) -> list[Override]:
    """``--params-file NODE=FILE``: every parameter the file gives node NODE, in order."""
    node, assign, path = arg.partition("=")
    if not (assign and node and path):
        raise ConfigError(f"--params-file {arg}: expected NODE=FILE, e.g. "
                          "observer=config/observer_retuned_example.yaml")
    found = [(key, params) for key, params in ros_parameters(Path(path))]
    mine = [params for key, params in found if applies_to(key, node)]
    if not mine:
        raise ConfigError(f"{path}: no parameters for node '{node}' (its keys: "
                          f"{', '.join(k for k, _ in found) or 'none'}; use /** or /**/{node})")
    return [Override(node, name, value, path) for params in mine for name, value in _flat(params)]


def _flat(params: dict, prefix: str = "") -> Iterable[tuple[str, Any]]:
    for key, value in params.items():
        if isinstance(value, dict):
            yield from _flat(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def node_parameters(spec: NodeSpec, files: Sequence[Path]) -> dict[str, tuple[Any, str]]:
    """Dotted name -> (value, file) of what node ``spec`` gets from ``files``, as ROS merges
    them (parameter by parameter, the later file winning)."""
    out: dict[str, tuple[Any, str]] = {}
    for path in files:
        for key, params in ros_parameters(Path(path)):
            if applies_to(key, spec.name):
                out.update((name, (value, str(path))) for name, value in _flat(params))
    return out


def _like(value: Any, reference: Any) -> Any:
    """``value`` as a float (or a list of floats) where the file's ``reference`` is one."""
    def floated(v, ref):
        return float(v) if isinstance(ref, float) and type(v) is int else v
    if isinstance(value, list) and isinstance(reference, list) and reference:
        return [floated(v, reference[0]) for v in value]
    return floated(value, reference)


def _unknown(o: Override, spec: NodeSpec, params: dict) -> ConfigError:
    sections = sorted({n.split(".")[0] for n in params if "." in n})
    hint = difflib.get_close_matches(o.name, sorted(params), n=1)
    return ConfigError(
        f"{o.source}: {o.name}: node '{spec.name}' has no such parameter "
        f"({'did you mean ' + repr(hint[0]) + '? ' if hint else ''}its sections: "
        f"{', '.join(sections)}{'; and ' + ', '.join(NODE_PARAMETERS) if spec.sim_time else ''})")


def check(overrides: Sequence[Override], scenario: Path, config_dir: Path) -> list[Override]:
    """The overrides, checked against every graph node they reach (module docstring) and
    with the file's number kinds; ConfigError (one line) on the first bad one."""
    specs = {s.name: s for s in GRAPH}
    for o in overrides:
        if o.node != EVERY_NODE and o.node not in specs:
            raise ConfigError(f"{o.source}: unknown node '{o.node}' (the graph's: "
                              f"{', '.join(specs)})")
    checked: dict[int, Override] = {}          # by position in ``overrides``
    for spec in GRAPH:
        mine = [(i, o) for i, o in enumerate(overrides) if o.node in (EVERY_NODE, spec.name)]
        if mine:
            params = node_parameters(spec, [config_dir / f for f in spec.params] + [scenario])
            checked.update(_apply(spec, params, mine))
    for i, o in enumerate(overrides):
        if i not in checked:                 # a --set that reached no node
            raise ConfigError(f"{o.source}: {o.name}: no node of the graph reads the section "
                              f"'{o.name.split('.')[0]}'")
    return [checked[i] for i in range(len(overrides))]


def _apply(spec: NodeSpec, params: dict, mine: Sequence[tuple[int, Override]]
           ) -> dict[int, Override]:
    """Apply ``mine`` (by position) to node ``spec``'s ``params`` and build its stage from
    them (ConfigError naming the override or the file); returns those that reach the node,
    with the file's number kinds."""
    from nodes.wiring import WIRING          # the stages: only when there are overrides
    from sim_bridge.health import HealthLog
    sections = {n.split(".")[0] for n in params if "." in n}
    applied: dict[int, Override] = {}
    for i, o in mine:
        section = o.name.split(".")[0]
        if o.node == EVERY_NODE and section not in sections:
            continue                                  # --set of a section this node lacks
        if section not in sections and not (spec.sim_time and o.name in NODE_PARAMETERS):
            raise _unknown(o, spec, params)
        if o.name in NODE_PARAMETERS and (type(o.value) is not int or o.value < 1):
            raise ConfigError(f"{o.source}: {o.name}: must be an integer >= 1, got "
                              f"{o.value!r}")
        if isinstance(o.value, dict):
            raise ConfigError(f"{o.source}: {o.name}: a mapping is not one parameter; "
                              "set its fields one by one")
        known = params.get(o.name)
        o = replace(o, value=_like(o.value, known[0]) if known else o.value)
        params[o.name] = (o.value, o.source)
        applied[i] = o
    values = {n: v for n, (v, _) in params.items()}

    def section(name: str):
        where = sorted({src for n, (_, src) in params.items() if n.startswith(name + ".")})
        return section_from_parameters(values, name, "; ".join(where) or f"node '{spec.name}'")
    wiring = WIRING[spec.name]
    try:
        wiring.stage.from_config(section, HealthLog(names=wiring.input_names()))
    except ConfigError as exc:
        raise _blame(exc, list(applied.values())) from None
    return applied


def _blame(exc: ConfigError, applied: Sequence[Override]) -> ConfigError:
    """``exc`` with the override of the field it names in front (not every source of the
    section), if it names one."""
    text = str(exc)
    for o in reversed(applied):
        at = text.find(f": {o.name}:")
        if at >= 0:
            return ConfigError(f"{o.source}{text[at:]}")
    return exc


def write(overrides: Sequence[Override], path: Path, namespace: str = names.DEFAULT) -> Path:
    """The overrides as one ROS parameter file at ``path``, keyed by node (module docstring)."""
    doc: dict[str, dict] = {}
    for o in overrides:
        key = EVERY_NODE if o.node == EVERY_NODE else names.resolve(o.node, namespace)
        doc.setdefault(key, {"ros__parameters": {}})["ros__parameters"][o.name] = o.value
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def scenario(overrides: Sequence[Override], path: Path):
    """The scenario of ``path`` as the plant gets it, ``overrides`` (checked) applied."""
    from sim_bridge.schema import ScenarioConfig
    from tools.graph import PLANT
    params = {n: v for n, (v, _) in node_parameters(PLANT, [path]).items()}
    params.update((o.name, o.value) for o in overrides if o.node in (EVERY_NODE, PLANT.name))
    return ScenarioConfig.from_fields(section_from_parameters(params, "scenario", str(path)))
