"""A node's config sections from its parameters (``--ros-args --params-file config/robot.yaml``)."""
from __future__ import annotations

from pathlib import Path

from rclpy.node import Node

from sim_bridge.config import (CONFIG_DIR, Fields, MissingSection, load_section,
                               section_from_parameters)


def config_section(node: Node, section: str, default_file: str | Path | None = None) -> Fields:
    """The ``section.*`` parameters of ``node`` as validated :class:`Fields`.

    Without any such parameter, reads ``default_file`` (default:
    ``config/<section>.yaml``) and logs that it did; ``default_file=""`` makes
    the section mandatory (:class:`MissingSection` without it).
    """
    params = {name: p.value for name, p in node.get_parameters_by_prefix(section).items()}
    if params:
        return section_from_parameters({f"{section}.{k}": v for k, v in params.items()},
                                       section, f"node '{node.get_name()}' parameters")
    if default_file == "":
        raise MissingSection(f"node '{node.get_name()}': no '{section}.*' parameters; pass its "
                          f"file with --ros-args --params-file")
    path = Path(default_file) if default_file else CONFIG_DIR / f"{section}.yaml"
    node.get_logger().info(f"no '{section}.*' parameters: using {path}")
    return load_section(path, section)
