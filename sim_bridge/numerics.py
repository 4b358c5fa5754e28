"""Which implementation of the per-tick numerics a run uses: compiled or the Python reference.

The compiled kernels (C++ on Pinocchio's C++ library, ``native/``, built by
``pip install``) compute the same equations in the same order as the Python
code, which stays the reference and the test oracle. The choice is
per process, by the environment variable ``FREEFLYER_NUMERICS``:

* ``native`` (default): the compiled kernels;
* ``python``: the reference implementation.

``freeflyer launch --numerics python`` sets it for every node of a run.
"""
from __future__ import annotations

import importlib
import os

import numpy as np
import pinocchio as pin

ENV = "FREEFLYER_NUMERICS"
CHOICES = ("native", "python")
DEFAULT = "native"

#: Joint kinds of :func:`model_arrays`, as native/model.hpp numbers them.
FREE_FLYER, REVOLUTE_UNALIGNED = 0, 1


class NumericsError(RuntimeError):
    """The numerics asked for cannot be used (a one-line reason)."""


def selected(choice: str | None = None) -> str:
    """``choice``, else ``$FREEFLYER_NUMERICS``, else the default; checked."""
    value = choice or os.environ.get(ENV) or DEFAULT
    if value not in CHOICES:
        raise NumericsError(f"{ENV}={value!r}: must be one of {', '.join(CHOICES)}")
    return value


def use_native(choice: str | None = None) -> bool:
    return selected(choice) == "native"


def native_module(name: str):
    """The compiled module ``name`` (e.g. ``sim_bridge._native``), or a one-line error."""
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise NumericsError(
            f"the compiled numerics ({name}) are not available ({exc}): run `make install` "
            f"(it needs a C++ compiler: Debian's build-essential), or set {ENV}=python"
        ) from None


def model_arrays(model: pin.Model) -> dict[str, np.ndarray]:
    """The joints of ``model`` as arrays for native/model.hpp's ``build_model``: kind, parent,
    placement (rotation row-major, translation), axis, body inertia (mass, lever, rotational
    inertia about the CoM row-major)."""
    kinds, parents, placements, axes, inertias = [], [], [], [], []
    for j in range(1, model.njoints):
        joint = model.joints[j]
        name = joint.shortname()
        if name == "JointModelFreeFlyer":
            kinds.append(FREE_FLYER)
            axes.append(np.zeros(3))
        elif name == "JointModelRevoluteUnaligned":
            kinds.append(REVOLUTE_UNALIGNED)
            axes.append(np.asarray(joint.extract().axis, float))
        else:
            raise NumericsError(f"model joint {model.names[j]!r}: {name} has no native form")
        parents.append(model.parents[j])
        M = model.jointPlacements[j]
        placements.append(np.concatenate([M.rotation.ravel(), M.translation]))
        inertia = model.inertias[j]
        inertias.append(np.concatenate([[inertia.mass], inertia.lever, inertia.inertia.ravel()]))
    return {"kinds": np.array(kinds, np.int32), "parents": np.array(parents, np.int32),
            "placements": np.array(placements), "axes": np.array(axes),
            "inertias": np.array(inertias)}
