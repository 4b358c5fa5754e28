"""Bags: a rosbag2-compatible MCAP writer and the reading helpers of the tools.

No rclpy at import (``info`` and ``recover`` stay fast); :func:`iter_messages`
imports ``rclpy.serialization`` when it is first used.

What a bag holds (as rosbag2's MCAP storage plugin writes it, Jazzy)
--------------------------------------------------------------------
* Profile ``ros2``. One Schema per type: name ``pkg/msg/Type``, encoding
  ``ros2msg``, data = the root ``.msg`` text followed, for each dependency
  (depth first, sorted, each once), by ``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n"``
  and its ``.msg`` text: rosbag2's ``LocalMessageDefinitionSource`` rule
  (``.idl`` fallback with ``IDL:`` and encoding ``ros2idl``).
* One Channel per topic: message encoding ``cdr``; metadata
  ``offered_qos_profiles`` (the publishers' QoS, YAML as rosbag2 version 9
  serializes it) and ``topic_type_hash`` (``RIHS01_...``).
* Messages: log time and publish time as given by the caller (the recorder:
  simulation time and the DDS source timestamp), sequence = the publication
  sequence number.
* Chunks: zstd (level 1, mcap's "Default") or lz4 compressed, with their CRC,
  each followed by its Message Index records. A chunk is closed when it holds
  ``chunk_size`` bytes (default 1 MiB uncompressed) or when its first message
  is ``chunk_period`` wall seconds old (default 1 s; :meth:`BagWriter.flush_if_due`),
  and written and flushed to the OS at once: a writer killed with SIGKILL
  loses at most the open chunk. Schema and Channel records are written (and
  flushed) to the data section when a topic is added, so even a killed bag
  with no complete chunk names its topics.
* At :meth:`BagWriter.close`: the ``rosbag2`` Metadata record
  (``serialized_metadata``: rosbag2 BagMetadata YAML, version 9), Data End,
  the summary (Schemas, Channels, Statistics, Chunk Indexes, Metadata Index,
  Summary Offsets), the Footer with the summary CRC. A rosbag2 directory also
  gets its ``metadata.yaml``.

Layout: a path ending in ``.mcap`` is one file; any other path ``P`` is a
rosbag2 directory ``P/`` holding ``P/<basename>_0.mcap`` and ``P/metadata.yaml``.

Reading
-------
:func:`read_info` (``freeflyer info``), :func:`iter_raw` (serialized messages),
:func:`iter_messages` (deserialized ROS messages with their log times),
:func:`recover` (``freeflyer bag recover``). All read what is readable: a
truncated file (recorder killed) is read up to its last complete chunk and the
problem is reported (``BagInfo.problem``), never raised; a path that is not a
bag raises :class:`BagError` with a one-line message.
"""
from __future__ import annotations

import heapq
import json
import mmap
import os
import re
import struct
import sys
import time
import zlib
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Sequence

from msgs_py import introspect

MAGIC = b"\x89MCAP0\r\n"
PROFILE = "ros2"
LIBRARY = "freeflyer-recorder"
ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
DEFAULT_CHUNK_SIZE = 1 << 20      # [bytes] uncompressed (rosbag2's mcap default is 768 KiB)
DEFAULT_CHUNK_PERIOD = 1.0        # [s wall] oldest message of an open chunk
ZSTD_LEVEL = 1                    # mcap CompressionLevel::Default
DELIMITER = "=" * 80 + "\n"
INFINITE_NS = 9_223_372_036_854_775_807   # RMW_DURATION_INFINITE

# Record opcodes (MCAP specification).
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT = 0x06, 0x07, 0x08, 0x09
OP_ATTACHMENT_INDEX, OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX = 0x0A, 0x0B, 0x0C, 0x0D
OP_SUMMARY_OFFSET, OP_DATA_END = 0x0E, 0x0F

_REC = struct.Struct("<BQ")                  # opcode, length
_MSG_HEAD = struct.Struct("<BQHIQQ")         # record head + channel, sequence, log, publish
_MSG_BODY = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQI")         # start, end, uncompressed size, crc
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_TIME_LE, _TIME_BE = struct.Struct("<iI"), struct.Struct(">iI")
_FOOTER_LEN = 9 + 20 + 8                      # footer record + magic


class BagError(Exception):
    """The path is not a readable bag (one-line message, no traceback needed)."""


# ================================================================ definitions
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


def _interface_file(package: str, filename: str) -> Path | None:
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
    path = _interface_file(package, f"{name}.{fmt}")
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
    path = _interface_file(m.group(1), f"{m.group(2)}.json")
    if path is None:
        return ""
    try:
        hashes = json.loads(path.read_text())["type_hashes"]
        full = f"{m.group(1)}/msg/{m.group(2)}"
        return next(h["hash_string"] for h in hashes if h["type_name"] == full)
    except (ValueError, KeyError, StopIteration):
        return ""


_installed_type_hash = type_hash


def message_class(type_name: str):
    """The Python message class of ``pkg/msg/Type`` (imports the package); BagError if unknown."""
    try:
        return introspect.message_class(type_name)
    except ValueError as exc:
        raise BagError(str(exc)) from None


def leading_stamp(msg_class) -> str | None:
    """Where a message type keeps its simulation time, readable from bytes 4..12
    of its CDR payload without decoding (:func:`cdr_stamp_ns`):

    * ``"header"``: the first field is a ``std_msgs/Header`` (the ICD: every
      data topic's ``header.stamp`` is simulation time);
    * ``"clock"``: ``rosgraph_msgs/Clock``, the simulation time itself;
    * None otherwise. A leading ``builtin_interfaces/Time`` of other types
      (``rcl_interfaces/Log``, ``ParameterEvent``) is the publishing node's
      clock, wall time for the plant, so it is not used.
    """
    if msg_class.__module__.startswith("rosgraph_msgs.") and msg_class.__name__ == "Clock":
        return "clock"
    fields = msg_class.get_fields_and_field_types()
    if fields and next(iter(fields.values())) == "std_msgs/Header":
        return "header"
    return None


def cdr_stamp_ns(data) -> int:
    """The leading builtin_interfaces/Time of a serialized message (CDR, either
    byte order), in ns, without decoding it."""
    unpack = _TIME_LE.unpack_from if data[1] & 1 else _TIME_BE.unpack_from
    sec, nanosec = unpack(data, 4)
    return sec * 1_000_000_000 + nanosec


# ======================================================================== QoS
def _policy_name(value) -> str:
    name = getattr(value, "name", None)
    if name is None:
        return str(value).lower()
    return name.lower()


def _duration_dict(value) -> dict:
    """``{sec, nsec}`` of an rclpy Duration (or ns); infinite (or negative) is RMW's infinite."""
    if isinstance(value, dict):
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    ns = int(getattr(value, "nanoseconds", value))
    if ns < 0 or ns > INFINITE_NS:
        ns = INFINITE_NS
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_dict(profile) -> dict:
    """One offered QoS profile as rosbag2 (metadata version 9) serializes it.

    Accepts an rclpy ``QoSProfile`` (as in ``TopicEndpointInfo.qos_profile``)
    or an already serialized dict. Policies are lower-case names
    (``keep_last``, ``reliable``, ``unknown`` ...); durations ``{sec, nsec}``
    with RMW_DURATION_INFINITE = 9223372036 s 854775807 ns.
    """
    if isinstance(profile, dict):
        return dict(profile)
    return {
        "history": _policy_name(profile.history),
        "depth": int(profile.depth),
        "reliability": _policy_name(profile.reliability),
        "durability": _policy_name(profile.durability),
        "deadline": _duration_dict(profile.deadline),
        "lifespan": _duration_dict(profile.lifespan),
        "liveliness": _policy_name(profile.liveliness),
        "liveliness_lease_duration": _duration_dict(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


# ----------------------------------------------------- YAML (yaml-cpp's layout)
_PLAIN = re.compile(r"[A-Za-z_/][A-Za-z0-9_./-]*")
_YAML_WORDS = {"true", "false", "null", "yes", "no", "on", "off", "y", "n", "~"}


def _scalar(v) -> str:
    if v is None:
        return "~"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, dict):
        return "{}"
    if isinstance(v, list):
        return "[]"
    s = str(v)
    if _PLAIN.fullmatch(s) and s.lower() not in _YAML_WORDS:
        return s
    return json.dumps(s)


def _yaml_lines(obj, indent: int) -> list[str]:
    pad = " " * indent
    if isinstance(obj, dict) and obj:
        lines = []
        for k, v in obj.items():
            if isinstance(v, (dict, list)) and v:
                lines.append(f"{pad}{k}:")
                lines += _yaml_lines(v, indent + 2)
            else:
                lines.append(f"{pad}{k}: {_scalar(v)}")
        return lines
    if isinstance(obj, list) and obj:
        lines = []
        for item in obj:
            sub = _yaml_lines(item, indent + 2)
            lines.append(f"{pad}- {sub[0][indent + 2:]}")
            lines += sub[1:]
        return lines
    return [pad + _scalar(obj)]


def to_yaml(obj) -> str:
    """Block YAML as yaml-cpp's ``YAML::Dump`` lays it out (no trailing newline)."""
    return "\n".join(_yaml_lines(obj, 0))


def qos_yaml(profiles: Iterable) -> str:
    """The ``offered_qos_profiles`` channel metadata value."""
    return to_yaml([qos_dict(p) for p in profiles])


def _parse_qos_yaml(text: str) -> list[dict]:
    if not text:
        return []
    import yaml
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return []
    return value if isinstance(value, list) else []


# ===================================================================== layout
@dataclass(frozen=True)
class BagLayout:
    """Where a bag's files are: one ``.mcap`` file, or a rosbag2 directory."""
    root: Path                 # the .mcap file or the directory
    mcap: Path                 # the (first) .mcap file
    metadata_yaml: Path | None # rosbag2 directory only

    @property
    def is_directory(self) -> bool:
        return self.metadata_yaml is not None


def layout_for_writing(path: str | Path) -> BagLayout:
    path = Path(path)
    if path.suffix == ".mcap":
        return BagLayout(path, path, None)
    name = path.resolve().name
    return BagLayout(path, path / f"{name}_0.mcap", path / "metadata.yaml")


def bag_files(path: str | Path) -> list[Path]:
    """The MCAP files of a bag: the file itself, or a rosbag2 directory's files in order."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_file():
        return [path]
    files: list[Path] = []
    meta = path / "metadata.yaml"
    if meta.is_file():
        try:
            import yaml
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            files = [path / Path(p).name for p in info.get("relative_file_paths", [])]
            files = [f for f in files if f.is_file()]
        except Exception:   # a broken metadata.yaml: fall back to the files present
            files = []
    if not files:
        files = sorted(path.glob("*.mcap"), key=_split_index)
    if not files:
        raise BagError(f"{path}: not a bag (no .mcap file in the directory)")
    return files


def _split_index(p: Path):
    m = re.search(r"_(\d+)\.mcap$", p.name)
    return (int(m.group(1)) if m else -1, p.name)


# ===================================================================== writer
def _str(s: str) -> bytes:
    b = s.encode()
    return _U32.pack(len(b)) + b


def _map(d: dict[str, str]) -> bytes:
    body = b"".join(_str(k) + _str(v) for k, v in d.items())
    return _U32.pack(len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return _REC.pack(op, len(body)) + body


@dataclass
class _Topic:
    channel_id: int
    topic: str
    type_name: str
    serialization: str
    offered_qos: list[dict]
    type_hash: str
    count: int = 0


@dataclass
class WriteSummary:
    path: Path
    message_count: int
    topic_counts: dict[str, int]
    chunk_count: int
    start_ns: int
    end_ns: int
    bytes: int


class BagWriter:
    """Writes a rosbag2-compatible MCAP bag (see the module docstring).

    ``write()`` is the hot path: it appends one Message record to the open
    chunk (no decoding, no per-message allocation beyond the record bytes).
    """

    def __init__(self, path: str | Path, compression: str = "zstd",
                 chunk_size: int = DEFAULT_CHUNK_SIZE, chunk_period: float = DEFAULT_CHUNK_PERIOD,
                 overwrite: bool = False, library: str = LIBRARY,
                 custom_data: dict[str, str] | None = None):
        if compression not in ("zstd", "lz4", "none", ""):
            raise ValueError(f"compression must be zstd, lz4 or none, got {compression!r}")
        if chunk_size < 1024:
            raise ValueError(f"chunk_size must be >= 1024 bytes, got {chunk_size}")
        self.layout = layout_for_writing(path)
        self._prepare(overwrite)
        self.compression = "" if compression in ("none", "") else compression
        if self.compression == "zstd":
            import zstandard
            self._compress = zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress
        elif self.compression == "lz4":
            import lz4.frame
            self._compress = lz4.frame.compress
        else:
            self._compress = bytes
        self.chunk_size = int(chunk_size)
        self.chunk_period = float(chunk_period)
        self.custom_data = dict(custom_data or {})
        self._file = open(self.layout.mcap, "wb")
        self._pos = 0
        self._schemas: dict[str, int] = {}               # type -> schema id
        self._schema_records: list[bytes] = []
        self._channel_records: list[bytes] = []
        self.topics: dict[int, _Topic] = {}
        self._by_name: dict[str, _Topic] = {}
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self.message_count = 0
        self.start_ns: int | None = None
        self.end_ns = 0
        self._new_chunk()
        self._emit(MAGIC + _record(OP_HEADER, _str(PROFILE) + _str(library)))
        self._file.flush()
        self.file_name = self.layout.mcap.name     # as named in the rosbag2 metadata
        self.closed = False

    def _prepare(self, overwrite: bool) -> None:
        lay = self.layout
        if lay.is_directory:
            if lay.root.exists() and (not lay.root.is_dir() or any(lay.root.iterdir())):
                if not overwrite:
                    raise BagError(f"{lay.root}: already exists (choose another bag name)")
                for f in (lay.mcap, lay.metadata_yaml):
                    if f.exists():
                        f.unlink()
            lay.root.mkdir(parents=True, exist_ok=True)
        else:
            if lay.mcap.exists() and not overwrite:
                raise BagError(f"{lay.mcap}: already exists (choose another bag name)")
            lay.mcap.parent.mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------ low level
    def _emit(self, data: bytes) -> None:
        self._file.write(data)
        self._pos += len(data)

    def _new_chunk(self) -> None:
        self._buf = bytearray()
        self._index: dict[int, array] = {}
        self._chunk_start = 0
        self._chunk_end = 0
        self._chunk_opened = 0.0

    # ---------------------------------------------------------------- topics
    def add_topic(self, topic: str, type_name: str, offered_qos: Sequence = (),
                  type_hash: str | None = None, serialization: str = "cdr",
                  definition: MessageDefinition | None = None) -> int:
        """Declare a topic (Schema once per type, one Channel); returns its channel id.

        ``offered_qos``: the publishers' QoS profiles (rclpy ``QoSProfile`` or
        :func:`qos_dict` dicts); ``type_hash``: ``RIHS01_...`` as the publishers
        report it (None: the installed type description's, see :func:`type_hash`).
        """
        if type_hash is None:
            type_hash = _installed_type_hash(type_name)
        if topic in self._by_name:
            return self._by_name[topic].channel_id
        schema_id = self._schemas.get(type_name)
        out = b""
        if schema_id is None:
            d = definition or message_definition(type_name)
            schema_id = len(self._schemas) + 1
            self._schemas[type_name] = schema_id
            data = d.text.encode()
            rec = _record(OP_SCHEMA, _U16.pack(schema_id) + _str(type_name) + _str(d.encoding)
                          + _U32.pack(len(data)) + data)
            self._schema_records.append(rec)
            out += rec
        channel_id = len(self.topics) + 1
        qos = [qos_dict(p) for p in offered_qos]
        meta = {"offered_qos_profiles": to_yaml(qos) if qos else "",
                "topic_type_hash": type_hash}
        rec = _record(OP_CHANNEL, _U16.pack(channel_id) + _U16.pack(schema_id) + _str(topic)
                      + _str(serialization) + _map(meta))
        self._channel_records.append(rec)
        self._emit(out + rec)
        self._file.flush()
        t = _Topic(channel_id, topic, type_name, serialization, qos, type_hash)
        self.topics[channel_id] = t
        self._by_name[topic] = t
        return channel_id

    # -------------------------------------------------------------- messages
    def write(self, channel_id: int, log_time: int, data, publish_time: int = 0,
              sequence: int = 0) -> None:
        """Append one serialized message (``data``: CDR bytes) to the open chunk."""
        buf = self._buf
        offset = len(buf)
        if offset == 0:
            self._chunk_start = self._chunk_end = log_time
            self._chunk_opened = time.monotonic()
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        buf += _MSG_HEAD.pack(OP_MESSAGE, 22 + len(data), channel_id, sequence & 0xFFFFFFFF,
                              log_time, publish_time)
        buf += data
        idx = self._index.get(channel_id)
        if idx is None:
            idx = self._index[channel_id] = array("Q")
        idx.append(log_time)
        idx.append(offset)
        self.topics[channel_id].count += 1
        if len(buf) >= self.chunk_size:
            self._finish_chunk()

    def flush_if_due(self, now: float | None = None) -> bool:
        """Close the open chunk if its first message is ``chunk_period`` s old."""
        if self._buf and ((now if now is not None else time.monotonic())
                          - self._chunk_opened >= self.chunk_period):
            self._finish_chunk()
            return True
        return False

    def flush(self) -> None:
        """Close the open chunk now (if it holds anything)."""
        if self._buf:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        buf = self._buf
        start, end = self._chunk_start, self._chunk_end
        crc = zlib.crc32(buf)
        compressed = self._compress(buf)
        comp = self.compression.encode()
        body_head = _CHUNK_HEAD.pack(start, end, len(buf), crc) + _U32.pack(len(comp)) + comp \
            + _U64.pack(len(compressed))
        chunk_offset = self._pos
        chunk_len = 9 + len(body_head) + len(compressed)
        parts = [_REC.pack(OP_CHUNK, len(body_head) + len(compressed)), body_head, compressed]
        index_offsets = []
        pos = chunk_offset + chunk_len
        n = 0
        for ch in sorted(self._index):
            idx = self._index[ch]
            times = idx[0::2]
            n += len(times)
            if any(times[i] > times[i + 1] for i in range(len(times) - 1)):
                pairs = sorted(zip(times, idx[1::2]))
                idx = array("Q", [v for pair in pairs for v in pair])
            entries = idx.tobytes() if sys.byteorder == "little" else _swap(idx)
            body = _U16.pack(ch) + _U32.pack(len(entries)) + entries
            rec = _REC.pack(OP_MESSAGE_INDEX, len(body)) + body
            index_offsets.append((ch, pos))
            parts.append(rec)
            pos += len(rec)
        blob = b"".join(parts)
        self._emit(blob)
        self._file.flush()
        offsets = b"".join(_U16.pack(ch) + _U64.pack(off) for ch, off in index_offsets)
        self._chunk_indexes.append(_record(OP_CHUNK_INDEX, struct.pack(
            "<QQQQ", start, end, chunk_offset, chunk_len) + _U32.pack(len(offsets)) + offsets
            + _U64.pack(pos - chunk_offset - chunk_len) + _U32.pack(len(comp)) + comp
            + struct.pack("<QQ", len(compressed), len(buf))))
        self.message_count += n
        if self.start_ns is None or start < self.start_ns:
            self.start_ns = start
        if end > self.end_ns:
            self.end_ns = end
        self._new_chunk()

    # ----------------------------------------------------------------- close
    def rosbag2_metadata(self) -> dict:
        """rosbag2 BagMetadata (version 9) of what has been written."""
        start = self.start_ns or 0
        duration = max(0, self.end_ns - start) if self.message_count else 0
        name = self.file_name
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self.message_count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.topic, "type": t.type_name,
                                    "serialization_format": t.serialization,
                                    "offered_qos_profiles": t.offered_qos,
                                    "type_description_hash": t.type_hash},
                 "message_count": t.count}
                for t in self.topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [name],
            "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration},
                       "message_count": self.message_count}],
            "custom_data": self.custom_data or None,
            "ros_distro": ROS_DISTRO,
        }

    @property
    def chunk_count(self) -> int:
        """Chunks written so far (the open one not counted)."""
        return len(self._chunk_indexes)

    @property
    def bytes_written(self) -> int:
        return self._pos

    def close(self) -> WriteSummary:
        """Finalize: last chunk, rosbag2 metadata, summary with indexes, footer."""
        if self.closed:
            return self._summary
        self.flush()
        meta = self.rosbag2_metadata()
        offset = self._pos
        rec = _record(OP_METADATA, _str("rosbag2") + _map({"serialized_metadata": to_yaml(meta)}))
        self._emit(rec)
        self._metadata_indexes.append(_record(
            OP_METADATA_INDEX, _U64.pack(offset) + _U64.pack(len(rec)) + _str("rosbag2")))
        self._emit(_record(OP_DATA_END, _U32.pack(0)))
        summary_start = self._pos
        groups: list[tuple[int, list[bytes]]] = [
            (OP_SCHEMA, self._schema_records), (OP_CHANNEL, self._channel_records)]
        counts = b"".join(_U16.pack(t.channel_id) + _U64.pack(t.count)
                          for t in self.topics.values())
        stats = struct.pack("<QHIIIIQQ", self.message_count, len(self._schemas), len(self.topics),
                            0, 1, len(self._chunk_indexes), self.start_ns or 0, self.end_ns) \
            + _U32.pack(len(counts)) + counts
        groups += [(OP_STATISTICS, [_record(OP_STATISTICS, stats)]),
                   (OP_CHUNK_INDEX, self._chunk_indexes),
                   (OP_METADATA_INDEX, self._metadata_indexes)]
        summary = bytearray()
        offsets = []
        for op, records in groups:
            if not records:
                continue
            group = b"".join(records)
            offsets.append(_record(OP_SUMMARY_OFFSET, struct.pack(
                "<BQQ", op, summary_start + len(summary), len(group))))
            summary += group
        summary_offset_start = summary_start + len(summary)
        for o in offsets:
            summary += o
        footer_head = _REC.pack(OP_FOOTER, 20) + _U64.pack(summary_start) \
            + _U64.pack(summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._emit(bytes(summary) + footer_head + _U32.pack(crc) + MAGIC)
        self._file.close()
        if self.layout.metadata_yaml is not None:
            write_metadata_yaml(self.layout.metadata_yaml, meta)
        self.closed = True
        self._summary = WriteSummary(self.layout.root, self.message_count,
                                     {t.topic: t.count for t in self.topics.values()},
                                     len(self._chunk_indexes), self.start_ns or 0, self.end_ns,
                                     self._pos)
        return self._summary

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _swap(idx: array) -> bytes:
    copy = array("Q", idx)
    copy.byteswap()
    return copy.tobytes()


def write_metadata_yaml(path: Path, meta: dict) -> None:
    """``metadata.yaml`` of a rosbag2 directory (atomically replaced)."""
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(to_yaml({"rosbag2_bagfile_information": meta}) + "\n")
    tmp.replace(path)


# ===================================================================== reader
@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class ChunkRef:
    """A chunk (or a message record outside chunks) of the data section."""
    offset: int                 # of the record
    end: int                    # end of the record
    start_ns: int
    end_ns: int
    compression: str
    channels: set[int] | None   # from the indexes; None if unknown


def _read_str(buf, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    return bytes(buf[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def _read_map(buf, pos: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    pos += 4
    out = {}
    while pos < end:
        k, pos = _read_str(buf, pos)
        v, pos = _read_str(buf, pos)
        out[k] = v
    return out, end


def _parse_schema(body) -> Schema:
    (sid,) = _U16.unpack_from(body, 0)
    name, pos = _read_str(body, 2)
    enc, pos = _read_str(body, pos)
    (n,) = _U32.unpack_from(body, pos)
    return Schema(sid, name, enc, bytes(body[pos + 4:pos + 4 + n]))


def _parse_channel(body) -> Channel:
    cid, sid = struct.unpack_from("<HH", body, 0)
    topic, pos = _read_str(body, 4)
    enc, pos = _read_str(body, pos)
    meta, _ = _read_map(body, pos)
    return Channel(cid, sid, topic, enc, meta)


def _parse_statistics(body) -> dict:
    (count, n_schemas, n_channels, _n_att, n_meta, n_chunks, t0, t1) = \
        struct.unpack_from("<QHIIIIQQ", body, 0)
    (n,) = _U32.unpack_from(body, 42)
    per = {}
    for i in range(46, 46 + n, 10):
        ch, c = struct.unpack_from("<HQ", body, i)
        per[ch] = c
    return {"message_count": count, "schema_count": n_schemas, "channel_count": n_channels,
            "chunk_count": n_chunks, "metadata_count": n_meta, "start": t0, "end": t1,
            "channel_message_counts": per}


def _parse_chunk_index(body) -> ChunkRef:
    t0, t1, offset, length = struct.unpack_from("<QQQQ", body, 0)
    (n,) = _U32.unpack_from(body, 32)
    channels = {_U16.unpack_from(body, 36 + i)[0] for i in range(0, n, 10)}
    comp, _ = _read_str(body, 36 + n + 8)
    return ChunkRef(offset, offset + length, t0, t1, comp, channels)


class _Corrupt(Exception):
    pass


_OPNAMES = {OP_SCHEMA: "Schema", OP_CHANNEL: "Channel", OP_MESSAGE: "Message",
            OP_CHUNK: "Chunk", OP_MESSAGE_INDEX: "Message Index", OP_METADATA: "Metadata",
            OP_ATTACHMENT: "Attachment"}


class McapFile:
    """One MCAP file, memory mapped: header, summary (if the file is complete),
    and a scan of the data section that stops at the first damaged byte.

    ``problem`` is None for a complete file, else one line saying what is
    missing (truncation, CRC ...); everything before it stays readable.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            self._fh = open(self.path, "rb")
        except OSError as exc:
            raise BagError(f"{self.path}: {(exc.strerror or str(exc)).lower()}") from None
        self.size = os.fstat(self._fh.fileno()).st_size
        if self.size < len(MAGIC) or self._fh.read(len(MAGIC)) != MAGIC:
            self._fh.close()
            raise BagError(f"{self.path}: not an MCAP file (no MCAP magic at its start)")
        self.buf = mmap.mmap(self._fh.fileno(), 0, access=mmap.ACCESS_READ)
        self.profile = self.library = ""
        self.problem: str | None = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.statistics: dict | None = None
        self.chunk_index: list[ChunkRef] | None = None     # from the summary
        self.metadata_index: list[tuple[int, int, str]] = []
        self.has_summary = False
        self.data_start = self.data_end = self.size
        self._records: list[tuple[int, int, int]] | None = None
        self._chunks: list[ChunkRef] | None = None
        self._metadata: dict[str, dict[str, str]] | None = None
        if self._read_header():
            self._read_summary()

    def close(self) -> None:
        self.buf.close()
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------ structure
    def _read_header(self) -> bool:
        buf = self.buf
        if self.size < 17:
            self.problem = "truncated MCAP file: cut inside its header record"
            return False
        op, length = _REC.unpack_from(buf, 8)
        if op != OP_HEADER or 17 + length > self.size:
            self.problem = ("truncated MCAP file: cut inside its header record" if op == OP_HEADER
                            else "not a valid MCAP file: no header record after the magic")
            return False
        try:
            self.profile, pos = _read_str(buf, 17)
            self.library, _ = _read_str(buf, pos)
        except (struct.error, UnicodeDecodeError):
            self.problem = "not a valid MCAP file: malformed header record"
            return False
        self.data_start = 17 + length
        return True

    def _read_summary(self) -> None:
        buf, size = self.buf, self.size
        if size < self.data_start + _FOOTER_LEN or buf[size - 8:size] != MAGIC:
            return
        foot = size - _FOOTER_LEN
        op, length = _REC.unpack_from(buf, foot)
        if op != OP_FOOTER or length != 20:
            return
        summary_start, _offsets, crc = struct.unpack_from("<QQI", buf, foot + 9)
        if summary_start == 0:          # valid footer, no summary section
            self.has_summary = True
            self.data_end = foot
            return
        if not self.data_start <= summary_start <= foot:
            return
        if crc and zlib.crc32(buf[foot:foot + 25], zlib.crc32(buf[summary_start:foot])) != crc:
            self.problem = "summary CRC mismatch (summary ignored)"
            return
        schemas, channels, chunks, metas, stats = {}, {}, [], [], None
        pos = summary_start
        try:
            while pos < foot:
                op, length = _REC.unpack_from(buf, pos)
                body = buf[pos + 9:pos + 9 + length]
                if op == OP_SCHEMA:
                    s = _parse_schema(body)
                    schemas[s.id] = s
                elif op == OP_CHANNEL:
                    c = _parse_channel(body)
                    channels[c.id] = c
                elif op == OP_STATISTICS:
                    stats = _parse_statistics(body)
                elif op == OP_CHUNK_INDEX:
                    chunks.append(_parse_chunk_index(body))
                elif op == OP_METADATA_INDEX:
                    off, n = struct.unpack_from("<QQ", body, 0)
                    metas.append((off, n, _read_str(body, 16)[0]))
                pos += 9 + length
        except (struct.error, UnicodeDecodeError):
            self.problem = "corrupt summary section (ignored)"
            return
        self.schemas, self.channels, self.statistics = schemas, channels, stats
        self.chunk_index = sorted(chunks, key=lambda c: c.offset)
        self.metadata_index = metas
        self.has_summary = True
        self.data_end = summary_start

    def records(self) -> list[tuple[int, int, int]]:
        """Data-section records (opcode, body start, body end), up to the first problem."""
        if self._records is not None:
            return self._records
        buf, end, pos = self.buf, self.data_end, self.data_start
        out: list[tuple[int, int, int]] = []
        complete = self.has_summary
        while pos < end:
            if pos + 9 > end:
                self._truncated(pos, "a record header")
                break
            op, length = _REC.unpack_from(buf, pos)
            body_end = pos + 9 + length
            if body_end > end:
                self._truncated(pos, f"a {_OPNAMES.get(op, f'0x{op:02x}')} record")
                break
            if op in (OP_DATA_END, OP_FOOTER):
                complete = True
                if not self.has_summary and self.problem is None:
                    self.problem = ("truncated MCAP file: cut after its data section (every "
                                    "message is there; no summary or footer)")
                break
            out.append((op, pos + 9, body_end))
            pos = body_end
        if not complete and self.problem is None and self.data_start < self.size:
            self.problem = (f"truncated MCAP file: no summary or footer (the data ends at byte "
                            f"{pos} of {self.size})")
        self._records = out
        return out

    def _truncated(self, pos: int, what: str) -> None:
        if self.problem is None:
            self.problem = (f"truncated MCAP file: cut inside {what} at byte {pos} of "
                            f"{self.size}, no summary")

    def chunks(self) -> list[ChunkRef]:
        """The chunks (and lone message records) in file order; reads the data
        section's Schema, Channel and Metadata records on the way."""
        if self._chunks is not None:
            return self._chunks
        buf = self.buf
        indexed = {c.offset: c for c in self.chunk_index or ()}
        chunks: list[ChunkRef] = []
        metadata: dict[str, dict[str, str]] = {}
        for op, start, end in self.records():
            try:
                if op == OP_CHUNK:
                    ref = indexed.get(start - 9)
                    if ref is None:
                        t0, t1 = struct.unpack_from("<QQ", buf, start)
                        ref = ChunkRef(start - 9, end, t0, t1, _read_str(buf, start + 28)[0], None)
                    chunks.append(ref)
                elif op == OP_MESSAGE_INDEX and chunks and chunks[-1].offset not in indexed:
                    if chunks[-1].channels is None:
                        chunks[-1].channels = set()
                    chunks[-1].channels.add(_U16.unpack_from(buf, start)[0])
                elif op == OP_MESSAGE:
                    t = _U64.unpack_from(buf, start + 6)[0]
                    chunks.append(ChunkRef(start - 9, end, t, t, "",
                                           {_U16.unpack_from(buf, start)[0]}))
                elif op == OP_SCHEMA:
                    s = _parse_schema(buf[start:end])
                    self.schemas.setdefault(s.id, s)
                elif op == OP_CHANNEL:
                    c = _parse_channel(buf[start:end])
                    self.channels.setdefault(c.id, c)
                elif op == OP_METADATA:
                    name, pos = _read_str(buf, start)
                    metadata[name], _ = _read_map(buf, pos)
            except (struct.error, UnicodeDecodeError):
                if self.problem is None:
                    self.problem = f"malformed {_OPNAMES.get(op, 'record')} at byte {start - 9}"
                break
        self._chunks = chunks
        if self._metadata is None:
            self._metadata = metadata
        return chunks

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (from the summary's index when there is one)."""
        if self._metadata is None:
            if self.has_summary:
                out = {}
                for off, _n, name in self.metadata_index:
                    try:
                        nm, pos = _read_str(self.buf, off + 9)
                        out[nm], _ = _read_map(self.buf, pos)
                    except (struct.error, UnicodeDecodeError):
                        continue
                self._metadata = out
            else:
                self.chunks()
        return self._metadata or {}

    def chunk_records(self, ref: ChunkRef):
        """The uncompressed records of a chunk (or a lone message record).

        Raises :class:`_Corrupt` if it does not decompress or fails its CRC.
        """
        buf = self.buf
        if buf[ref.offset] == OP_MESSAGE:
            return buf[ref.offset:ref.end]
        start = ref.offset + 9
        size, crc = struct.unpack_from("<QI", buf, start + 16)
        comp, pos = _read_str(buf, start + 28)
        (n,) = _U64.unpack_from(buf, pos)
        data = buf[pos + 8:pos + 8 + n]
        try:
            if comp == "":
                raw = data
            elif comp == "zstd":
                import zstandard
                raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
            elif comp == "lz4":
                import lz4.frame
                raw = lz4.frame.decompress(data)
            else:
                raise _Corrupt(f"chunk at byte {ref.offset}: unsupported compression {comp!r}")
        except _Corrupt:
            raise
        except Exception as exc:
            raise _Corrupt(f"chunk at byte {ref.offset} does not decompress ({exc})") from None
        if len(raw) != size:
            raise _Corrupt(f"chunk at byte {ref.offset}: {len(raw)} bytes, expected {size}")
        if crc and zlib.crc32(raw) != crc:
            raise _Corrupt(f"chunk at byte {ref.offset}: CRC mismatch")
        return raw

    def messages(self, ref: ChunkRef) -> list[tuple[int, int, int, int, bytes]]:
        """(channel, sequence, log time, publish time, data) of a chunk's messages;
        its Schema and Channel records are registered on the way."""
        records = self.chunk_records(ref)
        try:
            return list(_iter_records(records, self.schemas, self.channels))
        except (struct.error, UnicodeDecodeError):
            raise _Corrupt(f"chunk at byte {ref.offset}: malformed records") from None


def _iter_records(records, schemas: dict, channels: dict):
    pos, n = 0, len(records)
    unpack_rec, unpack_msg = _REC.unpack_from, _MSG_BODY.unpack_from
    while pos + 9 <= n:
        op, length = unpack_rec(records, pos)
        start, end = pos + 9, pos + 9 + length
        if end > n:
            raise _Corrupt("a record overruns its chunk")
        if op == OP_MESSAGE:
            ch, seq, t, pt = unpack_msg(records, start)
            yield ch, seq, t, pt, records[start + 22:end]
        elif op == OP_SCHEMA:
            s = _parse_schema(records[start:end])
            schemas.setdefault(s.id, s)
        elif op == OP_CHANNEL:
            c = _parse_channel(records[start:end])
            channels.setdefault(c.id, c)
        pos = end


# ----------------------------------------------------------------- messages
@dataclass(frozen=True)
class RawMessage:
    topic: str
    type_name: str
    log_time: int        # [ns] simulation time in our bags
    publish_time: int    # [ns] DDS source timestamp (wall clock) in our bags
    sequence: int
    data: bytes          # CDR


@dataclass(frozen=True)
class BagMessage:
    topic: str
    log_time: int        # [ns]
    msg: object          # the deserialized ROS message
    publish_time: int    # [ns]


def iter_raw(path: str | Path, topics: Iterable[str] | None = None,
             order: str = "log_time", problems: list[str] | None = None) -> Iterator[RawMessage]:
    """Serialized messages of ``topics`` (default: all), in log-time order
    (``order="log_time"``, ties in file order) or in file order (``"file"``).

    A truncated or damaged file is read up to its last readable chunk; what
    went wrong is appended to ``problems`` (one line per file) when given.
    """
    if order not in ("log_time", "file"):
        raise ValueError(f"order must be 'log_time' or 'file', got {order!r}")
    wanted = set(topics) if topics is not None else None
    for f in bag_files(path):
        with McapFile(f) as mf:
            yield from _iter_file(mf, wanted, order == "log_time", problems)


def _iter_file(mf: McapFile, wanted, ordered: bool, problems) -> Iterator[RawMessage]:
    chunks = mf.chunks()
    # Messages earlier than every later chunk's start can be released (exact log-time order).
    later_min = [1 << 64] * (len(chunks) + 1)
    for i in range(len(chunks) - 1, -1, -1):
        later_min[i] = min(later_min[i + 1], chunks[i].start_ns)
    heap: list = []
    serial = 0
    keep: dict[int, tuple[str, str] | None] = {}    # channel -> (topic, type) or None
    problem = None

    def describe(ch: int):
        c = mf.channels.get(ch)
        if c is None or (wanted is not None and c.topic not in wanted):
            return None
        s = mf.schemas.get(c.schema_id)
        return c.topic, s.name if s else ""

    for i, ref in enumerate(chunks):
        if ordered:
            while heap and heap[0][0] < later_min[i]:
                yield heapq.heappop(heap)[2]
        if wanted is not None and ref.channels is not None and \
                all(ch in mf.channels for ch in ref.channels) and \
                not any(mf.channels[ch].topic in wanted for ch in ref.channels):
            continue
        try:
            msgs = mf.messages(ref)
        except _Corrupt as exc:
            problem = f"{exc}; read up to there"
            break
        for ch, seq, t, pt, data in msgs:
            if ch not in keep:
                keep[ch] = describe(ch)
            desc = keep[ch]
            if desc is None:
                continue
            m = RawMessage(desc[0], desc[1], t, pt, seq, bytes(data))
            if ordered:
                heapq.heappush(heap, (t, serial, m))
                serial += 1
            else:
                yield m
    while heap:
        yield heapq.heappop(heap)[2]
    if problems is not None and (problem or mf.problem):
        problems.append(f"{mf.path}: {problem or mf.problem}")


def iter_messages(path: str | Path, topics: Iterable[str] | None = None,
                  order: str = "log_time", problems: list[str] | None = None
                  ) -> Iterator[BagMessage]:
    """Deserialized ROS messages of ``topics`` with their log times (see :func:`iter_raw`)."""
    from rclpy.serialization import deserialize_message
    classes: dict[str, type] = {}
    for raw in iter_raw(path, topics, order, problems):
        cls = classes.get(raw.type_name)
        if cls is None:
            cls = classes[raw.type_name] = message_class(raw.type_name)
        yield BagMessage(raw.topic, raw.log_time, deserialize_message(raw.data, cls),
                         raw.publish_time)


def read_topics(path: str | Path, topics: Iterable[str],
                problems: list[str] | None = None) -> dict[str, list[BagMessage]]:
    """Every message of each of ``topics``, by topic, in log-time order."""
    out: dict[str, list[BagMessage]] = {t: [] for t in topics}
    for m in iter_messages(path, out, problems=problems):
        out[m.topic].append(m)
    return out


# ----------------------------------------------------------------------- info
@dataclass
class TopicInfo:
    name: str
    type_name: str
    count: int
    serialization: str
    offered_qos: list[dict] = field(default_factory=list)
    type_hash: str = ""


@dataclass
class BagInfo:
    path: Path
    files: list[Path]
    size: int                      # [bytes]
    profile: str
    library: str
    ros_distro: str
    compression: str
    chunk_count: int
    message_count: int
    start_ns: int
    end_ns: int
    topics: list[TopicInfo]
    problem: str | None = None     # None: every file is complete and readable

    @property
    def duration_ns(self) -> int:
        return max(0, self.end_ns - self.start_ns) if self.message_count else 0


def _file_counts(mf: McapFile) -> tuple:
    """(per-channel counts, first log time, last log time, chunk count, compressions,
    problem) of one file: from its Statistics record, else by reading its chunks."""
    if mf.has_summary and mf.statistics is not None:
        st = mf.statistics
        comps = {c.compression for c in mf.chunk_index or ()}
        t0, t1 = (st["start"], st["end"]) if st["message_count"] else (None, None)
        return dict(st["channel_message_counts"]), t0, t1, st["chunk_count"], comps, None
    counts: dict[int, int] = {}
    t0 = t1 = None
    n_chunks, comps, problem = 0, set(), None
    for ref in mf.chunks():
        try:
            msgs = mf.messages(ref)
        except _Corrupt as exc:
            problem = f"{exc}; read up to there"
            break
        if mf.buf[ref.offset] == OP_CHUNK:
            n_chunks += 1
            comps.add(ref.compression)
        for ch, _seq, t, _pt, _data in msgs:
            counts[ch] = counts.get(ch, 0) + 1
            t0 = t if t0 is None or t < t0 else t0
            t1 = t if t1 is None or t > t1 else t1
    return counts, t0, t1, n_chunks, comps, problem or mf.problem


def read_info(path: str | Path) -> BagInfo:
    """What ``freeflyer info`` prints: from the summary when the file has one,
    else from a scan of its readable chunks (``problem`` then says why)."""
    files = bag_files(path)
    topics: dict[str, TopicInfo] = {}
    total, start, end, chunks, size = 0, None, 0, 0, 0
    problems: list[str] = []
    compressions: set[str] = set()
    profile = library = distro = ""
    for f in files:
        with McapFile(f) as mf:
            size += mf.size
            profile, library = profile or mf.profile, library or mf.library
            counts, t0, t1, n_chunks, comps, problem = _file_counts(mf)
            if not mf.has_summary:
                mf.chunks()
            if problem:
                problems.append(f"{f}: {problem}")
            chunks += n_chunks
            compressions |= comps
            serialized = mf.metadata().get("rosbag2", {}).get("serialized_metadata", "")
            m = re.search(r"^ros_distro:\s*(\S+)", serialized, re.MULTILINE)
            distro = distro or (m.group(1).strip('"') if m else "")
            for ch, c in sorted(mf.channels.items()):
                s = mf.schemas.get(c.schema_id)
                t = topics.get(c.topic)
                if t is None:
                    t = topics[c.topic] = TopicInfo(
                        c.topic, s.name if s else "", 0, c.message_encoding,
                        _parse_qos_yaml(c.metadata.get("offered_qos_profiles", "")),
                        c.metadata.get("topic_type_hash", ""))
                t.count += counts.get(ch, 0)
            total += sum(counts.values())
            if t0 is not None:
                start = t0 if start is None else min(start, t0)
                end = max(end, t1)
    return BagInfo(Path(path), files, size, profile, library, distro,
                   ", ".join(sorted(c or "none" for c in compressions)) or "-", chunks, total,
                   start or 0, end, list(topics.values()),
                   "; ".join(problems) if problems else None)


def _fmt_size(n: float) -> str:
    if n < 1024:
        return f"{int(n)} B"
    for unit in ("KiB", "MiB", "GiB"):
        n /= 1024
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}"
    return f"{n:.1f} GiB"


def _fmt_time(ns: int) -> str:
    s = f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"
    if ns >= 100_000_000 * 1_000_000_000:        # a wall-clock time (after 1973)
        stamp = time.strftime("%b %d %Y %H:%M:%S", time.gmtime(ns // 1_000_000_000))
        return f"{stamp}.{ns % 1_000_000_000:09d} UTC ({s})"
    return f"{s} s"


def format_info(info: BagInfo) -> str:
    """``ros2 bag info``-like text (times are the log times: simulation time in our bags)."""
    lines = [
        f"Files:             {', '.join(str(f) for f in info.files)}",
        f"Bag size:          {_fmt_size(info.size)}",
        f"Storage id:        mcap (profile {info.profile or '?'}, written by "
        f"{info.library or '?'})",
        f"ROS Distro:        {info.ros_distro or '-'}",
        f"Duration:          {info.duration_ns // 1_000_000_000}."
        f"{info.duration_ns % 1_000_000_000:09d}s",
        f"Start:             {_fmt_time(info.start_ns)}",
        f"End:               {_fmt_time(info.end_ns)}",
        f"Messages:          {info.message_count}",
        f"Chunks:            {info.chunk_count} ({info.compression})",
    ]
    width = max((len(t.name) for t in info.topics), default=0)
    twidth = max((len(t.type_name) for t in info.topics), default=0)
    head = "Topic information: "
    for i, t in enumerate(info.topics):
        lines.append(f"{head if i == 0 else ' ' * len(head)}Topic: {t.name:<{width}} | "
                     f"Type: {t.type_name:<{twidth}} | Count: {t.count} | "
                     f"Serialization Format: {t.serialization}")
    if not info.topics:
        lines.append(f"{head}(none)")
    return "\n".join(lines)


# -------------------------------------------------------------------- recover
@dataclass
class RecoverReport:
    source: Path
    output: Path
    message_count: int
    chunk_count: int
    topic_count: int
    skipped: int          # messages whose Channel record was never found
    problem: str | None   # what the source lacked, or where reading stopped


def recover(path: str | Path, out: str | Path | None = None,
            compression: str = "zstd") -> RecoverReport:
    """Rewrite a bag (typically a killed recorder's) with its summary and indexes.

    Every readable chunk is read in file order and its messages written again
    by :class:`BagWriter`, with the Schemas and Channels (and their QoS and
    type-hash metadata) as they were; the rosbag2 metadata is regenerated
    from the real counts, and a rosbag2 directory gets its ``metadata.yaml``.
    ``out`` (a ``.mcap`` file or a directory, as for the recorder) defaults to
    the bag itself, replaced atomically once the new file is complete.
    """
    src_root = Path(path)
    files = bag_files(path)
    if len(files) != 1:
        raise BagError(f"{path}: recover handles a bag of one .mcap file, found {len(files)}")
    src = files[0]
    in_place = out is None or Path(out).resolve() in (src_root.resolve(), src.resolve())
    with McapFile(src) as mf:
        target = src.with_name(src.stem + ".recovering.mcap") if in_place else Path(out)
        writer = BagWriter(target, compression=compression, overwrite=in_place,
                           library=mf.library or LIBRARY)
        if in_place:
            writer.file_name = src.name
        ch_map: dict[int, int] = {}
        chunks = mf.chunks()
        skipped, problem = 0, mf.problem

        def channel(ch: int) -> int | None:
            c = mf.channels.get(ch)
            s = mf.schemas.get(c.schema_id) if c else None
            if c is None or s is None:
                return None
            return writer.add_topic(
                c.topic, s.name, _parse_qos_yaml(c.metadata.get("offered_qos_profiles", "")),
                c.metadata.get("topic_type_hash", ""), c.message_encoding,
                MessageDefinition(s.name, s.encoding, s.data.decode(errors="replace")))

        try:
            for ref in chunks:
                try:
                    msgs = mf.messages(ref)
                except _Corrupt as exc:
                    problem = f"{exc}; read up to there"
                    break
                for ch, seq, t, pt, data in msgs:
                    new = ch_map.get(ch)
                    if new is None:
                        new = channel(ch)
                        if new is None:
                            skipped += 1
                            continue
                        ch_map[ch] = new
                    writer.write(new, t, data, pt, seq)
            for ch in sorted(mf.channels):        # declared topics without a message
                if ch not in ch_map and (new := channel(ch)) is not None:
                    ch_map[ch] = new
        finally:
            summary = writer.close()
    if in_place:
        target.replace(src)
        if src_root.is_dir():
            write_metadata_yaml(src_root / "metadata.yaml", writer.rosbag2_metadata())
    return RecoverReport(src_root, src_root if in_place else Path(out), summary.message_count,
                         summary.chunk_count, len(writer.topics), skipped, problem)
