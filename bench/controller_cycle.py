"""Time per control cycle of the controller node: check and decode the cycle's three
sensor frames, estimate, control, encode and protect the output frames.

Frames come from a recorded lock-step run of the paper's Fig. 5 scenario (regenerated
in-process if missing), so the controller is in ABS control most of the time. Prints
JSON with p50/p99/max per E2E backend.

    python bench/controller_cycle.py [--cycles 20000]
"""

from __future__ import annotations

import argparse
import gc
import json
import tempfile
import time
from pathlib import Path


import numpy as np

from abs_common.dbc import load_contract
from abs_common.e2e import Profile2, available_backends
from abs_node.config import load_abs
from abs_node.node import AbsNode
from abs_testcell.inproc import run_inproc
from abs_common.logs import iter_log

RX = {0x100, 0x110, 0x120}


def cycles_from_log(path: Path) -> list[list]:
    out, cur = [], []
    for m in iter_log(path):
        if m.arbitration_id in RX:
            cur.append(m)
            if m.arbitration_id == 0x100:  # the trigger closes the cycle's sensor frames
                out.append(cur)
                cur = []
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=20000)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    log = run_inproc("fig5_dry_slip010", tmp).log_path
    cycles = cycles_from_log(log)
    contract = load_contract()
    results = {}
    for backend in available_backends():
        cfg = load_abs()
        times = []
        gc.freeze()
        gc.disable()
        done = 0
        while done < a.cycles:
            node = AbsNode(cfg, contract, Profile2(backend))
            for k, frames in enumerate(cycles):
                now = k * 5_000_000
                t0 = time.perf_counter_ns()
                for m in frames:
                    node.feed(m, now)
                node.step(now)
                times.append(time.perf_counter_ns() - t0)
                done += 1
                if done >= a.cycles:
                    break
        gc.enable()
        us = np.asarray(times[200:]) / 1000.0
        results[backend] = {
            "cycles": len(us),
            "p50_us": round(float(np.percentile(us, 50)), 1),
            "p99_us": round(float(np.percentile(us, 99)), 1),
            "max_us": round(float(us.max()), 1),
            "mean_us": round(float(us.mean()), 1),
        }
    print(json.dumps({"benchmark": "controller_cycle", "frames_per_cycle_in": 3, "goal_p99_us": 50, "backends": results}, indent=2))


if __name__ == "__main__":
    main()
