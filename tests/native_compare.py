"""What the tests of the compiled kernels share: the module must load, and an output agrees
with the reference's to 1e-9 of its own scale (the largest |value|). Both sides compute the
same equations in the same order, so what differs is rounding, about 1e-15."""
from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.numerics import NumericsError, native_module

REL_TOL = 1e-9


def require(name: str):
    """The compiled module ``name``; the test module fails (never skips) without it."""
    try:
        return native_module(name)
    except NumericsError as exc:        # the suite must not pass silently without it
        pytest.fail(str(exc), pytrace=False)


def close(x, y, what: str) -> None:
    """``y`` (compiled) equals ``x`` (reference) to REL_TOL of x's largest |value|."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    scale = np.abs(x).max()
    assert x.shape == y.shape, f"{what}: shapes {x.shape} and {y.shape}"
    assert np.abs(x - y).max() <= REL_TOL * scale + 1e-300, (
        f"{what}: differs by {np.abs(x - y).max():.3g} (scale {scale:.3g})")
