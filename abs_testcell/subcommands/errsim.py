"""abs-testcell errsim: inject SocketCAN error frames, as can-utils' canerrsim does.

canerrsim is not in every can-utils (Debian 12 ships 2020.11, without it), so this
builds the same error frames (linux/can/error.h: the error class in the ID, the
controller status in data[1], the error counters in data[6..7]) and sends them with
python-can on any bus: on vcan every socket that listens for error frames receives
them as it would from a real controller; on udp_multicast the peers receive them as
error frames too. The condition names are canerrsim's (BusOff, Restarted, TxWarning...).
"""

from __future__ import annotations

import argparse
import time

from abs_common.cli import subcommand
from abs_common.bus import add_bus_arguments, open_bus, spec_from_args
from abs_common.errframes import CONDITIONS, ConditionError, error_frame
from abs_common.errors import UserError


def add_subparser(sub: argparse._SubParsersAction) -> None:
    p = subcommand(
        sub,
        "errsim",
        help="send SocketCAN error frames (canerrsim's conditions: BusOff, Restarted, TxPassive...)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("conditions", nargs="+", metavar="CONDITION", help=f"one or more of: {', '.join(CONDITIONS)}")
    p.add_argument("--repeat", type=int, default=1, help="send the frame this many times")
    p.add_argument("--gap", type=float, default=0.01, help="seconds between repeats")
    add_bus_arguments(p)
    p.set_defaults(func=_do)


def _do(args: argparse.Namespace) -> int:
    if args.repeat < 1:
        raise UserError(f"--repeat {args.repeat}: expected 1 or more")
    if not 0 <= args.gap <= 3600:
        raise UserError(f"--gap {args.gap:g}: expected 0 to 3600 s")
    try:
        msg = error_frame(args.conditions)
    except ConditionError as exc:
        raise UserError(str(exc)) from None
    bus, _ = open_bus(spec_from_args(args))
    with bus:
        for i in range(args.repeat):
            if i:
                time.sleep(args.gap)
            bus.send(msg)
        time.sleep(0.05)  # let a udp_multicast datagram leave before the socket closes
    return 0
