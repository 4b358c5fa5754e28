"""Topic names in a namespace: one robot's graph under ``/robot2`` beside another's.

The catalog (:mod:`msgs_py.topics`) holds relative names (``truth/base_odom``);
a node resolves them in its namespace as rcl does (``/truth/base_odom`` in
the default namespace ``/``, the ICD's names; ``/robot2/truth/base_odom``
under ``--namespace /robot2``). The tools that name topics themselves (the
recorder, ``echo``, ``replay``, the bag readers) use these functions. No
rclpy here: the bag readers import it.
"""
from __future__ import annotations

import re
from collections import Counter
from typing import Iterable

DEFAULT = "/"
#: rcl's rule for a namespace's tokens: alphanumerics and underscores, not starting with
#: a digit, no empty token, no trailing slash.
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class NamespaceError(ValueError):
    """Not a valid ROS namespace (the message says why)."""


def check_namespace(namespace: str) -> str:
    """``namespace`` if it is a valid absolute ROS namespace (``/`` or ``/a/b``), else
    NamespaceError naming it."""
    if namespace == DEFAULT:
        return namespace
    tokens = namespace.split("/")
    if not namespace.startswith("/") or not all(is_token(t) for t in tokens[1:]):
        raise NamespaceError(f"namespace {namespace!r}: must be '/' or absolute, '/' then "
                             "tokens of letters, digits and '_' (not starting with a "
                             "digit), separated by '/', e.g. /robot2")
    return namespace


def is_token(text: str) -> bool:
    """Is ``text`` one token of a name (letters, digits and '_', not starting with a digit)?"""
    return _TOKEN.fullmatch(text) is not None


def resolve(name: str, namespace: str = DEFAULT) -> str:
    """The absolute name of ``name`` (relative, or a default-namespace name such as the
    ICD's ``/truth/base_odom``) in ``namespace``: ``/robot2/truth/base_odom``."""
    relative = name.lstrip("/")
    return f"/{relative}" if namespace == DEFAULT else f"{namespace}/{relative}"


def strip(name: str, namespace: str = DEFAULT) -> str | None:
    """The default-namespace name of ``name`` if it lies in ``namespace``
    (``/robot2/clock`` -> ``/clock``), else None."""
    if namespace == DEFAULT:
        return name
    prefix = namespace + "/"
    return "/" + name[len(prefix):] if name.startswith(prefix) else None


def namespace_of(present: Iterable[str], known: Iterable[str]) -> str | None:
    """The namespace in which most of the ``known`` default-namespace names (a catalog's)
    appear among the ``present`` absolute names (a bag's topics), or None if none does."""
    known = set(known)
    found = Counter()
    for name in present:
        for i in [i for i, c in enumerate(name) if c == "/"]:
            if name[i:] in known:
                found[name[:i] or DEFAULT] += 1
    return found.most_common(1)[0][0] if found else None


def foreign(name: str, namespace: str, known: Iterable[str]) -> bool:
    """Is ``name`` one of the ``known`` (default-namespace) names resolved in a namespace
    other than ``namespace``, i.e. another robot's topic? (``/robot2/clock`` is, for the
    default namespace; ``/clock`` is, for ``/robot2``; ``/rosout`` is nobody's.)"""
    known = set(known)
    return namespace_of([name], known) is not None and strip(name, namespace) not in known
