"""Campaign throughput: five-second stops per second on a local Dask cluster of 1 and 2
worker processes (each run an in-process lock-step closed loop, reported from its log),
timed on a started and warmed cluster (its start-up, a few seconds, is printed apart).

    .venv/bin/python bench/campaign.py [--runs 40]

Prints JSON: runs per second per worker count, the speed-up, and stops per hour.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from abs_testcell.campaign import CampaignSpec, run_campaign

STOP = {"initial_speed_mps": 17.88, "pedal": {"apply_at_s": 1.7}, "surfaces": {"front": "dry_drum", "rear": "dry_drum"}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=40)
    a = ap.parse_args()
    out = {"benchmark": "campaign", "cpus": os.cpu_count(), "stop": "dry drum, 40 mph, pedal at 1.7 s: a five-second run", "workers": {}}
    for n in (1, 2):
        spec = CampaignSpec(description="bench", members=("drum",), scenarios={"stop": STOP}, laws=("robust",),
                            seeds=tuple(range(1, a.runs + 1)), constants="shipped")
        with tempfile.TemporaryDirectory() as tmp:
            # one local cluster of n worker processes (as `abs-testcell campaign --workers n`
            # starts), warmed by one run per worker (imports, JIT caches); then the timed
            # campaign on it: the throughput of the runs, the cluster's start-up apart
            from dask.distributed import LocalCluster

            t_start = time.perf_counter()
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
                startup = time.perf_counter() - t_start
                warm = CampaignSpec(description="warm-up", members=("drum",), scenarios={"stop": STOP}, laws=("robust",),
                                    seeds=tuple(range(1000, 1000 + n)), constants="shipped")
                run_campaign(warm, Path(tmp) / "w", scheduler=cluster.scheduler_address, plots=False)
                t0 = time.perf_counter()
                res = run_campaign(spec, Path(tmp) / "c", scheduler=cluster.scheduler_address, plots=False)
                wall = time.perf_counter() - t0
        sim_s = sum(r.get("cycles", 0) or 0 for r in res.rows) * 0.005
        out["workers"][str(n)] = {"runs": res.ran, "wall_s": round(wall, 2), "cluster_startup_s": round(startup, 2),
                                  "runs_per_s": round(res.ran / wall, 2),
                                  "simulated_s_per_wall_s": round(sim_s / wall, 1), "errors": sum(1 for r in res.rows if r.get("error"))}
    r1, r2 = out["workers"]["1"]["runs_per_s"], out["workers"]["2"]["runs_per_s"]
    out["speedup_2_over_1"] = round(r2 / r1, 2)
    out["stops_per_hour_2_workers"] = round(r2 * 3600)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
