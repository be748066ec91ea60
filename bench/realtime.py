"""Real-time figures of a 10 s run at 5 ms over udp_multicast (or any bus by flag):
sensor-to-command latency from the log, the controller's late cycles (ABS_TIMING) and
the plant's own. Prints JSON.

    python bench/realtime.py [--sched-fifo] [--pin] [-i socketcan -c vcan0]
"""

from __future__ import annotations

import argparse
import json
import re
import tempfile
from pathlib import Path


from abs_common.bus import add_bus_arguments, spec_from_args
from abs_testcell import report
from abs_common.logs import read_log
from abs_testcell.runner import run_scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sched-fifo", action="store_true")
    ap.add_argument("--pin", action="store_true")
    ap.add_argument("--scenario", default="realtime_10s")
    add_bus_arguments(ap)
    a = ap.parse_args()
    out = Path(tempfile.mkdtemp())
    res = run_scenario(
        a.scenario, out, realtime=True, bus=spec_from_args(a),
        rt_args=((["--sched-fifo", "50"] if a.sched_fifo else []) + (["--cpu", "1"] if a.pin else []),
                 (["--sched-fifo", "40"] if a.sched_fifo else []) + (["--cpu", "0"] if a.pin else [])),
    )
    m = report.compute(read_log(res.log_path))
    plant = (out / "plant_node.stderr").read_text()
    late = re.search(r"(\d+) late cycles \(worst (\d+) us\)", plant)
    ts = m.get("timing_stats", {})
    print(json.dumps({
        "benchmark": "realtime",
        "scenario": a.scenario,
        "bus": res.bus,
        "sched_fifo": a.sched_fifo,
        "pinned": a.pin,
        "latency_ms_p50": ts.get("latency_ms_p50"),
        "latency_ms_p99": ts.get("latency_ms_p99"),
        "latency_ms_max": ts.get("latency_ms_max"),
        "commands": ts.get("latency_samples"),
        "controller_late_cycles": ts.get("late_cycles"),
        "controller_worst_lateness_us": ts.get("worst_lateness_us"),
        "controller_max_cycle_us": ts.get("max_cycle_time_us"),
        "plant_late_cycles": int(late.group(1)) if late else None,
        "plant_worst_lateness_us": int(late.group(2)) if late else None,
        "goal": {"latency_ms_p99_max": 2.0, "deadline_misses": 0},
    }, indent=2))


if __name__ == "__main__":
    main()
