"""Benchmark: false alarms of the observer in long contact-free runs with every noise source.

Runs contact-free scenarios (default: ``contact_free_long``, the arm moving
slowly, and ``calibration_nominal``, the nominal manoeuvre without the
obstacle) stretched to ``--duration`` simulated seconds (default 60) for
``--seeds`` noise seeds, in one process (``tools/loop.py``, the stages' own
code), and counts the ticks whose ``/observer/status`` reports a contact
(Eq. 22: a residual component above its threshold) while ``/truth/contact``
has none. Writes ``bench/results/false_alarms.json``.

    python bench/false_alarms.py [--duration S] [--seeds N] [--scenarios NAME ...]
"""
from __future__ import annotations

import argparse

import yaml

from common import write_results
from msgs_py import topics as T
from sim_bridge.config import CONFIG_DIR
from tools.loop import document_loop, scenario_section

SCENARIOS = ("contact_free_long", "calibration_nominal")


def run(name: str, seed: int, duration: float) -> dict:
    """One run: ticks, ticks with a true contact, alarm ticks and the first alarm [s]."""
    doc = yaml.safe_load((CONFIG_DIR / "scenarios" / f"{name}.yaml").read_text())
    scenario_section(doc).update(duration=duration, seed=seed)
    counts = {"ticks": 0, "contact_ticks": 0, "alarm_ticks": 0, "first_alarm_s": None}

    def on_tick(ns: int, payloads: dict) -> None:
        counts["ticks"] += 1
        truth = payloads.get(T.TRUTH_CONTACT.name)
        if truth is not None and truth.frame != "none":
            counts["contact_ticks"] += 1
        status = payloads.get(T.OBSERVER_STATUS.name)
        if status is not None and status.contact:
            counts["alarm_ticks"] += 1
            if counts["first_alarm_s"] is None:
                counts["first_alarm_s"] = ns * 1e-9
    with document_loop(doc) as loop:
        loop.run(on_tick)
    return {"scenario": name, "seed": seed, **counts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    args = parser.parse_args()
    runs = []
    for name in args.scenarios:
        for seed in range(1, args.seeds + 1):
            r = run(name, seed, args.duration)
            runs.append(r)
            print(f"{name:<22} seed {seed}: {r['ticks']} ticks, true contact ticks "
                  f"{r['contact_ticks']}, alarm ticks {r['alarm_ticks']}"
                  + (f" (first at {r['first_alarm_s']:.3f} s)" if r["alarm_ticks"] else ""),
                  flush=True)
    false = sum(r["alarm_ticks"] > 0 and r["contact_ticks"] == 0 for r in runs)
    print(f"runs with a false alarm: {false} of {len(runs)} ({args.duration:g} s each)")
    write_results("false_alarms", {"duration_s": args.duration, "runs": runs,
                                   "runs_with_false_alarm": false})


if __name__ == "__main__":
    main()
