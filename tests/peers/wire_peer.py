"""A scripted peer for the process tests: sends or receives protected frames.

  python tests/peers/wire_peer.py send -i IF -c CH [--bus-kwargs port=P] --count N [--period-ms 5] [--corrupt K]
  python tests/peers/wire_peer.py recv -i IF -c CH [--bus-kwargs port=P] --count N --ready FILE
The receiver prints one JSON line with what it saw.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


from abs_common.bus import add_bus_arguments, open_bus, spec_from_args
from abs_common.dbc import load_contract
from abs_common.wire import OK, Encoder, Parser


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("mode", choices=("send", "recv"))
    add_bus_arguments(p)
    p.add_argument("--count", type=int, default=100)
    p.add_argument("--period-ms", type=float, default=2.0)
    p.add_argument("--corrupt", type=int, default=-1, help="corrupt the CRC of frame K")
    p.add_argument("--ready")
    a = p.parse_args()
    bus, why = open_bus(spec_from_args(a))
    c = load_contract()
    try:
        if a.mode == "send":
            enc = Encoder(c, ["WHEEL_SPEEDS"])
            for k in range(a.count):
                m = enc.encode("WHEEL_SPEEDS", {"WheelQual_F": 0, "WheelQual_R": 1, "WheelSpeed_F": k * 0.25, "WheelSpeed_R": 600.0})
                if k == a.corrupt:
                    m.data[0] ^= 0xFF
                bus.send(m)
                time.sleep(a.period_ms / 1000)
            return
        par = Parser(c, ["WHEEL_SPEEDS"], timeout_cycles=1000)
        results: dict[str, int] = {}
        last = None
        if a.ready:
            Path(a.ready).write_text("ready")
        deadline = time.monotonic() + 60
        while sum(results.values()) < a.count and time.monotonic() < deadline:
            m = bus.recv(timeout=1.0)
            if m is None or m.arbitration_id != c.message("WHEEL_SPEEDS").frame_id:
                continue
            r = par.feed(m, time.monotonic_ns())
            results[r] = results.get(r, 0) + 1
            if r == OK:
                last = par.values("WHEEL_SPEEDS")
        print(json.dumps({"bus": why, "results": results, "last": last}))
    finally:
        bus.shutdown()


if __name__ == "__main__":
    main()
