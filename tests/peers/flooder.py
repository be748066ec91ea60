"""Floods a bus with high-priority frames (IDs 0x001..0x00F, random payloads) as fast
as it can for --seconds; prints how many it sent."""

from __future__ import annotations

import argparse
import os
import time


import can

from abs_common.bus import add_bus_arguments, open_bus, spec_from_args


def main() -> None:
    a = argparse.ArgumentParser()
    add_bus_arguments(a)
    a.add_argument("--seconds", type=float, default=1.0)
    args = a.parse_args()
    bus, _ = open_bus(spec_from_args(args))
    msgs = [can.Message(arbitration_id=1 + i % 15, data=os.urandom(8), is_extended_id=False) for i in range(256)]
    n = 0
    end = time.monotonic() + args.seconds
    try:
        while time.monotonic() < end:
            for m in msgs[:32]:
                try:
                    bus.send(m)
                    n += 1
                except can.CanError:
                    pass
            msgs.append(msgs.pop(0))
    finally:
        bus.shutdown()
    print(n)


if __name__ == "__main__":
    main()
