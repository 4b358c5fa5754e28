"""Benchmark: ``freeflyer campaign`` throughput on Dask with 1 and 2 local workers.

For each worker count, a LocalCluster on 127.0.0.1 (one thread per worker
process) and the campaign on it (``config/campaigns/example_small.yaml``
unless told otherwise) into a fresh directory:

* **runs per hour**: runs / wall time from the first submission to the last
  result (the cluster's start excluded, printed apart), and the **scaling
  ratio** of 2 workers against 1;
* **per run**: the start-up (the stages built from their parameter files,
  ``setup_s``), the run itself (the loop, ``wall_s``) and the analysis (its bag
  read back and the metrics, ``analysis_s``), medians over the runs;
* **memory per worker**: each worker process's peak resident set (``ru_maxrss``).

Prints the figures and writes ``bench/results/campaign.json``. The machine's
load (``/proc/loadavg``) is printed with them: other processes share its cores.
"""
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from common import write_results

from sim_bridge.config import CONFIG_DIR
from tools.campaign.engine import CampaignOptions, run_campaign

CAMPAIGN = CONFIG_DIR / "campaigns" / "example_small.yaml"


def _peak_rss_mb() -> float:
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure(campaign: Path, workers: int, runs: int) -> dict:
    """One campaign on a fresh LocalCluster of ``workers`` processes."""
    from distributed import Client, LocalCluster
    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      host="127.0.0.1", dashboard_address=None) as cluster, \
            Client(cluster) as client, tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter() - t0
        out = Path(tmp) / "out"
        t1 = time.perf_counter()
        code = run_campaign(CampaignOptions(campaign, out, runs=runs,
                                            scheduler=cluster.scheduler_address))
        span = time.perf_counter() - t1
        rows = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
        rss = sorted(client.run(_peak_rss_mb).values())
    ok = [r for r in rows if r["status"] == "ok"]

    def median(key: str) -> float:
        return statistics.median(r[key] for r in ok)
    return {"workers": workers, "runs": runs, "ok": len(ok), "exit_code": code,
            "cluster_start_s": started, "campaign_s": span, "runs_per_hour": runs / span * 3600,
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
        print(f"{r['workers']} worker(s): {r['runs_per_hour']:.0f} runs/h ({r['ok']}/{r['runs']} "
              f"ok in {r['campaign_s']:.1f} s; cluster start {r['cluster_start_s']:.1f} s); per "
              f"run: start-up {r['setup_s_median']:.2f} s, run {r['run_s_median']:.2f} s, "
              f"analysis {r['analysis_s_median']:.2f} s; peak RSS per worker "
              f"{', '.join(f'{m:.0f}' for m in r['peak_rss_mb_per_worker'])} MB")
    print(f"scaling 2 / 1 workers: {results['scaling_ratio']:.2f}x; load average "
          f"{' '.join(load)} before, {' '.join(results['loadavg_after'])} after")
    write_results("campaign", results)


if __name__ == "__main__":
    main()
