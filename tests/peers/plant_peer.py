"""A scripted controller for the plant process tests.

Answers each SIM_TIME (lock-step) or WHEEL_SPEEDS (real time) with a VALVE_CMD that
holds the pressure (both valves closed, ACTIVE) until cycle --hold, then stays silent.
Prints one JSON line: frames seen per message, order facts and the last brake status.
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
    a = argparse.ArgumentParser()
    add_bus_arguments(a)
    a.add_argument("--hold", type=int, default=100)
    a.add_argument("--realtime", action="store_true")
    a.add_argument("--ready", required=True)
    a.add_argument("--seconds", type=float, default=600)
    args = a.parse_args()
    bus, _ = open_bus(spec_from_args(args))
    c = load_contract()
    rx = ["WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS", "PLANT_TRUTH", "PLANT_STATE", "PLANT_INFO", "SIM_TIME"]
    par = Parser(c, rx, timeout_cycles=1000)
    enc = Encoder(c, ["VALVE_CMD"])
    by_id = {c.message(n).frame_id: n for n in rx}
    counts = {n: 0 for n in rx}
    trigger = "WHEEL_SPEEDS" if args.realtime else "SIM_TIME"
    last_plant_before_sim = []
    prev = None
    cycles = 0
    ws_times = []
    Path(args.ready).write_text("ready")
    end = time.monotonic() + args.seconds
    idle_since = time.monotonic()
    try:
        while time.monotonic() < end:
            m = bus.recv(timeout=0.5)
            if m is None:
                if cycles and time.monotonic() - idle_since > 20:
                    break
                continue
            name = by_id.get(m.arbitration_id)
            if name is None:
                continue
            idle_since = time.monotonic()
            if par.feed(m, time.monotonic_ns()) != OK:
                continue
            counts[name] += 1
            if name == "SIM_TIME":
                last_plant_before_sim.append(prev)
            if name == "WHEEL_SPEEDS":
                ws_times.append(time.monotonic())
            prev = name
            if name == trigger:
                cycles += 1
                if cycles <= args.hold:
                    bus.send(enc.encode("VALVE_CMD", {"Mode_F": 1, "Mode_R": 1, "ApplyDuty_F": 0, "ReleaseDuty_F": 0,
                                                      "ApplyDuty_R": 0, "ReleaseDuty_R": 0, "TriggerCounter": 0}))
    finally:
        bus.shutdown()
    gaps = [b - a for a, b in zip(ws_times, ws_times[1:])]
    print(json.dumps({
        "counts": counts,
        "before_sim": sorted(set(x for x in last_plant_before_sim if x)),
        "brake": par.values("BRAKE_STATUS"),
        "truth": par.values("PLANT_TRUTH"),
        "ws_period_ms": 1000 * sum(gaps) / len(gaps) if gaps else None,
    }))


if __name__ == "__main__":
    main()
