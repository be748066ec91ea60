"""Replay throughput against the bare baseline, on the same log in the same run.

The baseline is python-can's LogReader with cantools decoding every frame (the
cheapest thing that turns a log into signals). The replay is the whole thing: read,
check (DLC, E2E CRC, counter, timeouts), decode, estimate, control, compare. The log
is a lock-step test-cell recording, repeated to ``--minutes`` of traffic, in each
format. Prints JSON with both rates and their ratio (goal: at least 0.5).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path


import can

from abs_common.dbc import load_contract
from abs_node.config import load_abs
from abs_node.replay import replay
from abs_testcell.inproc import run_inproc
from abs_common.logs import iter_log


def long_log(src: Path, dst: Path, repeat: int) -> int:
    """The recording repeated back to back, with increasing timestamps and SIM_TIME values."""
    msgs = list(can.LogReader(str(src)))
    span = msgs[-1].timestamp + 0.005
    n = 0
    c = load_contract()
    sim = c.message("SIM_TIME")
    from abs_common.wire import Encoder

    enc = Encoder(c, ["SIM_TIME"])
    with can.Logger(str(dst)) as w:
        for r in range(repeat):
            for m in msgs:
                if m.arbitration_id == sim.frame_id:
                    t_us = int(sim.cantools_message.decode(m.data)["SimTimeUs"]) + int(r * span * 1e6)
                    m = enc.encode("SIM_TIME", {"SimTimeUs": t_us}, timestamp=m.timestamp)
                w.on_message_received(can.Message(timestamp=m.timestamp + r * span, arbitration_id=m.arbitration_id,
                                                  data=m.data, is_extended_id=False))
                n += 1
    return n


def baseline(path: Path) -> float:
    db = load_contract().db
    t0 = time.perf_counter()
    n = 0
    for m in can.LogReader(str(path)):
        try:
            db.decode_message(m.arbitration_id, m.data)
        except KeyError:
            pass
        n += 1
    return n / (time.perf_counter() - t0)


def ours(path: Path, cfg_path: Path) -> tuple[float, int]:
    cfg = load_abs(cfg_path)
    c = load_contract()
    t0 = time.perf_counter()
    res = replay(iter_log(path), cfg, c, status_frames=False)  # as `abs-node replay LOG --no-report`
    rate = res.frames / (time.perf_counter() - t0)
    res.comparison(1.0)
    return rate, res.frames


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=20, help="copies of a 4.8 s stop (20: 96 s of traffic)")
    ap.add_argument("--formats", nargs="+", default=["log", "asc", "blf", "csv", "trc"])
    ap.add_argument("--trials", type=int, default=4)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    run = run_inproc("fig5_dry_slip010", tmp / "run")
    base_log = tmp / "long.log"
    frames = long_log(run.log_path, base_log, a.repeat)
    rows = {}
    for fmt in a.formats:
        path = base_log if fmt == "log" else tmp / f"long.{fmt}"
        if fmt != "log":
            with can.Logger(str(path)) as w:
                for m in can.LogReader(str(base_log)):
                    w.on_message_received(m)
        bs, rs = [], []
        for _ in range(a.trials):  # interleaved, best of each: this machine's speed drifts
            bs.append(baseline(path))
            rs.append(ours(path, tmp / "run" / "abs_node.yaml"))
        b = max(bs)
        r, n = max(rs, key=lambda x: x[0])
        rows[fmt] = {"frames": n, "baseline_fps": round(b), "replay_fps": round(r), "ratio": round(r / b, 3)}
    print(json.dumps({"benchmark": "replay", "frames_per_log": frames, "formats": rows, "goal_ratio": 0.5}, indent=2))


if __name__ == "__main__":
    main()
