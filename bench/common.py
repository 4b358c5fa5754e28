"""What every benchmark script shares: timing one call, and writing its figures.

The scripts run as ``python bench/NAME.py``, so this directory is on their path.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

RESULTS = Path(__file__).resolve().parent / "results"


def per_call_us(fn: Callable[[], object], calls: int,
                clock: Callable[[], float] = time.perf_counter) -> float:
    """Mean time of ``fn()`` over ``calls`` calls [us] (``clock``: wall by default, or
    ``time.process_time`` for CPU time)."""
    start = clock()
    for _ in range(calls):
        fn()
    return (clock() - start) / calls * 1e6


def write_results(name: str, results: dict) -> Path:
    """``bench/results/NAME.json`` (next to the printout, so that runs can be compared)."""
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(results, indent=2))
    print(f"written {path}")
    return path
