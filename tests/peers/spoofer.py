"""A third node that sends frames with the controller's command ID; prints how many.

--mode bad_crc: VALVE_CMD frames (full apply) whose CRC is wrong, about 1 kHz.
"""

from __future__ import annotations

import argparse
import time


import can

from abs_common.bus import add_bus_arguments, open_bus, spec_from_args
from abs_common.dbc import load_contract
from abs_common.e2e import Profile2


def main() -> None:
    a = argparse.ArgumentParser()
    add_bus_arguments(a)
    a.add_argument("--seconds", type=float, default=1.0)
    a.add_argument("--mode", choices=["bad_crc"], default="bad_crc")
    args = a.parse_args()
    bus, _ = open_bus(spec_from_args(args))
    c = load_contract()
    cmd = c.message("VALVE_CMD")
    e2e = Profile2()
    n = 0
    end = time.monotonic() + args.seconds
    try:
        while time.monotonic() < end:
            raw = bytearray(cmd.cantools_message.encode({"CRC": 0, "AliveCounter": n & 15, "Mode_F": 1, "Mode_R": 1, "ApplyDuty_F": 100,
                                                         "ReleaseDuty_F": 0, "ApplyDuty_R": 100, "ReleaseDuty_R": 0, "TriggerCounter": 0}))
            e2e.protect(raw, cmd.data_ids)
            raw[0] ^= 0x5A  # the CRC is wrong
            bus.send(can.Message(arbitration_id=cmd.frame_id, data=bytes(raw), is_extended_id=False))
            n += 1
            time.sleep(0.001)
    finally:
        bus.shutdown()
    print(n)


if __name__ == "__main__":
    main()
