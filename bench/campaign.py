"""Benchmark: ``freeflyer campaign`` throughput on Dask with 1 and 2 local workers.

For each worker count, a LocalCluster on 127.0.0.1 (one thread per worker
process, as ``freeflyer campaign`` makes it) and the campaign's runs on it
(``config/campaigns/example_small.yaml`` unless told otherwise), each the
command's task (:func:`tools.campaign.run.execute`):

* **runs per hour**: runs / wall time from the first submission to the last
  result, and the **scaling ratio** of 2 workers against 1. Apart: the
  cluster's start, which includes the workers' import of the run's modules
  (pinocchio, the stages: spawned workers import this script's imports);
* **per run**: the start-up (the stages built from their parameter files,
  ``setup_s``), the run itself (the loop, ``wall_s``) and the analysis (its bag
  read back and the metrics, ``analysis_s``), medians over the runs;
* **memory per worker**: each worker process's peak resident set (``ru_maxrss``).

Prints the figures and writes ``bench/results/campaign.json``. The machine's
load (``/proc/loadavg``) is printed with them: other processes share its cores.
"""
from __future__ import annotations

import argparse
import logging
import statistics
import time
from pathlib import Path

from common import write_results

from sim_bridge.config import CONFIG_DIR
from tools.campaign.run import execute
from tools.campaign.spec import load_campaign, run_inputs

CAMPAIGN = CONFIG_DIR / "campaigns" / "example_small.yaml"


def _peak_rss_mb() -> float:
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure(campaign: Path, workers: int, runs: int) -> dict:
    """The campaign's runs on a fresh LocalCluster of ``workers`` processes."""
    from distributed import Client, LocalCluster
    c = load_campaign(campaign)
    inputs = [run_inputs(c, run) for run in range(runs)]
    clock = time.perf_counter
    t0 = clock()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      host="127.0.0.1", dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        t1 = clock()
        rows = client.gather(client.map(execute, inputs, time_limit=c.time_limit,
                                        keep_dir=None, pure=False))
        span = clock() - t1
        rss = sorted(client.run(_peak_rss_mb).values())

    def median(key: str) -> float:
        return statistics.median(r[key] for r in rows)
    return {"workers": workers, "runs": runs, "cluster_start_s": t1 - t0,
            "campaign_s": span, "runs_per_hour": runs / span * 3600,
            "setup_s_median": median("setup_s"), "run_s_median": median("wall_s"),
            "analysis_s_median": median("analysis_s"), "total_s_median": median("total_s"),
            "peak_rss_mb_per_worker": rss}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--campaign", type=Path, default=CAMPAIGN)
    p.add_argument("--runs", type=int, default=8)
    args = p.parse_args()
    load = Path("/proc/loadavg").read_text().split()[:3]
    results = {"campaign": str(args.campaign), "loadavg_before": load,
               "by_workers": [measure(args.campaign, w, args.runs) for w in (1, 2)]}
    one, two = results["by_workers"]
    results["scaling_ratio"] = two["runs_per_hour"] / one["runs_per_hour"]
    results["loadavg_after"] = Path("/proc/loadavg").read_text().split()[:3]
    for r in results["by_workers"]:
        print(f"{r['workers']} worker(s): {r['runs_per_hour']:.0f} runs/h ({r['runs']} runs in "
              f"{r['campaign_s']:.1f} s; cluster start {r['cluster_start_s']:.1f} s); per "
              f"run: start-up {r['setup_s_median']:.2f} s, run {r['run_s_median']:.2f} s, "
              f"analysis {r['analysis_s_median']:.2f} s; peak RSS per worker "
              f"{', '.join(f'{m:.0f}' for m in r['peak_rss_mb_per_worker'])} MB")
    print(f"scaling 2 / 1 workers: {results['scaling_ratio']:.2f}x; load average "
          f"{' '.join(load)} before, {' '.join(results['loadavg_after'])} after")
    write_results("campaign", results)


if __name__ == "__main__":
    main()
