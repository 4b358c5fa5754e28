"""The tick path's messages as bytes, built and read without rosidl objects.

Every message a node sends on the tick path is a header, a few strings fixed
by the topic (frame ids, joint names) and blocks of float64 values. A
:class:`Layout` holds the serialized bytes of such a message with its strings
and every number zero (a template), with the byte offsets of the stamp and of
each block:

* :meth:`Layout.encode` copies the template and writes the stamp and the
  values in (the bytes equal :func:`msgs_py.cdr.encode` of the same message);
* :meth:`Layout.decode` reads the stamp and the values out of bytes that have
  this layout (:meth:`Layout.matches`: same size, same strings), as one
  float64 array per block.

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


@dataclass(frozen=True)
class Layout:
    """A message's bytes with its strings and zero values, and where its numbers go."""

    template: bytes
    stamp: int                              # offset of the stamp (sec, nanosec)
    blocks: tuple[tuple[int, int], ...]     # (offset, count) of each float64 block
    fixed: tuple[tuple[int, int], ...]      # [start, end) of the strings and sequence counts

    @property
    def size(self) -> int:
        return len(self.template)

    def encode(self, ns: int, *values) -> bytes:
        """The message of tick ``ns`` [ns] with each block's values (sequences of floats)."""
        b = bytearray(self.template)
        _TIME.pack_into(b, self.stamp, ns // NS_PER_S, ns % NS_PER_S)
        for (offset, n), v in zip(self.blocks, values, strict=True):
            if n:
                np.frombuffer(b, "<f8", n, offset)[:] = v
        return bytes(b)

    def matches(self, data) -> bool:
        """``data`` has this layout: the same size, strings and sequence lengths."""
        if len(data) != len(self.template):
            return False
        t = self.template
        return all(data[a:b] == t[a:b] for a, b in self.fixed)

    def decode(self, data) -> tuple[int, list[np.ndarray]]:
        """(stamp [ns], one array per block) of bytes that :meth:`matches` this layout."""
        sec, nanosec = _TIME.unpack_from(data, self.stamp)
        return (sec * NS_PER_S + nanosec,
                [np.frombuffer(data, "<f8", n, offset).copy() for offset, n in self.blocks])


class _Writer:
    """Appends CDR to a template, recording where the stamp and the float64 blocks are."""

    def __init__(self) -> None:
        self.b = bytearray(ENCAPSULATION)
        self.stamp = -1
        self.blocks: list[tuple[int, int]] = []
        self.fixed: list[tuple[int, int]] = []

    def _align(self, size: int) -> None:
        self.b += bytes(-(len(self.b) - 4) % size)

    def time(self) -> None:
        self._align(4)
        self.stamp = len(self.b)
        self.b += bytes(8)

    def _fixed(self, data: bytes) -> None:
        """Bytes every message of the layout has (strings, counts); alignment already done."""
        self.fixed.append((len(self.b), len(self.b) + len(data)))
        self.b += data

    def string(self, s: str) -> None:
        self._align(4)
        data = s.encode()
        self._fixed(_U32.pack(len(data) + 1) + data + b"\x00")

    def strings(self, items: Sequence[str]) -> None:
        self._align(4)
        self._fixed(_U32.pack(len(items)))
        for s in items:
            self.string(s)

    def doubles(self, n: int) -> None:
        """A fixed run of n float64 (fields or a fixed array)."""
        self._align(8)
        self.blocks.append((len(self.b), n))
        self.b += bytes(8 * n)

    def double_sequence(self, n: int) -> None:
        """sequence<double>: the uint32 count, then (if any) the aligned elements."""
        self._align(4)
        self._fixed(_U32.pack(n))
        if n:
            self.doubles(n)
        else:
            self.blocks.append((len(self.b), 0))

    def layout(self) -> Layout:
        return Layout(bytes(self.b), self.stamp, tuple(self.blocks), tuple(self.fixed))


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
