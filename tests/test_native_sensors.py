"""The compiled sensor models (native/sensors.cpp) against the Python reference (sensors.py).

Both draw the same numbers from the same streams (the compiled side a block of
ticks at a time) and apply the same operations in the same order, so the
measurements must be equal bit for bit, not only to rounding:

* the suites alone, on random truths over 1300 ticks (five blocks and a part
  of one, the 3 Hz star tracker and camera on their ticks), with and without
  the wrist F/T sensor, the biases compared at every tick;
* the sensor stage in the loop of two shipped scenarios (tools/loop.py), the
  compiled stage and a reference stage fed the same truth payloads at every
  tick: ``faults_sensors`` (dropouts, a stuck and a biased encoder) and
  ``capture_collision_hold`` (the wrist sensor, a grasp and a contact), for
  ``LOOP_SECONDS``.
"""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import yaml

from native_compare import require
from sim_bridge.config import CONFIG_DIR
from sim_bridge.schema import load_sensors
from sim_bridge.sensors import BLOCK, SensorSuite, TrueSignals
from tools.loop import Loop, scenario_section

require("sim_bridge._native")

TICK_NS = 5_000_000
TICKS = 5 * BLOCK + 20
#: [s simulated] each scenario's run: faults_sensors' faults all fall within 6 s (1200 ticks);
#: the capture grasps at 8.5 s and its contact comes after: it runs whole (14.5 s)
LOOP_SECONDS = {"faults_sensors": 6.0, "capture_collision_hold": 14.5}


def _truth(rng: np.random.Generator, wrist: bool) -> TrueSignals:
    q = rng.normal(size=4)
    return TrueSignals(q / np.linalg.norm(q), *rng.normal(size=(3, 3)), rng.normal(size=7),
                       rng.normal(size=7), 10 * rng.normal(size=7), rng.normal(size=4),
                       rng.normal(size=4), rng.normal(size=4), 100 * rng.normal(size=4),
                       *(rng.normal(size=(2, 3)) if wrist else (None, None)))


def _equal(a, b, what: str) -> None:
    """Two payloads (dataclasses of arrays, None or nested payloads) equal bit for bit."""
    if a is None or b is None:
        assert a is None and b is None, what
    elif hasattr(a, "__dataclass_fields__"):
        for f in fields(a):
            _equal(getattr(a, f.name), getattr(b, f.name), f"{what}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert np.array_equal(a, b, equal_nan=True), f"{what}: {a} against {b}"
    else:
        assert a == b, what


@pytest.mark.parametrize("wrist", [False, True], ids=["no_wrist", "wrist"])
@pytest.mark.parametrize("seed", [3, 11])
def test_the_compiled_suite_measures_what_the_reference_measures(seed, wrist):
    reference = SensorSuite(load_sensors(), seed, 200.0, "python")
    compiled = SensorSuite(load_sensors(), seed, 200.0, "native")
    rng = np.random.default_rng(seed + 100)
    for k in range(TICKS):
        x = _truth(rng, wrist)
        _equal(reference.sample(k * TICK_NS, x), compiled.sample(k * TICK_NS, x), f"tick {k}")
        assert np.array_equal(reference.gyro_bias, compiled.gyro_bias), k
        assert np.array_equal(reference.accel_bias, compiled.accel_bias), k


@pytest.mark.parametrize("scenario", sorted(LOOP_SECONDS))
def test_the_compiled_stage_gives_the_references_outputs_in_the_loop(scenario, tmp_path):
    doc = yaml.safe_load((CONFIG_DIR / "scenarios" / f"{scenario}.yaml").read_text())
    scenario_section(doc)["duration"] = LOOP_SECONDS[scenario]
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    loop = Loop(path, numerics="native")
    compiled = loop.stages["sensors"]
    reference = Loop(path, numerics="python").stages["sensors"]   # built as the loop builds it
    assert compiled.suite._core is not None and reference.suite._core is None
    compiled_step, ticks = compiled.step, []

    def both(ns, inputs):
        out = compiled_step(ns, inputs)
        _equal(reference.step(ns, inputs), out, f"{scenario} at {ns * 1e-9:.3f} s")
        ticks.append(ns)
        return out
    compiled.step = both
    loop.run()
    assert len(ticks) == round(LOOP_SECONDS[scenario] * 200) + 1
