"""Cost of authenticated valve commands (SecOC style); prints JSON.

    python bench/secoc.py [--out out/secoc] [--no-realtime]

- compute: sign (controller) and verify (plant) of one command, microseconds;
- bus load at a 5 ms period with and without VALVE_CMD_AUTH (worst-case stuffing);
- latency, measured on a real bus: two 10 s real-time runs over udp_multicast, one
  plain (realtime_10s) and one authenticated (authenticated); from each log, the time
  from the trigger frame (WHEEL_SPEEDS) to the VALVE_CMD answering it and, with
  authentication, to its VALVE_CMD_AUTH (the moment the plant may apply it).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import timeit
from pathlib import Path


import can
import numpy as np

from abs_common.busload import bus_load
from abs_common.dbc import load_contract
from abs_common.secoc import FreshnessStore, Signer, Verifier

ROOT = Path(__file__).resolve().parents[1]


def latencies(log: Path) -> dict:
    ws, cmd, auth = 0x100, 0x0A0, 0x0A1
    t_trig = None
    to_cmd, to_auth = [], []
    t_cmd = None
    for m in can.LogReader(str(log)):
        if m.arbitration_id == ws:
            t_trig = m.timestamp
        elif m.arbitration_id == cmd and t_trig is not None:
            t_cmd = m.timestamp
            to_cmd.append(t_cmd - t_trig)
        elif m.arbitration_id == auth and t_trig is not None and t_cmd is not None:
            to_auth.append(m.timestamp - t_trig)
            t_cmd = None

    def stats(x: list[float]) -> dict | None:
        if not x:
            return None
        a = np.array(x) * 1e6
        return {"n": len(a), "median_us": round(float(np.median(a)), 1), "p99_us": round(float(np.percentile(a, 99)), 1),
                "max_us": round(float(a.max()), 1)}

    return {"trigger_to_command": stats(to_cmd), "trigger_to_authenticator": stats(to_auth)}


def main() -> int:
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("--out", default="out/secoc")
    a.add_argument("--no-realtime", action="store_true")
    args = a.parse_args()
    key = os.urandom(16)
    s = Signer(key, 33, FreshnessStore(None))
    v = Verifier(key, 33)
    payload = bytes(range(8))
    n = 20000
    sign_us = timeit.timeit(lambda: s.sign(payload), number=n) / n * 1e6
    pairs = [(payload, *s.sign(payload)) for _ in range(n)]
    it = iter(pairs)
    verify_us = timeit.timeit(lambda: v.verify(*next(it)), number=n) / n * 1e6
    c = load_contract()
    plain, auth = bus_load(c, 5.0), bus_load(c, 5.0, include_auth=True)
    res: dict = {
        "sign_us": round(sign_us, 2),
        "verify_us": round(verify_us, 2),
        "bus_load_worst_case_pct": {"plain": round(plain.worst_case * 100, 1), "authenticated": round(auth.worst_case * 100, 1)},
        "bus_load_nominal_pct": {"plain": round(plain.nominal * 100, 1), "authenticated": round(auth.nominal * 100, 1)},
        "frames_per_s": {"plain": plain.frames_per_s, "authenticated": auth.frames_per_s},
        "authenticator_frame_time_us_500k": round((47 + 64 + (34 + 64 - 1) // 4) / 500_000 * 1e6, 1),
    }
    if not args.no_realtime:
        out = Path(args.out)
        for name, scen in (("plain", "realtime_10s"), ("authenticated", "authenticated")):
            d = out / name
            p = subprocess.run([sys.executable, "-m", "abs_testcell.cli", "run", scen, "--realtime", "--out", str(d), "--no-plot"],
                               cwd=ROOT, capture_output=True, text=True)
            if p.returncode != 0:
                res[name] = {"error": p.stderr[-500:]}
                continue
            res[name] = latencies(d / "run.log")
            pl = (d / "plant_node.stderr").read_text().strip().splitlines()
            res[name]["plant"] = pl[-1] if pl else None
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
