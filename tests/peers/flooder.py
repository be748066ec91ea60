"""Floods a bus with high-priority frames (IDs 0x001..0x00F, random payloads) as fast
as it can for --seconds; prints how many it sent."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import can  # noqa: E402

from abs_common.bus import BusSpec, open_bus  # noqa: E402


def main() -> None:
    a = argparse.ArgumentParser()
    a.add_argument("-i", "--interface", required=True)
    a.add_argument("-c", "--channel")
    a.add_argument("--bus-kwargs", nargs="*", default=[])
    a.add_argument("--seconds", type=float, default=1.0)
    args = a.parse_args()
    kw = {k: int(v) if v.isdigit() else v for k, v in (x.split("=", 1) for x in args.bus_kwargs)}
    bus, _ = open_bus(BusSpec(args.interface, args.channel, None, kw))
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
