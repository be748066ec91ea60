"""Real-time factor of the emulator with no bus: simulated seconds per wall second.

One stop (40 mph, dry drum, full pedal, base braking) at the 0.1 ms sub-step on one
core, the cost against the sub-step, and the throughput of many runs at once (one
process per core). Prints JSON.

    python bench/plant_rtf.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import time


from abs_common import config as cfgmod
from plant_node import core
from plant_node.config import PlantConfig, Scenario
from plant_node.batch import simulate

SCEN = {"pedal": {"apply_at_s": 0.5, "ramp_s": 0.05}, "duration_s": 10.0}


def one(substep_ms: float = 0.1, seed: int = 1, sensors: bool = True) -> tuple[float, float]:
    p = cfgmod.build(PlantConfig, {"substep_ms": substep_ms}, "bench")
    s = cfgmod.build(Scenario, dict(SCEN, seed=seed), "bench")
    t0 = time.perf_counter()
    rec = simulate(p, s, sensors=sensors)
    wall = time.perf_counter() - t0
    return rec.t[-1], wall


def _worker(seed: int) -> tuple[float, float]:
    return one(0.1, seed)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    one()  # compile / load the kernel
    runs = [one() for _ in range(a.repeat)]
    phys = [one(sensors=False) for _ in range(a.repeat)]
    sim_s = runs[0][0]
    best = min(w for _, w in runs)
    med = sorted(w for _, w in runs)[len(runs) // 2]
    sub = {}
    for h in (0.1, 0.05, 0.02, 0.01):
        one(h)
        s, w = min((one(h) for _ in range(3)), key=lambda r: r[1])
        sub[str(h)] = {"wall_s": round(w, 4), "rtf": round(s / w, 1)}
    ncpu = os.cpu_count() or 1
    many = {}
    for n in (1, ncpu, 4 * ncpu):
        with mp.get_context("fork").Pool(min(n, ncpu)) as pool:
            pool.map(_worker, range(min(n, ncpu)))  # warm each worker
            t0 = time.perf_counter()
            res = pool.map(_worker, range(n))
            wall = time.perf_counter() - t0
        many[str(n)] = {"runs": n, "wall_s": round(wall, 3), "simulated_s_per_wall_s": round(sum(r[0] for r in res) / wall, 1)}
    print(json.dumps({
        "benchmark": "plant_rtf",
        "jit": core.JIT,
        "machine": {"cpus": ncpu, "python": platform.python_version(), "processor": platform.machine()},
        "one_stop": {"simulated_s": round(sim_s, 3), "substep_ms": 0.1, "wall_s_best": round(best, 4),
                     "wall_s_median": round(med, 4), "rtf_best": round(sim_s / best, 1), "rtf_median": round(sim_s / med, 1),
                     "note": "physics, valves, hydraulics and every sensor and truth frame's signals each period"},
        "physics_only": {"rtf_best": round(sim_s / min(w for _, w in phys), 1),
                         "rtf_median": round(sim_s / sorted(w for _, w in phys)[len(phys) // 2], 1)},
        "substep": sub,
        "many_runs": many,
        "goal_rtf": 100,
    }, indent=2))


if __name__ == "__main__":
    main()
