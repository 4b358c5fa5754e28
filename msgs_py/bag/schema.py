"""The schema rosbag2 writes for a message type, and its RIHS01 type hash.

No library does this: rosbag2's ``LocalMessageDefinitionSource`` finds the
``.msg`` file of a type through the ament index and appends, for each
dependency (depth first, sorted, each once), ``"\n" + "=" * 80 + "\nMSG: pkg/Type\n"``
and its ``.msg`` text (``.idl`` fallback with ``IDL:`` and encoding ``ros2idl``).
The type hash is read from the installed type description (``Type.json``).
Both are read from the files of the installed interface packages: the venv's
wheels, or a sourced ROS install (``AMENT_PREFIX_PATH``).
"""
from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from msgs_py.bag.layout import BagError

DELIMITER = "=" * 80 + "\n"


@dataclass(frozen=True)
class MessageDefinition:
    type_name: str   # pkg/msg/Type
    encoding: str    # ros2msg | ros2idl
    text: str


_PACKAGE_TYPE = re.compile(r"^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$")
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_IDL_INCLUDE = re.compile(r"""(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)""")
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
               "int32", "uint32", "int64", "uint64", "string"}
_definition_cache: dict[str, MessageDefinition] = {}


def _prefixes() -> list[Path]:
    """Install prefixes to search, as the ament index does; the venv's own prefix last."""
    env = os.environ.get("AMENT_PREFIX_PATH", "")
    out = [Path(p) for p in env.split(os.pathsep) if p]
    for p in (Path(sys.prefix), Path(sys.base_prefix)):
        if p not in out:
            out.append(p)
    return out


def _index_entries(package: str) -> Iterator[tuple[Path, str]]:
    """(install prefix, content) of the ament index resource ``rosidl_interfaces`` of
    ``package``: through ament_index_python when AMENT_PREFIX_PATH is set (a sourced
    ROS install), else read from the prefixes of :func:`_prefixes` (the venv's wheels)."""
    try:
        from ament_index_python.resources import get_resource
        content, prefix = get_resource("rosidl_interfaces", package)
        yield Path(prefix), content
    except (ImportError, LookupError, OSError, ValueError):
        pass
    for prefix in _prefixes():
        resource = prefix / "share" / "ament_index" / "resource_index" / "rosidl_interfaces" \
            / package
        if resource.is_file():
            yield prefix, resource.read_text()


def interface_file(package: str, filename: str) -> Path | None:
    """``share/<package>/<relative path>`` of an interface file (``Type.msg``,
    ``Type.idl``, ``Type.json``) as rosbag2 finds it; None if there is none."""
    for prefix, content in _index_entries(package):
        for line in content.splitlines():
            if line and Path(line).name == filename:
                path = prefix / "share" / package / line
                if path.is_file():
                    return path
        direct = prefix / "share" / package / "msg" / filename
        if direct.is_file():
            return direct
    return None


def _load_spec(type_name: str, fmt: str, text_cache: dict) -> tuple[str, list[str]]:
    key = (type_name, fmt)
    if key in text_cache:
        return text_cache[key]
    m = _PACKAGE_TYPE.match(type_name)
    if not m:
        raise BagError(f"message type name {type_name!r} not understood")
    package, name = m.groups()
    path = interface_file(package, f"{name}.{fmt}")
    if path is None:
        raise FileNotFoundError(type_name)
    text = path.read_text()
    if fmt == "msg":
        deps = set()
        for t in _MSG_FIELD_TYPE.findall(text):
            if t in _PRIMITIVES:
                continue
            deps.add(t if "/" in t else f"{package}/{t}")
    else:
        deps = set(_IDL_INCLUDE.findall(text))
    text_cache[key] = (text, sorted(deps))
    return text_cache[key]


def message_definition(type_name: str) -> MessageDefinition:
    """The schema rosbag2 writes for ``type_name`` (``pkg/msg/Type``).

    The root ``.msg`` text comes first, without delimiter; each dependency
    found by rosbag2's field-type regex follows once, depth first in sorted
    order, after a line of 80 ``=`` and ``MSG: pkg/Type``. A type without
    ``.msg`` falls back to its ``.idl`` (``IDL:`` delimiters, ``ros2idl``).
    """
    if type_name in _definition_cache:
        return _definition_cache[type_name]
    texts: dict = {}

    def full_text(fmt: str, root_delimited: bool) -> str:
        seen: set[str] = set()
        tag = "MSG: " if fmt == "msg" else "IDL: "

        def append(name: str, depth: int) -> str:
            if depth <= 0:
                raise BagError(f"max recursion depth resolving the definition of {type_name}")
            text, deps = _load_spec(name, fmt, texts)
            out = text
            for dep in deps:
                if dep not in seen:
                    seen.add(dep)
                    out += "\n" + DELIMITER + tag + dep + "\n" + append(dep, depth - 1)
            return out

        head = DELIMITER + tag + type_name + "\n" if root_delimited else ""
        return head + append(type_name, 50)

    try:
        definition = MessageDefinition(type_name, "ros2msg", full_text("msg", False))
    except FileNotFoundError:
        try:
            definition = MessageDefinition(type_name, "ros2idl", full_text("idl", True))
        except FileNotFoundError as exc:
            raise BagError(f"no .msg or .idl definition found for {exc} "
                           f"(needed by {type_name})") from None
    _definition_cache[type_name] = definition
    return definition


def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` type hash of ``pkg/msg/Type`` from its installed type
    description (``share/pkg/msg/Type.json``); "" if there is none."""
    m = _PACKAGE_TYPE.match(type_name)
    if not m:
        return ""
    path = interface_file(m.group(1), f"{m.group(2)}.json")
    if path is None:
        return ""
    try:
        hashes = json.loads(path.read_text())["type_hashes"]
        full = f"{m.group(1)}/msg/{m.group(2)}"
        return next(h["hash_string"] for h in hashes if h["type_name"] == full)
    except (ValueError, KeyError, StopIteration):
        return ""
