"""Benchmark: the velocity KF's accuracy and consistency over seeds of a contact scenario.

Runs a scenario (default ``config/scenarios/observer_validation.yaml``: the
paper's 10.8 N push on link 5, 1.5-2.5 s) with N noise seeds in one process
(``tools/loop.py``, the stages' own code), once with the KF's prior of
``config/estimators.yaml`` and once started cold (b̂_a = 0, σ = rms(b_a,0),
:func:`tools.calibrate_bias.cold_section`), and reports per window

* the 3-D RMS of v̂_b - v_b [mm/s] (median and worst over the seeds);
* the mean NEES of v_b (3 dof: a consistent filter gives 3 on average) and of b_a;
* the filter's own σ_v, 3-D (sqrt of trace P_vv) [mm/s]: what it can claim.

Windows: the whole run once the KF is up (from 0.5 s), before the push, the
push, after it. Writes ``bench/results/velocity_kf_accuracy.json``.

    python bench/velocity_kf_accuracy.py [--seeds N] [--scenario PATH]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import yaml

from common import write_results
from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR
from tools.calibrate_bias import cold_section
from tools.loop import document_loop, scenario_section

SCENARIO = CONFIG_DIR / "scenarios" / "observer_validation.yaml"
WINDOWS = {"whole (0.5 s-end)": (0.5, None), "before the push": (0.5, 1.5),
           "push": (1.5, 2.5), "after the push": (2.5, None)}


def run(scenario: Path, seed: int, cold: bool) -> dict[str, np.ndarray]:
    """One run's series: t, v_b error [m/s], its NEES, b_a's NEES, σ_v 3-D [m/s]."""
    doc = yaml.safe_load(scenario.read_text())
    scenario_section(doc)["seed"] = seed
    if cold:
        doc["/**/velocity_kf"] = {"ros__parameters": {"velocity_kf": cold_section(
            CONFIG_DIR / "estimators.yaml", CONFIG_DIR / "sensors.yaml")}}
    rows = []
    with document_loop(doc) as loop:
        stage = loop.stages["velocity_kf"]
        accel = loop.stages["sensors"].suite.accel

        def on_tick(ns: int, payloads: dict) -> None:
            kf, est = stage.kf, payloads.get(T.ESTIMATION_BASE_TWIST.name)
            if not kf.ready or est is None or est.v_b is None:
                return
            e_v = est.v_b - payloads[T.TRUTH_BASE_ODOM.name].v_b
            P = kf.P_full
            e_b = kf.accel_bias - accel.bias
            rows.append((ns * 1e-9, *e_v, e_v @ np.linalg.solve(P[3:6, 3:6], e_v),
                         e_b @ np.linalg.solve(P[kf.i_b, kf.i_b], e_b),
                         np.sqrt(np.trace(P[3:6, 3:6]))))
        loop.run(on_tick)
    a = np.array(rows)
    return {"t": a[:, 0], "e_v": a[:, 1:4], "nees_v": a[:, 4], "nees_b": a[:, 5],
            "sigma_v": a[:, 6]}


def window_figures(runs: list[dict], lo: float, hi: float | None) -> dict:
    rms, nees_v, nees_b, sigma = [], [], [], []
    for r in runs:
        m = (r["t"] >= lo) & (r["t"] < (hi if hi is not None else np.inf))
        rms.append(1e3 * np.sqrt(np.mean(np.sum(r["e_v"][m] ** 2, axis=1))))
        nees_v.append(np.mean(r["nees_v"][m]))
        nees_b.append(np.mean(r["nees_b"][m]))
        sigma.append(1e3 * np.sqrt(np.mean(r["sigma_v"][m] ** 2)))
    return {"rms_mm_s_median": float(np.median(rms)), "rms_mm_s_max": float(np.max(rms)),
            "rms_mm_s": [float(x) for x in rms], "nees_v_mean": float(np.mean(nees_v)),
            "nees_b_mean": float(np.mean(nees_b)), "sigma_v_mm_s": float(np.mean(sigma))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--scenario", type=Path, default=SCENARIO)
    args = parser.parse_args()
    results = {"scenario": str(args.scenario), "seeds": args.seeds, "priors": {}}
    for prior, cold in (("config", False), ("cold", True)):
        runs = [run(args.scenario, seed, cold) for seed in range(1, args.seeds + 1)]
        results["priors"][prior] = {w: window_figures(runs, *span) for w, span in WINDOWS.items()}
    print(f"velocity KF over {args.seeds} seeds of {args.scenario.name}: v_b error 3-D RMS "
          "[mm/s] median / worst, NEES of v_b (3 dof) and b_a, the filter's sigma_v 3-D [mm/s]")
    for prior, by_window in results["priors"].items():
        for w, f in by_window.items():
            print(f"  prior {prior:<6} {w:<18} {f['rms_mm_s_median']:6.2f} / "
                  f"{f['rms_mm_s_max']:6.2f}   NEES v {f['nees_v_mean']:5.2f}  b "
                  f"{f['nees_b_mean']:5.2f}   sigma_v {f['sigma_v_mm_s']:5.2f}")
    write_results("velocity_kf_accuracy", results)


if __name__ == "__main__":
    main()
