"""Test-wide set-up: loopback-only DDS and a ROS domain of this run's own.

The domain is claimed with an exclusive lock file per domain id, so test runs
started in parallel on one machine never share a domain (and never see each
other's nodes). The lock is held for the whole session.
"""
from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

_LOCK_DIR = Path(tempfile.gettempdir()) / "freeflyer-domains"
_held = []


def _claim_domain() -> int:
    _LOCK_DIR.mkdir(exist_ok=True)
    for domain in range(1, 101):   # LOCALHOST range: domain ids 0..101 are safe
        fh = open(_LOCK_DIR / f"{domain}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        _held.append(fh)
        return domain
    raise RuntimeError(f"no free ROS domain id in 1..100 (locks in {_LOCK_DIR})")


os.environ["ROS_DOMAIN_ID"] = str(_claim_domain())

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture
def ctx():
    """A private rclpy context for one test (its nodes and executors), shut down after it."""
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)
