"""The stages against the graph they replaced: the same messages, tick for tick (issue 15).

``tests/data/stage_reference.json`` holds, for seven shipped scenarios (some
cut short, as it lists), a digest of every tick topic of the bag the graph
recorded before the stages existed: commit 77efec7, ``freeflyer launch
SCENARIO --composed --bag``, Python numerics (the only ones then). Each
topic's messages from 0.25 s on (a recorder may miss the first ticks while
DDS matches), one per stamp, decoded and re-encoded by ``msgs_py.cdr``, are
hashed in stamp order; the few stamps the recorder dropped on the loaded
host that made the reference (listed per topic, under 5 %) are skipped on both
sides; ``/control/mode`` is kept as its values in order; ``/diagnostics`` is
left out (wall-clock dependent counters).

Here the stages run the same scenarios in one loop (tools/loop.py) with the
Python reference numerics and the configuration that graph had: Eq. 20a as it is
(``hold_v_b_corrections: false``) with the allocated f_b (``thrust: allocated``), the paper's isolation
(``isolation.force_residual: false``; the fit with f_ext_t_hat came later) and the velocity
KF's cold bias prior (0, σ = rms(b_a,0); the calibrated one came later); each tick's
payloads, encoded by the topics'
codecs (byte for byte what ``msgs_py.cdr`` gives, tests/test_codecs.py), must
hash the same (``/scene/markers``, which came later, aside). The graph's nodes
run these very stages (tests/test_observer_validation.py compares a graph's bag
with the loop).

A byte-for-byte digest sees the last bit of every float, and the reference's
machine had no AVX-512: numpy's AVX-512 loops (exp, sin, cos) and OpenBLAS's
SkylakeX kernels (its small products) round differently in the last bits from
their AVX2 ones, and every topic's digest then differs (seen on a Sapphire
Rapids host). The loop therefore runs in a child process with the reference's
arithmetic (``REFERENCE_ARITHMETIC``: numpy's X86_V4 dispatch off, OpenBLAS's
Haswell kernels), which any x86-64 host with AVX2 gives.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from msgs_py import topics as T
from msgs_py.codecs import topic_codecs
from sim_bridge.config import CONFIG_DIR
from flight.velocity_kf import cold_prior, load_velocity_kf
from sim_bridge.schema import load_actuators, load_sensors
from tools.calibrate import edit_entry, yaml_list, yaml_number
from tools.loop import Loop

REFERENCE = json.loads((Path(__file__).parent / "data" / "stage_reference.json").read_text())
FROM_NS = 250_000_000
#: The reference's arithmetic, read by numpy and OpenBLAS when they load (module docstring).
REFERENCE_ARITHMETIC = {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
                        "OPENBLAS_CORETYPE": "Haswell"}


def _scenario(name: str, duration: float | None, tmp: Path) -> Path:
    text = (CONFIG_DIR / "scenarios" / f"{name}.yaml").read_text()
    if duration is not None:
        text, n = re.subn(r"^(      duration:\s*)[\d.]+", rf"\g<1>{duration}", text, count=1,
                          flags=re.M)
        assert n == 1
    path = tmp / f"{name}.yaml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def reference_config(tmp_path_factory) -> Path:
    """config/ as the reference's graph had it: Eq. 20a without the velocity corrections held,
    the allocated f_b in the integrands, the paper's isolation fit (Eq. 24-30 on m_ext_c_hat
    and tau_ext_star_hat only) with the outer-surface rule among ties only, the velocity KF's cold bias prior."""
    config = tmp_path_factory.mktemp("reference_config") / "config"
    shutil.copytree(CONFIG_DIR, config)
    observer = config / "observer.yaml"
    text = observer.read_text()
    for key in ("force_residual", "outer_surface", "hold_v_b_corrections"):  # ours, later
        text, n = re.subn(rf"^(\s*{key}:\s*)true", r"\g<1>false", text, count=1, flags=re.M)
        assert n == 1, f"config/observer.yaml: {key} not found"
    text, n = re.subn(r"^(\s*thrust:\s*)pwm_model", r"\g<1>allocated", text, count=1,
                      flags=re.M)                                    # ours, later
    assert n == 1, "config/observer.yaml: thrust not found"
    observer.write_text(text)
    cold = cold_prior(load_velocity_kf(config / "estimators.yaml"), load_sensors())
    estimators = config / "estimators.yaml"
    text = edit_entry(estimators.read_text(), "velocity_kf", "accel_bias_prior",
                      yaml_list(cold.accel_bias_prior))
    estimators.write_text(edit_entry(text, "velocity_kf", "accel_bias_prior_sigma",
                                     yaml_number(cold.accel_bias_prior_sigma)))
    return config


def _digests(scenario: Path, missing: dict[str, set[int]], config: Path
             ) -> tuple[dict, list[str]]:
    """Each topic's (ticks, digest) of the loop's payloads, and the mode changes, from a child
    process with the reference's arithmetic."""
    env = os.environ | REFERENCE_ARITHMETIC
    args = [sys.executable, __file__, str(scenario), str(config),
            json.dumps({t: sorted(ns) for t, ns in missing.items()})]
    run = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    got, modes = json.loads(run.stdout)
    return {t: tuple(v) for t, v in got.items()}, modes


def _loop_digests(scenario: Path, missing: dict[str, set[int]], config: Path
                  ) -> tuple[dict, list[str]]:
    """What :func:`_digests` gives, in this process."""
    codecs = topic_codecs(load_actuators())
    hashes = {name: hashlib.sha256() for name in codecs}
    ticks = dict.fromkeys(codecs, 0)
    modes: list[str] = []

    def on_tick(ns: int, payloads: dict) -> None:
        if payloads.get(T.CONTROL_MODE.name) is not None:
            modes.append(payloads[T.CONTROL_MODE.name])
        if ns < FROM_NS:
            return
        for name, payload in payloads.items():
            if name in codecs and ns not in missing.get(name, ()):
                hashes[name].update(ns.to_bytes(8, "little"))
                hashes[name].update(codecs[name].encode(ns, payload))
                ticks[name] += 1
    Loop(scenario, config, numerics="python").run(on_tick)
    return {n: (ticks[n], h.hexdigest()) for n, h in hashes.items() if ticks[n]}, modes


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_stages_give_the_graphs_messages(name, tmp_path, reference_config):
    ref = REFERENCE[name]
    missing = {t: set(d["missing_ns"]) for t, d in ref["topics"].items()}
    got, modes = _digests(_scenario(name, ref["duration"], tmp_path), missing,
                          reference_config)
    expected = {t: (d["ticks"], d["sha256"]) for t, d in ref["topics"].items()}
    assert set(got) - set(expected) == {T.SCENE_MARKERS.name}     # new since the reference
    got.pop(T.SCENE_MARKERS.name)
    assert sorted(got) == sorted(expected)
    differ = [t for t in expected if got[t] != expected[t]]
    assert not differ, f"{name}: {differ}"
    # The graph publishes the initial mode at start-up too; the loop gives the changes.
    assert modes == ref["modes"][1:]


if __name__ == "__main__":          # the child of _digests: scenario, config, missing stamps
    got, modes = _loop_digests(Path(sys.argv[1]), {t: set(ns) for t, ns in
                                                   json.loads(sys.argv[3]).items()},
                               Path(sys.argv[2]))
    print(json.dumps([got, modes]))
