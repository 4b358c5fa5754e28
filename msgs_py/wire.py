"""The tick path's messages as bytes, built and read without rosidl objects.

Every message a node sends on the tick path is a header, a few strings fixed
by the topic (frame ids, joint names) and blocks of float64 values. A
:class:`Layout` holds the serialized bytes of such a message with its strings
and every number zero (a template), with the byte offsets of the stamp (of
each header: a marker array has one per marker) and of each block:

* :meth:`Layout.encode` copies the template and writes the stamps and the
  values in (the bytes equal :func:`msgs_py.cdr.encode` of the same message);
* :meth:`Layout.decode` reads the (first) stamp and the values out of bytes
  that have this layout (:meth:`Layout.matches`: same size, same strings), as
  one float64 array per block.

Bytes that do not match (another publisher's joint order, another frame)
are read by the general decoder, :func:`msgs_py.cdr.decode`, and the readers
of :mod:`msgs_py.convert`. Wire format as in :mod:`msgs_py.cdr`: the 4-byte
CDR little-endian encapsulation, then XCDR1, each primitive aligned to its
size relative to the payload start.
"""
from __future__ import annotations

from dataclasses import dataclass
from struct import Struct
from typing import Sequence

import numpy as np

from msgs_py.cdr import ENCAPSULATION

_U32 = Struct("<I")
_TIME = Struct("<iI")       # builtin_interfaces/Time: int32 sec, uint32 nanosec
NS_PER_S = 1_000_000_000


#: Where the stamp of a message whose first field is a std_msgs/Header ends: the bytes from
#: here on are the same for two messages that differ by their stamp alone (:func:`write_stamp`).
STAMP_END = len(ENCAPSULATION) + _TIME.size


def write_stamp(data: bytearray, ns: int) -> None:
    """Write ``ns`` over the stamp of a message whose first field is a std_msgs/Header."""
    _TIME.pack_into(data, len(ENCAPSULATION), *divmod(ns, NS_PER_S))


@dataclass(frozen=True)
class Layout:
    """A message's bytes with its strings and zero values, and where its numbers go."""

    template: bytes
    stamps: tuple[int, ...]                 # offsets of the stamps (sec, nanosec)
    blocks: tuple[tuple[int, int], ...]     # (offset, count) of each float64 block
    fixed: tuple[tuple[int, int], ...]      # [start, end) of the strings and sequence counts

    def __post_init__(self) -> None:
        # encode: the template cut around the stamps and the non-empty blocks (their slots
        # in the list of parts that encode joins); decode: the blocks as slices of one run
        # of float64 from the first block's offset (all blocks are 8-aligned alike)
        cuts = sorted([(o, 8, None) for o in self.stamps]
                      + [(o, 8 * n, i) for i, (o, n) in enumerate(self.blocks) if n])
        parts, stamp_slots, block_slots, pos = [], [], [], 0
        for offset, size, block in cuts:
            parts.append(self.template[pos:offset])
            (stamp_slots if block is None else block_slots).append(len(parts))
            parts.append(b"")
            pos = offset + size
        parts.append(self.template[pos:])
        first = min((o for o, n in self.blocks if n), default=0)
        end = max((o + 8 * n for o, n in self.blocks if n), default=first)
        runs = tuple((max(o - first, 0) // 8, n) for o, n in self.blocks)
        object.__setattr__(self, "_parts", tuple(parts))
        object.__setattr__(self, "_stamp_slots", tuple(stamp_slots))
        object.__setattr__(self, "_block_slots", tuple(block_slots))
        object.__setattr__(self, "_run", (first, (end - first) // 8, runs))

    @property
    def size(self) -> int:
        return len(self.template)

    def encode(self, ns: int, *values) -> bytes:
        """The message of tick ``ns`` [ns] with each block's values (sequences of floats)."""
        if len(values) != len(self.blocks):
            raise ValueError(f"{len(values)} blocks of values for a layout of "
                             f"{len(self.blocks)}")
        parts = list(self._parts)
        stamp = _TIME.pack(*divmod(ns, NS_PER_S))
        for slot in self._stamp_slots:
            parts[slot] = stamp
        slots = iter(self._block_slots)
        for (_, n), v in zip(self.blocks, values):
            if n:
                a = np.asarray(v, "<f8")
                if a.shape != (n,):
                    raise ValueError(f"a block of {n} values given shape {a.shape}")
                parts[next(slots)] = a.tobytes()
        return b"".join(parts)

    def matches(self, data) -> bool:
        """``data`` has this layout: the same size, strings and sequence lengths."""
        t = self.template
        if len(data) != len(t):
            return False
        for a, b in self.fixed:
            if data[a:b] != t[a:b]:
                return False
        return True

    def decode(self, data) -> tuple[int, list[np.ndarray]]:
        """(stamp [ns], one array per block) of bytes that :meth:`matches` this layout."""
        sec, nanosec = _TIME.unpack_from(data, self.stamps[0])
        first, count, runs = self._run
        values = np.frombuffer(data, "<f8", count, first).copy()
        return sec * NS_PER_S + nanosec, [values[i:i + n] for i, n in runs]


class _Writer:
    """Appends CDR to a template, recording where the stamp and the float64 blocks are."""

    def __init__(self) -> None:
        self.b = bytearray(ENCAPSULATION)
        self.stamps: list[int] = []
        self.blocks: list[tuple[int, int]] = []
        self.fixed: list[tuple[int, int]] = []

    def _align(self, size: int) -> None:
        self.b += bytes(-(len(self.b) - 4) % size)

    def time(self) -> None:
        """A header's stamp, written by :meth:`Layout.encode`."""
        self._align(4)
        self.stamps.append(len(self.b))
        self.b += bytes(8)

    def pack(self, codes: str, *values) -> None:
        """Primitives of one size (struct ``codes``) that every message of the layout has."""
        self._align(Struct("<" + codes[0]).size)
        self._fixed(Struct("<" + codes).pack(*values))

    def count(self, n: int) -> None:
        """A sequence's length (its elements follow)."""
        self.pack("I", n)

    def _fixed(self, data: bytes) -> None:
        """Bytes every message of the layout has (strings, counts); alignment already done."""
        self.fixed.append((len(self.b), len(self.b) + len(data)))
        self.b += data

    def string(self, s: str) -> None:
        self._align(4)
        data = s.encode()
        self._fixed(_U32.pack(len(data) + 1) + data + b"\x00")

    def strings(self, items: Sequence[str]) -> None:
        self.count(len(items))
        for s in items:
            self.string(s)

    def doubles(self, n: int) -> None:
        """A fixed run of n float64 (fields or a fixed array)."""
        self._align(8)
        self.blocks.append((len(self.b), n))
        self.b += bytes(8 * n)

    def double_sequence(self, n: int) -> None:
        """sequence<double>: the uint32 count, then (if any) the aligned elements."""
        self.count(n)
        if n:
            self.doubles(n)
        else:
            self.blocks.append((len(self.b), 0))

    def layout(self) -> Layout:
        fixed: list[tuple[int, int]] = []      # adjacent ranges merged: fewer compares
        for a, b in self.fixed:
            if fixed and fixed[-1][1] == a:
                fixed[-1] = (fixed[-1][0], b)
            else:
                fixed.append((a, b))
        return Layout(bytes(self.b), tuple(self.stamps), tuple(self.blocks), tuple(fixed))


def _stamped(frame: str, *blocks: int) -> Layout:
    """std_msgs/Header (stamp, frame_id) then float64 runs: the *Stamped geometry types."""
    w = _Writer()
    w.time()
    w.string(frame)
    for n in blocks:
        w.doubles(n)
    return w.layout()


def clock() -> Layout:
    """rosgraph_msgs/Clock: the stamp alone."""
    w = _Writer()
    w.time()
    return w.layout()


def vector3_stamped(frame: str) -> Layout:
    """geometry_msgs/Vector3Stamped and PointStamped: one block (x, y, z)."""
    return _stamped(frame, 3)


def quaternion_stamped(frame: str) -> Layout:
    """geometry_msgs/QuaternionStamped: one block (x, y, z, w)."""
    return _stamped(frame, 4)


def pair_stamped(frame: str) -> Layout:
    """geometry_msgs/WrenchStamped (force, torque) and AccelStamped (linear, angular): one
    block of 6."""
    return _stamped(frame, 6)


def twist_with_covariance_stamped(frame: str) -> Layout:
    """geometry_msgs/TwistWithCovarianceStamped: one block, linear (3), angular (3),
    covariance (36, row-major)."""
    return _stamped(frame, 42)


def imu(frame: str) -> Layout:
    """sensor_msgs/Imu: one block, orientation (4), its covariance (9), angular velocity (3),
    its covariance (9), linear acceleration (3), its covariance (9)."""
    return _stamped(frame, 37)


def odometry(frame: str, child: str) -> Layout:
    """nav_msgs/Odometry: one block, position (3), orientation (4), pose covariance (36),
    linear (3), angular (3), twist covariance (36)."""
    w = _Writer()
    w.time()
    w.string(frame)
    w.string(child)
    w.doubles(85)
    return w.layout()


def joint_state(names: Sequence[str], position: bool, velocity: bool, effort: bool) -> Layout:
    """sensor_msgs/JointState with these names (empty frame_id): three blocks, position,
    velocity and effort, each one value per name or empty."""
    w = _Writer()
    w.time()
    w.string("")
    w.strings(names)
    for present in (position, velocity, effort):
        w.double_sequence(len(names) if present else 0)
    return w.layout()


#: A marker of :func:`marker_array`: namespace, id, type and action (visualization_msgs/Marker
#: constants), colour (r, g, b, a) and how many points it has.
MarkerSpec = tuple[str, int, int, int, tuple[float, float, float, float], int]


def _marker(w: _Writer, frame: str, spec: MarkerSpec) -> None:
    ns, marker_id, kind, action, rgba, n_points = spec
    w.time()
    w.string(frame)
    w.string(ns)
    w.pack("iii", marker_id, kind, action)
    w.doubles(10)                  # pose: position (3), orientation (x, y, z, w); scale (3)
    w.pack("ffff", *rgba)
    w.pack("iI", 0, 0)             # lifetime 0: until replaced
    w.pack("?", False)             # frame_locked
    w.count(n_points)
    if n_points:
        w.doubles(3 * n_points)    # points: x, y, z each
    w.count(0)                     # colors
    w.string("")                   # texture_resource
    w.pack("iI", 0, 0)             # texture (sensor_msgs/CompressedImage): header stamp,
    w.string("")                   # frame_id,
    w.string("")                   # format,
    w.count(0)                     # data
    w.count(0)                     # uv_coordinates
    w.string("")                   # text
    w.string("")                   # mesh_resource
    w.string("")                   # mesh_file: filename,
    w.count(0)                     # data
    w.pack("?", False)             # mesh_use_embedded_materials


def marker_array(frame: str, specs: Sequence[MarkerSpec]) -> Layout:
    """visualization_msgs/MarkerArray of these markers, each in ``frame`` and stamped: per
    marker a block of its pose and scale (10), then, if it has points, a block of them."""
    w = _Writer()
    w.count(len(specs))
    for spec in specs:
        _marker(w, frame, spec)
    return w.layout()
