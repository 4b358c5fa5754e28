"""CDR (de)serialisation of our message types in Python, for the tick path.

rclpy turns a message into C structures and back on every publish and take
(``Publisher.publish(msg)``, a non-raw subscription); for the small messages
of a 200 Hz tick that conversion costs more than DDS itself (bench/codec.py).
Here each message class gets a pair of functions generated from its rosidl
field list, once, that write and read the wire format directly:

* :func:`encode` ``msg -> bytes`` for ``Publisher.publish(bytes)``;
* :func:`decode` ``(bytes, type) -> msg`` for a subscription with ``raw=True``:
  an instance of the real rosidl class, its fields set directly (no
  ``__init__``, field checks off as rclpy's own conversion leaves them).

Wire format: the 4-byte encapsulation header (CDR little endian, as
``rclpy.serialization.serialize_message`` writes), then plain CDR (XCDR1):
each primitive aligned to its size relative to the payload start, strings
as uint32 length including the NUL, the bytes and the NUL, sequences as a
uint32 count and their elements. For every catalog type (tests/test_cdr.py)
the bytes equal rosbags' serialiser's, and rclpy reads them back, and we read
rclpy's, to equal messages (rclpy's own bytes differ only in padding, which
it leaves uninitialised). Supported field types: the numeric primitives, octet,
string, fixed arrays and sequences of numbers, sequences of strings, nested
messages and sequences of them, which covers every type of the catalog; any
other type raises :class:`TypeError` when its codec is first built.
"""
from __future__ import annotations

import re
import struct
from array import array
from struct import Struct
from typing import Callable

import numpy as np

from msgs_py.introspect import message_class

ENCAPSULATION = b"\x00\x01\x00\x00"     # CDR_LE, options 0
_PAD = tuple(b"\x00" * k for k in range(8))

#: primitive -> (struct code, size); rosidl stores each as a Python int/float.
_PRIMITIVES = {
    "double": ("d", 8), "float": ("f", 4),
    "int64": ("q", 8), "uint64": ("Q", 8), "int32": ("i", 4), "uint32": ("I", 4),
    "int16": ("h", 2), "uint16": ("H", 2), "int8": ("b", 1), "uint8": ("B", 1),
    "char": ("B", 1), "boolean": ("?", 1),
}
#: array.array type codes of sequences of numbers (rosidl stores them as array.array).
_ARRAY_CODES = {"double": "d", "float": "f", "int64": "q", "uint64": "Q", "int32": "i",
                "uint32": "I", "int16": "h", "uint16": "H", "int8": "b", "uint8": "B"}
_NUMPY = {"d": "<f8", "f": "<f4", "q": "<i8", "Q": "<u8", "i": "<i4", "I": "<u4",
          "h": "<i2", "H": "<u2", "b": "i1", "B": "u1"}
_FIXED = re.compile(r"^(\w+)\[(\d+)\]$")
_SEQUENCE = re.compile(r"^sequence<([\w/]+)>$")
_U32 = Struct("<I")


class DecodeError(ValueError):
    """The bytes are not a well-formed message of the type asked for."""


_encoders: dict[type, Callable] = {}
_decoders: dict[type, Callable] = {}


def encode(msg) -> bytes:
    """The serialized message (what ``serialize_message`` gives), for ``publish(bytes)``."""
    cls = type(msg)
    enc = _encoders.get(cls) or _codec(cls)[0]
    out = bytearray(ENCAPSULATION)
    enc(msg, out)
    return bytes(out)


def decode(data: bytes, cls: type):
    """The message of type ``cls`` in ``data`` (what ``deserialize_message`` gives)."""
    dec = _decoders.get(cls) or _codec(cls)[1]
    if data[:2] != ENCAPSULATION[:2]:
        raise DecodeError(f"{cls.__name__}: not little-endian CDR (header {bytes(data[:4])!r})")
    try:
        msg, end = dec(data, 4)
    except (struct.error, ValueError, IndexError) as exc:     # UnicodeDecodeError included
        raise DecodeError(f"{cls.__name__}: malformed CDR ({len(data)} bytes): {exc}") from None
    if end > len(data):
        raise DecodeError(f"{cls.__name__}: truncated CDR ({len(data)} bytes, {end} needed)")
    return msg


# ------------------------------------------------------------- leading stamp
_TIME_LE, _TIME_BE = Struct("<iI"), Struct(">iI")


def leading_stamp(cls: type) -> str | None:
    """Where a message type keeps its simulation time, readable from bytes 4..12
    of its CDR payload without decoding (:func:`leading_stamp_ns`):

    * ``"header"``: the first field is a ``std_msgs/Header`` (the ICD: every
      data topic's ``header.stamp`` is simulation time);
    * ``"clock"``: ``rosgraph_msgs/Clock``, the simulation time itself;
    * None otherwise. A leading ``builtin_interfaces/Time`` of other types
      (``rcl_interfaces/Log``, ``ParameterEvent``) is the publishing node's
      clock, wall time for the plant, so it is not used.
    """
    if cls.__module__.startswith("rosgraph_msgs.") and cls.__name__ == "Clock":
        return "clock"
    fields = cls.get_fields_and_field_types()
    if fields and next(iter(fields.values())) == "std_msgs/Header":
        return "header"
    return None


def leading_stamp_ns(data) -> int:
    """The leading builtin_interfaces/Time of a serialized message (CDR, either byte
    order) in ns, without decoding it (for a type with a :func:`leading_stamp`)."""
    unpack = _TIME_LE.unpack_from if data[1] & 1 else _TIME_BE.unpack_from
    sec, nanosec = unpack(data, 4)
    return sec * 1_000_000_000 + nanosec


# --------------------------------------------------------------- code generation
# Generated-code pieces shared by several field kinds: ``b`` is the output buffer, ``d`` the
# input and ``o`` the offset in it; alignment is relative to the payload (after 4 bytes).
def _align_enc(size: int, ind: str = "    ") -> str:
    return f"{ind}b += _PAD[-(len(b) - 4) % {size}]"


def _align_dec(size: int, ind: str = "    ") -> str:
    return f"{ind}o += -(o - 4) % {size}"


def _string_enc(expr: str, ind: str = "    ") -> list[str]:
    """uint32 length with the NUL, the UTF-8 bytes, the NUL."""
    return [f"{ind}s = {expr}.encode()", _align_enc(4, ind), f"{ind}b += _U32.pack(len(s) + 1)",
            f"{ind}b += s", f"{ind}b += b'\\x00'"]


def _string_dec(target: str, ind: str = "    ") -> list[str]:
    return [_align_dec(4, ind), f"{ind}(k,) = _U32.unpack_from(d, o)",
            f"{ind}{target} = bytes(d[o + 4:o + 3 + k]).decode()", f"{ind}o += 4 + k"]


#: A sequence's element count ``len(v)`` / ``n``.
_COUNT_ENC = [_align_enc(4), "    b += _U32.pack(len(v))"]
_COUNT_DEC = [_align_dec(4), "    (n,) = _U32.unpack_from(d, o)", "    o += 4"]


def _field_code(cls: type, name: str, typ: str, env: dict) -> tuple[list[str], list[str]]:
    """Encoder and decoder lines of one field that is not a numeric primitive (nested
    codecs go into ``env``); TypeError for a field type not supported."""
    enc: list[str] = []
    dec: list[str] = []
    fixed, seq = _FIXED.match(typ), _SEQUENCE.match(typ)
    if typ == "string":
        enc += _string_enc(f"m._{name}")
        dec += _string_dec(f"m._{name}")
    elif typ == "octet":
        enc.append(f"    b += m._{name}")
        dec += [f"    m._{name} = bytes(d[o:o + 1])", "    o += 1"]
    elif fixed and fixed.group(1) in _ARRAY_CODES:        # numpy array in rosidl
        code = _ARRAY_CODES[fixed.group(1)]
        size, n = _PRIMITIVES[fixed.group(1)][1], int(fixed.group(2))
        enc += [_align_enc(size),
                f"    b += np.ascontiguousarray(m._{name}, dtype='{_NUMPY[code]}').tobytes()"]
        dec += [_align_dec(size),
                f"    m._{name} = np.frombuffer(d, '{_NUMPY[code]}', {n}, o).copy()",
                f"    o += {size * n}"]
    elif seq and seq.group(1) in _ARRAY_CODES:          # array.array in rosidl
        code = _ARRAY_CODES[seq.group(1)]
        size = _PRIMITIVES[seq.group(1)][1]
        enc += [f"    v = m._{name}"] + _COUNT_ENC
        dec += list(_COUNT_DEC)
        if size > 4:                 # the elements' alignment, only when there are some
            enc.append(f"    if v: {_align_enc(size, '')}")
            dec.append(f"    if n: {_align_dec(size, '')}")
        enc.append(f"    b += v.tobytes() if isinstance(v, array) "
                   f"else np.asarray(v, dtype='{_NUMPY[code]}').tobytes()")
        dec += [f"    m._{name} = array('{code}', d[o:o + {size} * n])",
                f"    o += {size} * n"]
    elif seq and seq.group(1) == "string":
        enc += [f"    v = m._{name}"] + _COUNT_ENC + ["    for x in v:"] + _string_enc(
            "x", "        ")
        dec += _COUNT_DEC + ["    v = []", "    for _ in range(n):"] + _string_dec(
            "x", "        ") + ["        v.append(x)", f"    m._{name} = v"]
    elif seq and "/" in seq.group(1):
        env[f"enc_{name}"], env[f"dec_{name}"] = _codec(message_class(seq.group(1)))
        enc += [f"    v = m._{name}"] + _COUNT_ENC + [f"    for x in v: enc_{name}(x, b)"]
        dec += _COUNT_DEC + ["    v = []", "    for _ in range(n):",
                             f"        x, o = dec_{name}(d, o)", "        v.append(x)",
                             f"    m._{name} = v"]
    elif "/" in typ and not fixed and not seq:
        env[f"enc_{name}"], env[f"dec_{name}"] = _codec(message_class(typ))
        enc.append(f"    enc_{name}(m._{name}, b)")
        dec.append(f"    m._{name}, o = dec_{name}(d, o)")
    else:
        raise TypeError(f"{cls.__module__}.{cls.__name__}.{name}: field type {typ!r} "
                        "is not supported by msgs_py.cdr")
    return enc, dec


def _codec(cls: type) -> tuple[Callable, Callable]:
    """The encoder and decoder of ``cls``, generated and compiled on first use (with its parts').

    ``enc(msg, buffer)`` appends the message to a bytearray that starts with the
    encapsulation header; ``dec(data, offset) -> (msg, offset after it)``.
    """
    if cls in _encoders:
        return _encoders[cls], _decoders[cls]
    fields = cls.get_fields_and_field_types()
    env = {"Struct": Struct, "array": array, "np": np, "_PAD": _PAD, "_U32": _U32,
           "cls": cls, "new": object.__new__}
    enc = ["def enc(m, b):"]
    dec = ["def dec(d, o):", "    m = new(cls)", "    m._check_fields = False"]
    run: list[tuple[str, str]] = []        # consecutive primitives of one size: one Struct

    def flush() -> None:
        if not run:
            return
        size = _PRIMITIVES[run[0][1]][1]
        s = f"_s{len(env)}"
        env[s] = Struct("<" + "".join(_PRIMITIVES[t][0] for _, t in run))
        names = ", ".join(f"m._{n}" for n, _ in run)
        if size > 1:
            enc.append(_align_enc(size))
            dec.append(_align_dec(size))
        enc.append(f"    b += {s}.pack({names})")
        dec.append(f"    {names}{',' if len(run) == 1 else ''} = {s}.unpack_from(d, o)")
        dec.append(f"    o += {env[s].size}")
        run.clear()

    for name, typ in fields.items():
        if typ in _PRIMITIVES:
            if run and _PRIMITIVES[run[0][1]][1] != _PRIMITIVES[typ][1]:
                flush()
            run.append((name, typ))
            continue
        flush()
        e, d = _field_code(cls, name, typ, env)
        enc += e
        dec += d
    flush()
    enc.append("    return b")
    dec.append("    return m, o")
    exec(compile("\n".join(enc) + "\n" + "\n".join(dec), f"<cdr {cls.__name__}>", "exec"), env)
    _encoders[cls], _decoders[cls] = env["enc"], env["dec"]
    return env["enc"], env["dec"]
