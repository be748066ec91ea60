"""Counts the controller's frames on a bus until it has been quiet for 3 s (or, with
--stop-on-fault, until its ABS_STATUS first reports a fault); prints JSON."""

from __future__ import annotations

import argparse
import json
import time


from abs_common.bus import add_bus_arguments, open_bus, spec_from_args
from abs_common.dbc import load_contract


def main() -> None:
    a = argparse.ArgumentParser()
    add_bus_arguments(a)
    a.add_argument("--seconds", type=float, default=60)
    a.add_argument("--stop-on-fault", action="store_true")
    args = a.parse_args()
    bus, _ = open_bus(spec_from_args(args))
    c = load_contract()
    st = c.message("ABS_STATUS")
    cmd = c.message("VALVE_CMD").frame_id
    counts = {"VALVE_CMD": 0, "ABS_STATUS": 0, "active_max": 0, "fault_max": 0, "status_before_fault": None, "first_fault": None}
    end = time.monotonic() + args.seconds
    last = None
    try:
        while time.monotonic() < end:
            m = bus.recv(timeout=0.5)
            if m is None:
                if last and time.monotonic() - last > 3:
                    break
                continue
            if m.arbitration_id == cmd:
                counts["VALVE_CMD"] += 1
                last = time.monotonic()
            elif m.arbitration_id == st.frame_id and len(m.data) == st.dlc:
                d = st.cantools_message.decode(m.data, decode_choices=False)
                counts["ABS_STATUS"] += 1
                counts["active_max"] = max(counts["active_max"], int(d["Active_F"]))
                counts["fault_max"] = max(counts["fault_max"], int(d["FaultCode"]))
                if d["FaultCode"] and counts["status_before_fault"] is None:
                    counts["status_before_fault"] = counts["ABS_STATUS"] - 1
                    counts["first_fault"] = st.cantools_message.decode(m.data)["FaultCode"].name
                    if args.stop_on_fault:
                        break
    finally:
        bus.shutdown()
    print(json.dumps(counts))


if __name__ == "__main__":
    main()
