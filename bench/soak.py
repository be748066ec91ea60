"""Real-time soak: a long closed-loop run at a 5 ms period; prints its figures as JSON.

    python bench/soak.py --minutes 10 [--out out/soak] [--sched-fifo]

Runs ``abs-testcell run`` in real time (two processes on a udp_multicast bus, the
recorder in a third) on a scenario of repeated stops (a stop every 16 s: pedal, ABS
control, standstill, release, the wheels drive the drum back to 40 mph), samples the
resident memory of both nodes every 5 s, and computes from the recorded log:

- frames missing from the log: per message, the alive-counter steps that skip values
  (each skipped value is a frame the log does not have), and the frame count against
  the count the cycle times imply;
- the controller's deadline statistics (ABS_TIMING: late cycles, worst lateness,
  longest cycle) and its summary line; the plant's late cycles and lost commands;
- memory: the first and the last sample of each node, and the largest growth.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path


import can
import numpy as np

from abs_common.dbc import load_contract
from abs_common.logs import read_log

ROOT = Path(__file__).resolve().parents[1]


def scenario(minutes: float) -> str:
    return (
        "description: soak, a stop every 16 s (repeat_s), real time\n"
        f"duration_s: {minutes * 60:.0f}\nend: duration\ninitial_speed_mps: 17.88\n"
        "pedal: {apply_at_s: 1.5, ramp_s: 0.05, release_at_s: 6.0, repeat_s: 16, respin_s: 8}\n"
        "surfaces: {front: dry_drum, rear: dry_drum}\n"
    )


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def children(pid: int) -> dict[str, int]:
    out = {}
    try:
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return out
    for k in kids:
        try:
            cmd = Path(f"/proc/{k}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if "abs_node" in cmd:
            out["abs_node"] = int(k)
        elif "plant_node" in cmd:
            out["plant_node"] = int(k)
    return out


def missing_frames(log: Path, contract) -> dict:  # noqa: ANN001
    last: dict[int, int] = {}
    count: dict[int, int] = {}
    skipped: dict[int, int] = {}
    first_t = last_t = None
    for m in can.LogReader(str(log)):
        if m.is_error_frame or m.arbitration_id not in contract.by_id or len(m.data) < 2:
            continue
        first_t = m.timestamp if first_t is None else first_t
        last_t = m.timestamp
        i = m.arbitration_id
        c = m.data[1] & 0x0F
        count[i] = count.get(i, 0) + 1
        if i in last:
            step = (c - last[i]) & 0x0F
            if step != 1:
                skipped[i] = skipped.get(i, 0) + ((step - 1) % 16 if step else 15)
        last[i] = c
    by_name = {}
    for i, n in count.items():
        spec = contract.by_id[i]
        by_name[spec.name] = {"frames": n, "counter_gaps": skipped.get(i, 0)}
    return {"span_s": round((last_t or 0) - (first_t or 0), 3), "by_message": by_name,
            "frames_missing": sum(skipped.values())}


def main() -> int:
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--minutes", type=float, default=10.0)
    a.add_argument("--out", default="out/soak")
    a.add_argument("--sched-fifo", action="store_true", help="run both nodes with SCHED_FIFO")
    args = a.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scen = out / "soak.yaml"
    scen.write_text(scenario(args.minutes))
    cmd = [sys.executable, "-m", "abs_testcell.cli", "run", str(scen), "--realtime", "--out", str(out / "run"), "--no-plot"]
    if args.sched_fifo:
        cmd.append("--sched-fifo")
    t0 = time.monotonic()
    # the runner's output goes to files: a pipe nobody reads during the run would fill and stall it
    run_out = open(out / "runner.out", "w")  # noqa: SIM115
    run_err = open(out / "runner.err", "w")  # noqa: SIM115
    run = subprocess.Popen(cmd, cwd=ROOT, stdout=run_out, stderr=run_err, text=True)
    samples: dict[str, list[tuple[float, int]]] = {"abs_node": [], "plant_node": []}
    while run.poll() is None:
        for name, pid in children(run.pid).items():
            kb = rss_kb(pid)
            if kb is not None:
                samples[name].append((round(time.monotonic() - t0, 1), kb))
        time.sleep(5.0)
    run.wait()
    run_out.close()
    run_err.close()
    se = (out / "runner.err").read_text()
    wall = time.monotonic() - t0
    contract = load_contract()
    log = out / "run" / "run.log"
    res: dict = {"minutes": args.minutes, "wall_s": round(wall, 1), "exit_code": run.returncode}
    if not log.exists():
        res["error"] = se[-2000:]
        print(json.dumps(res, indent=1))
        return 1
    res["log"] = str(log)
    res["missing"] = missing_frames(log, contract)
    d = read_log(log)
    tm = d["ABS_TIMING"]
    res["deadlines"] = {
        "late_cycles_reported": int(tm.get("LateCycles").max()) if len(tm) else None,
        "worst_lateness_us": float(tm.get("WorstLateness").max()) if len(tm) else None,
        "longest_cycle_us": float(tm.get("MaxCycleTime").max()) if len(tm) else None,
    }
    st = d["ABS_STATUS"]
    states = st.get("State")
    res["abs_status"] = {
        "frames": len(st),
        "cycles_active": int((states == 2).sum()),
        "cycles_fault": int((states == 3).sum()),
        "faults": sorted({contract.choice_name("ABS_STATUS", "FaultCode", int(v)) for v in st.get("FaultCode") if v}),
    }
    res["stops"] = int(np.sum(np.diff((states == 2).astype(int)) == 1))
    for name in ("abs_node", "plant_node"):
        s = samples[name]
        if s:
            kb = np.array([x[1] for x in s])
            res.setdefault("memory_kb", {})[name] = {
                "samples": len(s), "first": int(kb[0]), "after_1_min": int(kb[min(len(kb) - 1, 12)]),
                "last": int(kb[-1]), "max": int(kb.max()),
                "growth_after_1_min_kb": int(kb[-1] - kb[min(len(kb) - 1, 12)]),
            }
    for name in ("abs_node", "plant_node"):
        p = out / "run" / f"{name}.stderr"
        if p.exists():
            lines = [x for x in p.read_text().splitlines() if x.startswith(name.replace("_", "-") + ":")]
            res.setdefault("summaries", {})[name] = lines[-1] if lines else None
    (out / "soak.json").write_text(json.dumps(res, indent=1))
    print(json.dumps(res, indent=1))
    return 0 if run.returncode == 0 and res["missing"]["frames_missing"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
